//! One Hive env behind `hive_rl.make`: reset, step and render in Rust, observations as NumPy arrays of
//! the env's element type and shape. `hive_rl/env.py` wraps it in a `gymnasium.Env`.

use std::sync::Mutex;

use hive_common::env::{Action, ActionError, Env, Obs, ObsDtype, ObsVec, Space, registry, scene};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{HiveError, options, space};

/// `obs` as a NumPy array of `shape` (one copy, no conversion).
pub fn array<'py>(py: Python<'py>, obs: Obs<'_>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    Ok(match obs {
        Obs::F32(x) => PyArray1::from_slice(py, x).reshape(shape.to_vec())?.into_any(),
        Obs::U8(x) => PyArray1::from_slice(py, x).reshape(shape.to_vec())?.into_any(),
    })
}

/// The shape of one element of `space` (a `Box`'s own; the flattened length for the others).
pub fn shape_of(space: &Space) -> Vec<usize> {
    match space {
        Space::Box { shape, .. } => shape.clone(),
        other => vec![other.flat_len()],
    }
}

/// An action that does not fit, said as the env's own check says it.
pub fn not_in(space: &Space, action: &Bound<'_, PyAny>) -> PyErr {
    let e = ActionError {
        space: space.clone(),
        action: action.to_string(),
    };
    HiveError::new_err(e.to_string())
}

/// The env and its current observation (behind a lock: a Python object may be shared by threads).
struct Inner {
    env: Box<dyn Env>,
    obs: ObsVec,
    /// The last continuous action (Pendulum's picture shows its torque).
    action: Vec<f32>,
    /// `reset` was called: a step before it is refused, as Gymnasium's order requires.
    reset: bool,
}

impl Inner {
    fn reset(&mut self, seed: Option<u64>) {
        match &mut self.obs {
            ObsVec::F32(o) => self.env.reset(seed, o),
            ObsVec::U8(o) => self.env.reset_u8(seed, o),
        }
        self.action.clear();
        self.reset = true;
    }

    fn step(&mut self, action: Action<'_>) -> hive_common::env::Step {
        match &mut self.obs {
            ObsVec::F32(o) => self.env.step(action, o),
            ObsVec::U8(o) => self.env.step_u8(action, o),
        }
    }
}

/// What a step returns: observation, reward, terminated, truncated, success (see [`PyEnv::step`]).
type StepOut<'py> = (Bound<'py, PyAny>, f64, bool, bool, Option<bool>);

#[pyclass(frozen, name = "Env", module = "hive_rl._hive")]
pub struct PyEnv {
    id: &'static str,
    observation_space: Space,
    obs_shape: Vec<usize>,
    action_space: Space,
    obs_dtype: ObsDtype,
    draws: bool,
    inner: Mutex<Inner>,
}

impl PyEnv {
    fn inner(&self) -> PyResult<std::sync::MutexGuard<'_, Inner>> {
        self.inner
            .lock()
            .map_err(|_| HiveError::new_err(format!("{}: an earlier call failed inside the env", self.id)))
    }

    fn obs_array<'py>(&self, py: Python<'py>, inner: &Inner) -> PyResult<Bound<'py, PyAny>> {
        array(py, inner.obs.as_obs(), &self.obs_shape)
    }
}

#[pymethods]
impl PyEnv {
    /// The env `env_id` built from `options` (its config section's keys).
    #[new]
    #[pyo3(signature = (env_id, options = None))]
    fn new(env_id: &str, options: Option<&Bound<'_, PyDict>>) -> PyResult<PyEnv> {
        let params = options::env_params(env_id, options).map_err(HiveError::new_err)?;
        let env = registry::make(env_id, &params).map_err(|e| HiveError::new_err(e.to_string()))?;
        let entry = registry::entry(env_id).ok_or_else(|| HiveError::new_err(env_id.to_string()))?;
        let observation_space = env.observation_space();
        let obs = ObsVec::zeros(env.obs_dtype(), observation_space.flat_len());
        Ok(PyEnv {
            id: entry.id,
            action_space: env.action_space(),
            obs_dtype: env.obs_dtype(),
            draws: entry.scene,
            obs_shape: shape_of(&observation_space),
            observation_space,
            inner: Mutex::new(Inner {
                env,
                obs,
                action: Vec::new(),
                reset: false,
            }),
        })
    }

    #[getter]
    fn id(&self) -> &'static str {
        self.id
    }

    fn observation_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        space::describe(py, &self.observation_space, self.obs_dtype)
    }

    fn action_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        space::describe(py, &self.action_space, ObsDtype::F32)
    }

    /// The time limit (Gymnasium's `max_episode_steps`), already applied by the env itself.
    #[getter]
    fn max_episode_steps(&self) -> PyResult<Option<usize>> {
        Ok(self.inner()?.env.max_episode_steps())
    }

    #[getter]
    fn reward_threshold(&self) -> PyResult<Option<f64>> {
        Ok(self.inner()?.env.reward_threshold())
    }

    /// Whether `render` can draw this env.
    #[getter]
    fn draws(&self) -> bool {
        self.draws
    }

    /// Gymnasium's `reset(seed)`: `None` continues the env's generator.
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(&self, py: Python<'py>, seed: Option<u64>) -> PyResult<Bound<'py, PyAny>> {
        let mut guard = self.inner()?;
        let inner = &mut *guard;
        py.detach(|| inner.reset(seed));
        self.obs_array(py, inner)
    }

    /// One step: `(obs, reward, terminated, truncated, success)`, `success` being `None` unless the
    /// episode ended on an env that judges success. A discrete action is an integer, a continuous one
    /// a float32 vector.
    fn step<'py>(&self, py: Python<'py>, action: &Bound<'py, PyAny>) -> PyResult<StepOut<'py>> {
        let mut guard = self.inner()?;
        let inner = &mut *guard;
        if !inner.reset {
            return Err(HiveError::new_err(format!("{}: call reset before step", self.id)));
        }
        let step = match &self.action_space {
            Space::Discrete(n) => {
                let a = action.extract::<usize>().ok().filter(|a| a < n);
                let a = a.ok_or_else(|| not_in(&self.action_space, action))?;
                py.detach(|| inner.step(Action::Discrete(a)))
            }
            Space::Box { .. } => {
                let a: PyReadonlyArray1<'py, f32> = action.extract()?;
                let a = a.as_slice()?;
                if a.len() != self.action_space.flat_len() {
                    return Err(not_in(&self.action_space, action));
                }
                let step = py.detach(|| inner.step(Action::Continuous(a)));
                inner.action.clear();
                inner.action.extend_from_slice(a);
                step
            }
            Space::MultiDiscrete(_) => {
                let a: Vec<usize> = action.extract().map_err(|_| not_in(&self.action_space, action))?;
                let space = &self.action_space;
                space
                    .check_action(Action::MultiDiscrete(&a))
                    .map_err(|e| HiveError::new_err(e.to_string()))?;
                py.detach(|| inner.step(Action::MultiDiscrete(&a)))
            }
        };
        let done = step.terminated || step.truncated;
        let success = if done { inner.env.success() } else { None };
        let obs = self.obs_array(py, inner)?;
        Ok((obs, step.reward, step.terminated, step.truncated, success))
    }

    /// The current state drawn as `(height, width, 3)` uint8 RGB (as `hive eval --render` draws it),
    /// or `None` for an env that does not draw.
    fn render<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let inner = self.inner()?;
        let picture = inner.env.scene().or_else(|| match &inner.obs {
            ObsVec::F32(o) => scene::from_observation(
                self.id,
                o,
                (!inner.action.is_empty()).then_some(&inner.action[..]),
            ),
            ObsVec::U8(_) => None,
        });
        let Some(picture) = picture else {
            return Ok(None);
        };
        let frame = py
            .detach(|| hive_deploy::render::rasterize(&picture, ""))
            .map_err(HiveError::new_err)?;
        let shape = [frame.height as usize, frame.width as usize, 3];
        Ok(Some(array(py, Obs::U8(&frame.rgb), &shape)?))
    }
}

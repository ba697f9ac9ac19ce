//! Many Hive envs of one id behind `hive_rl.make_vec`: common's [`VecEnv`] stepped in Rust, all envs in
//! one call with the GIL released, with Gymnasium 1.x's next-step autoreset. Each step hands back one
//! NumPy array per output (observations `(num_envs, *shape)`), not one per env.
//! `hive_rl/vector.py` wraps it in a `gymnasium.vector.VectorEnv`.

use std::sync::Mutex;

use hive_common::env::{Action, Autoreset, ObsDtype, Space, VecEnv};
use numpy::{PyArray1, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::env::{array, not_in, shape_of};
use crate::{HiveError, options};

/// The returns and lengths of the episodes that ended in a step, at their envs' places (0 elsewhere),
/// and which envs those are: `RecordEpisodeStatistics`'s `info["episode"]` `r`, `l` and `_episode`.
type Episodes<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<bool>>,
);

/// What a step returns: observations, rewards, terminated, truncated, and the finished episodes if any.
type StepOut<'py> = (
    Bound<'py, PyAny>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Option<Episodes<'py>>,
);

#[pyclass(frozen, name = "VecEnv", module = "hive_rl._hive")]
pub struct PyVecEnv {
    num_envs: usize,
    observation_space: Space,
    action_space: Space,
    obs_dtype: ObsDtype,
    /// `(num_envs, *shape of one observation)`.
    batch_shape: Vec<usize>,
    inner: Mutex<VecEnv>,
}

impl PyVecEnv {
    fn inner(&self) -> PyResult<std::sync::MutexGuard<'_, VecEnv>> {
        self.inner
            .lock()
            .map_err(|_| HiveError::new_err("an earlier call failed inside the vector env"))
    }
}

#[pymethods]
impl PyVecEnv {
    /// `num_envs` envs of `env_id` built from `options` (its config section's keys).
    #[new]
    #[pyo3(signature = (env_id, num_envs, options = None))]
    fn new(env_id: &str, num_envs: usize, options: Option<&Bound<'_, PyDict>>) -> PyResult<PyVecEnv> {
        if num_envs == 0 {
            return Err(HiveError::new_err("num_envs must be at least 1"));
        }
        let params = options::env_params(env_id, options).map_err(HiveError::new_err)?;
        let v = VecEnv::with_params(env_id, &params, num_envs, 0)
            .map_err(|e| HiveError::new_err(e.to_string()))?
            .with_autoreset(Autoreset::NextStep);
        let mut batch_shape = vec![num_envs];
        batch_shape.extend(shape_of(v.observation_space()));
        Ok(PyVecEnv {
            num_envs,
            observation_space: v.observation_space().clone(),
            action_space: v.action_space().clone(),
            obs_dtype: v.obs_dtype(),
            batch_shape,
            inner: Mutex::new(v),
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// One env's observation space.
    fn observation_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        crate::space::describe(py, &self.observation_space, self.obs_dtype)
    }

    /// One env's action space.
    fn action_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        crate::space::describe(py, &self.action_space, ObsDtype::F32)
    }

    /// Reset every env, env `i` with seed `seed + i` (Gymnasium's rule), or all continuing their
    /// generators for `None`.
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(&self, py: Python<'py>, seed: Option<u64>) -> PyResult<Bound<'py, PyAny>> {
        let mut guard = self.inner()?;
        let v = &mut *guard;
        py.detach(|| v.reset_with(seed));
        array(py, v.observations(), &self.batch_shape)
    }

    /// Step every env: `actions` is `(num_envs,)` int64 for a discrete space, `(num_envs, n)` float32
    /// for a continuous one, `(num_envs, n)` int64 for a multi-discrete one.
    fn step<'py>(&self, py: Python<'py>, actions: &Bound<'py, PyAny>) -> PyResult<StepOut<'py>> {
        let mut guard = self.inner()?;
        let v = &mut *guard;
        let result = match &self.action_space {
            Space::Discrete(_) | Space::MultiDiscrete(_) => {
                let a: PyReadonlyArrayDyn<'py, i64> = actions.extract()?;
                let a: Vec<usize> = a
                    .as_slice()?
                    .iter()
                    .map(|&x| usize::try_from(x))
                    .collect::<Result<_, _>>()
                    .map_err(|_| not_in(&self.action_space, actions))?;
                if let Space::MultiDiscrete(n) = &self.action_space {
                    let per: Vec<Action<'_>> = a.chunks(n.len().max(1)).map(Action::MultiDiscrete).collect();
                    py.detach(|| v.step(&per))
                } else {
                    py.detach(|| v.step_discrete(&a))
                }
            }
            Space::Box { .. } => {
                let a: PyReadonlyArrayDyn<'py, f32> = actions.extract()?;
                let a = a.as_slice()?;
                py.detach(|| v.step_continuous(a))
            }
        };
        result.map_err(|e| HiveError::new_err(e.to_string()))?;
        let obs = array(py, v.observations(), &self.batch_shape)?;
        let terminated = PyArray1::from_slice(py, v.terminated());
        let truncated = PyArray1::from_slice(py, v.truncated());
        let episodes = (!v.finished_episodes().is_empty()).then(|| {
            let k = self.num_envs;
            let (mut r, mut l, mut done) = (vec![0.0; k], vec![0i64; k], vec![false; k]);
            let ended = (0..k).filter(|&i| v.terminated()[i] || v.truncated()[i]);
            for (i, e) in ended.zip(v.finished_episodes()) {
                (r[i], l[i], done[i]) = (e.ret, e.len as i64, true);
            }
            (
                PyArray1::from_vec(py, r),
                PyArray1::from_vec(py, l),
                PyArray1::from_vec(py, done),
            )
        });
        Ok((
            obs,
            PyArray1::from_slice(py, v.rewards_f64()),
            terminated,
            truncated,
            episodes,
        ))
    }
}

//! A trained policy behind `hive_rl.load`: the checkpoint `hive eval RUN` acts with
//! (`hive_learner::eval::load_checkpoint`, so a bad one is refused in its words), its network run in
//! Rust on a batch of observations with the GIL released, after the checkpoint's observation
//! normaliser as evaluation applies it.

use std::path::Path;
use std::sync::Mutex;

use hive_common::algorithm::Algorithm;
use hive_common::env::{ObsDtype, Space, registry};
use hive_common::network::{actor_critic, drone_cnn, q_network};
use hive_common::nn::{ActorCritic, ActorCriticWorkspace, Spec, Workspace, categorical, gaussian};
use hive_common::normalize::RunningMeanStd;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::HiveError;
use crate::env::shape_of;

/// Evaluation's clip of normalised observations (`hive_common::eval`).
const OBS_CLIP: f64 = 10.0;

/// The network of the checkpoint's algorithm, as `hive_learner::eval::evaluate_checkpoint` picks it.
enum Net {
    /// PPO and PPO-CMA: logits or Gaussian means.
    ActorCritic(ActorCritic, Box<ActorCriticWorkspace>),
    /// DQN (and the drone's): Q-values, ε-greedy with `dqn.exploration_final_eps` when sampled.
    Q {
        spec: Spec,
        ws: Box<Workspace>,
        eps: f64,
    },
}

struct Inner {
    net: Net,
    params: Vec<f32>,
    obs_norm: Option<RunningMeanStd>,
    rng: ChaCha8Rng,
    /// Normalised observations (f32 only), and PPO-CMA's per-row log-stds.
    seen: Vec<f32>,
    rows: Vec<f32>,
}

/// What one `act` is given: `n` observations of either element type, flat.
enum Batch<'a> {
    F32(&'a [f32]),
    U8(&'a [u8]),
}

#[pyclass(frozen, name = "Policy", module = "hive_rl._hive")]
pub struct PyPolicy {
    path: String,
    algo: String,
    env_id: String,
    env_steps: u64,
    obs_dtype: ObsDtype,
    obs_shape: Vec<usize>,
    action_space: Space,
    inner: Mutex<Inner>,
}

fn refused(e: impl std::fmt::Display) -> PyErr {
    HiveError::new_err(e.to_string())
}

impl Inner {
    /// Discrete actions into `ints`, continuous ones into `floats` (`n × dims`, clipped to the bounds).
    fn act(
        &mut self,
        obs: Batch<'_>,
        n: usize,
        space: &Space,
        sample: bool,
        ints: &mut [usize],
        floats: &mut [f32],
    ) -> Result<(), String> {
        let obs = match (obs, &self.obs_norm) {
            (Batch::F32(x), Some(s)) => {
                self.seen.clear();
                self.seen.extend_from_slice(x);
                s.normalize(&mut self.seen, OBS_CLIP);
                Batch::F32(&self.seen)
            }
            (other, _) => other,
        };
        let e = |e: hive_common::nn::NnError| e.to_string();
        match &mut self.net {
            Net::ActorCritic(net, ws) => {
                let (out, _) = match obs {
                    Batch::F32(x) => ws.forward(net, &self.params, x, n),
                    Batch::U8(x) => ws.forward_u8(net, &self.params, x, n),
                }
                .map_err(e)?;
                match space {
                    Space::Box { low, high, .. } => {
                        floats.copy_from_slice(out);
                        if sample {
                            let mean = floats.to_vec();
                            let per_row = net.variance().is_some() && matches!(obs, Batch::F32(_));
                            if per_row {
                                self.rows.resize(mean.len(), 0.0);
                                if let Batch::F32(x) = obs {
                                    ws.log_std_rows(net, &self.params, x, n, &mut self.rows)
                                        .map_err(e)?;
                                }
                                gaussian::sample_per_row(&mean, &self.rows, low.len(), &mut self.rng, floats)
                                    .map_err(e)?;
                            } else {
                                gaussian::sample(&mean, net.log_std(&self.params), &mut self.rng, floats)
                                    .map_err(e)?;
                            }
                        }
                        for row in floats.chunks_exact_mut(low.len()) {
                            for (j, a) in row.iter_mut().enumerate() {
                                *a = a.clamp(low[j], high[j]);
                            }
                        }
                    }
                    _ if sample => {
                        categorical::sample(out, net.head().size(), &mut self.rng, ints).map_err(e)?
                    }
                    _ => categorical::argmax(out, net.head().size(), ints).map_err(e)?,
                }
            }
            Net::Q { spec, ws, eps } => {
                let q = match obs {
                    Batch::F32(x) => ws.forward(spec, &self.params, x, n),
                    Batch::U8(x) => ws.forward_u8(spec, &self.params, x, n),
                }
                .map_err(e)?;
                let actions = spec.output_size();
                categorical::argmax(q, actions, ints).map_err(e)?;
                if sample && *eps > 0.0 {
                    for a in ints.iter_mut() {
                        if self.rng.random::<f64>() < *eps {
                            *a = self.rng.random_range(0..actions);
                        }
                    }
                }
            }
        }
        Ok(())
    }
}

#[pymethods]
impl PyPolicy {
    /// The policy of `target`: a run directory (its newest checkpoint) or a checkpoint file. `seed`
    /// seeds the generator of sampled actions.
    #[new]
    #[pyo3(signature = (target, seed = 0))]
    fn new(py: Python<'_>, target: std::path::PathBuf, seed: u64) -> PyResult<PyPolicy> {
        let loaded = py
            .detach(|| hive_learner::eval::load_checkpoint(Path::new(&target)))
            .map_err(refused)?;
        let cfg = &loaded.config;
        let env = registry::make(&cfg.run.env, &cfg.final_env_params()).map_err(refused)?;
        let net = match Algorithm::of(cfg).map_err(refused)? {
            Algorithm::DroneDqn | Algorithm::Dqn => {
                let (spec, _) = if Algorithm::of(cfg) == Ok(Algorithm::DroneDqn) {
                    drone_cnn(cfg)
                } else {
                    q_network(cfg)
                }
                .map_err(refused)?;
                let ws = Box::new(Workspace::new(&spec));
                let eps = if Algorithm::of(cfg) == Ok(Algorithm::Dqn) {
                    cfg.dqn.exploration_final_eps
                } else {
                    0.0
                };
                Net::Q { spec, ws, eps }
            }
            Algorithm::CmaEs => {
                let net = hive_learner::cmaes_policy::network(cfg).map_err(refused)?;
                let ws = Box::new(ActorCriticWorkspace::new(&net));
                Net::ActorCritic(net, ws)
            }
            Algorithm::Ppo | Algorithm::PpoCma => {
                let net = actor_critic(cfg).map_err(refused)?;
                let ws = Box::new(ActorCriticWorkspace::new(&net));
                Net::ActorCritic(net, ws)
            }
        };
        let ckpt = loaded.checkpoint;
        Ok(PyPolicy {
            path: loaded.path.display().to_string(),
            algo: cfg.run.algo.clone(),
            env_id: cfg.run.env.clone(),
            env_steps: ckpt.env_steps,
            obs_dtype: env.obs_dtype(),
            obs_shape: shape_of(&env.observation_space()),
            action_space: env.action_space(),
            inner: Mutex::new(Inner {
                net,
                params: ckpt.weights,
                obs_norm: ckpt.obs_norm,
                rng: ChaCha8Rng::seed_from_u64(seed),
                seen: Vec::new(),
                rows: Vec::new(),
            }),
        })
    }

    /// `{"checkpoint", "algo", "env", "trained_env_steps"}`, as `hive eval` names them.
    fn describe<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("checkpoint", &self.path)?;
        d.set_item("algo", &self.algo)?;
        d.set_item("env", &self.env_id)?;
        d.set_item("trained_env_steps", self.env_steps)?;
        Ok(d)
    }

    /// One observation's shape (a batch adds a leading axis).
    #[getter]
    fn obs_shape(&self) -> Vec<usize> {
        self.obs_shape.clone()
    }

    /// `float32` or `uint8`.
    #[getter]
    fn obs_dtype(&self) -> &'static str {
        match self.obs_dtype {
            ObsDtype::F32 => "float32",
            ObsDtype::U8 => "uint8",
        }
    }

    /// The env's action space, as `hive_rl.spaces.space_from` reads it.
    fn action_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        crate::space::describe(py, &self.action_space, ObsDtype::F32)
    }

    /// Actions for a batch `obs` of shape `(n, *obs_shape)` (C-contiguous, the policy's dtype): int64
    /// `(n,)` for a discrete space, float32 `(n, dims)` clipped to the bounds for a continuous one.
    /// Greedy (argmax, the Gaussian mean) unless `deterministic` is false.
    #[pyo3(signature = (obs, deterministic = true))]
    fn act_batch<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        deterministic: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let one: usize = self.obs_shape.iter().product();
        let mut guard = self
            .inner
            .lock()
            .map_err(|_| HiveError::new_err("an earlier call failed inside the policy"))?;
        let inner = &mut *guard;
        let (f32s, u8s);
        let (batch, shape) = match self.obs_dtype {
            ObsDtype::F32 => {
                f32s = obs.extract::<PyReadonlyArrayDyn<'py, f32>>()?;
                (Batch::F32(f32s.as_slice()?), f32s.shape().to_vec())
            }
            ObsDtype::U8 => {
                u8s = obs.extract::<PyReadonlyArrayDyn<'py, u8>>()?;
                (Batch::U8(u8s.as_slice()?), u8s.shape().to_vec())
            }
        };
        if shape.len() != self.obs_shape.len() + 1 || shape[1..] != self.obs_shape[..] {
            return Err(HiveError::new_err(format!(
                "observations of shape {shape:?}: this policy ({}) takes {:?} or a batch (n, {})",
                self.env_id,
                self.obs_shape,
                self.obs_shape
                    .iter()
                    .map(|d| d.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        let n = shape[0];
        debug_assert_eq!(
            n * one,
            match batch {
                Batch::F32(x) => x.len(),
                Batch::U8(x) => x.len(),
            }
        );
        let space = &self.action_space;
        let dims = match space {
            Space::Box { .. } => space.flat_len(),
            _ => 0,
        };
        let (mut ints, mut floats) = (
            vec![0usize; if dims == 0 { n } else { 0 }],
            vec![0.0f32; n * dims],
        );
        py.detach(|| inner.act(batch, n, space, !deterministic, &mut ints, &mut floats))
            .map_err(HiveError::new_err)?;
        Ok(if dims == 0 {
            PyArray1::from_vec(py, ints.into_iter().map(|a| a as i64).collect()).into_any()
        } else {
            PyArray1::from_vec(py, floats).reshape([n, dims])?.into_any()
        })
    }
}

//! K environments of one id stepped together, with auto-reset in the same step.
//!
//! Semantics (SB3 / CleanRL style, Gymnasium's `AutoresetMode.SAME_STEP`, which
//! `tests/tests/gymnasium_exact.rs` checks bit for bit against Gymnasium's `SyncVectorEnv`):
//! - [`VecEnv::new`] resets env `i` with seed `seed + i`; later auto-resets pass no seed, so each env
//!   keeps drawing from its own generator (as Gymnasium's vector envs do).
//! - After a step, [`VecEnv::obs`] holds, for an env whose episode just ended (terminated *or*
//!   truncated), the first observation of its next episode; the true last observation of the finished
//!   episode is in [`VecEnv::final_obs`], so PPO can bootstrap a truncated episode from it.
//! - Per-env return and length are accumulated (like `RecordEpisodeStatistics`) and reported in
//!   [`VecEnv::finished_episodes`] for the episodes that ended in the last step.
//! - [`Autoreset::NextStep`] (Gymnasium 1.x's default, for the Python bindings) instead leaves a finished
//!   env's last observation in [`VecEnv::obs`] and resets it on the next step, which ignores its action
//!   and reports reward 0, not terminated, not truncated. Each env draws from its own generator either
//!   way, so the two modes see the same episodes; only when a reset is shown differs.
//!
//! All buffers are flat and allocated once; a step does not allocate. The envs are `Box<dyn Env>`:
//! an earlier version dispatched on the concrete env types and measured no faster (the bench
//! `cargo bench -p hive-common --bench envs` showed the two within noise for all four envs).

use super::registry::{self, EnvError, EnvParams};
use super::{Action, ActionError, Env, Obs, ObsDtype, ObsElem, Space, UnknownEnv, make};
use crate::state::{self, StateError};

/// Return and length of one finished episode.
#[derive(Debug, Clone, Copy, PartialEq, bincode::Encode, bincode::Decode)]
pub struct EpisodeStats {
    pub ret: f64,
    pub len: usize,
}

/// A step request that does not fit the vector.
#[derive(Debug, Clone, PartialEq)]
pub enum VecStepError {
    /// The action slice has the wrong length (`expected` = envs × flattened action length).
    WrongLength { expected: usize, got: usize },
    /// Env `env` was given an action outside its action space.
    Action { env: usize, error: ActionError },
}

impl std::fmt::Display for VecStepError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            VecStepError::WrongLength { expected, got } => {
                write!(
                    f,
                    "expected {expected} action values (one per env and action dimension), got {got}"
                )
            }
            VecStepError::Action { env, error } => write!(f, "env {env}: {error}"),
        }
    }
}

impl std::error::Error for VecStepError {}

/// The current observation of every env and the true last one of those whose episode just ended, of the
/// envs' element type.
struct Frames<T> {
    obs: Vec<T>,
    final_obs: Vec<T>,
}

impl<T: ObsElem> Frames<T> {
    fn new(len: usize) -> Frames<T> {
        Frames {
            obs: vec![T::default(); len],
            final_obs: vec![T::default(); len],
        }
    }
}

/// [`Frames`] of `f32` or of `u8`: matched once per vector step, not per env.
enum AnyFrames {
    F32(Frames<f32>),
    U8(Frames<u8>),
}

impl AnyFrames {
    fn obs(&self) -> Obs<'_> {
        match self {
            AnyFrames::F32(f) => Obs::F32(&f.obs),
            AnyFrames::U8(f) => Obs::U8(&f.obs),
        }
    }

    fn final_obs(&self) -> Obs<'_> {
        match self {
            AnyFrames::F32(f) => Obs::F32(&f.final_obs),
            AnyFrames::U8(f) => Obs::U8(&f.final_obs),
        }
    }

    /// Appends the observations and the episode counters, as one tuple (for `f32` the encoding
    /// checkpoints have always had).
    fn append_state(&self, ep_ret: &[f64], ep_len: &[usize], out: &mut Vec<u8>) {
        match self {
            AnyFrames::F32(f) => state::append(&(&f.obs, ep_ret, ep_len), out),
            AnyFrames::U8(f) => state::append(&(&f.obs, ep_ret, ep_len), out),
        }
    }

    /// Decodes what [`Self::append_state`] wrote, as this element type: the observations (no final
    /// ones) and the episode counters.
    fn read_state(&self, into: &str, bytes: &[u8]) -> Result<(AnyFrames, Vec<f64>, Vec<usize>), StateError> {
        fn frames<T>(obs: Vec<T>) -> Frames<T> {
            Frames {
                obs,
                final_obs: Vec::new(),
            }
        }
        Ok(match self {
            AnyFrames::F32(_) => {
                let (obs, ep_ret, ep_len) = state::read(into, bytes)?;
                (AnyFrames::F32(frames(obs)), ep_ret, ep_len)
            }
            AnyFrames::U8(_) => {
                let (obs, ep_ret, ep_len) = state::read(into, bytes)?;
                (AnyFrames::U8(frames(obs)), ep_ret, ep_len)
            }
        })
    }

    /// Takes the observations of `decoded`, which [`Self::read_state`] made for this element type.
    fn set_obs(&mut self, decoded: AnyFrames) {
        match (self, decoded) {
            (AnyFrames::F32(f), AnyFrames::F32(d)) => f.obs = d.obs,
            (AnyFrames::U8(f), AnyFrames::U8(d)) => f.obs = d.obs,
            _ => unreachable!("read_state decodes the frames' own element type"),
        }
    }
}

/// When a finished env starts its next episode (Gymnasium's `AutoresetMode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Autoreset {
    /// In the step that ended the episode (SB3, CleanRL; what training uses).
    #[default]
    SameStep,
    /// In the step after it, which ignores that env's action (Gymnasium 1.x's vector envs).
    NextStep,
}

/// The per-step outputs and the episode bookkeeping, all flat.
struct Buffers {
    obs_dim: usize,
    autoreset: Autoreset,
    /// Envs whose episode ended in the last step and that reset in the next ([`Autoreset::NextStep`]).
    pending_reset: Vec<bool>,
    rewards: Vec<f32>,
    /// The rewards as the envs gave them (Gymnasium's vector envs return `float64`).
    rewards_f64: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    has_final: Vec<bool>,
    ep_ret: Vec<f64>,
    ep_len: Vec<usize>,
    finished: Vec<EpisodeStats>,
    /// Whether each finished episode met its env's success condition ([`Env::success`]), beside `finished`.
    finished_success: Vec<Option<bool>>,
}

impl Buffers {
    /// Step every env with `action(i)`, auto-resetting finished ones.
    #[inline(always)]
    fn step_all<'a>(
        &mut self,
        frames: &mut AnyFrames,
        envs: &mut [Box<dyn Env>],
        action: impl Fn(usize) -> Action<'a>,
    ) {
        match frames {
            AnyFrames::F32(f) => self.step_frames(f, envs, action),
            AnyFrames::U8(f) => self.step_frames(f, envs, action),
        }
    }

    #[inline(always)]
    fn step_frames<'a, T: ObsElem>(
        &mut self,
        f: &mut Frames<T>,
        envs: &mut [Box<dyn Env>],
        action: impl Fn(usize) -> Action<'a>,
    ) {
        let d = self.obs_dim;
        self.finished.clear();
        self.finished_success.clear();
        for (i, env) in envs.iter_mut().enumerate() {
            let obs = &mut f.obs[i * d..(i + 1) * d];
            if self.pending_reset[i] {
                self.pending_reset[i] = false;
                T::reset(env.as_mut(), None, obs);
                self.rewards[i] = 0.0;
                self.rewards_f64[i] = 0.0;
                self.terminated[i] = false;
                self.truncated[i] = false;
                self.has_final[i] = false;
                continue;
            }
            let step = T::step(env.as_mut(), action(i), obs);
            self.rewards[i] = step.reward as f32;
            self.rewards_f64[i] = step.reward;
            self.terminated[i] = step.terminated;
            self.truncated[i] = step.truncated;
            self.ep_ret[i] += step.reward;
            self.ep_len[i] += 1;
            let done = step.terminated || step.truncated;
            self.has_final[i] = done;
            if done {
                f.final_obs[i * d..(i + 1) * d].copy_from_slice(obs);
                self.finished.push(EpisodeStats {
                    ret: self.ep_ret[i],
                    len: self.ep_len[i],
                });
                self.finished_success.push(env.success());
                self.ep_ret[i] = 0.0;
                self.ep_len[i] = 0;
                match self.autoreset {
                    Autoreset::SameStep => T::reset(env.as_mut(), None, obs),
                    Autoreset::NextStep => self.pending_reset[i] = true,
                }
            }
        }
    }
}

/// Reset env `i` of `envs` with seed `seed + i` (or with none) into its `d` values of `obs`.
fn reset_frames<T: ObsElem>(envs: &mut [Box<dyn Env>], seed: Option<u64>, d: usize, obs: &mut [T]) {
    for (i, env) in envs.iter_mut().enumerate() {
        T::reset(
            env.as_mut(),
            seed.map(|s| s.wrapping_add(i as u64)),
            &mut obs[i * d..(i + 1) * d],
        );
    }
}

/// What a vector of envs of one id shares.
struct Meta {
    id: &'static str,
    observation_space: Space,
    action_space: Space,
    max_episode_steps: Option<usize>,
    reward_threshold: Option<f64>,
}

impl Meta {
    fn of(e: &dyn Env) -> Meta {
        Meta {
            id: e.id(),
            observation_space: e.observation_space(),
            action_space: e.action_space(),
            max_episode_steps: e.max_episode_steps(),
            reward_threshold: e.reward_threshold(),
        }
    }
}

/// K envs of one id stepped together. See the module documentation for the auto-reset semantics.
pub struct VecEnv {
    envs: Vec<Box<dyn Env>>,
    id: &'static str,
    observation_space: Space,
    action_space: Space,
    max_episode_steps: Option<usize>,
    reward_threshold: Option<f64>,
    frames: AnyFrames,
    buf: Buffers,
}

impl VecEnv {
    /// `k` envs of `id` with the registry's default parameters; env `i` is reset with seed `seed + i`
    /// (wrapping).
    pub fn new(id: &str, k: usize, seed: u64) -> Result<VecEnv, UnknownEnv> {
        let meta = Meta::of(make(id)?.as_ref());
        let envs = (0..k).map(|_| make(id)).collect::<Result<Vec<_>, _>>()?;
        Ok(Self::assemble(meta, envs, seed))
    }

    /// [`Self::new`] with the envs built from `params` (a config's `Config::env_params`), as the
    /// actors of a run build them.
    pub fn with_params(id: &str, params: &EnvParams, k: usize, seed: u64) -> Result<VecEnv, EnvError> {
        let envs = (0..k)
            .map(|_| registry::make(id, params))
            .collect::<Result<Vec<_>, _>>()?;
        if envs.is_empty() {
            // no env to read the spaces from: the registry's default one describes them
            return Ok(Self::new(id, 0, seed)?);
        }
        Ok(Self::from_envs(envs, seed))
    }

    /// Any envs (of one id and one space; the first one's are used). Panics if `envs` is empty.
    pub fn from_envs(envs: Vec<Box<dyn Env>>, seed: u64) -> VecEnv {
        assert!(!envs.is_empty(), "VecEnv::from_envs needs at least one env");
        let meta = Meta::of(envs[0].as_ref());
        Self::assemble(meta, envs, seed)
    }

    fn assemble(meta: Meta, envs: Vec<Box<dyn Env>>, seed: u64) -> VecEnv {
        let Meta {
            id,
            observation_space,
            action_space,
            max_episode_steps,
            reward_threshold,
        } = meta;
        let k = envs.len();
        let d = observation_space.flat_len();
        let frames = match envs[0].obs_dtype() {
            ObsDtype::F32 => AnyFrames::F32(Frames::new(k * d)),
            ObsDtype::U8 => AnyFrames::U8(Frames::new(k * d)),
        };
        let buf = Buffers {
            obs_dim: d,
            autoreset: Autoreset::SameStep,
            pending_reset: vec![false; k],
            rewards: vec![0.0; k],
            rewards_f64: vec![0.0; k],
            terminated: vec![false; k],
            truncated: vec![false; k],
            has_final: vec![false; k],
            ep_ret: vec![0.0; k],
            ep_len: vec![0; k],
            finished: Vec::with_capacity(k),
            finished_success: Vec::with_capacity(k),
        };
        let mut v = VecEnv {
            envs,
            id,
            observation_space,
            action_space,
            max_episode_steps,
            reward_threshold,
            frames,
            buf,
        };
        v.reset(seed);
        v
    }

    /// Reset every env, env `i` with seed `seed + i`, and clear the episode statistics.
    pub fn reset(&mut self, seed: u64) {
        self.reset_with(Some(seed));
    }

    /// [`Self::reset`], or with `None` every env continues its own generator (Gymnasium's
    /// `reset(seed=None)`).
    pub fn reset_with(&mut self, seed: Option<u64>) {
        let b = &mut self.buf;
        let d = b.obs_dim;
        match &mut self.frames {
            AnyFrames::F32(f) => reset_frames(&mut self.envs, seed, d, &mut f.obs),
            AnyFrames::U8(f) => reset_frames(&mut self.envs, seed, d, &mut f.obs),
        }
        b.pending_reset.fill(false);
        b.rewards.fill(0.0);
        b.rewards_f64.fill(0.0);
        b.terminated.fill(false);
        b.truncated.fill(false);
        b.has_final.fill(false);
        b.ep_ret.fill(0.0);
        b.ep_len.fill(0);
        b.finished.clear();
        b.finished_success.clear();
    }

    /// Reset finished envs as `mode` says from now on ([`Autoreset::SameStep`] unless set).
    /// [`Self::save_state`] does not keep a pending [`Autoreset::NextStep`] reset: checkpoints are
    /// written by training, which resets in the same step.
    pub fn with_autoreset(mut self, mode: Autoreset) -> VecEnv {
        self.buf.autoreset = mode;
        self
    }

    /// Step env `i` with the discrete action `actions[i]`.
    pub fn step_discrete(&mut self, actions: &[usize]) -> Result<(), VecStepError> {
        let k = self.num_envs();
        if actions.len() != k {
            return Err(VecStepError::WrongLength {
                expected: k,
                got: actions.len(),
            });
        }
        let n = match self.action_space {
            Space::Discrete(n) => n,
            _ => 0,
        };
        if let Some(env) = actions.iter().position(|&a| a >= n) {
            let error = self
                .action_space
                .check_action(Action::Discrete(actions[env]))
                .unwrap_err();
            return Err(VecStepError::Action { env, error });
        }
        let b = &mut self.buf;
        b.step_all(&mut self.frames, &mut self.envs, |i| Action::Discrete(actions[i]));
        Ok(())
    }

    /// Step env `i` with the continuous action `actions[i * a .. (i + 1) * a]`, `a` being the
    /// flattened action length.
    pub fn step_continuous(&mut self, actions: &[f32]) -> Result<(), VecStepError> {
        let a = match self.action_space {
            Space::Box { .. } => self.action_space.flat_len(),
            _ => {
                let error = self
                    .action_space
                    .check_action(Action::Continuous(actions))
                    .unwrap_err();
                return Err(VecStepError::Action { env: 0, error });
            }
        };
        let expected = self.num_envs() * a;
        if actions.len() != expected {
            return Err(VecStepError::WrongLength {
                expected,
                got: actions.len(),
            });
        }
        let b = &mut self.buf;
        b.step_all(&mut self.frames, &mut self.envs, |i| {
            Action::Continuous(&actions[i * a..(i + 1) * a])
        });
        Ok(())
    }

    /// Step env `i` with `actions[i]`, whatever the space.
    pub fn step(&mut self, actions: &[Action<'_>]) -> Result<(), VecStepError> {
        let k = self.num_envs();
        if actions.len() != k {
            return Err(VecStepError::WrongLength {
                expected: k,
                got: actions.len(),
            });
        }
        for (env, &a) in actions.iter().enumerate() {
            self.action_space
                .check_action(a)
                .map_err(|error| VecStepError::Action { env, error })?;
        }
        let b = &mut self.buf;
        b.step_all(&mut self.frames, &mut self.envs, |i| actions[i]);
        Ok(())
    }

    pub fn id(&self) -> &'static str {
        self.id
    }

    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Flattened observation length of one env.
    pub fn obs_dim(&self) -> usize {
        self.buf.obs_dim
    }

    pub fn observation_space(&self) -> &Space {
        &self.observation_space
    }

    pub fn action_space(&self) -> &Space {
        &self.action_space
    }

    pub fn max_episode_steps(&self) -> Option<usize> {
        self.max_episode_steps
    }

    pub fn reward_threshold(&self) -> Option<f64> {
        self.reward_threshold
    }

    /// The element type of the observations (the envs' [`Env::obs_dtype`]).
    pub fn obs_dtype(&self) -> ObsDtype {
        self.observations().dtype()
    }

    /// The current observations, `num_envs() * obs_dim()` values, env-major, of either element type.
    pub fn observations(&self) -> Obs<'_> {
        self.frames.obs()
    }

    /// [`Self::observations`] as `T`; panics if the envs write another element type (the caller chose
    /// `T` from [`Self::obs_dtype`], so that is a programming error).
    pub fn obs_of<T: ObsElem>(&self) -> &[T] {
        self.typed(self.frames.obs())
    }

    fn typed<'a, T: ObsElem>(&self, obs: Obs<'a>) -> &'a [T] {
        T::of(obs).unwrap_or_else(|| {
            panic!(
                "{} observations are {:?}, read as {:?}",
                self.id,
                obs.dtype(),
                T::DTYPE
            )
        })
    }

    /// The current `f32` observations, `num_envs() * obs_dim()` values, env-major ([`Self::obs_of`]).
    pub fn obs(&self) -> &[f32] {
        self.obs_of::<f32>()
    }

    /// The last step's rewards (the exact `f64` reward rounded to `f32`; returns use the `f64`).
    pub fn rewards(&self) -> &[f32] {
        &self.buf.rewards
    }

    /// The last step's rewards exactly as the envs gave them.
    pub fn rewards_f64(&self) -> &[f64] {
        &self.buf.rewards_f64
    }

    pub fn terminated(&self) -> &[bool] {
        &self.buf.terminated
    }

    pub fn truncated(&self) -> &[bool] {
        &self.buf.truncated
    }

    /// The true last `T` observation of env `i`'s episode if it ended in the last step; panics as
    /// [`Self::obs_of`] does for another element type.
    pub fn final_obs_of<T: ObsElem>(&self, i: usize) -> Option<&[T]> {
        let d = self.buf.obs_dim;
        let all = self.typed::<T>(self.frames.final_obs());
        self.buf
            .has_final
            .get(i)
            .copied()
            .unwrap_or(false)
            .then(|| &all[i * d..(i + 1) * d])
    }

    /// The true last `f32` observation of env `i`'s episode if it ended in the last step.
    pub fn final_obs(&self, i: usize) -> Option<&[f32]> {
        self.final_obs_of::<f32>(i)
    }

    /// The episodes that ended in the last step, in env order.
    pub fn finished_episodes(&self) -> &[EpisodeStats] {
        &self.buf.finished
    }

    /// Whether each of [`Self::finished_episodes`] met its env's success condition (`None` for an env
    /// without one).
    pub fn finished_successes(&self) -> &[Option<bool>] {
        &self.buf.finished_success
    }

    /// Append the vector's state to `out`: every env's [`Env::save_state`] and the observations and
    /// running episode returns and lengths, so a checkpoint continues every episode exactly.
    pub fn save_state(&self, out: &mut Vec<u8>) {
        let b = &self.buf;
        state::append(&(self.id, self.envs.len() as u64, b.obs_dim as u64), out);
        for env in &self.envs {
            // Each env's bytes behind their length, so loading can hand every env exactly its own.
            state::append_bytes(|out| env.save_state(out), out);
        }
        self.frames.append_state(&b.ep_ret, &b.ep_len, out);
    }

    /// Put back what [`Self::save_state`] wrote. Refused, with nothing changed, for the state of
    /// another env id or another number of envs.
    pub fn load_state(&mut self, bytes: &[u8]) -> Result<(), StateError> {
        let into = format!("a vector of {} {} envs", self.envs.len(), self.id);
        let err = |reason: &str| StateError {
            into: into.clone(),
            reason: reason.to_string(),
        };
        let ((id, k, obs_dim), at): ((String, u64, u64), usize) = state::read_prefix(&into, bytes)?;
        if id != self.id || k != self.envs.len() as u64 || obs_dim != self.buf.obs_dim as u64 {
            return Err(err(&format!("it is the state of {k} {id} envs")));
        }
        let mut env_bytes = Vec::with_capacity(self.envs.len());
        let mut rest = &bytes[at..];
        for _ in &self.envs {
            let (mine, after) = state::split_bytes(&into, rest)?;
            env_bytes.push(mine);
            rest = after;
        }
        let (obs, ep_ret, ep_len) = self.frames.read_state(&into, rest)?;
        let b = &self.buf;
        if obs.obs().len() != self.frames.obs().len()
            || ep_ret.len() != b.ep_ret.len()
            || ep_len.len() != b.ep_len.len()
        {
            return Err(err("its buffers have other lengths"));
        }
        // An env refusing its bytes must leave the vector as it was: keep the old states to put back.
        let mut old = Vec::new();
        self.save_state(&mut old);
        for (i, (env, b)) in self.envs.iter_mut().zip(env_bytes).enumerate() {
            if let Err(e) = env.load_state(b) {
                self.load_state(&old)
                    .map_err(|_| err("its own state did not load back"))?;
                return Err(err(&format!("env {i}: {}", e.reason)));
            }
        }
        self.frames.set_obs(obs);
        let b = &mut self.buf;
        (b.ep_ret, b.ep_len) = (ep_ret, ep_len);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_reset_matches_single_envs_and_keeps_final_obs() {
        let k = 3;
        let mut v = VecEnv::new("CartPole-v1", k, 7).unwrap();
        let mut singles: Vec<_> = (0..k).map(|_| make("CartPole-v1").unwrap()).collect();
        let mut obs = vec![0.0f32; 4];
        let mut want = vec![0.0f32; k * 4];
        for (i, e) in singles.iter_mut().enumerate() {
            e.reset(Some(7 + i as u64), &mut want[i * 4..(i + 1) * 4]);
        }
        assert_eq!(v.obs(), &want[..]);
        let (mut episodes, mut ret) = (0, vec![0.0f64; k]);
        for t in 0..300 {
            let actions: Vec<usize> = (0..k).map(|i| (t * 7 + i * 3) % 5 % 2).collect();
            v.step_discrete(&actions).unwrap();
            let mut finished = Vec::new();
            for (i, e) in singles.iter_mut().enumerate() {
                let s = e.step(Action::Discrete(actions[i]), &mut obs);
                ret[i] += s.reward;
                assert_eq!(v.terminated()[i], s.terminated);
                assert_eq!(v.rewards()[i], s.reward as f32);
                if s.terminated || s.truncated {
                    assert_eq!(v.final_obs(i), Some(&obs[..]));
                    finished.push(ret[i]);
                    ret[i] = 0.0;
                    e.reset(None, &mut obs);
                } else {
                    assert_eq!(v.final_obs(i), None);
                }
                assert_eq!(&v.obs()[i * 4..(i + 1) * 4], &obs[..]);
            }
            let got: Vec<f64> = v.finished_episodes().iter().map(|e| e.ret).collect();
            assert_eq!(got, finished);
            episodes += finished.len();
        }
        assert!(
            episodes > 5,
            "the action pattern should end several episodes, ended {episodes}"
        );
    }

    #[test]
    fn next_step_autoreset_shows_the_same_episodes_one_step_later() {
        // One env, so that the step the next-step vector spends on a reset is a step the same-step
        // vector skips: both then see the same observations, one step apart after each episode's end.
        let mut same = VecEnv::new("CartPole-v1", 1, 5).unwrap();
        let mut next = VecEnv::new("CartPole-v1", 1, 5)
            .unwrap()
            .with_autoreset(Autoreset::NextStep);
        let mut ended = 0;
        for t in 0..100 {
            let pending = next.terminated()[0] || next.truncated()[0];
            next.step_discrete(&[1]).unwrap();
            if pending {
                assert_eq!(next.rewards_f64(), [0.0]);
                assert!(!next.terminated()[0] && !next.truncated()[0] && next.final_obs(0).is_none());
                assert_eq!(next.obs(), same.obs(), "step {t}: the reset");
                continue;
            }
            same.step_discrete(&[1]).unwrap();
            assert_eq!(same.rewards_f64(), next.rewards_f64());
            assert_eq!(same.finished_episodes(), next.finished_episodes());
            assert_eq!(next.obs(), same.final_obs(0).unwrap_or(same.obs()), "step {t}");
            ended += next.finished_episodes().len();
        }
        assert!(ended >= 2, "episodes ended: {ended}");
    }

    #[test]
    fn truncation_is_reported_with_final_obs() {
        let mut v = VecEnv::new("Pendulum-v1", 2, 0).unwrap();
        for t in 1..=200 {
            v.step_continuous(&[0.5, -0.5]).unwrap();
            assert_eq!(v.truncated(), &[t == 200, t == 200]);
        }
        assert!(v.final_obs(0).is_some() && v.final_obs(1).is_some());
        assert_eq!(v.finished_episodes().len(), 2);
        assert_eq!(v.finished_episodes()[0].len, 200);
        v.step_continuous(&[0.0, 0.0]).unwrap();
        assert!(v.final_obs(0).is_none() && v.finished_episodes().is_empty());
    }

    #[test]
    fn bad_actions_are_errors() {
        let mut v = VecEnv::new("Acrobot-v1", 2, 0).unwrap();
        assert!(matches!(
            v.step_discrete(&[0]),
            Err(VecStepError::WrongLength { expected: 2, got: 1 })
        ));
        assert!(matches!(
            v.step_discrete(&[0, 3]),
            Err(VecStepError::Action { env: 1, .. })
        ));
        assert!(v.step_continuous(&[0.0, 0.0]).is_err());
        let mut p = VecEnv::new("Pendulum-v1", 2, 0).unwrap();
        assert!(matches!(
            p.step_continuous(&[0.0]),
            Err(VecStepError::WrongLength { expected: 2, got: 1 })
        ));
        assert!(p.step_discrete(&[0, 0]).is_err());
        assert!(VecEnv::new("Nope-v0", 1, 0).is_err());
    }

    #[test]
    fn from_envs_steps_like_new() {
        let mut a = VecEnv::new("MountainCarContinuous-v0", 2, 3).unwrap();
        let mut b = VecEnv::from_envs(
            vec![
                make("MountainCarContinuous-v0").unwrap(),
                make("MountainCarContinuous-v0").unwrap(),
            ],
            3,
        );
        for t in 0..50 {
            let act = [(t as f32 * 0.37).sin(), 1.5];
            a.step_continuous(&act).unwrap();
            b.step_continuous(&act).unwrap();
            assert_eq!(a.obs(), b.obs());
            assert_eq!(a.rewards(), b.rewards());
        }
    }
}

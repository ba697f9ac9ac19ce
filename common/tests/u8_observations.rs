//! Pixels end to end through `common`, before any pixel env exists: a tiny test-only env that draws `u8`
//! frames goes through `VecEnv` (auto-reset, final frames, state), a rollout layout chosen from its
//! dtype (writer, owned message, validated view) and a conv network's `u8` forward pass.

use hive_common::env::{Action, Env, Obs, ObsDtype, Space, Step, VecEnv};
use hive_common::nn::{Padding, Shape, Spec, Workspace};
use hive_common::shm::{ColumnKind, DType, LayoutError, ObsFormat, OwnedRollout, RolloutLayout};
use hive_common::state::{self, StateError};

const H: usize = 6;
const W: usize = 8;
const EPISODE: usize = 7;

/// A dot on a gradient, moved left or right by the action; the episode ends at the left edge
/// (terminated) or after [`EPISODE`] steps (truncated).
struct Dot {
    x: usize,
    t: usize,
}

impl Dot {
    const ID: &'static str = "Dot-v0";

    fn new() -> Dot {
        Dot { x: 0, t: 0 }
    }

    /// The frame as `T`, from each pixel's `u8` value.
    fn draw<T>(&self, obs: &mut [T], px: impl Fn(u8) -> T) {
        for (i, o) in obs.iter_mut().enumerate() {
            let (r, c) = (i / W, i % W);
            *o = px(if c == self.x { 255 } else { (r * 10 + c) as u8 });
        }
    }

    fn reset_state(&mut self, seed: Option<u64>) {
        self.x = match seed {
            Some(s) => 2 + s as usize % (W - 2),
            None => 2 + (self.x + 3) % (W - 2),
        };
        self.t = 0;
    }

    fn step_state(&mut self, action: Action<'_>) -> Step {
        let Action::Discrete(a) = action else {
            panic!("Dot-v0 takes a discrete action")
        };
        self.x = if a == 0 {
            self.x - 1
        } else {
            (self.x + 1).min(W - 1)
        };
        self.t += 1;
        Step {
            reward: self.x as f64,
            terminated: self.x == 0,
            truncated: self.t == EPISODE,
        }
    }
}

impl Env for Dot {
    fn id(&self) -> &'static str {
        Dot::ID
    }
    fn observation_space(&self) -> Space {
        Space::Box {
            low: vec![0.0; H * W],
            high: vec![255.0; H * W],
            shape: vec![1, H, W],
        }
    }
    fn action_space(&self) -> Space {
        Space::Discrete(2)
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(EPISODE)
    }
    fn obs_dtype(&self) -> ObsDtype {
        ObsDtype::U8
    }
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        self.reset_state(seed);
        self.draw(obs, |p| p as f32 / 255.0);
    }
    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) -> Step {
        let s = self.step_state(action);
        self.draw(obs, |p| p as f32 / 255.0);
        s
    }
    fn reset_u8(&mut self, seed: Option<u64>, obs: &mut [u8]) {
        self.reset_state(seed);
        self.draw(obs, |p| p);
    }
    fn step_u8(&mut self, action: Action<'_>, obs: &mut [u8]) -> Step {
        let s = self.step_state(action);
        self.draw(obs, |p| p);
        s
    }
    fn save_state(&self, out: &mut Vec<u8>) {
        state::append(&(self.x as u64, self.t as u64), out);
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<(), StateError> {
        let (x, t): (u64, u64) = state::read(Dot::ID, bytes)?;
        (self.x, self.t) = (x as usize, t as usize);
        Ok(())
    }
}

fn dots(k: usize, seed: u64) -> VecEnv {
    VecEnv::from_envs(
        (0..k).map(|_| Box::new(Dot::new()) as Box<dyn Env>).collect(),
        seed,
    )
}

fn actions(t: usize, k: usize) -> Vec<usize> {
    (0..k).map(|i| (t + i) % 3 % 2).collect()
}

#[test]
fn vec_env_steps_u8_frames_with_auto_reset_like_single_envs() {
    let k = 3;
    let mut v = dots(k, 4);
    assert_eq!(v.obs_dtype(), ObsDtype::U8);
    let mut singles: Vec<Dot> = (0..k).map(|_| Dot::new()).collect();
    let mut frame = vec![0u8; H * W];
    for (i, e) in singles.iter_mut().enumerate() {
        e.reset_u8(Some(4 + i as u64), &mut frame);
        assert_eq!(&v.obs_of::<u8>()[i * H * W..][..H * W], &frame[..]);
    }
    let mut finished = 0;
    for t in 0..40 {
        let a = actions(t, k);
        v.step_discrete(&a).unwrap();
        for (i, e) in singles.iter_mut().enumerate() {
            let s = e.step_u8(Action::Discrete(a[i]), &mut frame);
            assert_eq!((v.terminated()[i], v.truncated()[i]), (s.terminated, s.truncated));
            if s.terminated || s.truncated {
                assert_eq!(v.final_obs_of::<u8>(i), Some(&frame[..]));
                e.reset_u8(None, &mut frame);
                finished += 1;
            } else {
                assert_eq!(v.final_obs_of::<u8>(i), None);
            }
            assert_eq!(&v.obs_of::<u8>()[i * H * W..][..H * W], &frame[..]);
        }
    }
    assert!(
        finished > 6,
        "the actions should end several episodes, ended {finished}"
    );
    assert!(matches!(v.observations(), Obs::U8(o) if o.len() == k * H * W));
}

#[test]
#[should_panic(expected = "Dot-v0 observations are U8, read as F32")]
fn reading_u8_frames_as_f32_is_refused() {
    dots(1, 0).obs();
}

#[test]
fn u8_vec_env_state_round_trips() {
    let mut v = dots(2, 9);
    v.step_discrete(&[1, 0]).unwrap();
    let mut saved = Vec::new();
    v.save_state(&mut saved);
    let want = v.obs_of::<u8>().to_vec();
    let mut w = dots(2, 1);
    w.load_state(&saved).unwrap();
    assert_eq!(w.obs_of::<u8>(), &want[..]);
    for t in 0..10 {
        v.step_discrete(&actions(t, 2)).unwrap();
        w.step_discrete(&actions(t, 2)).unwrap();
        assert_eq!(v.obs_of::<u8>(), w.obs_of::<u8>());
    }
}

/// A PPO rollout of u8 frames: the layout follows the env's dtype, the writer hands out `u8` columns,
/// the view refuses to read them as `f32` (or a run expecting `f32`), and a conv network runs on the
/// view's frames in place.
#[test]
fn u8_frames_travel_env_to_rollout_to_network() {
    let (n_steps, k) = (8, 3);
    let mut v = dots(k, 2);
    let obs = ObsFormat::of(&v);
    assert_eq!(
        obs,
        ObsFormat {
            len: H * W,
            dtype: DType::U8
        }
    );
    let layout = RolloutLayout::ppo(n_steps, k, obs, 1);
    let mut r = OwnedRollout::new(&layout);
    let d = H * W;
    let mut finals = 0;
    {
        let mut w = r.writer(&layout);
        let c = w.ppo_mut_of::<u8>();
        for t in 0..n_steps {
            c.obs[t * k * d..][..k * d].copy_from_slice(v.obs_of::<u8>());
            let a = actions(t, k);
            v.step_discrete(&a).unwrap();
            for (i, &a) in a.iter().enumerate() {
                c.actions[t * k + i] = a as f32;
                if let Some(f) = v.final_obs_of::<u8>(i) {
                    c.final_obs[finals * d..][..d].copy_from_slice(f);
                    c.final_obs_index[finals] = (t * k + i) as u32;
                    finals += 1;
                }
            }
        }
        c.bootstrap_obs.copy_from_slice(v.obs_of::<u8>());
        w.set_rows(ColumnKind::FinalObs, finals);
        w.set_rows(ColumnKind::FinalObsIndex, finals);
    }
    let view = r.view().unwrap();
    view.check_obs(ObsDtype::U8).unwrap();
    assert!(matches!(
        view.check_obs(ObsDtype::F32),
        Err(LayoutError::WrongDType {
            kind: ColumnKind::Obs,
            expected: DType::F32,
            found: DType::U8
        })
    ));
    assert!(matches!(
        view.obs::<f32>(ColumnKind::Obs),
        Err(LayoutError::WrongDType { .. })
    ));
    let frames = view.obs::<u8>(ColumnKind::Obs).unwrap();
    assert_eq!(frames.len(), n_steps * k * d);
    assert_eq!(
        view.obs::<u8>(ColumnKind::BootstrapObs).unwrap(),
        v.obs_of::<u8>()
    );
    assert_eq!(view.obs::<u8>(ColumnKind::FinalObs).unwrap().len(), finals * d);
    assert!(finals > 0, "the rollout should end an episode");

    let spec = Spec::new(Shape::image(1, H, W))
        .conv2d(4, 3, 1, Padding::Valid)
        .relu()
        .flatten()
        .linear(2)
        .build()
        .unwrap();
    let params: Vec<f32> = (0..spec.num_params())
        .map(|i| ((i * 37 % 11) as f32 - 5.0) / 20.0)
        .collect();
    let batch = n_steps * k;
    let mut ws = Workspace::new(&spec);
    let from_u8 = ws.forward_u8(&spec, &params, frames, batch).unwrap().to_vec();
    let scaled: Vec<f32> = frames.iter().map(|&p| p as f32 / 255.0).collect();
    assert_eq!(from_u8, ws.forward(&spec, &params, &scaled, batch).unwrap());
}

/// DQN transitions of u8 frames: both observation columns are `u8`.
#[test]
fn u8_transitions_have_u8_obs_and_next_obs() {
    let mut v = dots(2, 0);
    let layout = RolloutLayout::transitions(4, 2, ObsFormat::of(&v), 1);
    let mut r = OwnedRollout::new(&layout);
    {
        let mut w = r.writer(&layout);
        let c = w.transitions_mut_of::<u8>();
        c.obs[..2 * H * W].copy_from_slice(v.obs_of::<u8>());
        v.step_discrete(&[1, 1]).unwrap();
        c.next_obs[..2 * H * W].copy_from_slice(v.obs_of::<u8>());
        w.set_steps(1);
    }
    let view = r.view().unwrap();
    view.check_obs(ObsDtype::U8).unwrap();
    assert_eq!(view.obs::<u8>(ColumnKind::NextObs).unwrap(), v.obs_of::<u8>());
    assert_eq!(view.obs::<u8>(ColumnKind::Obs).unwrap().len(), 2 * H * W);
}

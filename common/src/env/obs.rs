//! Observation element types: `f32` vectors (classic control, the drone) or `u8` pixels.
//!
//! A pixel frame travels as `u8` from the env through [`super::VecEnv`] and the rollout's columns to the
//! network, which scales it by 1/255 while packing its input (`nn::Workspace::forward_u8`), so no `f32`
//! copy of a batch of frames is ever made. An env says which it writes with [`super::Env::obs_dtype`];
//! code generic over the two is generic over [`ObsElem`], and code that chooses at run time (the layout
//! of a rollout) matches on [`ObsDtype`].

use super::{Action, Env, Step};

/// Which element type an env's observations are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObsDtype {
    F32,
    /// Pixels, 0..=255; the network reads `x / 255`.
    U8,
}

/// Observations of either element type, borrowed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Obs<'a> {
    F32(&'a [f32]),
    U8(&'a [u8]),
}

impl Obs<'_> {
    pub fn dtype(&self) -> ObsDtype {
        match self {
            Obs::F32(_) => ObsDtype::F32,
            Obs::U8(_) => ObsDtype::U8,
        }
    }

    pub fn len(&self) -> usize {
        match self {
            Obs::F32(x) => x.len(),
            Obs::U8(x) => x.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for u8 {}
}

/// An observation element: `f32` or `u8`, nothing else (sealed), so every bit pattern of a shared-memory
/// column is a valid value of it and a byte column can be viewed as `[Self]` once aligned.
pub trait ObsElem:
    sealed::Sealed
    + Copy
    + Default
    + PartialEq
    + std::fmt::Debug
    + Send
    + Sync
    + bincode::Encode
    + bincode::Decode<()>
    + 'static
{
    const DTYPE: ObsDtype;
    /// [`Env::reset`] or [`Env::reset_u8`].
    fn reset(env: &mut dyn Env, seed: Option<u64>, obs: &mut [Self]);
    /// [`Env::step`] or [`Env::step_u8`].
    fn step(env: &mut dyn Env, action: Action<'_>, obs: &mut [Self]) -> Step;
    /// The slice, if `obs` is of this element type.
    fn of<'a>(obs: Obs<'a>) -> Option<&'a [Self]>;
}

impl ObsElem for f32 {
    const DTYPE: ObsDtype = ObsDtype::F32;

    #[inline(always)]
    fn reset(env: &mut dyn Env, seed: Option<u64>, obs: &mut [f32]) {
        env.reset(seed, obs)
    }

    #[inline(always)]
    fn step(env: &mut dyn Env, action: Action<'_>, obs: &mut [f32]) -> Step {
        env.step(action, obs)
    }

    fn of<'a>(obs: Obs<'a>) -> Option<&'a [f32]> {
        match obs {
            Obs::F32(x) => Some(x),
            Obs::U8(_) => None,
        }
    }
}

impl ObsElem for u8 {
    const DTYPE: ObsDtype = ObsDtype::U8;

    #[inline(always)]
    fn reset(env: &mut dyn Env, seed: Option<u64>, obs: &mut [u8]) {
        env.reset_u8(seed, obs)
    }

    #[inline(always)]
    fn step(env: &mut dyn Env, action: Action<'_>, obs: &mut [u8]) -> Step {
        env.step_u8(action, obs)
    }

    fn of<'a>(obs: Obs<'a>) -> Option<&'a [u8]> {
        match obs {
            Obs::U8(x) => Some(x),
            Obs::F32(_) => None,
        }
    }
}

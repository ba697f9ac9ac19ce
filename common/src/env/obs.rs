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

    /// Elements `range` (for rows of `d` values, `i * d..(i + 1) * d`).
    pub fn slice(&self, range: std::ops::Range<usize>) -> Obs<'_> {
        match self {
            Obs::F32(x) => Obs::F32(&x[range]),
            Obs::U8(x) => Obs::U8(&x[range]),
        }
    }
}

/// Observations of either element type, owned: what the learner keeps of a batch (a batch of frames
/// stays `u8`: a quarter of the memory), or an actor's current frames.
#[derive(Debug, Clone, PartialEq)]
pub enum ObsVec {
    F32(Vec<f32>),
    U8(Vec<u8>),
}

impl ObsVec {
    /// `len` zeros of `dtype`.
    pub fn zeros(dtype: ObsDtype, len: usize) -> ObsVec {
        match dtype {
            ObsDtype::F32 => ObsVec::F32(vec![0.0; len]),
            ObsDtype::U8 => ObsVec::U8(vec![0; len]),
        }
    }

    /// An empty vector of `dtype` with room for `capacity` values.
    pub fn with_capacity(dtype: ObsDtype, capacity: usize) -> ObsVec {
        match dtype {
            ObsDtype::F32 => ObsVec::F32(Vec::with_capacity(capacity)),
            ObsDtype::U8 => ObsVec::U8(Vec::with_capacity(capacity)),
        }
    }

    pub fn as_obs(&self) -> Obs<'_> {
        match self {
            ObsVec::F32(x) => Obs::F32(x),
            ObsVec::U8(x) => Obs::U8(x),
        }
    }

    pub fn dtype(&self) -> ObsDtype {
        self.as_obs().dtype()
    }

    pub fn len(&self) -> usize {
        self.as_obs().len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The values as `O`; panics for the other element type (the caller chose `O` from the dtype).
    pub fn of_mut<O: ObsElem>(&mut self) -> &mut [O] {
        let found = self.dtype();
        O::vec_mut(self).unwrap_or_else(|| panic!("{found:?} observations used as {:?}", O::DTYPE))
    }

    pub fn clear(&mut self) {
        match self {
            ObsVec::F32(x) => x.clear(),
            ObsVec::U8(x) => x.clear(),
        }
    }

    /// Appends `x`, which must be of this element type (checked: a mismatch is a programming error).
    pub fn extend_from(&mut self, x: Obs<'_>) {
        match (self, x) {
            (ObsVec::F32(v), Obs::F32(x)) => v.extend_from_slice(x),
            (ObsVec::U8(v), Obs::U8(x)) => v.extend_from_slice(x),
            (v, x) => panic!("{:?} observations appended to {:?} ones", x.dtype(), v.dtype()),
        }
    }

    /// Overwrites values `at..at + x.len()` with `x`, of this element type.
    pub fn copy_at(&mut self, at: usize, x: Obs<'_>) {
        match (self, x) {
            (ObsVec::F32(v), Obs::F32(x)) => v[at..at + x.len()].copy_from_slice(x),
            (ObsVec::U8(v), Obs::U8(x)) => v[at..at + x.len()].copy_from_slice(x),
            (v, x) => panic!("{:?} observations copied into {:?} ones", x.dtype(), v.dtype()),
        }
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
    /// `x` as an [`Obs`] (what the network's forward pass takes).
    fn obs(x: &[Self]) -> Obs<'_>;
    /// The slice as `f32`, if that is this element type (what observation normalisation writes).
    fn f32s_mut(x: &mut [Self]) -> Option<&mut [f32]>;
    /// The vector's values, if it holds this element type.
    fn vec_mut(v: &mut ObsVec) -> Option<&mut [Self]>;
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

    fn obs(x: &[f32]) -> Obs<'_> {
        Obs::F32(x)
    }

    fn f32s_mut(x: &mut [f32]) -> Option<&mut [f32]> {
        Some(x)
    }

    fn vec_mut(v: &mut ObsVec) -> Option<&mut [f32]> {
        match v {
            ObsVec::F32(x) => Some(x),
            ObsVec::U8(_) => None,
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

    fn obs(x: &[u8]) -> Obs<'_> {
        Obs::U8(x)
    }

    fn f32s_mut(_: &mut [u8]) -> Option<&mut [f32]> {
        None
    }

    fn vec_mut(v: &mut ObsVec) -> Option<&mut [u8]> {
        match v {
            ObsVec::U8(x) => Some(x),
            ObsVec::F32(_) => None,
        }
    }
}

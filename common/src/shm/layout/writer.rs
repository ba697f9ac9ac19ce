//! The actor's side: [`RolloutWriter`], mutable column slices over a loaned payload, and [`OwnedRollout`],
//! the same format in ordinary memory for the in-process transport.

use super::error::LayoutError;
use super::schema::{ColumnKind, DType, EPISODE_ROW_LEN, EpisodeRecord, RolloutHeader, RolloutLayout, find};
use super::view::{RolloutView, validate};
use crate::env::ObsElem;
use crate::normalize::RunningMeanStd;

/// The actor's side: mutable column slices over a loaned payload, laid out by a [`RolloutLayout`].
pub struct RolloutWriter<'a> {
    header: &'a mut RolloutHeader,
    payload: &'a mut [u8],
}

impl<'a> RolloutWriter<'a> {
    /// Stamp `layout` into `header` and wrap the payload. Panics only on a programming error (a payload
    /// of another length than the layout was made for, or an unaligned buffer).
    pub fn new(layout: &RolloutLayout, header: &'a mut RolloutHeader, payload: &'a mut [u8]) -> Self {
        assert_eq!(
            payload.len(),
            layout.payload_bytes(),
            "payload loaned for another layout"
        );
        assert!(
            (payload.as_ptr() as usize).is_multiple_of(4),
            "payload must be 4-byte aligned"
        );
        let id = (
            header.actor_id,
            header.incarnation,
            header.seq,
            header.policy_version,
        );
        *header = layout.header();
        (
            header.actor_id,
            header.incarnation,
            header.seq,
            header.policy_version,
        ) = id;
        RolloutWriter { header, payload }
    }

    /// Wrap a header that was already stamped with a layout (e.g. by [`RolloutLayout::header`]). The
    /// column slices this writer hands out are only sound for a table whose columns are in bounds,
    /// aligned and disjoint, so the header is validated against the payload as the learner validates
    /// it ([`validate`]), and refused otherwise.
    pub fn stamped(header: &'a mut RolloutHeader, payload: &'a mut [u8]) -> Result<Self, LayoutError> {
        validate(header, payload.len())?;
        if !(payload.as_ptr() as usize).is_multiple_of(4) {
            return Err(LayoutError::Misaligned {
                kind: ColumnKind::Obs,
                offset: payload.as_ptr() as u64 % 4,
            });
        }
        Ok(RolloutWriter { header, payload })
    }

    pub fn header(&self) -> &RolloutHeader {
        self.header
    }

    /// Set the sender's identity. The rest of the header stays as stamped: the column slices this
    /// writer hands out rely on its column table, so no safe code may rewrite it.
    pub fn set_identity(&mut self, actor_id: u32, incarnation: u64, seq: u64, policy_version: u64) {
        let h = &mut *self.header;
        (h.actor_id, h.incarnation, h.seq, h.policy_version) = (actor_id, incarnation, seq, policy_version);
    }

    fn range(&self, kind: ColumnKind, dtype: DType) -> std::ops::Range<usize> {
        let i = find(self.header, kind).unwrap_or_else(|| panic!("layout has no {kind:?} column"));
        let c = &self.header.columns[i];
        assert_eq!(c.dtype, dtype as u32, "column {kind:?} is not {dtype:?}");
        let start = c.offset as usize;
        start..start + c.capacity_rows as usize * c.row_len as usize * dtype.size()
    }

    /// The whole capacity of an `f32` column (panics if the layout has no such column: the actor chose
    /// the layout, so that is a programming error, not input).
    pub fn f32_mut(&mut self, kind: ColumnKind) -> &mut [f32] {
        let r = self.range(kind, DType::F32);
        cast_mut::<f32>(&mut self.payload[r])
    }

    /// Writes `stats` into the [`ColumnKind::ObsStats`] row (the layout must have one of its size).
    pub fn set_obs_stats(&mut self, stats: &RunningMeanStd) {
        let r = self.range(ColumnKind::ObsStats, DType::F64);
        let values = std::iter::once(stats.count)
            .chain(stats.mean.iter().copied())
            .chain(stats.var.iter().copied());
        let out = &mut self.payload[r];
        assert_eq!(
            out.len(),
            8 * (1 + 2 * stats.mean.len()),
            "ObsStats column of another size"
        );
        for (o, v) in out.chunks_exact_mut(8).zip(values) {
            o.copy_from_slice(&v.to_le_bytes());
        }
    }

    /// Writes the actor's state into the [`ColumnKind::ActorState`] column; refused when it is longer
    /// than the room the layout has for it.
    pub fn set_actor_state(&mut self, state: &[u8]) -> Result<(), LayoutError> {
        let room = self.range(ColumnKind::ActorState, DType::U8);
        if state.len() > room.len() {
            return Err(LayoutError::BadLength {
                what: "actor state (bytes, at most)",
                expected: room.len() as u64,
                found: state.len() as u64,
            });
        }
        self.payload[room.start..room.start + state.len()].copy_from_slice(state);
        self.set_rows(ColumnKind::ActorState, state.len());
        Ok(())
    }

    /// Appends one finished episode to the [`ColumnKind::Episodes`] column (the layout must have one,
    /// see [`RolloutLayout::with_episodes`]); refused when the batch's room is used up, which an actor
    /// that records at most one episode per env step never meets.
    pub fn push_episode(&mut self, e: &EpisodeRecord) -> Result<(), LayoutError> {
        let i = find(self.header, ColumnKind::Episodes).ok_or(LayoutError::MissingColumn {
            kind: ColumnKind::Episodes,
        })?;
        let (used, capacity) = (self.header.columns[i].rows, self.header.columns[i].capacity_rows);
        if used >= capacity {
            return Err(LayoutError::RowsOverCapacity {
                kind: ColumnKind::Episodes,
                rows: used + 1,
                capacity,
            });
        }
        let r = self.range(ColumnKind::Episodes, DType::F64);
        let at = r.start + used as usize * EPISODE_ROW_LEN * 8;
        for (o, v) in self.payload[at..at + EPISODE_ROW_LEN * 8]
            .chunks_exact_mut(8)
            .zip(e.to_row())
        {
            o.copy_from_slice(&v.to_le_bytes());
        }
        self.header.columns[i].rows = used + 1;
        Ok(())
    }

    /// Forget the episodes recorded so far (a reused buffer starts its batch with none).
    pub fn clear_episodes(&mut self) {
        if find(self.header, ColumnKind::Episodes).is_some() {
            self.set_rows(ColumnKind::Episodes, 0);
        }
    }

    pub fn u8_mut(&mut self, kind: ColumnKind) -> &mut [u8] {
        let r = self.range(kind, DType::U8);
        &mut self.payload[r]
    }

    pub fn u32_mut(&mut self, kind: ColumnKind) -> &mut [u32] {
        let r = self.range(kind, DType::U32);
        // SAFETY: in-bounds, 4-aligned (COLUMN_ALIGN offsets on a 4-aligned payload), any bits valid.
        let (pre, mid, _) = unsafe { self.payload[r].align_to_mut::<u32>() };
        debug_assert!(pre.is_empty());
        mid
    }

    /// Several `f32` columns at once (they never overlap), e.g. obs and actions while stepping.
    pub fn f32_many<const N: usize>(&mut self, kinds: [ColumnKind; N]) -> [&mut [f32]; N] {
        for i in 0..N {
            for j in i + 1..N {
                assert!(kinds[i] != kinds[j], "f32_many: {:?} requested twice", kinds[i]);
            }
        }
        let ranges = kinds.map(|k| self.range(k, DType::F32));
        let mut out: [&mut [f32]; N] = std::array::from_fn(|_| <&mut [f32]>::default());
        let base = self.payload.as_mut_ptr();
        for (o, r) in out.iter_mut().zip(ranges.iter()) {
            // SAFETY: the columns are in bounds and disjoint (built by `RolloutLayout::push`, or
            // validated by `stamped`), and `kinds` are distinct columns (checked above, before any
            // slice exists), so the slices do not alias.
            *o = cast_mut::<f32>(unsafe { std::slice::from_raw_parts_mut(base.add(r.start), r.len()) });
        }
        out
    }

    /// Every column of a [`RolloutLayout::ppo`] layout with `f32` observations at once, for the loop
    /// that fills a rollout step by step.
    pub fn ppo_mut(&mut self) -> PpoColumnsMut<'_> {
        self.ppo_mut_of::<f32>()
    }

    /// [`Self::ppo_mut`] for a layout whose observation columns are `O` (`f32`, or `u8` pixels); panics
    /// for a layout of the other element type (the actor chose it).
    pub fn ppo_mut_of<O: ObsElem>(&mut self) -> PpoColumnsMut<'_, O> {
        let o = [ColumnKind::Obs, ColumnKind::BootstrapObs, ColumnKind::FinalObs]
            .map(|k| self.range(k, O::DTYPE.into()));
        let f = [
            ColumnKind::Actions,
            ColumnKind::Rewards,
            ColumnKind::LogProbs,
            ColumnKind::Values,
        ]
        .map(|k| self.range(k, DType::F32));
        let b = [ColumnKind::Terminated, ColumnKind::Truncated].map(|k| self.range(k, DType::U8));
        let idx = self.range(ColumnKind::FinalObsIndex, DType::U32);
        let base = self.payload.as_mut_ptr();
        // SAFETY: the ten columns of a ppo layout are distinct, disjoint and in bounds (RolloutLayout::push
        // or, for a stamped header, `validate` in `stamped`, which refuses repeated kinds and shared
        // bytes), so the slices never alias; alignment as in `f32_mut`.
        unsafe {
            let raw = |r: &std::ops::Range<usize>| std::slice::from_raw_parts_mut(base.add(r.start), r.len());
            let (pre, final_obs_index, _) = raw(&idx).align_to_mut::<u32>();
            debug_assert!(pre.is_empty());
            PpoColumnsMut {
                obs: cast_mut(raw(&o[0])),
                actions: cast_mut(raw(&f[0])),
                rewards: cast_mut(raw(&f[1])),
                log_probs: cast_mut(raw(&f[2])),
                values: cast_mut(raw(&f[3])),
                bootstrap_obs: cast_mut(raw(&o[1])),
                final_obs: cast_mut(raw(&o[2])),
                terminated: raw(&b[0]),
                truncated: raw(&b[1]),
                final_obs_index,
            }
        }
    }

    /// Every column of a [`RolloutLayout::transitions`] layout with `f32` observations at once.
    pub fn transitions_mut(&mut self) -> TransitionColumnsMut<'_> {
        self.transitions_mut_of::<f32>()
    }

    /// [`Self::transitions_mut`] for a layout whose observation columns are `O`.
    pub fn transitions_mut_of<O: ObsElem>(&mut self) -> TransitionColumnsMut<'_, O> {
        let o = [ColumnKind::Obs, ColumnKind::NextObs].map(|k| self.range(k, O::DTYPE.into()));
        let f = [ColumnKind::Actions, ColumnKind::Rewards].map(|k| self.range(k, DType::F32));
        let b = [ColumnKind::Terminated, ColumnKind::Truncated].map(|k| self.range(k, DType::U8));
        let p =
            find(self.header, ColumnKind::Priorities).map(|_| self.range(ColumnKind::Priorities, DType::F32));
        let base = self.payload.as_mut_ptr();
        // SAFETY: as `ppo_mut_of`: six (seven with priorities) distinct, disjoint, in-bounds columns, so
        // the slices never alias.
        unsafe {
            let raw = |r: &std::ops::Range<usize>| std::slice::from_raw_parts_mut(base.add(r.start), r.len());
            TransitionColumnsMut {
                obs: cast_mut(raw(&o[0])),
                actions: cast_mut(raw(&f[0])),
                rewards: cast_mut(raw(&f[1])),
                next_obs: cast_mut(raw(&o[1])),
                terminated: raw(&b[0]),
                truncated: raw(&b[1]),
                priorities: p.map_or(&mut [][..], |r| cast_mut(raw(&r))),
            }
        }
    }

    /// Mark the first `steps` steps (of `n_envs` each) of a transitions batch as used.
    pub fn set_steps(&mut self, steps: usize) {
        let rows = steps * self.header.n_envs as usize;
        for kind in [
            ColumnKind::Obs,
            ColumnKind::Actions,
            ColumnKind::Rewards,
            ColumnKind::Terminated,
            ColumnKind::Truncated,
            ColumnKind::NextObs,
        ] {
            self.set_rows(kind, rows);
        }
        if find(self.header, ColumnKind::Priorities).is_some() {
            self.set_rows(ColumnKind::Priorities, rows);
        }
        self.header.n_steps = steps as u32;
    }

    /// Set how many rows of a variable-length column (FinalObs, FinalObsIndex) are used.
    pub fn set_rows(&mut self, kind: ColumnKind, rows: usize) {
        let i = find(self.header, kind).unwrap_or_else(|| panic!("layout has no {kind:?} column"));
        let c = &mut self.header.columns[i];
        assert!(
            rows <= c.capacity_rows as usize,
            "{kind:?}: {rows} rows over capacity"
        );
        c.rows = rows as u32;
    }
}

/// All columns of a PPO rollout (full capacity), see [`RolloutWriter::ppo_mut`]; the observation
/// columns are `O` (`f32`, or `u8` pixels).
pub struct PpoColumnsMut<'a, O = f32> {
    pub obs: &'a mut [O],
    pub actions: &'a mut [f32],
    pub rewards: &'a mut [f32],
    pub terminated: &'a mut [u8],
    pub truncated: &'a mut [u8],
    pub log_probs: &'a mut [f32],
    pub values: &'a mut [f32],
    pub bootstrap_obs: &'a mut [O],
    pub final_obs: &'a mut [O],
    pub final_obs_index: &'a mut [u32],
}

/// All columns of a DQN transitions batch (full capacity), see [`RolloutWriter::transitions_mut`]; the
/// observation columns are `O`.
pub struct TransitionColumnsMut<'a, O = f32> {
    pub obs: &'a mut [O],
    pub actions: &'a mut [f32],
    pub rewards: &'a mut [f32],
    pub terminated: &'a mut [u8],
    pub truncated: &'a mut [u8],
    pub next_obs: &'a mut [O],
    /// [`ColumnKind::Priorities`]; empty when the layout has none.
    pub priorities: &'a mut [f32],
}

/// A rollout in ordinary memory with the same layout: the in-process transport and the bench's
/// no-IPC baseline use it, so the learning code reads one format through either transport.
pub struct OwnedRollout {
    header: RolloutHeader,
    words: Vec<u64>, // u64 storage keeps the byte buffer 8-aligned
    bytes: usize,
}

impl OwnedRollout {
    pub fn new(layout: &RolloutLayout) -> Self {
        let bytes = layout.payload_bytes();
        OwnedRollout {
            header: layout.header(),
            words: vec![0; bytes.div_ceil(8)],
            bytes,
        }
    }

    pub(super) fn payload_mut(&mut self) -> (&mut RolloutHeader, &mut [u8]) {
        // SAFETY: u64 storage reinterpreted as bytes; length within the allocation.
        let b = unsafe { std::slice::from_raw_parts_mut(self.words.as_mut_ptr().cast::<u8>(), self.bytes) };
        (&mut self.header, b)
    }

    pub fn writer(&mut self, layout: &RolloutLayout) -> RolloutWriter<'_> {
        let (h, p) = self.payload_mut();
        RolloutWriter::new(layout, h, p)
    }

    /// The header as filled so far, for the transport to stamp the sender's identity on it after the
    /// actor wrote the batch (a new [`OwnedRollout::writer`] would reset what the actor set).
    pub fn header_mut(&mut self) -> &mut RolloutHeader {
        &mut self.header
    }

    pub fn view(&self) -> Result<RolloutView<'_>, LayoutError> {
        // SAFETY: as `payload_mut`.
        let b = unsafe { std::slice::from_raw_parts(self.words.as_ptr().cast::<u8>(), self.bytes) };
        RolloutView::new(&self.header, b)
    }
}

/// A column's bytes as `T` (`f32` or `u8`: [`ObsElem`] is sealed to those two).
fn cast_mut<T: ObsElem>(b: &mut [u8]) -> &mut [T] {
    // SAFETY: callers pass in-bounds column bytes at a COLUMN_ALIGN offset of a 4-aligned payload, so
    // aligned for `T`; every bit pattern is a valid `f32` or `u8`.
    let (pre, mid, _) = unsafe { b.align_to_mut::<T>() };
    debug_assert!(pre.is_empty());
    mid
}

#[cfg(test)]
mod tests {
    use super::super::schema::ObsFormat;
    use super::super::schema::tests::layout;
    use super::*;

    #[test]
    fn written_rollout_reads_back() {
        let l = layout();
        let mut r = OwnedRollout::new(&l);
        {
            let mut w = r.writer(&l);
            w.set_identity(0, 0, 7, 0);
            let [obs, rew] = w.f32_many([ColumnKind::Obs, ColumnKind::Rewards]);
            obs.iter_mut().enumerate().for_each(|(i, x)| *x = i as f32);
            rew.fill(1.5);
            w.u8_mut(ColumnKind::Truncated)[5] = 1;
            w.u32_mut(ColumnKind::FinalObsIndex)[0] = 5;
            w.f32_mut(ColumnKind::FinalObs)[..4].copy_from_slice(&[9.0; 4]);
            w.set_rows(ColumnKind::FinalObs, 1);
            w.set_rows(ColumnKind::FinalObsIndex, 1);
        }
        let v = r.view().unwrap();
        assert_eq!(v.header().seq, 7);
        assert_eq!(v.f32s(ColumnKind::Obs).unwrap().len(), 8 * 3 * 4);
        assert_eq!(v.f32s(ColumnKind::Obs).unwrap()[13], 13.0);
        assert!(v.f32s(ColumnKind::Rewards).unwrap().iter().all(|&x| x == 1.5));
        assert_eq!(v.u8s(ColumnKind::Truncated).unwrap()[5], 1);
        assert_eq!(v.u32s(ColumnKind::FinalObsIndex).unwrap(), &[5]);
        assert_eq!(v.f32s(ColumnKind::FinalObs).unwrap(), &[9.0; 4]);
        assert!(matches!(
            v.f32s(ColumnKind::NextObs),
            Err(LayoutError::MissingColumn { .. })
        ));
        assert!(matches!(
            v.f32s(ColumnKind::Terminated),
            Err(LayoutError::WrongDType { .. })
        ));
    }

    /// `stamped` takes a header from anywhere: one whose table would make slices out of bounds or
    /// aliasing is refused instead of wrapped, so no safe call can make an out-of-bounds `&mut`.
    #[test]
    fn stamped_refuses_a_header_that_does_not_fit_its_payload() {
        let l = layout();
        let mut words = vec![0u64; l.payload_bytes().div_ceil(8)];
        // SAFETY: u64 storage seen as bytes, within the allocation.
        let payload =
            unsafe { std::slice::from_raw_parts_mut(words.as_mut_ptr().cast::<u8>(), l.payload_bytes()) };
        let mut good = l.header();
        assert!(RolloutWriter::stamped(&mut good, payload).is_ok());
        let forged: [&dyn Fn(&mut RolloutHeader); 5] = [
            &|h| h.columns[0].capacity_rows = u32::MAX,
            &|h| h.columns[4].offset = 1 << 40,
            &|h| h.columns[6].offset = h.columns[5].offset,
            &|h| h.columns[2].kind = ColumnKind::Actions as u32,
            &|h| h.payload_bytes += 64,
        ];
        for (i, forge) in forged.iter().enumerate() {
            let mut h = l.header();
            forge(&mut h);
            assert!(
                RolloutWriter::stamped(&mut h, payload).is_err(),
                "forgery {i} was wrapped"
            );
        }
    }

    #[test]
    #[should_panic(expected = "requested twice")]
    fn f32_many_refuses_a_column_twice() {
        let l = layout();
        let mut r = OwnedRollout::new(&l);
        let _ = r.writer(&l).f32_many([ColumnKind::Rewards, ColumnKind::Rewards]);
    }

    #[test]
    fn transitions_and_pixels() {
        let l = RolloutLayout::transitions(
            16,
            2,
            ObsFormat {
                len: 84 * 84,
                dtype: DType::U8,
            },
            1,
        );
        let mut r = OwnedRollout::new(&l);
        r.writer(&l).u8_mut(ColumnKind::NextObs)[0] = 255;
        let v = r.view().unwrap();
        assert_eq!(v.u8s(ColumnKind::Obs).unwrap().len(), 32 * 84 * 84);
        assert_eq!(v.u8s(ColumnKind::NextObs).unwrap()[0], 255);
        assert_eq!(v.header().n_envs, 2);
    }

    #[test]
    fn transitions_batch_uses_only_the_steps_written() {
        let l = RolloutLayout::transitions(
            8,
            3,
            ObsFormat {
                len: 4,
                dtype: DType::F32,
            },
            1,
        );
        let mut r = OwnedRollout::new(&l);
        {
            let mut w = r.writer(&l);
            let c = w.transitions_mut();
            assert_eq!((c.obs.len(), c.next_obs.len(), c.terminated.len()), (96, 96, 24));
            c.actions[5] = 1.0;
            c.next_obs[5 * 4] = 2.5;
            c.truncated[5] = 1;
            w.set_steps(2);
        }
        let v = r.view().unwrap();
        assert_eq!(v.header().n_steps, 2);
        assert_eq!(
            v.f32s(ColumnKind::Actions).unwrap(),
            &[0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
        );
        assert_eq!(v.f32s(ColumnKind::NextObs).unwrap().len(), 6 * 4);
        assert_eq!(v.f32s(ColumnKind::NextObs).unwrap()[20], 2.5);
        assert_eq!(v.u8s(ColumnKind::Truncated).unwrap()[5], 1);
    }

    #[test]
    fn transitions_with_priorities_carry_one_per_used_row() {
        let obs = ObsFormat {
            len: 4,
            dtype: DType::F32,
        };
        let l = RolloutLayout::transitions(8, 3, obs, 1).with_priorities();
        let mut r = OwnedRollout::new(&l);
        {
            let mut w = r.writer(&l);
            let c = w.transitions_mut();
            assert_eq!(c.priorities.len(), 24);
            c.priorities[4] = 0.75;
            w.set_steps(2);
        }
        let v = r.view().unwrap();
        let p = v.f32s(ColumnKind::Priorities).unwrap();
        assert_eq!(p.len(), 6, "only the steps written");
        assert_eq!(p[4], 0.75);
        let mut plain = OwnedRollout::new(&RolloutLayout::transitions(8, 3, obs, 1));
        assert!(
            plain
                .writer(&RolloutLayout::transitions(8, 3, obs, 1))
                .transitions_mut()
                .priorities
                .is_empty()
        );
        assert!(matches!(
            plain.view().unwrap().f32s(ColumnKind::Priorities),
            Err(LayoutError::MissingColumn { .. })
        ));
    }
}

//! The learner's side: [`RolloutView`], a received sample checked before any column is read. The sample
//! comes from another process, so every field of its header is distrusted: magic, version, the column
//! table, every offset, capacity and row count against the payload it came with.

use super::error::LayoutError;
use super::schema::{
    Column, ColumnKind, DType, EPISODE_ROW_LEN, EpisodeRecord, MAX_COLUMNS, OBS_COLUMNS,
    ROLLOUT_LAYOUT_VERSION, ROLLOUT_MAGIC, RolloutHeader, RolloutLayout, find,
};
use crate::env::{Obs, ObsDtype, ObsElem};
use crate::normalize::RunningMeanStd;

/// A validated, read-only rollout: the learner's view of a received sample.
#[derive(Debug, Clone, Copy)]
pub struct RolloutView<'a> {
    header: &'a RolloutHeader,
    payload: &'a [u8],
}

impl<'a> RolloutView<'a> {
    /// Check everything a corrupt or foreign sender could get wrong before exposing any column.
    pub fn new(header: &'a RolloutHeader, payload: &'a [u8]) -> Result<Self, LayoutError> {
        validate(header, payload.len())?;
        if !(payload.as_ptr() as usize).is_multiple_of(4) {
            // the service is created with 64-byte payload alignment; this only fires for a foreign buffer
            return Err(LayoutError::Misaligned {
                kind: ColumnKind::Obs,
                offset: payload.as_ptr() as u64 % 4,
            });
        }
        Ok(RolloutView { header, payload })
    }

    pub fn header(&self) -> &'a RolloutHeader {
        self.header
    }

    /// The payload the header was validated against (a relay forwards it as it is).
    pub fn payload(&self) -> &'a [u8] {
        self.payload
    }

    pub fn column(&self, kind: ColumnKind) -> Option<&'a Column> {
        find(self.header, kind).map(|i| &self.header.columns[i])
    }

    fn bytes(&self, kind: ColumnKind, dtype: DType) -> Result<(&'a [u8], &'a Column), LayoutError> {
        let c = self.column(kind).ok_or(LayoutError::MissingColumn { kind })?;
        let found = DType::from_u32(c.dtype).ok_or(LayoutError::UnknownDType {
            index: 0,
            found: c.dtype,
        })?;
        if found != dtype {
            return Err(LayoutError::WrongDType {
                kind,
                expected: dtype,
                found,
            });
        }
        let start = c.offset as usize;
        let len = c.rows as usize * c.row_len as usize * dtype.size();
        Ok((&self.payload[start..start + len], c))
    }

    pub fn f32s(&self, kind: ColumnKind) -> Result<&'a [f32], LayoutError> {
        let (b, _) = self.bytes(kind, DType::F32)?;
        Ok(cast(b))
    }

    /// An observation column ([`ColumnKind::Obs`], `BootstrapObs`, `FinalObs`, `NextObs`) as `O`;
    /// [`LayoutError::WrongDType`] when the sample's observations are of the other element type.
    pub fn obs<O: ObsElem>(&self, kind: ColumnKind) -> Result<&'a [O], LayoutError> {
        let (b, _) = self.bytes(kind, O::DTYPE.into())?;
        Ok(cast(b))
    }

    /// An observation column as [`Obs`] of the run's element type `dtype` (the learner's code is not
    /// generic over it); [`LayoutError::WrongDType`] for the other one.
    pub fn observations(&self, kind: ColumnKind, dtype: ObsDtype) -> Result<Obs<'a>, LayoutError> {
        Ok(match dtype {
            ObsDtype::F32 => Obs::F32(self.obs::<f32>(kind)?),
            ObsDtype::U8 => Obs::U8(self.obs::<u8>(kind)?),
        })
    }

    /// Refuses a sample whose observation columns are not of the element type the run expects (an
    /// actor of a pixel env talking to a learner of a vector one, or the other way round).
    pub fn check_obs(&self, dtype: ObsDtype) -> Result<(), LayoutError> {
        let expected = DType::from(dtype);
        for kind in OBS_COLUMNS {
            if let Some(c) = self.column(kind)
                && c.dtype != expected as u32
            {
                let found = DType::from_u32(c.dtype).ok_or(LayoutError::UnknownDType {
                    index: find(self.header, kind).unwrap_or(0),
                    found: c.dtype,
                })?;
                return Err(LayoutError::WrongDType {
                    kind,
                    expected,
                    found,
                });
            }
        }
        Ok(())
    }

    pub fn u8s(&self, kind: ColumnKind) -> Result<&'a [u8], LayoutError> {
        Ok(self.bytes(kind, DType::U8)?.0)
    }

    pub fn u32s(&self, kind: ColumnKind) -> Result<&'a [u32], LayoutError> {
        let (b, _) = self.bytes(kind, DType::U32)?;
        // SAFETY: validated in-bounds, offset aligned to 4 (checked in `validate` and `new`), every bit
        // pattern is a valid u32.
        let (pre, mid, _) = unsafe { b.align_to::<u32>() };
        debug_assert!(pre.is_empty());
        Ok(mid)
    }

    /// Bytes of used rows, over all columns.
    pub fn used_bytes(&self) -> u64 {
        RolloutLayout::used_bytes(&self.header.columns[..self.header.n_columns as usize])
    }

    /// The actor's state it sent with the batch ([`ColumnKind::ActorState`]), if the layout has one.
    pub fn actor_state(&self) -> Result<Option<&'a [u8]>, LayoutError> {
        match self.column(ColumnKind::ActorState) {
            None => Ok(None),
            Some(_) => self.u8s(ColumnKind::ActorState).map(Some),
        }
    }

    /// The observation statistics the actor sent ([`ColumnKind::ObsStats`]), if it sent any.
    pub fn obs_stats(&self) -> Result<Option<RunningMeanStd>, LayoutError> {
        if self.column(ColumnKind::ObsStats).is_none() {
            return Ok(None);
        }
        let (b, c) = self.bytes(ColumnKind::ObsStats, DType::F64)?;
        let dim = (c.row_len as usize).saturating_sub(1) / 2;
        if c.rows != 1 || c.row_len as usize != 1 + 2 * dim {
            return Err(LayoutError::BadLength {
                what: "observation statistics (rows x row length)",
                expected: 1 + 2 * dim as u64,
                found: c.rows as u64 * c.row_len as u64,
            });
        }
        let values: Vec<f64> = b
            .chunks_exact(8)
            .map(|x| f64::from_le_bytes(x.try_into().unwrap_or([0; 8])))
            .collect();
        Ok(Some(RunningMeanStd {
            count: values[0],
            mean: values[1..1 + dim].to_vec(),
            var: values[1 + dim..].to_vec(),
        }))
    }
}

impl RolloutView<'_> {
    /// Refuses a sample with a NaN or infinity in any of its `f32` columns (observations, actions,
    /// rewards, log-probs, values, priorities) or its observation statistics: one read of each used
    /// row, branch-free per value so it vectorises, before the learner folds any of it into a
    /// normaliser, the replay or Adam. (Episode records are checked when read: their success flag
    /// is NaN for none.)
    pub fn check_finite(&self) -> Result<(), LayoutError> {
        for c in &self.header.columns[..self.header.n_columns as usize] {
            let Some(kind) = ColumnKind::from_u32(c.kind) else {
                continue; // `validate` refused unknown kinds already
            };
            if kind == ColumnKind::ObsStats {
                // f64: evaluation and the checkpoints normalise with them
                let (b, _) = self.bytes(kind, DType::F64)?;
                if b.chunks_exact(8)
                    .any(|x| !f64::from_le_bytes(x.try_into().unwrap_or([0; 8])).is_finite())
                {
                    return Err(LayoutError::NonFinite { kind, row: 0 });
                }
                continue;
            }
            if c.dtype != DType::F32 as u32 {
                continue;
            }
            let values = self.f32s(kind)?;
            if !crate::nn::all_finite(values) {
                let at = values.iter().position(|x| !x.is_finite()).unwrap_or(0);
                return Err(LayoutError::NonFinite {
                    kind,
                    row: at / (c.row_len as usize).max(1),
                });
            }
        }
        Ok(())
    }
}

/// The largest episode length an `f64` holds exactly.
const MAX_EPISODE_LEN: f64 = (1u64 << 53) as f64;

impl<'a> RolloutView<'a> {
    /// The episodes that ended in the batch ([`ColumnKind::Episodes`]), in row order; empty when the
    /// layout has no such column. Each record is checked, as it came from another process: its row
    /// inside the batch and after the previous record's, a finite return, a whole length of at least
    /// 1 and a success flag of 0, 1 or none.
    pub fn episodes(&self) -> Result<Vec<EpisodeRecord>, LayoutError> {
        if self.column(ColumnKind::Episodes).is_none() {
            return Ok(Vec::new());
        }
        let (b, c) = self.bytes(ColumnKind::Episodes, DType::F64)?;
        if c.row_len as usize != EPISODE_ROW_LEN {
            return Err(LayoutError::BadLength {
                what: "episode record (values per row)",
                expected: EPISODE_ROW_LEN as u64,
                found: c.row_len as u64,
            });
        }
        let rows = self.header.n_steps as u64 * self.header.n_envs as u64;
        let mut out = Vec::with_capacity(c.rows as usize);
        for (index, r) in b.chunks_exact(8 * EPISODE_ROW_LEN).enumerate() {
            let v: [f64; EPISODE_ROW_LEN] =
                std::array::from_fn(|i| f64::from_le_bytes(r[8 * i..8 * i + 8].try_into().unwrap_or([0; 8])));
            let bad = |what: &'static str| LayoutError::BadEpisode { index, what };
            let after = out.last().map_or(-1.0, |e: &EpisodeRecord| e.row as f64);
            if !(v[0].fract() == 0.0 && v[0] > after && v[0] < rows as f64) {
                return Err(bad(
                    "its row is not a row of the batch after the previous episode's",
                ));
            }
            if !v[1].is_finite() {
                return Err(bad("its return is not finite"));
            }
            if !(v[2].fract() == 0.0 && v[2] >= 1.0 && v[2] <= MAX_EPISODE_LEN) {
                return Err(bad("its length is not a whole number of steps of at least 1"));
            }
            let success = match v[3] {
                x if x.is_nan() => None,
                0.0 => Some(false),
                1.0 => Some(true),
                _ => return Err(bad("its success flag is neither 0, 1 nor NaN")),
            };
            out.push(EpisodeRecord {
                row: v[0] as u32,
                ret: v[1],
                len: v[2] as u64,
                success,
            });
        }
        Ok(out)
    }
}

/// A validated column's bytes as `T` (`f32` or `u8`: [`ObsElem`] is sealed to those two).
fn cast<T: ObsElem>(b: &[u8]) -> &[T] {
    // SAFETY: callers pass validated, 4-aligned, in-bounds column bytes; every bit pattern is a valid
    // `f32` or `u8`.
    let (pre, mid, _) = unsafe { b.align_to::<T>() };
    debug_assert!(pre.is_empty());
    mid
}

/// Validate a header against the length of the payload it came with.
pub fn validate(h: &RolloutHeader, payload_len: usize) -> Result<(), LayoutError> {
    if h.magic != ROLLOUT_MAGIC {
        return Err(LayoutError::BadMagic {
            what: "rollout",
            expected: ROLLOUT_MAGIC,
            found: h.magic,
        });
    }
    if h.layout_version != ROLLOUT_LAYOUT_VERSION {
        return Err(LayoutError::BadVersion {
            what: "rollout",
            expected: ROLLOUT_LAYOUT_VERSION,
            found: h.layout_version,
        });
    }
    if h.payload_bytes != payload_len as u64 {
        return Err(LayoutError::BadLength {
            what: "rollout payload",
            expected: h.payload_bytes,
            found: payload_len as u64,
        });
    }
    if h.n_columns as usize > MAX_COLUMNS {
        return Err(LayoutError::TooManyColumns { found: h.n_columns });
    }
    // (kind, first byte, end) of every column checked so far: a column must not repeat a kind or share
    // a byte with another, so a writer's slices of two columns never alias.
    let mut seen: [(ColumnKind, u64, u64); MAX_COLUMNS] = [(ColumnKind::Obs, 0, 0); MAX_COLUMNS];
    for (index, c) in h.columns[..h.n_columns as usize].iter().enumerate() {
        let kind =
            ColumnKind::from_u32(c.kind).ok_or(LayoutError::UnknownColumnKind { index, found: c.kind })?;
        let dtype = DType::from_u32(c.dtype).ok_or(LayoutError::UnknownDType {
            index,
            found: c.dtype,
        })?;
        if !c.offset.is_multiple_of(dtype.size() as u64) {
            return Err(LayoutError::Misaligned {
                kind,
                offset: c.offset,
            });
        }
        if c.rows > c.capacity_rows {
            return Err(LayoutError::RowsOverCapacity {
                kind,
                rows: c.rows,
                capacity: c.capacity_rows,
            });
        }
        let end = c
            .capacity_bytes()
            .and_then(|b| b.checked_add(c.offset))
            .unwrap_or(u64::MAX);
        if end > payload_len as u64 {
            return Err(LayoutError::ColumnOutOfBounds {
                kind,
                end,
                payload_bytes: payload_len as u64,
            });
        }
        for &(other, start, other_end) in &seen[..index] {
            if other == kind {
                return Err(LayoutError::DuplicateColumn { kind });
            }
            if c.offset < other_end && start < end {
                return Err(LayoutError::ColumnsOverlap {
                    first: other,
                    second: kind,
                });
            }
        }
        seen[index] = (kind, c.offset, end);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::schema::tests::layout;
    use super::super::writer::OwnedRollout;
    use super::*;

    #[test]
    fn foreign_or_corrupt_headers_are_refused_with_what_was_expected() {
        let l = layout();
        let good = l.header();
        let n = l.payload_bytes();
        assert!(validate(&good, n).is_ok());

        let mut h = good;
        h.magic = 0xdead_beef;
        let e = validate(&h, n).unwrap_err();
        assert!(e.to_string().contains("expected 0x"), "{e}");

        let mut h = good;
        h.layout_version = 99;
        assert_eq!(
            validate(&h, n).unwrap_err(),
            LayoutError::BadVersion {
                what: "rollout",
                expected: ROLLOUT_LAYOUT_VERSION,
                found: 99
            }
        );

        let e = validate(&good, n - 1).unwrap_err();
        assert!(matches!(e, LayoutError::BadLength { .. }));
        assert!(e.to_string().contains(&format!("expected {n}")), "{e}");

        let mut h = good;
        h.columns[2].offset = n as u64; // past the end
        h.payload_bytes = n as u64;
        assert!(matches!(
            validate(&h, n),
            Err(LayoutError::ColumnOutOfBounds { .. })
        ));

        let mut h = good;
        h.columns[0].rows = h.columns[0].capacity_rows + 1;
        assert!(matches!(
            validate(&h, n),
            Err(LayoutError::RowsOverCapacity { .. })
        ));

        let mut h = good;
        h.n_columns = 200;
        assert!(matches!(validate(&h, n), Err(LayoutError::TooManyColumns { .. })));

        let mut h = good;
        h.columns[1].kind = 77;
        assert!(matches!(
            validate(&h, n),
            Err(LayoutError::UnknownColumnKind { index: 1, found: 77 })
        ));

        let mut h = good;
        h.columns[1].capacity_rows = u32::MAX;
        h.columns[1].row_len = u32::MAX;
        assert!(matches!(
            validate(&h, n),
            Err(LayoutError::ColumnOutOfBounds { .. })
        ));
    }

    /// Two entries of one kind, or two columns sharing bytes, would let a writer hand out aliasing
    /// slices: refused, naming them.
    #[test]
    fn repeated_or_overlapping_columns_are_refused() {
        let l = layout();
        let (good, n) = (l.header(), l.payload_bytes());
        let mut h = good;
        h.columns[3].kind = h.columns[1].kind;
        assert_eq!(
            validate(&h, n),
            Err(LayoutError::DuplicateColumn {
                kind: ColumnKind::Actions
            })
        );
        let mut h = good;
        h.columns[2].offset = h.columns[1].offset; // rewards over actions (both f32, in bounds)
        let e = validate(&h, n).unwrap_err();
        assert_eq!(
            e,
            LayoutError::ColumnsOverlap {
                first: ColumnKind::Actions,
                second: ColumnKind::Rewards
            }
        );
        assert!(e.to_string().contains("Actions and Rewards"), "{e}");
    }

    /// A NaN or infinity anywhere in an f32 column is refused naming the column and its row; u8
    /// observations and unused rows are not read.
    #[test]
    fn non_finite_values_are_refused_naming_the_column_and_row() {
        let l = layout().with_episodes();
        let mut r = OwnedRollout::new(&l);
        assert_eq!(r.view().unwrap().check_finite(), Ok(()));
        for (kind, at, row_len, x) in [
            (ColumnKind::Rewards, 5, 1, f32::NAN),
            (ColumnKind::Obs, 9, 4, f32::INFINITY),
            (ColumnKind::Obs, 95, 4, f32::NEG_INFINITY),
            (ColumnKind::LogProbs, 23, 1, f32::NAN),
            (ColumnKind::Values, 0, 1, -f32::NAN),
            (ColumnKind::BootstrapObs, 2, 4, f32::NAN),
        ] {
            let mut r = OwnedRollout::new(&l);
            r.writer(&l).f32_mut(kind)[at] = x;
            assert_eq!(
                r.view().unwrap().check_finite(),
                Err(LayoutError::NonFinite {
                    kind,
                    row: at / row_len
                }),
                "{kind:?}[{at}] = {x}"
            );
        }
        // the f64 observation statistics, read when they are taken
        let stats = layout().with_obs_stats(4);
        let mut with_stats = OwnedRollout::new(&stats);
        let mut rms = RunningMeanStd::new(4);
        with_stats.writer(&stats).set_obs_stats(&rms);
        assert_eq!(with_stats.view().unwrap().check_finite(), Ok(()));
        rms.var[2] = f64::NAN;
        with_stats.writer(&stats).set_obs_stats(&rms);
        assert_eq!(
            with_stats.view().unwrap().check_finite(),
            Err(LayoutError::NonFinite {
                kind: ColumnKind::ObsStats,
                row: 0
            })
        );
        // beyond the used rows: not part of the sample
        r.writer(&l).f32_mut(ColumnKind::FinalObs)[0] = f32::NAN;
        assert_eq!(r.view().unwrap().check_finite(), Ok(()));
        let pixels = RolloutLayout::ppo(
            2,
            1,
            super::super::schema::ObsFormat {
                len: 3,
                dtype: DType::U8,
            },
            1,
        );
        let mut r = OwnedRollout::new(&pixels);
        r.writer(&pixels).u8_mut(ColumnKind::Obs).fill(255);
        assert_eq!(r.view().unwrap().check_finite(), Ok(()));
    }

    #[test]
    fn episodes_written_are_read_back_and_foreign_ones_are_refused() {
        let l = layout().with_episodes();
        let mut r = OwnedRollout::new(&l);
        assert!(r.view().unwrap().episodes().unwrap().is_empty());
        let first = EpisodeRecord {
            row: 4,
            ret: -123.25,
            len: 200,
            success: None,
        };
        let second = EpisodeRecord {
            row: 23,
            ret: 1.0,
            len: 1,
            success: Some(true),
        };
        {
            let mut w = r.writer(&l);
            w.push_episode(&first).unwrap();
            w.push_episode(&second).unwrap();
        }
        assert_eq!(r.view().unwrap().episodes().unwrap(), vec![first, second]);

        // A record another process wrote badly: each field is checked.
        let bad_value = |value_index: usize, value: f64| {
            let mut r = OwnedRollout::new(&l);
            r.writer(&l).push_episode(&first).unwrap();
            let (header, payload) = r.payload_mut();
            let at = header.columns[find(header, ColumnKind::Episodes).unwrap()].offset as usize;
            payload[at + 8 * value_index..at + 8 * value_index + 8].copy_from_slice(&value.to_le_bytes());
            r.view().unwrap().episodes().unwrap_err()
        };
        for (i, v) in [
            (0, 24.0),
            (0, 2.5),
            (1, f64::INFINITY),
            (2, 0.0),
            (2, 1.5),
            (3, 2.0),
        ] {
            assert!(
                matches!(bad_value(i, v), LayoutError::BadEpisode { index: 0, .. }),
                "value {i} = {v} was accepted"
            );
        }
        // Full: at most one episode per row.
        let mut r = OwnedRollout::new(&l);
        let mut w = r.writer(&l);
        for row in 0..24 {
            w.push_episode(&EpisodeRecord { row, ..first }).unwrap();
        }
        assert!(matches!(
            w.push_episode(&first),
            Err(LayoutError::RowsOverCapacity { .. })
        ));
        w.clear_episodes();
        assert!(r.view().unwrap().episodes().unwrap().is_empty());
    }

    #[test]
    fn a_sample_of_other_observations_than_the_run_expects_is_refused() {
        let r = OwnedRollout::new(&layout());
        let v = r.view().unwrap();
        assert!(v.check_obs(ObsDtype::F32).is_ok());
        assert_eq!(
            v.check_obs(ObsDtype::U8),
            Err(LayoutError::WrongDType {
                kind: ColumnKind::Obs,
                expected: DType::U8,
                found: DType::F32
            })
        );
        assert_eq!(v.obs::<f32>(ColumnKind::BootstrapObs).unwrap().len(), 3 * 4);
        assert!(matches!(
            v.obs::<u8>(ColumnKind::Obs),
            Err(LayoutError::WrongDType { .. })
        ));
    }
}

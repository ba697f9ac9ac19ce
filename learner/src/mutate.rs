//! Test support: rollout samples as another process could send them, mutated field by field, for the
//! property tests of the learner's validators (`RolloutView`, then the PPO and DQN ingest).
//!
//! A sample is a header and an aligned byte payload of its own (not an `OwnedRollout`), so that every
//! header field, every column entry, the payload's length and any byte can be forged.

use hive_common::shm::layout::MAX_COLUMNS;
use hive_common::shm::{RolloutHeader, RolloutLayout, RolloutView, RolloutWriter};
use proptest::prelude::*;

/// A rollout sample: its header and payload, as a sender laid them out.
pub struct Sample {
    pub header: RolloutHeader,
    words: Vec<u64>,
    /// Bytes of the payload the receiver sees (a mutation may shorten it).
    pub len: usize,
}

impl Sample {
    /// A sample of `layout`, filled through the real writer by `fill`.
    pub fn new(layout: &RolloutLayout, fill: impl FnOnce(&mut RolloutWriter<'_>)) -> Sample {
        let len = layout.payload_bytes();
        let mut s = Sample {
            header: layout.header(),
            words: vec![0; len.div_ceil(8)],
            len,
        };
        let (header, payload) = s.parts();
        fill(&mut RolloutWriter::stamped(header, payload).expect("a layout's own header"));
        s
    }

    fn parts(&mut self) -> (&mut RolloutHeader, &mut [u8]) {
        // SAFETY: u64 storage seen as bytes, within the allocation (len <= 8 * words.len()); any byte
        // is a valid u8 and u64.
        let bytes = unsafe {
            std::slice::from_raw_parts_mut(self.words.as_mut_ptr().cast::<u8>(), 8 * self.words.len())
        };
        (&mut self.header, bytes)
    }

    /// The sample as the learner receives it: validated first, as every transport does.
    pub fn view(&self) -> Result<RolloutView<'_>, String> {
        // SAFETY: as `parts`.
        let bytes = unsafe { std::slice::from_raw_parts(self.words.as_ptr().cast::<u8>(), self.len) };
        let view = RolloutView::new(&self.header, bytes).map_err(|e| e.to_string())?;
        view.check_finite().map_err(|e| e.to_string())?;
        Ok(view)
    }

    /// Apply one mutation.
    pub fn mutate(&mut self, m: &Mutation) {
        match *m {
            Mutation::Header { field, value } => {
                let h = &mut self.header;
                let v = |old: u64| value.apply(old);
                match field % 11 {
                    0 => h.magic = v(h.magic as u64) as u32,
                    1 => h.layout_version = v(h.layout_version as u64) as u32,
                    2 => h.actor_id = v(h.actor_id as u64) as u32,
                    3 => h.n_columns = v(h.n_columns as u64) as u32,
                    4 => h.incarnation = v(h.incarnation),
                    5 => h.seq = v(h.seq),
                    6 => h.policy_version = v(h.policy_version),
                    7 => h.t_send_ns = v(h.t_send_ns),
                    8 => h.n_steps = v(h.n_steps as u64) as u32,
                    9 => h.n_envs = v(h.n_envs as u64) as u32,
                    _ => h.payload_bytes = v(h.payload_bytes),
                }
            }
            Mutation::Column { index, field, value } => {
                let c = &mut self.header.columns[index % MAX_COLUMNS];
                match field % 6 {
                    0 => c.kind = value.apply(c.kind as u64) as u32,
                    1 => c.dtype = value.apply(c.dtype as u64) as u32,
                    2 => c.offset = value.apply(c.offset),
                    3 => c.rows = value.apply(c.rows as u64) as u32,
                    4 => c.capacity_rows = value.apply(c.capacity_rows as u64) as u32,
                    _ => c.row_len = value.apply(c.row_len as u64) as u32,
                }
            }
            Mutation::NonFinite { column, at, which } => {
                let n = (self.header.n_columns as usize).min(MAX_COLUMNS);
                if n == 0 {
                    return;
                }
                let c = self.header.columns[column % n];
                let used = c.rows as usize * c.row_len as usize;
                if c.dtype != 1 || used == 0 {
                    return; // not an f32 column with rows used
                }
                let x = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY][which % 3];
                let at = c.offset as usize + 4 * (at % used);
                let (_, bytes) = self.parts();
                if let Some(b) = bytes.get_mut(at..at + 4) {
                    b.copy_from_slice(&x.to_le_bytes());
                }
            }
            Mutation::Byte { at, value } => {
                let len = self.len;
                let (_, bytes) = self.parts();
                if len > 0 {
                    bytes[at % len] = value;
                }
            }
            Mutation::Truncate { by } => self.len = self.len.saturating_sub(by),
        }
    }
}

/// A new value for a field: set outright or moved by a little from the old one.
#[derive(Debug, Clone, Copy)]
pub enum Value {
    Set(u64),
    Add(i8),
}

impl Value {
    fn apply(self, old: u64) -> u64 {
        match self {
            Value::Set(v) => v,
            Value::Add(d) => old.wrapping_add_signed(d as i64),
        }
    }
}

/// One forgery of a sample.
#[derive(Debug, Clone)]
pub enum Mutation {
    /// A scalar field of the header (magic .. payload_bytes, in declaration order).
    Header { field: usize, value: Value },
    /// A field of a column-table entry (kind, dtype, offset, rows, capacity, row length).
    Column {
        index: usize,
        field: usize,
        value: Value,
    },
    /// A NaN or infinity at a used value of an f32 column.
    NonFinite { column: usize, at: usize, which: usize },
    /// Any byte of the payload (flags, indices, episode records, ...).
    Byte { at: usize, value: u8 },
    /// The payload shorter than its header says.
    Truncate { by: usize },
}

fn value() -> impl Strategy<Value = Value> {
    prop_oneof![
        (-3i8..=3).prop_map(Value::Add),
        (0u64..8).prop_map(Value::Set),
        prop_oneof![
            Just(u32::MAX as u64),
            Just(u64::MAX),
            Just(1u64 << 32),
            any::<u64>()
        ]
        .prop_map(Value::Set),
    ]
}

/// A few forgeries of any kind.
pub fn mutations() -> impl Strategy<Value = Vec<Mutation>> {
    let one = prop_oneof![
        (0usize..11, value()).prop_map(|(field, value)| Mutation::Header { field, value }),
        (0usize..MAX_COLUMNS, 0usize..6, value()).prop_map(|(index, field, value)| Mutation::Column {
            index,
            field,
            value
        }),
        (any::<usize>(), any::<usize>(), 0usize..3).prop_map(|(column, at, which)| Mutation::NonFinite {
            column,
            at,
            which
        }),
        (any::<usize>(), any::<u8>()).prop_map(|(at, value)| Mutation::Byte { at, value }),
        (1usize..200).prop_map(|by| Mutation::Truncate { by }),
    ];
    prop::collection::vec(one, 1..4)
}

/// What a refusal must name: a header field, a column (by kind or index), or what of the batch
/// does not fit the run.
const NAMES: [&str; 29] = [
    "magic",
    "layout version",
    "payload",
    "columns",
    "column ",
    "Obs",
    "Actions",
    "Rewards",
    "Terminated",
    "Truncated",
    "LogProbs",
    "Values",
    "FinalObs",
    "FinalObsIndex",
    "BootstrapObs",
    "NextObs",
    "ObsStats",
    "ActorState",
    "Priorities",
    "Episodes",
    "episode record",
    "observation statistics",
    "steps x",
    "actor id",
    "action ",
    "priorit",
    "policy version",
    "incarnation",
    "sequence number",
];

/// Whether a refusal names what it refused.
pub fn names_the_field(why: &str) -> bool {
    NAMES.iter().any(|n| why.contains(n))
}

/// The proptest settings of these tests: a few thousand cases, no failure files in the tree.
pub fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

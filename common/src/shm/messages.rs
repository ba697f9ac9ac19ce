//! The small messages beside rollouts: weights (learner → actors), control (actor → learner and
//! supervisor) and acknowledgements (learner → one actor: credits and the goodbye handshake).

use super::layout::LayoutError;
use iceoryx2::prelude::ZeroCopySend;

pub const WEIGHTS_MAGIC: u32 = u32::from_le_bytes(*b"HVWT");
pub const CONTROL_MAGIC: u32 = u32::from_le_bytes(*b"HVCT");
pub const ACK_MAGIC: u32 = u32::from_le_bytes(*b"HVAK");
pub const MESSAGES_VERSION: u32 = 1;

/// User header of a weights sample; the payload is `n_params` `f32` (a network's flat parameters).
#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("hive.WeightsHeader.v2")]
pub struct WeightsHeader {
    pub magic: u32,
    pub layout_version: u32,
    /// Increases by one per published update; 0 means "no weights yet".
    pub version: u64,
    pub n_params: u64,
    /// Hash of the network spec the parameters belong to (`Spec::spec_hash`, `ActorCritic::spec_hash`;
    /// 0 = unchecked), so an actor with another network refuses them instead of running garbage.
    pub spec_hash: u64,
    pub t_pub_ns: u64,
    /// The curriculum stage the weights are for (0 without a curriculum): an actor acting with them
    /// rebuilds its envs for it first.
    pub stage: u32,
    pub reserved: u32,
}

impl WeightsHeader {
    pub fn new(version: u64, n_params: usize, spec_hash: u64, t_pub_ns: u64) -> Self {
        WeightsHeader {
            magic: WEIGHTS_MAGIC,
            layout_version: MESSAGES_VERSION,
            version,
            n_params: n_params as u64,
            spec_hash,
            t_pub_ns,
            stage: 0,
            reserved: 0,
        }
    }

    /// Check a received header against its payload length and the spec the reader expects.
    pub fn validate(&self, payload_len: usize, expected_spec_hash: u64) -> Result<(), LayoutError> {
        if self.magic != WEIGHTS_MAGIC {
            return Err(LayoutError::BadMagic {
                what: "weights",
                expected: WEIGHTS_MAGIC,
                found: self.magic,
            });
        }
        if self.layout_version != MESSAGES_VERSION {
            return Err(LayoutError::BadVersion {
                what: "weights",
                expected: MESSAGES_VERSION,
                found: self.layout_version,
            });
        }
        if self.n_params != payload_len as u64 {
            return Err(LayoutError::BadLength {
                what: "weights payload (f32 count)",
                expected: self.n_params,
                found: payload_len as u64,
            });
        }
        if expected_spec_hash != 0 && self.spec_hash != 0 && self.spec_hash != expected_spec_hash {
            return Err(LayoutError::SpecHash {
                expected: expected_spec_hash,
                found: self.spec_hash,
            });
        }
        Ok(())
    }
}

/// What an actor tells the learner and the supervisor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ControlKind {
    /// Connected and about to produce (starts an incarnation).
    Hello = 1,
    /// Alive; `sent` is the number of batches sent so far by this incarnation.
    Heartbeat = 2,
    /// Stopping after `sent` batches; waits for the learner's goodbye ack before exiting.
    Goodbye = 3,
}

#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("hive.ControlMsg.v1")]
pub struct ControlMsg {
    pub magic: u32,
    pub kind: u32,
    pub actor_id: u32,
    pub version: u32,
    pub incarnation: u64,
    pub sent: u64,
    pub pid: u64,
    pub t_ns: u64,
}

impl ControlMsg {
    pub fn new(kind: ControlKind, actor_id: u32, incarnation: u64, sent: u64, t_ns: u64) -> Self {
        ControlMsg {
            magic: CONTROL_MAGIC,
            kind: kind as u32,
            actor_id,
            version: MESSAGES_VERSION,
            incarnation,
            sent,
            pid: std::process::id() as u64,
            t_ns,
        }
    }

    pub fn kind(&self) -> Result<ControlKind, LayoutError> {
        if self.magic != CONTROL_MAGIC {
            return Err(LayoutError::BadMagic {
                what: "control",
                expected: CONTROL_MAGIC,
                found: self.magic,
            });
        }
        if self.version != MESSAGES_VERSION {
            return Err(LayoutError::BadVersion {
                what: "control",
                expected: MESSAGES_VERSION,
                found: self.version,
            });
        }
        match self.kind {
            1 => Ok(ControlKind::Hello),
            2 => Ok(ControlKind::Heartbeat),
            3 => Ok(ControlKind::Goodbye),
            k => Err(LayoutError::BadLength {
                what: "control kind (1..=3)",
                expected: 3,
                found: k as u64,
            }),
        }
    }
}

/// Ack flags.
pub const ACK_HELLO: u32 = 1;
pub const ACK_GOODBYE: u32 = 2;

/// The learner's running acknowledgement to one actor (pub/sub with history 1, newest wins), so lost
/// or coalesced wake-ups never desynchronise credits: in flight = sent − consumed.
#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("hive.Ack.v1")]
pub struct Ack {
    pub magic: u32,
    pub flags: u32,
    pub incarnation: u64,
    /// Batches of this incarnation the learner has received and released.
    pub consumed: u64,
}

impl Ack {
    pub fn new(incarnation: u64, consumed: u64, flags: u32) -> Self {
        Ack {
            magic: ACK_MAGIC,
            flags,
            incarnation,
            consumed,
        }
    }

    pub fn validate(&self) -> Result<(), LayoutError> {
        if self.magic != ACK_MAGIC {
            return Err(LayoutError::BadMagic {
                what: "ack",
                expected: ACK_MAGIC,
                found: self.magic,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_header_checks_length_magic_and_spec() {
        let h = WeightsHeader::new(3, 10, 42, 0);
        assert!(h.validate(10, 42).is_ok());
        assert!(h.validate(10, 0).is_ok());
        let e = h.validate(9, 42).unwrap_err();
        assert!(e.to_string().contains("expected 10"), "{e}");
        let e = h.validate(10, 43).unwrap_err().to_string();
        assert!(
            e.contains("spec hash 0x000000000000002a, expected 0x000000000000002b"),
            "{e}"
        );
        let mut bad = h;
        bad.magic = 1;
        assert!(matches!(
            bad.validate(10, 42),
            Err(LayoutError::BadMagic { what: "weights", .. })
        ));
    }

    #[test]
    fn control_kinds_round_trip_and_foreign_is_refused() {
        for k in [ControlKind::Hello, ControlKind::Heartbeat, ControlKind::Goodbye] {
            assert_eq!(ControlMsg::new(k, 1, 2, 3, 4).kind().unwrap(), k);
        }
        let mut m = ControlMsg::new(ControlKind::Hello, 0, 0, 0, 0);
        m.kind = 9;
        assert!(m.kind().is_err());
        m.magic = 0;
        assert!(matches!(m.kind(), Err(LayoutError::BadMagic { .. })));
        assert!(Ack::default().validate().is_err());
        assert!(Ack::new(0, 0, ACK_HELLO).validate().is_ok());
    }
}

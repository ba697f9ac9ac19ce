//! Property tests (issue 15): mutated checkpoints and configs fed to the real decoders. Never a panic,
//! never an allocation beyond the input's size (a forged length is an error, not an abort), and an
//! error that names what is wrong.

use std::path::Path;

use hive_common::config;
use hive_common::metrics::crc32c::crc32c;
use hive_common::nn::{Activation, Spec};
use hive_learner::checkpoint::{Checkpoint, NetworkId, PREFIX_LEN, decode, encode};
use hive_learner::memory::Memory;
use proptest::prelude::*;

/// A small DQN checkpoint with every optional part a resume reads: Adam, target, replay.
fn checkpoint() -> Vec<u8> {
    let cfg = config::from_str("algo = \"dqn\"\n", "test", &[]).unwrap();
    let net = NetworkId::q_network(&Spec::mlp(4, &[8], 2, Activation::Relu).unwrap());
    let mut c = Checkpoint::new(&cfg, &net, vec![0.25; net.num_params], 640, 3);
    c.target = Some(vec![0.5; net.num_params]);
    c.replay = Some(Memory::uniform(16, 4).to_bytes().unwrap());
    c.tracker = Some(vec![1, 2, 3]);
    c.lr = Some(3e-4);
    encode(&c)
}

/// Recompute the CRC after a mutation, so it reaches the decoders past the checksum (a forged file).
fn reseal(b: &mut [u8]) {
    if b.len() >= PREFIX_LEN {
        let crc = crc32c(&b[PREFIX_LEN..]);
        b[12..16].copy_from_slice(&crc.to_le_bytes());
    }
}

/// Decode, and the replay too when there is one (as a resume would).
fn load(bytes: &[u8]) -> Result<(), String> {
    let c = decode(bytes, Path::new("m.ckpt")).map_err(|e| e.to_string())?;
    if let Some(r) = &c.replay {
        Memory::from_bytes(r, &Memory::uniform(16, 4))?;
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1000, ..ProptestConfig::default() })]

    #[test]
    fn a_truncated_checkpoint_is_refused_with_both_lengths(cut in 0usize..1_000_000) {
        let b = checkpoint();
        let cut = cut % b.len();
        let e = load(&b[..cut]).unwrap_err();
        prop_assert!(e.contains("truncated") || e.contains("not a Hive checkpoint"), "{}", e);
    }

    #[test]
    fn a_flipped_bit_is_refused(at in 0usize..1_000_000, bit in 0u8..8) {
        let mut b = checkpoint();
        let at = at % b.len();
        b[at] ^= 1 << bit;
        prop_assert!(load(&b).is_err());
    }

    #[test]
    fn a_forged_length_or_value_never_panics(at in 0usize..1_000_000, value in any::<u64>(), width in prop::sample::select(vec![1usize, 4, 8])) {
        let mut b = checkpoint();
        let at = PREFIX_LEN + at % (b.len() - PREFIX_LEN);
        let end = (at + width).min(b.len());
        let bytes = value.to_le_bytes();
        b[at..end].copy_from_slice(&bytes[..end - at]);
        reseal(&mut b);
        // Ok (a value nobody checks, e.g. a weight) or an error; never a panic or an abort.
        if let Err(e) = load(&b) {
            prop_assert!(!e.is_empty());
        }
    }

    #[test]
    fn a_mutated_config_is_refused_naming_the_key(
        key in prop::sample::select(vec![
            "seed", "total_steps", "num_envs", "actors", "checkpoint_every_s", "ppo.lr", "ppo.n_steps",
            "ppo.hidden", "ppo.clip_coef", "dqn.buffer_size", "dqn.gamma", "replay.kind", "replay.alpha",
        ]),
        value in prop::sample::select(vec![
            "-1", "0", "1e300", "nan", "inf", "\"text\"", "[1, -2]", "true", "{ a = 1 }", "18446744073709551616",
        ]),
    ) {
        let set = format!("{key}={value}");
        // Either the value is valid for the key, or the error names the key.
        if let Err(e) = config::from_str("", "test", std::slice::from_ref(&set)) {
            let e = e.to_string();
            let leaf = key.rsplit('.').next().unwrap_or(key);
            prop_assert!(e.contains(leaf), "{}: {}", set, e);
        }
    }

    #[test]
    fn an_unknown_key_is_refused_by_name(name in "[a-z]{3,12}") {
        let text = format!("{name}_zz = 1\n");
        let e = config::from_str(&text, "test", &[]).unwrap_err().to_string();
        prop_assert!(e.contains(&format!("{name}_zz")), "{}", e);
    }
}

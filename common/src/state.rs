//! Saved state, so a checkpoint can continue a run exactly: an env's physics, NumPy generator and
//! step counter (a drone world's maps and positions too), a vector of envs, an actor (its envs,
//! sampler and normaliser), the learner's per-actor streams.
//!
//! bincode with fixed-width integers: a given env (and, for the drone world, given parameters) always
//! encodes to the same number of bytes, which lets an actor reserve room for its state in every
//! rollout it sends (see `hive_actor::ppo_actor::PpoActor::save_state`).

use bincode::config::{Configuration, Fixint, LittleEndian, NoLimit};
use bincode::error::DecodeError;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The encoding of every saved state.
pub const CONFIG: Configuration<LittleEndian, Fixint, NoLimit> =
    bincode::config::standard().with_fixed_int_encoding();

/// bincode's limit is a type parameter: one decode per power of four from 4 KiB to 64 TiB, the
/// smallest that holds [`bound`] of the input chosen at run time.
macro_rules! bounded {
    ($bytes:expr, $config:expr) => {{
        let bytes: &[u8] = $bytes;
        let config = $config;
        match bound(bytes.len()) {
            b if b <= 1 << 12 => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 12 }>()),
            b if b <= 1 << 14 => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 14 }>()),
            b if b <= 1 << 16 => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 16 }>()),
            b if b <= 1 << 18 => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 18 }>()),
            b if b <= 1 << 20 => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 20 }>()),
            b if b <= 1 << 22 => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 22 }>()),
            b if b <= 1 << 24 => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 24 }>()),
            b if b <= 1 << 26 => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 26 }>()),
            b if b <= 1 << 28 => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 28 }>()),
            b if b <= 1 << 30 => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 30 }>()),
            b if b <= 1 << 32 => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 32 }>()),
            b if b <= 1 << 34 => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 34 }>()),
            b if b <= 1 << 36 => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 36 }>()),
            b if b <= 1 << 38 => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 38 }>()),
            b if b <= 1 << 40 => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 40 }>()),
            b if b <= 1 << 42 => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 42 }>()),
            b if b <= 1 << 44 => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 44 }>()),
            _ => bincode::decode_from_slice(bytes, config.with_limit::<{ 1 << 46 }>()),
        }
    }};
}

/// Saved state that cannot be put back: of another env, other parameters, or damaged.
#[derive(Debug, Clone, PartialEq)]
pub struct StateError {
    /// What the state was to be loaded into, e.g. `CartPole-v1` or `a vector of 8 envs`.
    pub into: String,
    pub reason: String,
}

impl std::fmt::Display for StateError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "cannot load the saved state into {}: {}",
            self.into, self.reason
        )
    }
}

impl std::error::Error for StateError {}

/// A ChaCha8 generator's full state as 56 bytes: seed (32), stream (8), word position (16), both
/// little-endian. The learner's checkpoint keeps its own generator in this form too.
pub fn chacha_bytes(rng: &ChaCha8Rng) -> [u8; 56] {
    let mut out = [0u8; 56];
    out[..32].copy_from_slice(&rng.get_seed());
    out[32..40].copy_from_slice(&rng.get_stream().to_le_bytes());
    out[40..].copy_from_slice(&rng.get_word_pos().to_le_bytes());
    out
}

/// The generator [`chacha_bytes`] saved, at the same position in the same stream.
pub fn chacha_from_bytes(b: &[u8; 56]) -> ChaCha8Rng {
    let mut seed = [0u8; 32];
    seed.copy_from_slice(&b[..32]);
    let mut rng = ChaCha8Rng::from_seed(seed);
    let mut stream = [0u8; 8];
    stream.copy_from_slice(&b[32..40]);
    let mut pos = [0u8; 16];
    pos.copy_from_slice(&b[40..]);
    rng.set_stream(u64::from_le_bytes(stream));
    rng.set_word_pos(u128::from_le_bytes(pos));
    rng
}

/// Append `bytes` behind their length (u64), so a reader can hand them on whole.
pub fn append_bytes(bytes_of: impl FnOnce(&mut Vec<u8>), out: &mut Vec<u8>) {
    let at = out.len();
    out.extend_from_slice(&[0; 8]);
    bytes_of(out);
    let len = (out.len() - at - 8) as u64;
    out[at..at + 8].copy_from_slice(&len.to_le_bytes());
}

/// Split off what [`append_bytes`] wrote at the start of `bytes`: (those bytes, the rest).
pub fn split_bytes<'a>(into: &str, bytes: &'a [u8]) -> Result<(&'a [u8], &'a [u8]), StateError> {
    let cut = || StateError {
        into: into.to_string(),
        reason: "it is cut short".into(),
    };
    let len = bytes
        .get(..8)
        .map(|l| u64::from_le_bytes(l.try_into().unwrap_or_default()))
        .ok_or_else(cut)?;
    let end = usize::try_from(len)
        .ok()
        .and_then(|l| l.checked_add(8))
        .ok_or_else(cut)?;
    let inner = bytes.get(8..end).ok_or_else(cut)?;
    Ok((inner, &bytes[end..]))
}

/// Append `value`'s encoding to `out`.
pub fn append<T: bincode::Encode>(value: &T, out: &mut Vec<u8>) {
    // Writing into a Vec cannot fail; an encoding error would be a bug in a derive.
    let _ = bincode::encode_into_std_write(value, out, CONFIG);
}

/// Decode a `T` from the start of `bytes`; also returns how many bytes it took.
pub fn read_prefix<T: bincode::Decode<()>>(into: &str, bytes: &[u8]) -> Result<(T, usize), StateError> {
    bounded!(bytes, CONFIG).map_err(|e| StateError {
        into: into.to_string(),
        reason: match e {
            DecodeError::LimitExceeded => format!(
                "a length in it claims more than the memory limit of {} bytes that its {} bytes allow                  (forged or damaged)",
                bound(bytes.len()),
                bytes.len()
            ),
            e => format!("{e}"),
        },
    })
}

/// Decode a `T` written with `bincode::config::standard()` (varint integers) from the start of
/// `bytes`, under the same memory bound as every state ([`bound`]); also returns the bytes it took.
pub fn decode_standard<T: bincode::Decode<()>>(bytes: &[u8]) -> Result<(T, usize), DecodeError> {
    bounded!(bytes, bincode::config::standard())
}

/// The most bytes a decode of `len` input bytes may claim for its containers: eight per input byte
/// (the most any element grows from its encoding to memory: a varint `usize` of one byte, a `None`
/// of an `Option<u64>`), rounded up to a power of four. A forged length (a `Vec` said to hold 2^60
/// floats) is then refused before anything is allocated, instead of aborting the process.
pub fn bound(len: usize) -> usize {
    let need = len.saturating_mul(8).max(1 << BOUND_MIN_EXP);
    (BOUND_MIN_EXP..=BOUND_MAX_EXP)
        .step_by(2)
        .map(|k| 1usize << k)
        .find(|&b| b >= need)
        .unwrap_or(1 << BOUND_MAX_EXP)
}

const BOUND_MIN_EXP: u32 = 12;
const BOUND_MAX_EXP: u32 = 46;

/// Decode a whole `bytes` (nothing may be left over) as the state of `into`.
pub fn read<T: bincode::Decode<()>>(into: &str, bytes: &[u8]) -> Result<T, StateError> {
    let err = |reason: String| StateError {
        into: into.to_string(),
        reason,
    };
    let (value, used) = read_prefix(into, bytes)?;
    if used != bytes.len() {
        return Err(err(format!(
            "{} bytes given, the state is {used} (a state of another env?)",
            bytes.len()
        )));
    }
    Ok(value)
}

#[cfg(test)]
mod tests {
    use crate::env::{CONTROL_ENV_IDS, DRONE_ENV_IDS, ENV_IDS, Space, VecEnv};

    /// Random but reproducible actions for any of the registry's action spaces.
    fn actions(space: &Space, k: usize, t: usize) -> (Vec<usize>, Vec<f32>) {
        let h = |i: usize| ((t * 7919 + i * 104_729) % 1000) as f32 / 1000.0;
        match space {
            Space::Discrete(n) => ((0..k).map(|i| (h(i) * *n as f32) as usize).collect(), vec![]),
            Space::Box { low, .. } => (vec![], (0..k * low.len()).map(|i| 2.0 * h(i) - 1.0).collect()),
            other => panic!("no test actions for {other}"),
        }
    }

    fn step(v: &mut VecEnv, t: usize) {
        let (d, c) = actions(v.action_space(), v.num_envs(), t);
        if d.is_empty() {
            v.step_continuous(&c).unwrap();
        } else {
            v.step_discrete(&d).unwrap();
        }
    }

    /// Observations, rewards, terminated and truncated flags after one step.
    type Frame = (Vec<f32>, Vec<f32>, Vec<bool>, Vec<bool>);

    /// Observations, rewards and flags of `steps` steps from `t0` on.
    fn trajectory(v: &mut VecEnv, t0: usize, steps: usize) -> Vec<Frame> {
        (t0..t0 + steps)
            .map(|t| {
                step(v, t);
                (
                    v.obs().to_vec(),
                    v.rewards().to_vec(),
                    v.terminated().to_vec(),
                    v.truncated().to_vec(),
                )
            })
            .collect()
    }

    #[test]
    fn a_loaded_state_continues_every_env_exactly_and_keeps_its_length() {
        for id in ENV_IDS.iter().chain(DRONE_ENV_IDS).chain(CONTROL_ENV_IDS) {
            let mut a = VecEnv::new(id, 3, 11).unwrap();
            let mut len = None;
            // Across many steps and auto-resets the encoding keeps one length (actors reserve it).
            for t in 0..700 {
                step(&mut a, t);
                let mut s = Vec::new();
                a.save_state(&mut s);
                assert_eq!(
                    *len.get_or_insert(s.len()),
                    s.len(),
                    "{id}: state length changed at step {t}"
                );
            }
            let mut saved = Vec::new();
            a.save_state(&mut saved);
            // Another vector of the same env, elsewhere in its episodes, then loaded: the same future.
            let mut b = VecEnv::new(id, 3, 999).unwrap();
            step(&mut b, 5);
            b.load_state(&saved).unwrap();
            assert_eq!(b.obs(), a.obs(), "{id}");
            let (ta, tb) = (trajectory(&mut a, 700, 600), trajectory(&mut b, 700, 600));
            assert!(ta == tb, "{id}: the loaded vector went another way");
        }
    }

    #[test]
    fn a_forged_length_is_refused_before_it_allocates() {
        // A Vec<f32> said to hold 2^58 floats, in both encodings: an error, not an abort.
        let mut fixint = (1u64 << 58).to_le_bytes().to_vec();
        fixint.extend_from_slice(&[0; 16]);
        let e = super::read::<Vec<f32>>("a forged vector", &fixint).unwrap_err();
        assert!(e.to_string().contains("limit"), "{e}");
        let mut varint = vec![253u8];
        varint.extend_from_slice(&(1u64 << 58).to_le_bytes());
        assert!(super::decode_standard::<Vec<f32>>(&varint).is_err());
        // What was written still reads back, whatever its size.
        let xs = vec![7usize; 100_000];
        let bytes = bincode::encode_to_vec(&xs, bincode::config::standard()).unwrap();
        assert_eq!(super::decode_standard::<Vec<usize>>(&bytes).unwrap().0, xs);
        assert!(super::bound(0) == 1 << 12 && super::bound(1 << 20) == 1 << 24);
    }

    #[test]
    fn a_foreign_or_damaged_state_is_refused_and_changes_nothing() {
        let mut cart = VecEnv::new("CartPole-v1", 2, 1).unwrap();
        let mut other = Vec::new();
        VecEnv::new("Pendulum-v1", 2, 1).unwrap().save_state(&mut other);
        let e = cart.load_state(&other).unwrap_err();
        assert!(e.to_string().contains("2 Pendulum-v1 envs"), "{e}");
        let mut three = Vec::new();
        VecEnv::new("CartPole-v1", 3, 1).unwrap().save_state(&mut three);
        assert!(
            cart.load_state(&three)
                .unwrap_err()
                .to_string()
                .contains("3 CartPole-v1")
        );

        let mut before = Vec::new();
        cart.save_state(&mut before);
        // Env 1's generator tag made invalid (after the header and env 0's bytes, and env 1's 32 bytes of
        // physics): env 1 refuses, and env 0, already loaded, must be put back.
        let mut shifted = VecEnv::new("CartPole-v1", 2, 77).unwrap();
        step(&mut shifted, 3);
        let mut bad = Vec::new();
        shifted.save_state(&mut bad);
        let header = 8 + "CartPole-v1".len() + 16;
        let len0 = u64::from_le_bytes(bad[header..header + 8].try_into().unwrap()) as usize;
        bad[header + 8 + len0 + 8 + 32] = 7;
        let e = cart.load_state(&bad).unwrap_err();
        assert!(e.to_string().contains("env 1"), "{e}");
        let mut after = Vec::new();
        cart.save_state(&mut after);
        assert_eq!(before, after, "a refused load changed the vector");

        // A drone world refuses the state of a world with other parameters.
        use crate::env::{DroneDistributed, DroneParams, Env};
        let mut one = DroneDistributed::new(DroneParams::default()).unwrap();
        one.reset(Some(1), &mut vec![0.0; one.observation_space().flat_len()]);
        let params = DroneParams {
            overlap_malus: -0.3,
            ..DroneParams::default()
        };
        let mut two = DroneDistributed::new(params).unwrap();
        two.reset(Some(1), &mut vec![0.0; two.observation_space().flat_len()]);
        let mut s = Vec::new();
        two.save_state(&mut s);
        let e = one.load_state(&s).unwrap_err();
        assert!(e.to_string().contains("other parameters"), "{e}");
    }
}

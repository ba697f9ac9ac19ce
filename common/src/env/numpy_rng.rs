//! NumPy's random generator, bit for bit, as Gymnasium seeds its environments.
//!
//! Gymnasium 1.x's `reset(seed=s)` builds
//! `np.random.Generator(np.random.PCG64(np.random.SeedSequence(s)))` (`gymnasium.utils.seeding.np_random`)
//! and the classic-control resets then draw `Generator.uniform(low, high, size)`, which is
//! `low + (high - low) * next_double()` with `high - low` computed in `f64` first. This module
//! reproduces exactly that chain: [`SeedSequence`] (NumPy's entropy pool and `generate_state`),
//! [`Pcg64`] (the 128-bit LCG with the XSL-RR output) and [`NumpyRng::uniform`].
//!
//! `reset(seed=None)` on an env that has never been seeded makes NumPy draw 128 bits from the OS
//! (`SeedSequence(None)`); [`NumpyRng::from_entropy`] does the same through `rand`'s OS-seeded
//! generator, so such runs are not reproducible, exactly as in Gymnasium. A later `reset(seed=None)`
//! keeps drawing from the same generator.

/// `np.random.SeedSequence(entropy)` with the default pool size of 4 words and no spawn key.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SeedSequence {
    pool: [u32; POOL_SIZE],
}

const POOL_SIZE: usize = 4;
const INIT_A: u32 = 0x43b0_d7e5;
const MULT_A: u32 = 0x931e_8875;
const INIT_B: u32 = 0x8b51_f9dd;
const MULT_B: u32 = 0x58f3_8ded;
const MIX_MULT_L: u32 = 0xca01_f9dd;
const MIX_MULT_R: u32 = 0x4973_f715;
const XSHIFT: u32 = 16;

fn hashmix(value: u32, hash_const: &mut u32) -> u32 {
    let mut value = value ^ *hash_const;
    *hash_const = hash_const.wrapping_mul(MULT_A);
    value = value.wrapping_mul(*hash_const);
    value ^ (value >> XSHIFT)
}

fn mix(x: u32, y: u32) -> u32 {
    let result = MIX_MULT_L
        .wrapping_mul(x)
        .wrapping_sub(MIX_MULT_R.wrapping_mul(y));
    result ^ (result >> XSHIFT)
}

impl SeedSequence {
    /// The entropy is split into 32-bit words, least significant first, as NumPy does for a Python
    /// int (`0` is one zero word). Seeds up to 128 bits cover both `reset(seed=<u64>)` and NumPy's own
    /// 128-bit OS entropy.
    pub fn new(entropy: u128) -> Self {
        let mut words = [0u32; 4];
        let mut n = 0;
        let mut e = entropy;
        loop {
            words[n] = e as u32;
            n += 1;
            e >>= 32;
            if e == 0 {
                break;
            }
        }
        // With at most 4 entropy words and a pool of 4, NumPy's third loop (extra entropy) never runs.
        let entropy = &words[..n];
        let mut pool = [0u32; POOL_SIZE];
        let mut hash_const = INIT_A;
        for (i, slot) in pool.iter_mut().enumerate() {
            *slot = hashmix(entropy.get(i).copied().unwrap_or(0), &mut hash_const);
        }
        for i_src in 0..POOL_SIZE {
            for i_dst in 0..POOL_SIZE {
                if i_src != i_dst {
                    pool[i_dst] = mix(pool[i_dst], hashmix(pool[i_src], &mut hash_const));
                }
            }
        }
        SeedSequence { pool }
    }

    /// `generate_state(N, np.uint64)`: 2N 32-bit words, paired little-endian into u64s.
    pub fn generate_state_u64<const N: usize>(&self) -> [u64; N] {
        let mut hash_const = INIT_B;
        let mut word = |i: usize| {
            let mut v = self.pool[i % POOL_SIZE] ^ hash_const;
            hash_const = hash_const.wrapping_mul(MULT_B);
            v = v.wrapping_mul(hash_const);
            v ^ (v >> XSHIFT)
        };
        let mut out = [0u64; N];
        for (j, o) in out.iter_mut().enumerate() {
            let lo = word(2 * j) as u64;
            let hi = word(2 * j + 1) as u64;
            *o = lo | (hi << 32);
        }
        out
    }
}

/// NumPy's `PCG64` bit generator (PCG XSL-RR 128/64, "advance then output").
#[derive(Debug, Clone, PartialEq, Eq, bincode::Encode, bincode::Decode)]
pub struct Pcg64 {
    state: u128,
    inc: u128,
}

const PCG_MULT: u128 = 0x2360_ed05_1fc6_5da4_4385_df64_9fcc_f645;

impl Pcg64 {
    /// `np.random.PCG64(seed_seq)`: four state words, the first two the seed, the last two the stream.
    pub fn from_seed_sequence(ss: &SeedSequence) -> Self {
        let v = ss.generate_state_u64::<4>();
        let seed = ((v[0] as u128) << 64) | v[1] as u128;
        let initseq = ((v[2] as u128) << 64) | v[3] as u128;
        // pcg_setseq_128_srandom_r
        let mut rng = Pcg64 {
            state: 0,
            inc: (initseq << 1) | 1,
        };
        rng.step();
        rng.state = rng.state.wrapping_add(seed);
        rng.step();
        rng
    }

    /// The internal 128-bit state and increment (NumPy's `bit_generator.state["state"]`).
    pub fn state(&self) -> (u128, u128) {
        (self.state, self.inc)
    }

    #[inline(always)]
    fn step(&mut self) {
        self.state = self.state.wrapping_mul(PCG_MULT).wrapping_add(self.inc);
    }

    /// `random_raw()`: one 64-bit output.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.step();
        let hi = (self.state >> 64) as u64;
        let lo = self.state as u64;
        (hi ^ lo).rotate_right((hi >> 58) as u32)
    }

    /// NumPy's `next_double`: the top 53 bits scaled to [0, 1).
    #[inline]
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }
}

/// `np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))`, the part the envs use.
#[derive(Debug, Clone, PartialEq, Eq, bincode::Encode, bincode::Decode)]
pub struct NumpyRng {
    bits: Pcg64,
}

impl NumpyRng {
    /// What `gymnasium.utils.seeding.np_random(seed)` returns for a non-negative int seed.
    pub fn from_seed(seed: u64) -> Self {
        Self::from_entropy_value(seed as u128)
    }

    /// Any entropy value up to 128 bits (NumPy accepts arbitrary Python ints; we stop at 128 bits).
    pub fn from_entropy_value(entropy: u128) -> Self {
        NumpyRng {
            bits: Pcg64::from_seed_sequence(&SeedSequence::new(entropy)),
        }
    }

    /// What `np_random(None)` does: 128 bits of OS-seeded entropy, so the run is not reproducible.
    pub fn from_entropy() -> Self {
        Self::from_entropy_value(rand::random::<u128>())
    }

    /// `Generator.uniform(low, high)` for one value: `low + (high - low) * next_double()`.
    /// NumPy computes `high - low` once per call in `f64`; for scalar bounds that is the same per value.
    #[inline]
    pub fn uniform(&mut self, low: f64, high: f64) -> f64 {
        let range = high - low;
        low + range * self.bits.next_f64()
    }

    /// `Generator.uniform(low, high, size=out.len())` with scalar bounds, in C order.
    pub fn uniform_fill(&mut self, low: f64, high: f64, out: &mut [f64]) {
        let range = high - low;
        for o in out {
            *o = low + range * self.bits.next_f64();
        }
    }

    /// The bit generator, for tests.
    pub fn bit_generator(&mut self) -> &mut Pcg64 {
        &mut self.bits
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Reference numbers printed by NumPy 2.4.6:
    //   ss = np.random.SeedSequence(seed); ss.generate_state(4, np.uint64); np.random.PCG64(ss).state;
    //   [g.bit_generator.random_raw() for _ in range(3)]; g.uniform(-0.05, 0.05, size=3)
    struct Ref {
        seed: u64,
        words: [u64; 4],
        state: u128,
        inc: u128,
        raw: [u64; 3],
        uniform: [f64; 3],
    }

    const REFS: &[Ref] = &[
        Ref {
            seed: 0,
            words: [
                0xdb2cd7e7b0f478be,
                0xabf4641a2c71ba49,
                0x20c6ed6d9d7b8d41,
                0x2c4099de223c39d4,
            ],
            state: 0x1aa1b5345996452d09585eb7a69561e3,
            inc: 0x418ddadb3af71a82588133bc447873a9,
            raw: [0xa30febcfd9c2825f, 0x4510bdf882d9d721, 0xa7d3da94ecde8b8],
            uniform: [0.013696168732145436, -0.02302132862361297, -0.045902647606380534],
        },
        Ref {
            seed: 42,
            words: [
                0x9f1e2e6dcd540ab7,
                0xd57873dc79fb94b6,
                0x7d282a1b64d420b7,
                0x336579714692d5ff,
            ],
            state: 0xcea44f6798798f2aacbc7c9d68860ac8,
            inc: 0xfa505436c9a8416e66caf2e28d25abff,
            raw: [0xc621fbcd16d92688, 0x705a5661a791ffc1, 0xdbcd12c26eda1624],
            uniform: [0.027395604855596334, -0.006112156024794771, 0.03585979199113824],
        },
        Ref {
            seed: 4294967296,
            words: [
                0x50ff846cec53f444,
                0x7a4918dbe8278562,
                0x3bff9f6c362e2b19,
                0xbdb177539a0654e3,
            ],
            state: 0x24d060cf1520dbdd21bbf7fbff1ac5d4,
            inc: 0x77ff3ed86c5c56337b62eea7340ca9c7,
            raw: [0xe3c5ebe285ac1625, 0x8ea09968fe31dbcc, 0xcd084ff84d8de9be],
            uniform: [0.03897387912781343, 0.005713805020622631, 0.03009080868919721],
        },
        Ref {
            seed: u64::MAX,
            words: [
                0xaebca151928cad0d,
                0x119c30448638dc7a,
                0x1bbb155659e642a7,
                0xa76b11e3e8c4a8f6,
            ],
            state: 0xddc419442aebde794d8b0a3b048acdb0,
            inc: 0x37762aacb3cc854f4ed623c7d18951ed,
            raw: [0xae163a7a8c47568f, 0xd86659f5f3382359, 0x1e52b195bc2d24a],
            uniform: [0.018002667896169305, 0.03453117585624743, -0.049259691840074],
        },
    ];

    #[test]
    fn seed_sequence_generate_state_matches_numpy() {
        for r in REFS {
            assert_eq!(
                SeedSequence::new(r.seed as u128).generate_state_u64::<4>(),
                r.words,
                "seed {}",
                r.seed
            );
        }
    }

    #[test]
    fn pcg64_state_and_raw_outputs_match_numpy() {
        for r in REFS {
            let mut g = NumpyRng::from_seed(r.seed);
            assert_eq!(g.bit_generator().state(), (r.state, r.inc), "seed {}", r.seed);
            let raw: Vec<u64> = (0..3).map(|_| g.bit_generator().next_u64()).collect();
            assert_eq!(raw, r.raw, "seed {}", r.seed);
        }
    }

    #[test]
    fn uniform_matches_numpy_bit_for_bit() {
        for r in REFS {
            let mut g = NumpyRng::from_seed(r.seed);
            for &want in &r.uniform {
                assert_eq!(
                    g.uniform(-0.05, 0.05).to_bits(),
                    want.to_bits(),
                    "seed {}",
                    r.seed
                );
            }
        }
    }

    #[test]
    fn entropy_seeding_differs_between_calls() {
        let mut a = NumpyRng::from_entropy();
        let mut b = NumpyRng::from_entropy();
        assert_ne!(a.bit_generator().next_u64(), b.bit_generator().next_u64());
    }
}

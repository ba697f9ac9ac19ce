//! FNV-1a, 64-bit, written out: the spec hashes must be the same in every build that shares a network
//! (an actor and a learner, a checkpoint and the run resuming it), and std's `DefaultHasher` promises no
//! stable output across Rust versions.

/// An FNV-1a state over little-endian `u64` words.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Fnv1a(u64);

impl Fnv1a {
    const OFFSET_BASIS: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;

    pub(crate) fn new() -> Self {
        Fnv1a(Self::OFFSET_BASIS)
    }

    pub(crate) fn bytes(mut self, bytes: &[u8]) -> Self {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(Self::PRIME);
        }
        self
    }

    pub(crate) fn u64(self, x: u64) -> Self {
        self.bytes(&x.to_le_bytes())
    }

    pub(crate) fn usize(self, x: usize) -> Self {
        self.u64(x as u64)
    }

    /// The hash, never 0: a weights header's 0 means "not checked".
    pub(crate) fn finish(self) -> u64 {
        if self.0 == 0 { 1 } else { self.0 }
    }
}

#[cfg(test)]
mod tests {
    use super::Fnv1a;

    #[test]
    fn matches_the_published_test_vectors() {
        // From the FNV reference (http://www.isthe.com/chongo/tech/comp/fnv/): "" and "a".
        assert_eq!(Fnv1a::new().bytes(b"").finish(), 0xcbf2_9ce4_8422_2325);
        assert_eq!(Fnv1a::new().bytes(b"a").finish(), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(Fnv1a::new().bytes(b"foobar").finish(), 0x8594_4171_f739_67e8);
    }
}

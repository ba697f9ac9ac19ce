//! A sum tree: leaves hold priorities, every inner node the sum of its children, so that sampling a slot
//! with probability `p_i / Σ p` and changing one priority both take O(log n).

/// A complete binary tree over `capacity` leaves stored in one array (node 1 is the root, node k's
/// children are 2k and 2k+1, the leaves start at `size`, the capacity rounded up to a power of two).
#[derive(Debug, Clone, bincode::Encode, bincode::Decode)]
pub struct SumTree {
    size: usize,
    capacity: usize,
    nodes: Vec<f64>,
}

impl SumTree {
    pub fn new(capacity: usize) -> SumTree {
        let size = capacity.max(1).next_power_of_two();
        SumTree {
            size,
            capacity,
            nodes: vec![0.0; 2 * size],
        }
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The tree's invariants, for a decoded one: its shape for its capacity, every priority finite
    /// and non-negative, none past the capacity, every inner node exactly the sum of its children
    /// (as [`SumTree::set`] computes it).
    pub fn check(&self) -> Result<(), String> {
        let size = self.capacity.max(1).next_power_of_two();
        if self.size != size || self.nodes.len() != 2 * size {
            return Err(format!(
                "a sum tree of {} nodes (size {}) for {} leaves",
                self.nodes.len(),
                self.size,
                self.capacity
            ));
        }
        let leaves = &self.nodes[size..];
        if let Some(i) = leaves.iter().position(|p| !(p.is_finite() && *p >= 0.0)) {
            return Err(format!("priority {} at slot {i}", leaves[i]));
        }
        if leaves[self.capacity..].iter().any(|&p| p != 0.0) {
            return Err("a priority past the capacity".into());
        }
        if let Some(k) = (1..size).find(|&k| self.nodes[k] != self.nodes[2 * k] + self.nodes[2 * k + 1]) {
            return Err(format!("inner node {k} is not the sum of its children"));
        }
        Ok(())
    }

    /// Sum of all priorities.
    pub fn total(&self) -> f64 {
        self.nodes[1]
    }

    pub fn get(&self, i: usize) -> f64 {
        self.nodes[self.size + i]
    }

    /// Set leaf `i` (`i < capacity`) to `p ≥ 0` and fix the sums above it.
    pub fn set(&mut self, i: usize, p: f64) {
        let mut k = self.size + i;
        self.nodes[k] = p;
        while k > 1 {
            k /= 2;
            self.nodes[k] = self.nodes[2 * k] + self.nodes[2 * k + 1];
        }
    }

    /// The leaf whose cumulative range holds `mass` (`0 ≤ mass < total`): descend left when the mass fits
    /// in the left subtree, else subtract it and go right. A mass at or past the total (rounding) lands on
    /// the last leaf with a positive priority.
    pub fn find(&self, mut mass: f64) -> usize {
        let mut k = 1;
        while k < self.size {
            let left = self.nodes[2 * k];
            if mass < left || self.nodes[2 * k + 1] <= 0.0 {
                k *= 2;
            } else {
                mass -= left;
                k = 2 * k + 1;
            }
        }
        (k - self.size).min(self.capacity.saturating_sub(1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    #[test]
    fn check_finds_what_a_forged_tree_gets_wrong() {
        let mut t = SumTree::new(5);
        for (i, p) in [0.1, 0.7, 3.0, 2.5, 1e-9].iter().enumerate() {
            t.set(i, *p);
        }
        assert_eq!(t.check(), Ok(()));
        let broken = |f: &dyn Fn(&mut SumTree)| {
            let mut b = t.clone();
            f(&mut b);
            b.check().unwrap_err()
        };
        assert!(broken(&|b| b.nodes[8 + 2] = f64::NAN).contains("priority NaN at slot 2"));
        assert!(broken(&|b| b.nodes[8 + 1] = -1.0).contains("priority -1 at slot 1"));
        assert!(broken(&|b| b.nodes[8 + 6] = 1.0).contains("past the capacity"));
        assert!(broken(&|b| b.nodes[1] += 1.0).contains("inner node 1"));
        assert!(broken(&|b| b.nodes.pop().map(drop).unwrap_or_default()).contains("nodes"));
    }

    #[test]
    fn sums_and_lookups_are_exact() {
        let mut t = SumTree::new(5);
        for (i, p) in [1.0, 0.0, 3.0, 2.0, 4.0].iter().enumerate() {
            t.set(i, *p);
        }
        assert_eq!(t.total(), 10.0);
        assert_eq!(t.find(0.5), 0);
        assert_eq!(t.find(1.0), 2, "slot 1 has priority 0 and is never hit");
        assert_eq!(t.find(3.99), 2);
        assert_eq!(t.find(4.0), 3);
        assert_eq!(t.find(9.99), 4);
        assert_eq!(t.find(10.0), 4, "rounding past the total stays in range");
        t.set(2, 0.5);
        assert_eq!(t.total(), 7.5);
    }

    /// Draw 200k slots from priorities 1:2:3:4 (+ a zero); each frequency must be within 1% (absolute)
    /// of p_i / Σ p. The standard error is about 0.1%, so a broken tree fails and a correct one passes.
    #[test]
    fn sampling_frequencies_match_the_priorities() {
        let ps = [1.0, 2.0, 0.0, 3.0, 4.0];
        let mut t = SumTree::new(ps.len());
        for (i, p) in ps.iter().enumerate() {
            t.set(i, *p);
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let n = 200_000;
        let mut counts = [0usize; 5];
        for _ in 0..n {
            counts[t.find(rng.random::<f64>() * t.total())] += 1;
        }
        for (i, p) in ps.iter().enumerate() {
            let want = p / 10.0;
            let got = counts[i] as f64 / n as f64;
            assert!((got - want).abs() < 0.01, "slot {i}: {got} vs {want}");
        }
        assert_eq!(counts[2], 0);
    }
}

//! Running statistics for observation and reward normalisation, as SB3's `VecNormalize` computes them.

/// Mean and variance over everything seen so far (Chan et al.'s parallel update), per dimension.
#[derive(Debug, Clone, PartialEq, bincode::Encode, bincode::Decode)]
pub struct RunningMeanStd {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    pub count: f64,
}

impl RunningMeanStd {
    pub fn new(dim: usize) -> RunningMeanStd {
        // SB3 starts at count = epsilon so the first batch dominates without dividing by zero.
        RunningMeanStd {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
        }
    }

    /// Fold in a batch of `rows` (row-major, `rows.len() / dim` rows).
    pub fn update(&mut self, rows: &[f32]) {
        let dim = self.mean.len();
        let n = (rows.len() / dim) as f64;
        if n == 0.0 {
            return;
        }
        for d in 0..dim {
            let col = rows.iter().skip(d).step_by(dim).map(|&x| x as f64);
            let batch_mean = col.clone().sum::<f64>() / n;
            let batch_var = col.map(|x| (x - batch_mean).powi(2)).sum::<f64>() / n;
            let delta = batch_mean - self.mean[d];
            let total = self.count + n;
            let m2 = self.var[d] * self.count + batch_var * n + delta * delta * self.count * n / total;
            self.mean[d] += delta * n / total;
            self.var[d] = m2 / total;
        }
        self.count += n;
    }

    /// The inverse of [`Self::normalize`]: `clip(z, -clip, clip) * sqrt(var + 1e-8) + mean`, in place
    /// (skrl's `RunningStandardScaler(inverse=True)`, for values predicted in normalised units).
    pub fn denormalize(&self, rows: &mut [f32], clip: f64) {
        let dim = self.mean.len();
        for (i, x) in rows.iter_mut().enumerate() {
            let d = i % dim;
            let v = (*x as f64).clamp(-clip, clip) * (self.var[d] + 1e-8).sqrt() + self.mean[d];
            *x = v as f32;
        }
    }

    /// `clip((x - mean) / sqrt(var + 1e-8), -clip, clip)`, in place.
    pub fn normalize(&self, rows: &mut [f32], clip: f64) {
        let dim = self.mean.len();
        for (i, x) in rows.iter_mut().enumerate() {
            let d = i % dim;
            let z = (*x as f64 - self.mean[d]) / (self.var[d] + 1e-8).sqrt();
            *x = z.clamp(-clip, clip) as f32;
        }
    }
}

/// Reward scaling by the running std of the discounted return (VecNormalize's `norm_reward`).
#[derive(Debug, Clone, PartialEq, bincode::Encode, bincode::Decode)]
pub struct RewardScaler {
    pub gamma: f64,
    pub returns: Vec<f64>,
    pub stats: RunningMeanStd,
    scratch: Vec<f32>,
}

impl RewardScaler {
    pub fn new(num_envs: usize, gamma: f64) -> RewardScaler {
        RewardScaler {
            gamma,
            returns: vec![0.0; num_envs],
            stats: RunningMeanStd::new(1),
            scratch: Vec::new(),
        }
    }

    /// Scale one step's rewards of every env in place; `done` resets the env's return afterwards.
    pub fn scale(&mut self, rewards: &mut [f32], done: &[bool]) {
        self.scratch.clear();
        for (e, r) in rewards.iter().enumerate() {
            self.returns[e] = self.returns[e] * self.gamma + *r as f64;
            self.scratch.push(self.returns[e] as f32);
        }
        self.stats.update(&self.scratch);
        let std = (self.stats.var[0] + 1e-8).sqrt();
        for (e, r) in rewards.iter_mut().enumerate() {
            *r = ((*r as f64) / std).clamp(-10.0, 10.0) as f32;
            if done[e] {
                self.returns[e] = 0.0;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_stats_match_batch_stats() {
        let data: Vec<f32> = (0..100).map(|i| (i as f32 * 0.37).sin() * 3.0 + 1.0).collect();
        let mut rms = RunningMeanStd::new(1);
        for chunk in data.chunks(7) {
            rms.update(chunk);
        }
        let mean = data.iter().map(|&x| x as f64).sum::<f64>() / 100.0;
        let var = data.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / 100.0;
        assert!((rms.mean[0] - mean).abs() < 1e-4, "{} vs {mean}", rms.mean[0]);
        assert!((rms.var[0] - var).abs() < 1e-3, "{} vs {var}", rms.var[0]);
    }

    #[test]
    fn denormalize_inverts_normalize_inside_the_clip() {
        let mut rms = RunningMeanStd::new(1);
        rms.update(&[3.0, 7.0, 11.0]);
        let raw = [5.0f32, 9.0, -1.0, 2.0];
        let mut x = raw;
        rms.normalize(&mut x, 5.0);
        rms.denormalize(&mut x, 5.0);
        for (a, b) in x.iter().zip(raw) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        let mut far = [100.0f32];
        rms.denormalize(&mut far, 5.0); // clipped to 5 standard deviations first
        assert!((far[0] as f64 - (rms.mean[0] + 5.0 * (rms.var[0] + 1e-8).sqrt())).abs() < 1e-4);
    }

    #[test]
    fn normalize_clips() {
        let mut rms = RunningMeanStd::new(2);
        rms.update(&[0.0, 10.0, 2.0, 10.0]);
        let mut x = [1.0f32, 1e9];
        rms.normalize(&mut x, 10.0);
        assert!(x[0].abs() < 1e-3);
        assert_eq!(x[1], 10.0);
    }
}

//! The multi-agent drone world: real map, per-drone known maps, positions, rewards.

use super::{DroneError, DroneParams};
use crate::env::numpy_rng::NumpyRng;
use crate::state::StateError;

/// Stand, Left, Right, Down, Up.
pub const NUM_ACTIONS: usize = 5;

/// What a step returns besides the per-drone rewards.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwarmStep {
    /// The episode reached `episode_steps` (it never terminates otherwise).
    pub truncated: bool,
    /// The success condition holds after this step (see [`DroneSwarm::success`]).
    pub success: bool,
}

/// N drones over one grid. Every buffer is allocated in [`DroneSwarm::new`]; reset and step do not allocate.
#[derive(Debug, Clone, bincode::Encode, bincode::Decode)]
pub struct DroneSwarm {
    p: DroneParams,
    rng: Option<NumpyRng>,
    /// Real cell values, row-major W×W.
    real: Vec<f32>,
    /// Known map of each drone, N × W×W.
    known: Vec<f32>,
    /// (row, column) of each drone.
    pos: Vec<(usize, usize)>,
    /// (row, column) and peak of each target.
    centres: Vec<(usize, usize)>,
    peaks: Vec<f64>,
    best_peak: f64,
    /// Steps taken this episode, and whose turn it is (turn mode).
    t: usize,
    turn: usize,
    /// Scratch: which drones tried to leave the grid this step; a shuffled region order.
    left: Vec<bool>,
    regions: Vec<usize>,
    /// Targets covered before the step (the shaping potential's count).
    covered: usize,
}

impl DroneSwarm {
    /// Append the world's whole state (parameters, generator, maps, positions, clock) to `out`.
    pub fn save_state(&self, out: &mut Vec<u8>) {
        crate::state::append(self, out);
    }

    /// Put back what [`Self::save_state`] wrote; refused for a world with other parameters.
    pub fn load_state(&mut self, into: &str, bytes: &[u8]) -> Result<(), StateError> {
        let world: DroneSwarm = crate::state::read(into, bytes)?;
        if world.p != self.p {
            return Err(StateError {
                into: into.to_string(),
                reason: "it is the state of a drone world with other parameters".into(),
            });
        }
        *self = world;
        Ok(())
    }

    pub fn new(params: DroneParams) -> Result<DroneSwarm, DroneError> {
        params.check()?;
        let (w, n, k) = (params.grid, params.drones, params.targets);
        let r = params.regions_per_side();
        Ok(DroneSwarm {
            rng: None,
            real: vec![0.0; w * w],
            known: vec![1.0; n * w * w],
            pos: vec![(0, 0); n],
            centres: vec![(0, 0); k],
            peaks: (0..k).map(|i| params.peak(i)).collect(),
            best_peak: (0..k).map(|i| params.peak(i)).fold(0.0, f64::max),
            t: 0,
            turn: 0,
            left: vec![false; n],
            regions: (0..r * r).collect(),
            covered: 0,
            p: params,
        })
    }

    pub fn params(&self) -> &DroneParams {
        &self.p
    }
    pub fn num_agents(&self) -> usize {
        self.p.drones
    }
    pub fn grid(&self) -> usize {
        self.p.grid
    }
    /// Channels of one drone's observation (known map, own cell, other drones).
    pub const OBS_CHANNELS: usize = 3;
    /// Length of one drone's observation, `3 × W × W`.
    pub fn obs_len(&self) -> usize {
        Self::OBS_CHANNELS * self.p.grid * self.p.grid
    }
    /// Channels of the global state: the union of the known maps, then one per drone.
    pub fn state_channels(&self) -> usize {
        1 + self.p.drones
    }
    pub fn state_len(&self) -> usize {
        self.state_channels() * self.p.grid * self.p.grid
    }
    /// Steps taken in this episode.
    pub fn t(&self) -> usize {
        self.t
    }
    pub fn positions(&self) -> &[(usize, usize)] {
        &self.pos
    }
    pub fn target_centres(&self) -> &[(usize, usize)] {
        &self.centres
    }
    pub fn target_peaks(&self) -> &[f64] {
        &self.peaks
    }
    /// The real map, row-major W×W.
    pub fn real_map(&self) -> &[f32] {
        &self.real
    }
    /// Drone `i`'s known map, row-major W×W.
    pub fn known_map(&self, i: usize) -> &[f32] {
        let ww = self.p.grid * self.p.grid;
        &self.known[i * ww..(i + 1) * ww]
    }

    /// The drones that act in the next step: one, in turn (default), or all (simultaneous).
    pub fn movers(&self) -> std::ops::Range<usize> {
        if self.p.simultaneous {
            0..self.p.drones
        } else {
            self.turn..self.turn + 1
        }
    }

    /// Start an episode: place the targets (one per random region, or the fixed layout), the drones
    /// (random distinct cells, or the fixed starts), and reveal the window around each drone.
    /// `Some(seed)` re-seeds (NumPy's generator, as the other envs); `None` continues.
    pub fn reset(&mut self, seed: Option<u64>) {
        let w = self.p.grid;
        let rng = crate::env::seeded(&mut self.rng, seed);
        if self.p.fixed_targets.is_empty() {
            let r = self.p.regions_per_side();
            shuffle(rng, &mut self.regions);
            for (k, &region) in self.regions.iter().take(self.p.targets).enumerate() {
                let (ry, rx) = (region / r, region % r);
                let (y0, y1) = (ry * w / r, (ry + 1) * w / r);
                let (x0, x1) = (rx * w / r, (rx + 1) * w / r);
                self.centres[k] = (y0 + below(rng, y1 - y0), x0 + below(rng, x1 - x0));
            }
        } else {
            for (k, c) in self.centres.iter_mut().enumerate() {
                *c = (self.p.fixed_targets[2 * k], self.p.fixed_targets[2 * k + 1]);
            }
        }
        if self.p.fixed_starts.is_empty() {
            for i in 0..self.p.drones {
                // Rejection sampling: distinct cells (drones ≤ W² is checked in `new`).
                loop {
                    let c = (below(rng, w), below(rng, w));
                    if !self.pos[..i].contains(&c) {
                        self.pos[i] = c;
                        break;
                    }
                }
            }
        } else {
            for (i, c) in self.pos.iter_mut().enumerate() {
                *c = (self.p.fixed_starts[2 * i], self.p.fixed_starts[2 * i + 1]);
            }
        }
        // The max (not the sum) of the Gaussians keeps every value in [0, 1] and each centre at its peak.
        let two_var = 2.0 * self.p.spread * self.p.spread;
        for y in 0..w {
            for x in 0..w {
                let mut v = 0.0f64;
                for (&(cy, cx), &peak) in self.centres.iter().zip(&self.peaks) {
                    let d2 = (y as f64 - cy as f64).powi(2) + (x as f64 - cx as f64).powi(2);
                    v = v.max(peak * (-d2 / two_var).exp());
                }
                self.real[y * w + x] = v as f32;
            }
        }
        self.known.fill(1.0);
        for i in 0..self.p.drones {
            self.reveal(i);
        }
        self.t = 0;
        self.turn = 0;
        self.covered = self.covered_targets();
    }

    /// Targets occupied by exactly one drone (one drone: 1 on a highest target, else 0).
    pub fn covered_targets(&self) -> usize {
        if self.p.drones == 1 {
            return usize::from(self.success());
        }
        self.centres
            .iter()
            .filter(|c| self.pos.iter().filter(|p| p == c).count() == 1)
            .count()
    }

    /// Copy the real values of the window around drone `i` into its known map (every drone's, with
    /// `shared_map`).
    fn reveal(&mut self, i: usize) {
        let (w, r) = (self.p.grid, self.p.reveal_radius);
        let (y, x) = self.pos[i];
        let maps = if self.p.shared_map {
            0..self.p.drones
        } else {
            i..i + 1
        };
        for m in maps {
            let known = &mut self.known[m * w * w..(m + 1) * w * w];
            for yy in y.saturating_sub(r)..(y + r + 1).min(w) {
                for xx in x.saturating_sub(r)..(x + r + 1).min(w) {
                    known[yy * w + xx] = self.real[yy * w + xx];
                }
            }
        }
    }

    /// Apply one action per drone (`actions.len() == N`; the actions of drones that are not movers this
    /// step are ignored) and write each drone's reward into `rewards` (length N).
    pub fn step(&mut self, actions: &[usize], rewards: &mut [f64]) -> Result<SwarmStep, DroneError> {
        let n = self.p.drones;
        if actions.len() != n || rewards.len() != n || actions.iter().any(|&a| a >= NUM_ACTIONS) {
            return Err(DroneError::BadActions {
                expected: n,
                got: format!("{actions:?} (with {} reward slots)", rewards.len()),
            });
        }
        self.left.fill(false);
        for i in self.movers() {
            let (y, x) = self.pos[i];
            let w = self.p.grid;
            let to = match actions[i] {
                0 => Some((y, x)),
                1 => x.checked_sub(1).map(|x| (y, x)),
                2 => (x + 1 < w).then_some((y, x + 1)),
                3 => (y + 1 < w).then_some((y + 1, x)),
                _ => y.checked_sub(1).map(|y| (y, x)),
            };
            match to {
                Some(c) => self.pos[i] = c,
                None => self.left[i] = true,
            }
            self.reveal(i);
        }
        let success = self.success();
        let covered = self.covered_targets();
        let shaping = if self.p.shaping != 0.0 {
            self.p.shaping * (self.p.shaping_gamma * covered as f64 - self.covered as f64)
        } else {
            0.0
        };
        self.covered = covered;
        for (i, r) in rewards.iter_mut().enumerate() {
            let (y, x) = self.pos[i];
            let mut reward = if self.p.proportional_reward {
                self.real[y * self.p.grid + x] as f64
            } else if success {
                self.p.target_reward
            } else {
                0.0
            };
            if self.left[i] {
                reward += self.p.leave_malus;
            }
            if n > 1
                && self
                    .pos
                    .iter()
                    .enumerate()
                    .any(|(j, &c)| j != i && c == self.pos[i])
            {
                reward += self.p.overlap_malus;
            }
            *r = reward + shaping;
        }
        self.t += 1;
        self.turn = (self.turn + 1) % n;
        Ok(SwarmStep {
            truncated: self.t >= self.p.episode_steps,
            success,
        })
    }

    /// Success now: one drone on the centre of a highest target; several drones on min(N, K) distinct
    /// target centres with no two drones on one cell.
    /// The world as a picture: every cell coloured by its value where some drone has seen it (grey
    /// where none has), targets as red rings, drones as discs, the caption the step and coverage.
    pub fn scene(&self) -> crate::env::scene::Scene {
        use crate::env::scene::{Rgb, Scene, heat};
        let w = self.grid();
        let real = self.real_map();
        let seen = |r: usize, c: usize| {
            (0..self.num_agents()).any(|i| (self.known_map(i)[r * w + c] - real[r * w + c]).abs() < 1e-6)
        };
        let mut s = Scene::grid(w, w, |r, c| {
            if seen(r, c) {
                heat(real[r * w + c] as f64)
            } else {
                Rgb(70, 70, 70)
            }
        });
        for &(r, c) in self.target_centres() {
            s.ring(w, r, c, 0.8, Rgb(230, 30, 30));
        }
        const DRONES: [Rgb; 4] = [
            Rgb(255, 255, 255),
            Rgb(255, 140, 0),
            Rgb(0, 200, 255),
            Rgb(255, 60, 200),
        ];
        for (i, &(r, c)) in self.positions().iter().enumerate() {
            s.disc(w, r, c, 0.55, DRONES[i % DRONES.len()]);
        }
        s.caption = format!(
            "drones {}, targets covered {}/{}, step {}",
            self.num_agents(),
            self.covered_targets(),
            self.target_centres().len(),
            self.t()
        );
        s
    }

    pub fn success(&self) -> bool {
        if self.p.drones == 1 {
            let c = self.pos[0];
            return self
                .centres
                .iter()
                .zip(&self.peaks)
                .any(|(&t, &peak)| t == c && peak >= self.best_peak);
        }
        let n = self.pos.len();
        for i in 0..n {
            if self.pos[i + 1..].contains(&self.pos[i]) {
                return false;
            }
        }
        let covered = self.centres.iter().filter(|c| self.pos.contains(c)).count();
        covered >= n.min(self.centres.len())
    }

    /// Drone `i`'s observation, `3 × W × W`: known map, own cell, the other drones' cells.
    pub fn observe(&self, i: usize, out: &mut [f32]) {
        let ww = self.p.grid * self.p.grid;
        let w = self.p.grid;
        out[..ww].copy_from_slice(self.known_map(i));
        out[ww..3 * ww].fill(0.0);
        for (j, &(y, x)) in self.pos.iter().enumerate() {
            let channel = if j == i { 1 } else { 2 };
            out[channel * ww + y * w + x] = 1.0;
        }
    }

    /// The global state, `(1 + N) × W × W`: for each cell the smallest known value over the drones (an
    /// unseen cell is 1 and every real value is at most 1, so this is what any drone has seen), then a
    /// one-hot channel per drone.
    pub fn state(&self, out: &mut [f32]) {
        let ww = self.p.grid * self.p.grid;
        out[..ww].fill(1.0);
        for i in 0..self.p.drones {
            for (o, &k) in out[..ww].iter_mut().zip(self.known_map(i)) {
                *o = o.min(k);
            }
        }
        out[ww..].fill(0.0);
        for (i, &(y, x)) in self.pos.iter().enumerate() {
            out[(1 + i) * ww + y * self.p.grid + x] = 1.0;
        }
    }
}

/// A uniform index in `0..n` (`n ≥ 1`).
fn below(rng: &mut NumpyRng, n: usize) -> usize {
    ((rng.uniform(0.0, 1.0) * n as f64) as usize).min(n - 1)
}

/// Fisher–Yates.
fn shuffle(rng: &mut NumpyRng, v: &mut [usize]) {
    for i in (1..v.len()).rev() {
        v.swap(i, below(rng, i + 1));
    }
}

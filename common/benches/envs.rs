//! Raw env speed: steps per second on one core, single env (`make(id)`, a `Box<dyn Env>`) and
//! VecEnv with 8 and 64 envs.
//!
//! `cargo bench -p hive-common --bench envs` prints the table; add `-- --gym` to also time
//! Gymnasium's own envs in the same run (`python3 common/benches/gym_speed.py`, needs
//! `pip install gymnasium`) and print the ratio. Actions are pre-generated random ones; finished
//! episodes are reset (VecEnv: its auto-reset; single env: `reset(None)` on done), so resets count.
//! Each cell is the best of 5 runs of about 0.2 s (the best run is the one least disturbed on a shared
//! machine).

use std::hint::black_box;
use std::time::{Duration, Instant};

use hive_common::env::{Action, ENV_IDS, Space, VecEnv, make};

const ACTIONS: usize = 1 << 16;

/// Pre-generated actions: indices for discrete envs, values in 1.2x the box for continuous ones.
fn random_actions(space: &Space, n: usize, seed: u64) -> (Vec<usize>, Vec<f32>) {
    let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    match space {
        Space::Discrete(k) => ((0..n).map(|_| (next() * *k as f64) as usize).collect(), vec![]),
        Space::Box { low, high, .. } => {
            let (lo, hi) = (low[0] as f64 * 1.2, high[0] as f64 * 1.2);
            (vec![], (0..n).map(|_| (lo + (hi - lo) * next()) as f32).collect())
        }
        Space::MultiDiscrete(_) => unreachable!("no classic-control env is MultiDiscrete"),
    }
}

/// Best steps/s over 5 runs of `run(steps)` of about 0.2 s.
fn measure(mut run: impl FnMut(usize)) -> f64 {
    // Calibrate the number of steps for ~0.2 s.
    let mut steps = 10_000;
    loop {
        let t = Instant::now();
        run(steps);
        if t.elapsed() > Duration::from_millis(50) {
            steps = (steps as f64 * 0.2 / t.elapsed().as_secs_f64()) as usize;
            break;
        }
        steps *= 4;
    }
    (0..5)
        .map(|_| {
            let t = Instant::now();
            run(steps);
            steps as f64 / t.elapsed().as_secs_f64()
        })
        .fold(0.0, f64::max)
}

fn single(id: &str) -> f64 {
    let mut env = make(id).unwrap();
    let (disc, cont) = random_actions(&env.action_space(), ACTIONS, 1);
    let mut obs = vec![0.0f32; env.observation_space().flat_len()];
    env.reset(Some(0), &mut obs);
    let mut i = 0;
    measure(|steps| {
        for _ in 0..steps {
            i = (i + 1) % ACTIONS;
            let a = if disc.is_empty() {
                Action::Continuous(&cont[i..i + 1])
            } else {
                Action::Discrete(disc[i])
            };
            let s = env.step(a, &mut obs);
            if s.terminated || s.truncated {
                env.reset(None, &mut obs);
            }
        }
        black_box(&obs);
    })
}

fn vectorised(mut v: VecEnv) -> f64 {
    let k = v.num_envs();
    let (disc, cont) = random_actions(v.action_space(), ACTIONS, 2);
    let mut i = 0;
    measure(|steps| {
        for _ in 0..steps.div_ceil(k) {
            i = (i + k) % (ACTIONS - k);
            if disc.is_empty() {
                v.step_continuous(&cont[i..i + k]).unwrap();
            } else {
                v.step_discrete(&disc[i..i + k]).unwrap();
            }
        }
        black_box(v.obs());
    })
}

fn gym_speeds() -> Option<serde_json::Value> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/gym_speed.py");
    let out = std::process::Command::new("python3").arg(script).output().ok()?;
    if !out.status.success() {
        eprintln!("gym_speed.py failed: {}", String::from_utf8_lossy(&out.stderr));
        return None;
    }
    serde_json::from_slice(&out.stdout).ok()
}

fn main() {
    let with_gym = std::env::args().any(|a| a == "--gym");
    let gym = if with_gym { gym_speeds() } else { None };
    // EnvPool's CartPole numbers from issue 2 (same kind of machine); the target is 10x them for
    // every env.
    let (envpool8, envpool64) = (155e3, 480e3);
    println!(
        "| env | single | VecEnv 8 | VecEnv 64 | VecEnv 8 / EnvPool 8 | VecEnv 64 / EnvPool 64 | Gymnasium single | single / Gymnasium |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    let m = |x: f64| format!("{:.2}M", x / 1e6);
    for id in ENV_IDS {
        let s = single(id);
        let v8 = vectorised(VecEnv::new(id, 8, 0).unwrap());
        let v64 = vectorised(VecEnv::new(id, 64, 0).unwrap());
        let g = gym.as_ref().and_then(|g| g[*id].as_f64());
        let (gs, ratio) = match g {
            Some(g) => (format!("{:.0}k", g / 1e3), format!("{:.0}x", s / g)),
            None => ("-".into(), "-".into()),
        };
        println!(
            "| {id} | {} | {} | {} | {:.0}x | {:.0}x | {gs} | {ratio} |",
            m(s),
            m(v8),
            m(v64),
            v8 / envpool8,
            v64 / envpool64
        );
    }
    println!("(env steps per second on one core, best of 5; M = million; EnvPool = its CartPole figures)");
}

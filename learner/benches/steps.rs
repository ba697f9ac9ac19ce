//! The compute bound of each learning config: the time of one gradient step of its networks at its
//! batch size, times the gradient steps it takes per env step.
//!
//!     cargo bench -p hive-learner --bench steps
//!
//! Prints, per config, the median time of one gradient step (loss, backward, clip, Adam) and the
//! env steps/s a learner could reach if gradient steps were all it did.

use std::time::Instant;

use hive_common::config::{self, Config};
use hive_common::env::{Obs, ObsDtype};
use hive_common::nn::{ActorCriticWorkspace, Adam, clip_grad_norm};
use hive_learner::dqn::{self, TdLoss};
use hive_learner::ppo::{self, LossCoefs, LossScratch, Minibatch};
use hive_learner::replay::Batch;

fn load(file: &str) -> Config {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(file);
    config::load(&path, &[]).expect("shipped config")
}

/// Median seconds of `f` over `reps` runs after a warm-up.
fn median(reps: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..reps / 5 + 1 {
        f();
    }
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(|a, b| a.total_cmp(b));
    t[reps / 2]
}

fn ppo_row(file: &str) {
    let cfg = load(file);
    let p = &cfg.ppo;
    let net = ppo::network(&cfg).unwrap();
    let mut params = net.init(1);
    let d = net.obs_size();
    let a_len = net.head().action_len();
    let m = p.minibatch_size;
    let mut mb = Minibatch::with_capacity(m, d, ObsDtype::F32, a_len);
    let idx: Vec<usize> = (0..m).collect();
    let obs: Vec<f32> = (0..m * d).map(|i| (i % 7) as f32 * 0.1 - 0.3).collect();
    let actions: Vec<f32> = (0..m * a_len).map(|i| (i % 2) as f32).collect();
    let ones = vec![0.5f32; m];
    mb.gather(
        &idx,
        Obs::F32(&obs),
        &actions,
        &vec![-0.7; m],
        &ones,
        &ones,
        &ones,
    );
    let k = LossCoefs {
        clip: p.clip_coef as f32,
        ent_coef: p.ent_coef as f32,
        vf_coef: p.vf_coef as f32,
        clip_vloss: p.clip_vloss,
        vf_clip: p.vf_clip_coef as f32,
    };
    let mut ws = ActorCriticWorkspace::new(&net);
    let mut s = LossScratch::new(&net, m);
    let mut grads = vec![0.0; params.len()];
    let mut adam = Adam::new(params.len(), 1e-5);
    let t = median(200, || {
        grads.fill(0.0);
        ppo::loss_and_grad(&net, &mut ws, &params, &mb, &k, &mut s, &mut grads).unwrap();
        clip_grad_norm(&mut grads, 0.5);
        adam.step(&mut params, &grads, 1e-4).unwrap();
    });
    let rollout = cfg.run.actors * cfg.run.num_envs * p.n_steps;
    let steps_per_env_step = (p.epochs * rollout / m) as f64 / rollout as f64;
    report(file, m, t, steps_per_env_step);
}

fn dqn_row(file: &str) {
    let cfg = load(file);
    let q = &cfg.dqn;
    let (spec, n_actions) = dqn::network(&cfg).unwrap();
    let mut params = spec.init_torch_default(1);
    let target = params.clone();
    let bs = q.batch_size;
    let d = spec.input_size();
    let batch = Batch {
        obs: (0..bs * d).map(|i| (i % 7) as f32 * 0.1 - 0.3).collect(),
        next_obs: (0..bs * d).map(|i| (i % 5) as f32 * 0.1 - 0.2).collect(),
        actions: (0..bs).map(|i| i % n_actions).collect(),
        rewards: vec![1.0; bs],
        terminated: (0..bs).map(|i| i % 9 == 0).collect(),
        indices: (0..bs).collect(),
    };
    let mut td = TdLoss::new(&spec, bs, q.gamma as f32, q.double, q.loss == "huber");
    let mut grads = vec![0.0; params.len()];
    let mut adam = Adam::new(params.len(), 1e-8);
    let t = median(200, || {
        grads.fill(0.0);
        td.loss_and_grad(&spec, &params, &target, &batch, &mut grads)
            .unwrap();
        clip_grad_norm(&mut grads, 10.0);
        adam.step(&mut params, &grads, 1e-4).unwrap();
    });
    let steps_per_env_step = q.gradient_steps as f64 / q.train_freq as f64;
    report(file, bs, t, steps_per_env_step);
}

fn report(file: &str, batch: usize, t: f64, grad_steps_per_env_step: f64) {
    let bound = 1.0 / (t * grad_steps_per_env_step);
    println!(
        "| {file:22} | {batch:>5} | {:>8.3} | {grad_steps_per_env_step:>8.4} | {bound:>12.0} |",
        t * 1e3
    );
}

fn main() {
    println!("| config                 | batch | step ms  | steps/env step | bound env steps/s |");
    println!("|---|---:|---:|---:|---:|");
    ppo_row("cartpole-ppo.toml");
    ppo_row("pendulum-ppo.toml");
    ppo_row("acrobot-ppo.toml");
    dqn_row("cartpole-dqn.toml");
}

//! Short learning runs that keep the suite fast: they show that PPO and DQN learn, and that a run is
//! reproducible from its config and seed.

use hive_common::config::{self, Config};
use hive_learner::UpdateReport;

fn config(file: &str, sets: &[&str]) -> Config {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(file);
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    config::load(&path, &sets).expect("the shipped config is valid")
}

/// Every update's scalars except the ones that measure time.
fn run(cfg: &Config) -> (Vec<Vec<(&'static str, f64)>>, hive_learner::Outcome) {
    let mut updates = Vec::new();
    let outcome = hive_deploy::in_process::train(cfg, &mut |r: &UpdateReport| {
        let scalars = r
            .scalars
            .iter()
            .filter(|(k, _)| !k.starts_with("time/") && *k != "charts/SPS")
            .copied()
            .collect();
        updates.push(scalars);
    })
    .expect("training runs");
    (updates, outcome)
}

#[test]
fn ppo_cartpole_reaches_mean_200_within_30k_steps() {
    let cfg = config("cartpole-ppo.toml", &["total_steps=30000", "eval_episodes=0"]);
    let (updates, _) = run(&cfg);
    let last = updates.last().expect("at least one update");
    let ret = last
        .iter()
        .find(|(k, _)| *k == "charts/episodic_return")
        .map(|(_, v)| *v)
        .unwrap();
    assert!(
        ret >= 200.0,
        "mean return of the last 100 episodes after 30k steps: {ret}"
    );
}

#[test]
fn same_config_and_seed_give_identical_metrics() {
    for file in ["cartpole-ppo.toml", "pendulum-ppo.toml", "cartpole-dqn.toml"] {
        let cfg = config(
            file,
            &["total_steps=4096", "eval_episodes=2", "dqn.learning_starts=500"],
        );
        let (a, oa) = run(&cfg);
        let (b, ob) = run(&cfg);
        assert!(!a.is_empty(), "{file}: no updates");
        // Bit-identical, NaN included (an empty episode window is NaN in both).
        let bits = |u: &Vec<Vec<(&str, f64)>>| -> Vec<Vec<u64>> {
            u.iter()
                .map(|r| r.iter().map(|(_, v)| v.to_bits()).collect())
                .collect()
        };
        assert_eq!(bits(&a), bits(&b), "{file}: metrics differ between two runs");
        assert_eq!(oa.final_params, ob.final_params, "{file}: final weights differ");
        assert_eq!(oa.eval_returns, ob.eval_returns, "{file}: evaluation differs");
        // And a different seed gives a different run.
        let other = config(
            file,
            &[
                "total_steps=4096",
                "eval_episodes=2",
                "dqn.learning_starts=500",
                "seed=2",
            ],
        );
        assert_ne!(
            run(&other).1.final_params,
            oa.final_params,
            "{file}: the seed has no effect"
        );
    }
}

#[test]
fn two_actor_threads_train_like_one_vector_env() {
    // Sync mode: every rollout comes from the current weights, so two actors with 4 envs each are a
    // valid 8-env run; it must learn too.
    let cfg = config(
        "cartpole-ppo.toml",
        &["total_steps=30000", "eval_episodes=0", "actors=2", "num_envs=4"],
    );
    let (updates, _) = run(&cfg);
    let ret = updates
        .last()
        .unwrap()
        .iter()
        .find(|(k, _)| *k == "charts/episodic_return")
        .unwrap()
        .1;
    assert!(ret >= 150.0, "mean return after 30k steps with 2 actors: {ret}");
}

#[test]
fn async_ppo_runs_on_actor_threads() {
    // The threads run the actor processes' loop over channels: each rollout is on the newest weights
    // the actor has, at most `max_policy_lag` versions behind the learner's.
    let cfg = config(
        "cartpole-ppo.toml",
        &[
            "total_steps=8192",
            "eval_episodes=0",
            "actors=2",
            "num_envs=4",
            "ppo.mode=\"async\"",
            "ppo.max_policy_lag=2",
        ],
    );
    assert_eq!(cfg.ppo.mode, "async");
    let (updates, outcome) = run(&cfg);
    assert!(outcome.env_steps >= 8192, "ended early at {}", outcome.env_steps);
    for u in &updates {
        let lag = u.iter().find(|(k, _)| *k == "charts/policy_lag_max").unwrap().1;
        assert!(lag <= 2.0, "a rollout {lag} versions old was trained on");
    }
}

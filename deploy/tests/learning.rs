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

/// The scalars bit for bit, NaN included (an empty episode window is NaN in both).
fn bits(u: &[Vec<(&str, f64)>]) -> Vec<Vec<u64>> {
    u.iter()
        .map(|r| r.iter().map(|(_, v)| v.to_bits()).collect())
        .collect()
}

/// The best mean of the last 100 training episodes over a run's updates.
fn peak_return(updates: &[Vec<(&str, f64)>]) -> f64 {
    updates
        .iter()
        .flat_map(|u| u.iter().filter(|(k, _)| *k == "charts/episodic_return"))
        .fold(f64::MIN, |m, (_, v)| m.max(*v))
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

/// DQN with two actor threads in lockstep (each collects half of every round's steps, the learner
/// ingests them in actor order): the same seed gives the same run, bit for bit, and it learns. The
/// threshold is the one of two actor processes (`tests/tests/train_processes.rs`): the best mean-100
/// training return, as this config's greedy policy at exactly 50k steps swings from seed to seed.
#[test]
fn two_dqn_actor_threads_are_reproducible_and_learn() {
    let short = ["total_steps=4096", "eval_episodes=2", "dqn.learning_starts=500"];
    let cfg = config("cartpole-dqn.toml", &[&short[..], &["actors=2"]].concat());
    let (a, oa) = run(&cfg);
    let (b, ob) = run(&cfg);
    assert!(!a.is_empty(), "no updates");
    assert_eq!(bits(&a), bits(&b), "metrics differ between two runs");
    assert_eq!(oa.final_params, ob.final_params, "final weights differ");
    assert_eq!(oa.target_params, ob.target_params, "target networks differ");
    assert_eq!(oa.eval_returns, ob.eval_returns, "evaluation differs");
    assert_eq!(oa.actors.len(), 2, "both actors' parts");
    let one = run(&config("cartpole-dqn.toml", &short)).1;
    assert_ne!(
        one.final_params, oa.final_params,
        "the second actor has no effect"
    );

    let (updates, outcome) = run(&config("cartpole-dqn.toml", &["eval_episodes=0", "actors=2"]));
    assert_eq!(outcome.env_steps, 50_000);
    let peak = peak_return(&updates);
    assert!(
        peak >= 100.0,
        "best mean-100 training return {peak}: it did not learn"
    );
}

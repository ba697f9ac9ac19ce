//! A checkpoint of a finished run, written to disk and read back, evaluates to exactly the run's own
//! final evaluation: same returns, episode by episode.

use hive_common::config::{self, Config};
use hive_learner::checkpoint::{self, Checkpoint};
use hive_learner::eval::{EvalOptions, evaluate_checkpoint};

fn config(file: &str, sets: &[&str]) -> Config {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(file);
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    config::load(&path, &sets).expect("the shipped config is valid")
}

#[test]
fn checkpoint_eval_reproduces_the_final_eval() {
    let dir = std::env::temp_dir().join(format!("hive-ckpt-eval-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Short runs, so the policies are mediocre and their returns differ from episode to episode;
    // Pendulum with obs normalisation checks that the normaliser travels with the weights.
    for (file, sets) in [
        ("cartpole-ppo.toml", vec!["total_steps=3000", "eval_episodes=6"]),
        (
            "pendulum-ppo.toml",
            vec!["total_steps=4096", "eval_episodes=3", "ppo.norm_obs=true"],
        ),
        (
            "cartpole-dqn.toml",
            vec!["total_steps=2000", "eval_episodes=4", "dqn.learning_starts=500"],
        ),
    ] {
        let cfg = config(file, &sets);
        let outcome = hive_deploy::in_process::train(&cfg, &mut |_| {}).expect("training runs");
        let path = dir.join(format!("{file}.ckpt"));
        let net = hive_learner::network::id_for(&cfg).unwrap();
        checkpoint::write(&path, &Checkpoint::from_outcome(&cfg, &net, &outcome)).unwrap();

        let ckpt = checkpoint::read(&path).unwrap();
        assert_eq!(ckpt.env_steps, outcome.env_steps, "{file}");
        assert_eq!(
            ckpt.adam.as_ref().map(|a| a.steps),
            outcome.adam.as_ref().map(|a| a.steps())
        );
        assert_eq!(
            ckpt.target.is_some(),
            cfg.run.algo == "dqn",
            "{file}: target network"
        );
        assert_eq!(
            ckpt.obs_norm.is_some(),
            cfg.ppo.norm_obs && cfg.run.algo == "ppo",
            "{file}: normaliser"
        );
        let loaded = ckpt.config().unwrap();
        assert_eq!(loaded, cfg, "{file}: the stored config");

        let result =
            evaluate_checkpoint(&loaded, &ckpt, &EvalOptions::final_eval(&loaded), &mut |_| {}).unwrap();
        assert_eq!(result.returns, outcome.eval_returns, "{file}");
        assert_eq!(result.lengths, outcome.eval_lengths, "{file}");
        if file.starts_with("cartpole") {
            let distinct = result.returns.iter().any(|r| *r != result.returns[0]);
            assert!(
                distinct,
                "{file}: returns {:?} all equal: a weak comparison",
                result.returns
            );
        }

        // A sampled evaluation is a different, but itself reproducible, set of episodes.
        let sampled = EvalOptions {
            stochastic: true,
            ..EvalOptions::final_eval(&loaded)
        };
        let a = evaluate_checkpoint(&loaded, &ckpt, &sampled, &mut |_| {}).unwrap();
        let b = evaluate_checkpoint(&loaded, &ckpt, &sampled, &mut |_| {}).unwrap();
        assert_eq!(a, b, "{file}: sampled evaluation with one seed");
        if cfg.run.algo == "ppo" {
            assert_ne!(a.returns, result.returns, "{file}: sampled differs from greedy");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

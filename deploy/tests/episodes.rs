//! Episode statistics are counted once, by the actor's `VecEnv`, and travel in the rollout: the
//! episodes a real in-process run reports are exactly the ones its actor's envs finished.

use hive_actor::Resume;
use hive_actor::ppo_actor::PpoActor;
use hive_common::config::{self, Config};
use hive_common::env::EpisodeStats;
use hive_common::shm::OwnedRollout;
use hive_deploy::in_process;

fn pendulum(sets: &[&str]) -> Config {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/pendulum-ppo.toml");
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    config::load(&path, &sets).expect("the shipped config is valid")
}

/// The episodes actor `id` of `cfg`'s run finishes in its first `steps` steps with `params`, read
/// from its `VecEnv` after every step, and the same episodes' returns summed from the `f32` rewards
/// the rollout's reward column holds.
fn vec_env_episodes(cfg: &Config, params: &[f32], steps: usize) -> (Vec<EpisodeStats>, Vec<f64>) {
    let net = hive_learner::ppo::network(cfg).unwrap();
    let (mut actor, _) = PpoActor::for_run(cfg, net, 0, 0, Resume::default()).unwrap();
    let layout = actor.layout(1);
    let mut r = OwnedRollout::new(&layout);
    let (mut episodes, mut from_f32) = (Vec::new(), Vec::new());
    let mut running = vec![0.0f64; cfg.run.num_envs];
    for _ in 0..steps {
        actor.collect(params, 1, &mut r.writer(&layout)).unwrap();
        episodes.extend_from_slice(actor.envs.finished_episodes());
        for (e, &x) in actor.envs.rewards().iter().enumerate() {
            running[e] += x as f64;
            if actor.envs.terminated()[e] || actor.envs.truncated()[e] {
                from_f32.push(std::mem::take(&mut running[e]));
            }
        }
    }
    (episodes, from_f32)
}

/// One update of Pendulum (1 actor, 2 envs x 480 steps: two 200-step episodes each): its rollout is
/// collected with the initial weights, with which a twin of the actor steps again one step at a time.
/// The learner reports those episodes exactly, with the env's own `f64` returns, which differ from the
/// sums of the `f32` reward column.
#[test]
fn the_learner_reports_exactly_the_episodes_the_actors_vec_env_counted() {
    let cfg = pendulum(&["actors=1", "num_envs=2", "ppo.n_steps=480", "total_steps=960"]);
    let net = hive_learner::ppo::network(&cfg).unwrap();
    // The learner's initial weights, which the one rollout is collected with.
    let mut params = net.init(cfg.run.seed);
    params[net.log_std_params()].fill(cfg.ppo.log_std_init as f32);
    let (episodes, from_f32) = vec_env_episodes(&cfg, &params, cfg.ppo.n_steps);
    assert_eq!(episodes.len(), 4);

    let mut reports = Vec::new();
    in_process::train(&cfg, &mut |r| reports.push(r.clone())).unwrap();
    assert_eq!(reports.len(), 1, "one update");
    let scalar = |name: &str| {
        reports[0]
            .scalars
            .iter()
            .find(|(k, _)| *k == name)
            .map(|(_, v)| *v)
            .unwrap_or_else(|| panic!("no {name} in the report"))
    };
    let n = episodes.len() as f64;
    let mean = episodes.iter().map(|e| e.ret).sum::<f64>() / n;
    let (lo, hi) = episodes
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), e| {
            (lo.min(e.ret), hi.max(e.ret))
        });
    assert_eq!(scalar("charts/episodes"), n);
    assert_eq!(scalar("charts/episodic_return"), mean);
    assert_eq!(reports[0].mean100, Some(mean));
    assert_eq!(
        (
            scalar("charts/episodic_return_min"),
            scalar("charts/episodic_return_max")
        ),
        (lo, hi)
    );
    assert_eq!(scalar("charts/episodic_length"), 200.0);
    // Not what the reward column adds up to: the learner took the actor's count.
    assert_ne!(from_f32.iter().sum::<f64>() / n, mean);
}

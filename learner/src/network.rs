//! The network a config trains, named as checkpoints name it ([`NetworkId`]): the one place that asks
//! `hive_common::network`'s builders by the algorithm registry, so the checkpoint code takes built networks and imports no algorithm.

use std::path::PathBuf;

use hive_common::algorithm::Algorithm;
use hive_common::config::Config;
use hive_common::network;

use crate::checkpoint::{CheckpointError, NetworkId};

/// The network `cfg` builds: the drone CNN for DQN on a drone env, DQN's Q-network, or PPO's
/// actor-critic. Refused (as [`CheckpointError::Network`]) when the config cannot build one.
pub fn id_for(cfg: &Config) -> Result<NetworkId, CheckpointError> {
    let id = match Algorithm::of(cfg).map_err(|e| e.to_string()) {
        Ok(Algorithm::DroneDqn) => network::drone_cnn(cfg).map(|(spec, _)| NetworkId::drone_q_network(&spec)),
        Ok(Algorithm::Dqn) => network::q_network(cfg).map(|(spec, _)| NetworkId::q_network(&spec)),
        Ok(Algorithm::Ppo | Algorithm::PpoCma | Algorithm::CmaEs) => {
            network::actor_critic(cfg).map(|net| NetworkId::actor_critic(&net))
        }
        Err(e) => Err(e),
    };
    id.map_err(|reason| CheckpointError::Network {
        path: PathBuf::new(),
        reason,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(sets: &[&str]) -> Config {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        hive_common::config::from_str("", "test", &sets).unwrap()
    }

    /// The descriptions are the text checkpoints have always stored: files without a spec hash are
    /// checked against them, so they must not change.
    #[test]
    fn each_algorithm_is_described_as_checkpoints_always_described_it() {
        let ppo = id_for(&cfg(&[])).unwrap();
        assert!(
            ppo.description
                .starts_with("ppo actor-critic obs 4: trunk 4x1x1 [] policy 4x1x1 [linear 64, tanh"),
            "{}",
            ppo.description
        );
        assert_eq!(ppo.obs_size, Some(4));
        let dqn = id_for(&cfg(&["algo=dqn"])).unwrap();
        assert!(
            dqn.description.starts_with("dqn q-network 4x1x1 [linear"),
            "{}",
            dqn.description
        );
        assert_eq!(dqn.obs_size, None);
        let drone = id_for(&cfg(&["algo=dqn", "env=DroneCentralized-v0"])).unwrap();
        assert!(
            drone.description.starts_with("drone dqn q-network "),
            "{}",
            drone.description
        );
        assert!(drone.description.contains("conv "), "{}", drone.description);
        // Other networks, other hashes.
        assert_ne!(ppo.spec_hash, dqn.spec_hash);
        assert_ne!(
            id_for(&cfg(&["ppo.hidden=[16]"])).unwrap().spec_hash,
            ppo.spec_hash
        );
    }
}

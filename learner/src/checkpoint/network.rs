//! Which network a checkpoint's weights belong to, taken from the built network itself (not from the
//! config, so this code needs no algorithm's builder): a one-line description for people, the spec hash
//! for the check, the parameter count.

use hive_common::nn::{ActorCritic, Spec};

/// The network a checkpoint's weights belong to, as its header records it and a restore compares it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NetworkId {
    /// One line naming the network: `ppo actor-critic obs 4: trunk … head …`, `dqn q-network 4x1x1
    /// [linear 64, …]` (the same text checkpoints have always stored, so older files compare by it).
    pub description: String,
    pub num_params: usize,
    /// [`ActorCritic::spec_hash`] or [`Spec::spec_hash`]: never 0.
    pub spec_hash: u64,
    /// The observation width a saved observation normaliser must have (PPO's network; DQN has none).
    pub obs_size: Option<usize>,
}

impl NetworkId {
    /// PPO's actor-critic.
    pub fn actor_critic(net: &ActorCritic) -> Self {
        NetworkId {
            description: format!("ppo {}", net.describe()),
            num_params: net.num_params(),
            spec_hash: net.spec_hash(),
            obs_size: Some(net.obs_size()),
        }
    }

    /// DQN's Q-network.
    pub fn q_network(spec: &Spec) -> Self {
        Self::q("dqn q-network", spec)
    }

    /// The drone trainer's Q-network (the thesis CNN).
    pub fn drone_q_network(spec: &Spec) -> Self {
        Self::q("drone dqn q-network", spec)
    }

    fn q(what: &str, spec: &Spec) -> Self {
        NetworkId {
            description: format!("{what} {}", spec.describe()),
            num_params: spec.num_params(),
            spec_hash: spec.spec_hash(),
            obs_size: None,
        }
    }
}

//! The networks a config trains, built here so the actor and the learner build the same one from the
//! same config: PPO's actor-critic, DQN's Q-network on a registry env, the thesis CNN on a drone view.

use crate::config::Config;
use crate::env::drone::{Runner, View};
use crate::env::{Space, make};
use crate::nn::{Activation, ActorCritic, PolicyHead, Spec};

/// A config's network: what [`network_for`] builds.
#[derive(Debug, Clone)]
pub enum Network {
    /// PPO's actor-critic.
    ActorCritic(ActorCritic),
    /// A Q-network (an MLP, or the drone CNN) and its number of actions.
    Q(Spec, usize),
}

/// The network `cfg.run.algo` trains on `cfg.run.env`: a Q-network for `dqn`, else PPO's actor-critic.
pub fn network_for(cfg: &Config) -> Result<Network, String> {
    match cfg.run.algo.as_str() {
        "dqn" => q_network(cfg).map(|(spec, actions)| Network::Q(spec, actions)),
        _ => actor_critic(cfg).map(Network::ActorCritic),
    }
}

/// A config's activation name as the network library's enum.
pub fn activation(name: &str) -> Activation {
    match name {
        "relu" => Activation::Relu,
        "elu" => Activation::Elu,
        _ => Activation::Tanh,
    }
}

/// The network PPO trains for a config: categorical logits for a Discrete action space, Gaussian
/// means (plus a learned log-std) for a Box.
pub fn actor_critic(cfg: &Config) -> Result<ActorCritic, String> {
    let env = make(&cfg.run.env).map_err(|e| e.to_string())?;
    let head = match env.action_space() {
        Space::Discrete(n) => PolicyHead::Categorical { actions: n },
        Space::Box { low, .. } => PolicyHead::Gaussian { dims: low.len() },
        other => return Err(format!("PPO does not handle the action space {other} yet")),
    };
    let obs_dim = env.observation_space().flat_len();
    let act = activation(&cfg.ppo.activation);
    ActorCritic::mlp(obs_dim, &cfg.ppo.hidden, act, head, cfg.ppo.shared_trunk).map_err(|e| e.to_string())
}

/// The Q-network for a config (obs -> hidden... -> one value per action) and the number of actions. A
/// drone env gets the thesis CNN ([`drone_cnn`]).
pub fn q_network(cfg: &Config) -> Result<(Spec, usize), String> {
    if View::of_env(&cfg.run.env).is_some() {
        return drone_cnn(cfg);
    }
    let env = make(&cfg.run.env).map_err(|e| e.to_string())?;
    let Space::Discrete(n_actions) = env.action_space() else {
        return Err(format!(
            "DQN needs a Discrete action space; {} has {}",
            cfg.run.env,
            env.action_space()
        ));
    };
    let obs_dim = env.observation_space().flat_len();
    let spec = Spec::mlp(
        obs_dim,
        &cfg.dqn.hidden,
        n_actions,
        activation(&cfg.dqn.activation),
    )
    .map_err(|e| e.to_string())?;
    Ok((spec, n_actions))
}

/// The thesis CNN on the rows of the drone view `cfg.run.env` names (3 input channels and 5 actions
/// distributed, 1 + N channels and 5^N actions centralized), with `drone_train.conv_channels`, and its
/// number of actions.
pub fn drone_cnn(cfg: &Config) -> Result<(Spec, usize), String> {
    let view = View::of_env(&cfg.run.env).ok_or_else(|| format!("`{}` is not a drone env", cfg.run.env))?;
    let runner = Runner::new(&cfg.drone_params(), view).map_err(|e| e.to_string())?;
    let spec = runner
        .network(cfg.drone_train.conv_channels)
        .map_err(|e| e.to_string())?;
    Ok((spec, runner.num_actions()))
}

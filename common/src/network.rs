//! The networks a config trains, built here so the actor and the learner build the same one from the
//! same config: PPO's actor-critic, DQN's Q-network on a registry env, the thesis CNN on a drone view.

use crate::algorithm::Algorithm;
use crate::config::Config;
use crate::env::drone::{Runner, View};
use crate::env::{Env, Obs, ObsDtype, Space, registry};
use crate::nn::{
    Activation, ActorCritic, ActorCriticWorkspace, NnError, Padding, PolicyHead, Shape, Spec, VarianceNet,
};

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

/// The env a config trains on, built with its parameters (`[drone]`, ...): an env's shapes may depend
/// on them, so the network is sized from this one, not from the registry's default.
fn env_of(cfg: &Config) -> Result<Box<dyn Env>, String> {
    registry::make(&cfg.run.env, &cfg.env_params()).map_err(|e| e.to_string())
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
/// means (plus a learned log-std) for a Box; for PPO-CMA, [`ppo_cma_network`].
pub fn actor_critic(cfg: &Config) -> Result<ActorCritic, String> {
    let env = env_of(cfg)?;
    match Algorithm::of(cfg) {
        Ok(Algorithm::PpoCma) => return ppo_cma_network(cfg, &env.observation_space(), &env.action_space()),
        Ok(Algorithm::CmaEs) => return cmaes_network(cfg, &env.observation_space(), &env.action_space()),
        _ => {}
    }
    let head = match env.action_space() {
        Space::Discrete(n) => PolicyHead::Categorical { actions: n },
        Space::Box { low, .. } => PolicyHead::Gaussian { dims: low.len() },
        other => return Err(format!("PPO does not handle the action space {other} yet")),
    };
    if cfg.ppo.network == "nature_cnn" {
        return nature_cnn(&cfg.run.env, &env.observation_space(), head);
    }
    let obs_dim = env.observation_space().flat_len();
    let act = activation(&cfg.ppo.activation);
    ActorCritic::mlp(obs_dim, &cfg.ppo.hidden, act, head, cfg.ppo.shared_trunk).map_err(|e| e.to_string())
}

/// PPO-CMA's networks (policy.py, `separateVarAdapt`): separate MLPs of `ppo_cma.hidden` for the
/// policy's mean, its variance ([`VarianceNet`], log σ soft-clipped per action dimension into
/// [ln min_std, ln (max_std × range)]) and the value. The actor samples from the mean and variance
/// networks, so both are part of the actor-critic; the value network is PPO's.
fn ppo_cma_network(cfg: &Config, obs: &Space, action: &Space) -> Result<ActorCritic, String> {
    let c = &cfg.ppo_cma;
    let Space::Box { low, high, .. } = action else {
        return Err(format!(
            "PPO-CMA needs a continuous (Box) action space; {} has {action}",
            cfg.run.env
        ));
    };
    if low.iter().chain(high).any(|x| !x.is_finite()) {
        return Err(format!(
            "PPO-CMA bounds its std by the action range, and {} has an unbounded one",
            cfg.run.env
        ));
    }
    let (act, dims) = (activation(&c.activation), low.len());
    let log_std_max = low
        .iter()
        .zip(high)
        .map(|(l, h)| ((h - l) as f64 * c.max_std).ln() as f32);
    let net = || -> Result<ActorCritic, NnError> {
        let variance = VarianceNet {
            spec: Spec::mlp(obs.flat_len(), &c.hidden, dims, act)?,
            log_std_min: vec![c.min_std.ln() as f32; dims],
            log_std_max: log_std_max.collect(),
        };
        ActorCritic::mlp(
            obs.flat_len(),
            &c.hidden,
            act,
            PolicyHead::Gaussian { dims },
            false,
        )?
        .with_variance(variance)
    };
    net().map_err(|e| format!("PPO-CMA's networks: {e}"))
}

/// CMA-ES's policy: an MLP of `cmaes.hidden` from the observation to the action's logits (argmax) or
/// mean (clipped to the bounds), as the policy head of an actor-critic, so evaluation, checkpoints and
/// rendering are PPO's. The search is over [`ActorCritic::policy_params`] alone (no trunk); the value
/// head is one linear layer that nothing trains, kept only so the network is an actor-critic.
fn cmaes_network(cfg: &Config, obs: &Space, action: &Space) -> Result<ActorCritic, String> {
    let head = match action {
        Space::Discrete(n) => PolicyHead::Categorical { actions: *n },
        Space::Box { low, .. } => PolicyHead::Gaussian { dims: low.len() },
        other => return Err(format!("CMA-ES does not handle the action space {other}")),
    };
    let act = activation(&cfg.cmaes.activation);
    let net = || -> Result<ActorCritic, NnError> {
        let policy = Spec::mlp(obs.flat_len(), &cfg.cmaes.hidden, head.size(), act)?;
        let value = Spec::mlp(obs.flat_len(), &[], 1, act)?;
        ActorCritic::separate(policy, value, head)
    };
    net().map_err(|e| format!("CMA-ES's policy network: {e}"))
}

/// The Nature-DQN CNN as CleanRL's Atari PPO shares it: conv 32 8x8 stride 4, conv 64 4x4 stride 2,
/// conv 64 3x3 stride 1 (valid padding, ReLU after each), flatten, dense 512, ReLU, then a policy and a
/// value head (orthogonal gains 0.01 and 1, see [`ActorCritic::init`]). The frames are `(H, W, C)`
/// row-major (C > 1: a frame stack); `u8` frames are packed channel-major as the convolutions read
/// them (`nn::input`).
fn nature_cnn(env: &str, space: &Space, head: PolicyHead) -> Result<ActorCritic, String> {
    let refuse = |why: String| format!("config key `ppo.network`: \"nature_cnn\" on {env}: {why}");
    let (h, w, c) = match space {
        Space::Box { shape, .. } => match shape[..] {
            [h, w, c] => (h, w, c),
            _ => {
                return Err(refuse(format!(
                    "it needs an observation space of shape (H, W, C), {env} has {shape:?}"
                )));
            }
        },
        other => return Err(refuse(format!("it needs a Box observation space, not {other}"))),
    };
    let net = || -> Result<ActorCritic, NnError> {
        let trunk = Spec::new(Shape::image(c, h, w))
            .conv2d(32, 8, 4, Padding::Valid)
            .relu()
            .conv2d(64, 4, 2, Padding::Valid)
            .relu()
            .conv2d(64, 3, 1, Padding::Valid)
            .relu()
            .flatten()
            .linear(512)
            .relu()
            .build()?;
        let feat = trunk.output();
        let policy = Spec::new(feat).linear(head.size()).build()?;
        let value = Spec::new(feat).linear(1).build()?;
        ActorCritic::shared(trunk, policy, value, head)
    };
    net().map_err(|e| {
        refuse(format!(
            "{e} (the convolutions need frames of at least 36x36, not {h}x{w})"
        ))
    })
}

/// [`ActorCriticWorkspace::forward`] on observations of either element type (`u8` pixels go through
/// [`ActorCriticWorkspace::forward_u8`]): the one call the actor and the learner make whatever the env.
pub fn forward<'w>(
    ws: &'w mut ActorCriticWorkspace,
    ac: &ActorCritic,
    params: &[f32],
    obs: Obs<'_>,
    batch: usize,
) -> Result<(&'w [f32], &'w [f32]), NnError> {
    match obs {
        Obs::F32(x) => ws.forward(ac, params, x, batch),
        Obs::U8(x) => ws.forward_u8(ac, params, x, batch),
    }
}

/// The Q-network for a config (obs -> hidden... -> one value per action) and the number of actions. A
/// drone env gets the thesis CNN ([`drone_cnn`]).
pub fn q_network(cfg: &Config) -> Result<(Spec, usize), String> {
    if View::of_env(&cfg.run.env).is_some() {
        return drone_cnn(cfg);
    }
    let env = env_of(cfg)?;
    if env.obs_dtype() == ObsDtype::U8 {
        // The replay and the DQN actor store f32 rows; u8 frames through them are still to come.
        return Err(format!(
            "DQN does not train on u8 (pixel) observations yet; {} has them",
            cfg.run.env
        ));
    }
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

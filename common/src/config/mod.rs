//! Experiment configuration: one TOML file per experiment, every key documented with its default.
//!
//! ```toml
//! algo = "ppo"
//! env = "CartPole-v1"
//! total_steps = 100000
//! [ppo]
//! learning_rate = 0.001
//! ```
//! [`load`] reads a file, applies `--set key=value` overrides, refuses unknown keys (naming the closest
//! known one), wrong types and out-of-range values, and returns a [`Config`] whose sections are plain
//! structs. `hive config keys` prints [`all_keys`].

pub mod curriculum;
pub mod schema;

use crate::config_section;
use schema::{Check, ConfigError, Flat, KeyDoc};

/// The values of `algo`; [`crate::algorithm::Algorithm::of`] says what each one runs.
pub const ALGOS: &[&str] = &["ppo", "dqn", "ppo_cma", "cmaes"];
const ACTIVATIONS: &[&str] = &["tanh", "relu", "elu"];
/// The values of `ppo.network`; [`crate::network::actor_critic`] builds each.
pub const PPO_NETWORKS: &[&str] = &["mlp", "nature_cnn"];
const EPS_SCHEDULES: &[&str] = &["linear", "exponential", "step"];
const LOSSES: &[&str] = &["huber", "mse"];
const INITS: &[&str] = &["torch", "orthogonal"];
const TRANSPORTS: &[&str] = &["threads", "processes"];
const PPO_MODES: &[&str] = &["sync", "async"];
const MAX: f64 = f64::MAX;

config_section! {
    /// What to run: the algorithm, the environment, the budget and the seed.
    pub struct RunConfig in "" {
        /// Name of the experiment; run directories are `runs/<name>-<timestamp>`. Empty: the config file's stem.
        name: String = String::new(), Check::Any;
        /// The learning algorithm.
        algo: String = "ppo".into(), Check::OneOf(ALGOS);
        /// Environment id, as `hive env list` prints it.
        env: String = "CartPole-v1".into(), Check::Any;
        /// Environment steps to train for (all envs together).
        total_steps: u64 = 100_000, Check::Range(1.0, 1e12);
        /// Seed of everything: env i of actor a is seeded with seed + 1000 a + i; networks with seed.
        seed: u64 = 1, Check::Range(0.0, 4294967295.0);
        /// Envs stepped together by each actor.
        num_envs: usize = 8, Check::Range(1.0, 65536.0);
        /// Actors: threads (transport = "threads") or processes (transport = "processes").
        actors: usize = 1, Check::Range(1.0, 256.0);
        /// How actors reach the learner: threads in this process, or processes over shared memory (PPO, DQN).
        transport: String = "threads".into(), Check::OneOf(TRANSPORTS);
        /// Deterministic evaluation episodes at the end of training.
        eval_episodes: usize = 10, Check::Range(0.0, 100000.0);
        /// Seconds between checkpoints (checkpoints/latest.ckpt) during training; 0: only when the run ends or a signal stops it.
        checkpoint_every_s: f64 = 60.0, Check::Range(0.0, 1e9);
    }
}

config_section! {
    /// PPO, with every detail of CleanRL's ppo.py / ppo_continuous_action.py as a key.
    pub struct PpoConfig in "ppo" {
        /// Steps per env per rollout (CleanRL num_steps, SB3 n_steps).
        n_steps: usize = 128, Check::Range(1.0, 1e7);
        /// Minibatch size in samples (SB3 batch_size). Must divide num_envs * n_steps.
        minibatch_size: usize = 64, Check::Range(1.0, 1e9);
        /// Passes over each rollout (CleanRL update_epochs, SB3 n_epochs).
        epochs: usize = 10, Check::Range(1.0, 10000.0);
        /// Adam learning rate at the start.
        learning_rate: f64 = 3e-4, Check::AboveRange(0.0, 10.0);
        /// Anneal the learning rate linearly to 0 over the run.
        anneal_lr: bool = false, Check::Any;
        /// Adam epsilon.
        adam_eps: f64 = 1e-5, Check::AboveRange(0.0, 1.0);
        /// Discount factor.
        gamma: f64 = 0.99, Check::Range(0.0, 1.0);
        /// GAE lambda.
        gae_lambda: f64 = 0.95, Check::Range(0.0, 1.0);
        /// Normalise advantages per minibatch.
        norm_adv: bool = true, Check::Any;
        /// Surrogate clip range at the start.
        clip_coef: f64 = 0.2, Check::AboveRange(0.0, 10.0);
        /// Anneal the clip range linearly to 0 over the run (SB3's lin_0.2).
        anneal_clip: bool = false, Check::Any;
        /// Clip the value loss around the old values (CleanRL clip_vloss).
        clip_vloss: bool = false, Check::Any;
        /// Value clip range when clip_vloss is on.
        vf_clip_coef: f64 = 0.2, Check::AboveRange(0.0, MAX);
        /// Entropy bonus coefficient.
        ent_coef: f64 = 0.0, Check::Range(0.0, 10.0);
        /// Value loss coefficient.
        vf_coef: f64 = 0.5, Check::Range(0.0, 100.0);
        /// Global gradient-norm clip.
        max_grad_norm: f64 = 0.5, Check::AboveRange(0.0, MAX);
        /// Stop an update's epochs early when approx-KL exceeds this (0: never).
        target_kl: f64 = 0.0, Check::Range(0.0, MAX);
        /// Hidden layer sizes of the policy and value MLPs.
        hidden: Vec<usize> = vec![64, 64], Check::Any;
        /// Hidden activation.
        activation: String = "tanh".into(), Check::OneOf(ACTIVATIONS);
        /// One trunk with two heads instead of separate policy and value networks.
        shared_trunk: bool = false, Check::Any;
        /// mlp: ppo.hidden layers of ppo.activation. nature_cnn (pixel envs, observation (H, W, C), C > 1 a frame stack): a shared trunk conv 32 8x8 s4, conv 64 4x4 s2, conv 64 3x3 s1, dense 512, ReLU (ppo.hidden, activation and shared_trunk unused).
        network: String = "mlp".into(), Check::OneOf(PPO_NETWORKS);
        /// Initial log standard deviation of the Gaussian policy (continuous actions).
        log_std_init: f64 = 0.0, Check::Range(-20.0, 2.0);
        /// Running mean/std normalisation of observations (clipped to +-10).
        norm_obs: bool = false, Check::Any;
        /// Scale rewards by a running std of the discounted return (Gymnasium NormalizeReward).
        norm_reward: bool = false, Check::Any;
        /// Value targets in running-standardised units (skrl's value_preprocessor): the value head predicts (V - mean) / std of the returns so far, clipped to +-5; GAE uses the de-standardised values.
        norm_value: bool = false, Check::Any;
        /// Constant reward multiplier applied before anything else (skrl's reward scale; 1 = off).
        reward_scale: f64 = 1.0, Check::AboveRange(0.0, MAX);
        /// skrl KLAdaptiveLR: halve/double the learning rate when KL leaves [kl/2, 2 kl].
        kl_adaptive_lr: bool = false, Check::Any;
        /// KL threshold of the adaptive learning rate.
        kl_threshold: f64 = 0.008, Check::AboveRange(0.0, MAX);
        /// sync: each update trains on one rollout per actor from the current weights. async: actors never wait for new weights; the learner takes the first rollouts to arrive.
        mode: String = "sync".into(), Check::OneOf(PPO_MODES);
        /// async: drop rollouts collected more than this many weights versions ago (counted as stale).
        max_policy_lag: u64 = 4, Check::Range(0.0, 1e9);
        /// Correct lagged rollouts with V-trace (IMPALA): value targets and advantages from truncated importance weights instead of GAE.
        vtrace: bool = false, Check::Any;
        /// V-trace's rho-bar: clip of the importance weight in the TD error and the advantage.
        vtrace_rho_bar: f64 = 1.0, Check::AboveRange(0.0, MAX);
        /// V-trace's c-bar: clip of the importance weight in the trace (times gae_lambda).
        vtrace_c_bar: f64 = 1.0, Check::AboveRange(0.0, MAX);
    }
}

config_section! {
    /// PPO-CMA (Hämäläinen, Babadi, Ma, Lehtinen 2018, arXiv 1810.02541), `algo = "ppo_cma"`, with the defaults of the authors' code (github.com/ppocma/ppocma, mode PPO-CMA-m). Its rollouts, GAE and observations are PPO's keys: an iteration is ppo.n_steps x num_envs x actors env steps (the code: 4000), with ppo.gamma (0.99), ppo.gae_lambda (0.95), ppo.norm_obs, ppo.reward_scale.
    pub struct PpoCmaConfig in "ppo_cma" {
        /// H: the variance network trains on the samples of this many latest iterations (Agent.py H=9).
        history: usize = 9, Check::Range(1.0, 10000.0);
        /// Samples per minibatch, drawn with replacement (Run.py batch_size=2048).
        minibatch_size: usize = 2048, Check::Range(1.0, 1e7);
        /// Minibatches per iteration for each network: variance, then mean, then value (Run.py n_updates=100).
        minibatches: usize = 100, Check::Range(1.0, 1e6);
        /// Adam learning rate of the three networks (Run.py learning_rate=5e-4).
        learning_rate: f64 = 5e-4, Check::AboveRange(0.0, 10.0);
        /// Adam epsilon (TensorFlow's AdamOptimizer default, which the code uses).
        adam_eps: f64 = 1e-8, Check::AboveRange(0.0, 1.0);
        /// Hidden layers of each of the mean, variance and value MLPs (Agent.py nHidden=2, nUnitsPerLayer=128).
        hidden: Vec<usize> = vec![128, 128], Check::Any;
        /// Hidden activation (the code: leaky ReLU with slope 0.1, which Hive's networks lack; ReLU is the nearest).
        activation: String = "relu".into(), Check::OneOf(ACTIVATIONS);
        /// Lower bound of the policy's std (Agent.py sdLowLimit=0.01).
        min_std: f64 = 0.01, Check::AboveRange(0.0, 1e6);
        /// Upper bound of the std, as a fraction of each action dimension's range (policy.py maxSigma = 1.0 (max - min)).
        max_std: f64 = 1.0, Check::AboveRange(0.0, 1e6);
        /// Initial std, as a fraction of the action range (Agent.py initialSd = 0.5 (max - min)).
        init_std: f64 = 0.5, Check::AboveRange(0.0, 1e6);
        /// Mirror negative-advantage actions around the old mean into positive ones for the mean's loss (PPO-CMA-m, the code's default mode); false: PPO-CMA, negative-advantage actions unused.
        mirror: bool = true, Check::Any;
        /// Width of the mirroring's kernel, in policy stds: a mirrored action is weighted by the mean over dimensions of exp(-(a - mean)^2 / (2 (w std)^2)) (policy.py negativeAdvantageAvoidanceSigma=1).
        mirror_kernel: f64 = 1.0, Check::AboveRange(0.0, 1e6);
    }
}

config_section! {
    /// CMA-ES (`algo = "cmaes"`, Hansen's tutorial / pycma) on the flat parameters of a deterministic policy: the mean head of an MLP actor-critic (`cmaes.hidden`; its value head is a single linear layer nobody trains). Each generation's candidates are scored by the actors, `cmaes.episodes` greedy episodes each from seeds of the generation; the fitness is their mean return. `total_steps` counts the env steps of those episodes.
    pub struct CmaesConfig in "cmaes" {
        /// λ, candidates per generation; 0: pycma's default 4 + floor(3 ln n) for the policy's n parameters.
        popsize: usize = 0, Check::Range(0.0, 1e6);
        /// Initial step size σ0, in parameter units (the search starts at the network's initial weights).
        sigma0: f64 = 0.1, Check::AboveRange(0.0, 1e6);
        /// Evaluation episodes per candidate; all candidates of a generation play the same seeds.
        episodes: usize = 4, Check::Range(1.0, 1e6);
        /// Hidden layers of the policy MLP (the covariance is n x n over its parameters: keep it small).
        hidden: Vec<usize> = vec![16], Check::Any;
        /// Hidden activation of the policy MLP.
        activation: String = "tanh".into(), Check::OneOf(ACTIVATIONS);
        /// Active CMA (pycma's default): the worse half of each generation shrinks the covariance along its steps.
        active: bool = true, Check::Any;
    }
}

config_section! {
    /// DQN: double DQN with a target network, replay, epsilon-greedy.
    pub struct DqnConfig in "dqn" {
        /// Adam learning rate.
        learning_rate: f64 = 1e-4, Check::AboveRange(0.0, 10.0);
        /// Adam epsilon (SB3 DQN uses torch's default 1e-8).
        adam_eps: f64 = 1e-8, Check::AboveRange(0.0, 1.0);
        /// Replay capacity in transitions.
        buffer_size: usize = 100_000, Check::Range(1.0, 1e9);
        /// Env steps of pure exploration before training starts.
        learning_starts: u64 = 1000, Check::Range(0.0, 1e12);
        /// Minibatch size.
        batch_size: usize = 32, Check::Range(1.0, 1e7);
        /// Discount factor.
        gamma: f64 = 0.99, Check::Range(0.0, 1.0);
        /// Copy the online network into the target every this many env steps (with tau).
        target_update_interval: u64 = 10_000, Check::Range(1.0, 1e12);
        /// Polyak factor of the target update (1 = hard copy).
        tau: f64 = 1.0, Check::AboveRange(0.0, 1.0);
        /// Train every this many env steps (all envs together).
        train_freq: u64 = 4, Check::Range(1.0, 1e9);
        /// Gradient steps each time it trains.
        gradient_steps: usize = 1, Check::Range(1.0, 1e6);
        /// Use the online network to pick the next action and the target to value it (double DQN).
        double: bool = true, Check::Any;
        /// TD loss.
        loss: String = "huber".into(), Check::OneOf(LOSSES);
        /// Global gradient-norm clip.
        max_grad_norm: f64 = 10.0, Check::AboveRange(0.0, MAX);
        /// Shape of the epsilon schedule over exploration_fraction of the run.
        eps_schedule: String = "linear".into(), Check::OneOf(EPS_SCHEDULES);
        /// Fraction of the run over which epsilon goes from initial to final.
        exploration_fraction: f64 = 0.1, Check::Range(0.0, 1.0);
        /// Epsilon at the start.
        exploration_initial_eps: f64 = 1.0, Check::Range(0.0, 1.0);
        /// Epsilon at the end.
        exploration_final_eps: f64 = 0.05, Check::Range(0.0, 1.0);
        /// Hidden layer sizes of the Q-network.
        hidden: Vec<usize> = vec![64, 64], Check::Any;
        /// Weight initialisation: PyTorch's default (uniform +-1/sqrt(fan_in), as SB3 and CleanRL) or orthogonal.
        init: String = "torch".into(), Check::OneOf(INITS);
        /// Hidden activation.
        activation: String = "relu".into(), Check::OneOf(ACTIVATIONS);
        /// transport = "processes": vector steps an actor process collects per batch it sends (a batch holds actor_batch_steps * num_envs transitions).
        actor_batch_steps: usize = 64, Check::Range(1.0, 1e7);
        /// transport = "processes": an actor process takes the newest weights every this many of its env steps (at the next batch boundary).
        actor_refresh_steps: u64 = 64, Check::Range(1.0, 1e12);
        /// Ape-X exploration: actor i of N acts with eps_i = apex_eps_base^(1 + 7 i / (N - 1)) for the whole run instead of the schedule (pure exploration until learning_starts stays).
        apex_eps: bool = false, Check::Any;
        /// Base epsilon of apex_eps (Ape-X: 0.4).
        apex_eps_base: f64 = 0.4, Check::Range(0.0, 1.0);
        /// Put the replay buffer into every checkpoint, so a resumed run continues with it (off: it refills its replay before training again).
        checkpoint_replay: bool = false, Check::Any;
    }
}

const JOINT_REWARDS: &[&str] = &["mean", "min"];
const EPS_PROFILES: &[&str] = &["linear", "fast", "slow"];
const REPLAY_KINDS: &[&str] = &["uniform", "prioritized", "bucketed", "prioritized_bucketed"];
const PRIORITY_SOURCES: &[&str] = &["td", "maxq"];
const INITIAL_PRIORITIES: &[&str] = &["actor", "max"];
const PENDULUM_TASKS: &[&str] = crate::env::cart_double_pendulum::Task::NAMES;

config_section! {
    /// The drone world of `env = "Drone-v0"` (distributed view) or `"DroneCentralized-v0"` (centralized).
    pub struct DroneConfig in "drone" {
        /// Side of the square grid.
        grid: usize = 6, Check::Range(2.0, 4096.0);
        /// Number of drones.
        drones: usize = 1, Check::Range(1.0, 65536.0);
        /// Number of Gaussian targets, placed one per region of a ceil(sqrt(targets))^2 partition.
        targets: usize = 1, Check::Range(1.0, 65536.0);
        /// Peak value of each target, in (0, 1]; the last one repeats for further targets.
        peaks: Vec<f64> = vec![0.8], Check::Any;
        /// Standard deviation of each target's Gaussian, in cells.
        spread: f64 = 1.5, Check::AboveRange(0.0, 1e6);
        /// A drone reveals the (2r+1)x(2r+1) window around itself.
        reveal_radius: usize = 1, Check::Range(0.0, 4096.0);
        /// Steps per episode.
        episode_steps: usize = 100, Check::Range(1.0, 1e9);
        /// Reward of success (one drone on the highest target; all drones on distinct targets).
        target_reward: f64 = 1.0, Check::Range(-1e6, 1e6);
        /// Every drone earns its cell's real value each step instead of target_reward on success.
        proportional_reward: bool = false, Check::Any;
        /// Added to the reward of each drone that shares its cell.
        overlap_malus: f64 = -0.4, Check::Range(-1e6, 1e6);
        /// Added to the reward of a drone that tries to leave the grid (it stays).
        leave_malus: f64 = -1.0, Check::Range(-1e6, 1e6);
        /// All drones move every step instead of one per step, in turn.
        simultaneous: bool = false, Check::Any;
        /// The drones share what they see (every reveal goes into every known map).
        shared_map: bool = false, Check::Any;
        /// Fixed target centres [row0, col0, row1, col1, ...]; empty: random placement per episode.
        fixed_targets: Vec<usize> = Vec::new(), Check::Any;
        /// Fixed drone start cells [row0, col0, ...]; empty: random distinct cells per episode.
        fixed_starts: Vec<usize> = Vec::new(), Check::Any;
        /// Centralized view: the joint reward is the mean or the min of the drones' rewards.
        joint_reward: String = "mean".into(), Check::OneOf(JOINT_REWARDS);
        /// Centralized view: refuse more joint actions (5^drones) than this.
        max_joint_actions: usize = 625, Check::Range(1.0, 1e9);
        /// Potential-based shaping coefficient (0 = the thesis's reward): each target taken by exactly one drone is a potential of this size, with dqn.gamma; optimal policies are unchanged.
        shaping: f64 = 0.0, Check::Range(-1e6, 1e6);
    }
}

config_section! {
    /// The FPS levels (`Fps-Basic-v0`, `Fps-DefendTheCenter-v0`, `Fps-DeadlyCorridor-v0`; docs/fps.md). Time is in tics.
    pub struct FpsConfig in "fps" {
        /// Tics per env step: the action is repeated, the rewards summed, only the last frame observed.
        frame_skip: u32 = 1, Check::Range(1.0, 1000.0);
        /// Frames per observation: the last K frames stacked as channels, (100, 160, K), the newest last; a reset fills the stack with its frame (Gymnasium's FrameStackObservation).
        frame_stack: u32 = 1, Check::Range(1.0, 64.0);
        /// Tics per episode before it is truncated; 0: the level's own (Basic 300, Defend The Center and Deadly Corridor 2100).
        time_limit: u32 = 0, Check::Range(0.0, 1e9);
        /// Deadly Corridor's map: easy (2 enemies, short), medium (4), hard (6, the full corridor).
        difficulty: String = "hard".into(), Check::OneOf(crate::env::fps::DIFFICULTIES);
        /// Deadly Corridor: reward for reaching the flag (ends the episode).
        corridor_flag: f64 = 1000.0, Check::Range(-1e9, 1e9);
        /// Deadly Corridor: reward for dying (ends the episode).
        corridor_death: f64 = -1000.0, Check::Range(-1e9, 1e9);
        /// Deadly Corridor: reward, once, for firing the last bullet with enemies left.
        corridor_out_of_ammo: f64 = -500.0, Check::Range(-1e9, 1e9);
        /// Deadly Corridor shaping: reward per unit walked towards the flag (the same negative away from it).
        corridor_progress: f64 = 1.0, Check::Range(-1e9, 1e9);
        /// Deadly Corridor shaping: penalty per health point lost.
        corridor_damage: f64 = 10.0, Check::Range(-1e9, 1e9);
        /// Deadly Corridor shaping: reward per hit on an enemy.
        corridor_hit: f64 = 200.0, Check::Range(-1e9, 1e9);
        /// Deadly Corridor shaping: penalty per bullet fired.
        corridor_ammo: f64 = 5.0, Check::Range(-1e9, 1e9);
    }
}

config_section! {
    /// The drone DQN's budget in episodes (the thesis's 500 random + 1000 training episodes), its
    /// epsilon profile over the training episodes and its network. For drone envs `total_steps` is unused.
    pub struct DroneTrainConfig in "drone_train" {
        /// Random-policy episodes the learner loads into the replay before training (the actors never make them).
        pretrain_episodes: usize = 500, Check::Range(0.0, 1e9);
        /// Store the pre-training set here and reload it when it matches; empty: keep it in memory only.
        pretrain_file: String = String::new(), Check::Any;
        /// Training episodes (epsilon-greedy).
        train_episodes: usize = 1000, Check::Range(0.0, 1e9);
        /// Epsilon over the training episodes: linear, fast (early exponential decay), slow (late decay).
        eps_profile: String = "linear".into(), Check::OneOf(EPS_PROFILES);
        /// Epsilon at the end of the profile.
        eps_final: f64 = 0.05, Check::Range(0.0, 1.0);
        /// Filters of each of the three conv layers of the thesis CNN.
        conv_channels: usize = 20, Check::Range(1.0, 4096.0);
        /// Greedy test episodes after training (success rate, mean reward per step).
        eval_episodes: usize = 200, Check::Range(0.0, 1e7);
        /// Every this many training episodes, test greedily on validation episodes (their own seeds) and keep the best network as the result (0: keep the last). Off by default: on the swarm, 30-episode checks picked a network that tested at 68.5% where the last one tested at 80%.
        validate_every: usize = 0, Check::Range(0.0, 1e9);
        /// Validation episodes per check.
        validate_episodes: usize = 30, Check::Range(1.0, 1e7);
        /// n-step returns: the replay gets the discounted sum of the next n rewards and bootstraps with gamma^n (1 = one-step DQN). Computed by the learner, one stream per actor and drone, in one process and over actor processes.
        n_step: usize = 1, Check::Range(1.0, 1000.0);
    }
}

config_section! {
    /// DQN replay variants (read by the drone DQN).
    pub struct ReplayConfig in "replay" {
        /// uniform, prioritized (sum tree), bucketed (by reward sign), or prioritized_bucketed.
        kind: String = "uniform".into(), Check::OneOf(REPLAY_KINDS);
        /// What sets a priority: td (|TD error|, Schaul et al.) or maxq (the thesis: transitions whose greedy action changed since the last sweep).
        priority: String = "td".into(), Check::OneOf(PRIORITY_SOURCES);
        /// Priority exponent alpha (0 = uniform).
        alpha: f64 = 0.6, Check::Range(0.0, 10.0);
        /// Importance-sampling exponent at the start; annealed linearly to 1 over training.
        beta0: f64 = 0.4, Check::Range(0.0, 1.0);
        /// Added to |TD error| so that no transition gets priority 0.
        priority_eps: f64 = 1e-3, Check::AboveRange(0.0, 1e6);
        /// maxq priorities: recompute every this many episodes.
        maxq_interval_episodes: usize = 50, Check::Range(1.0, 1e9);
        /// maxq priorities: priority of a changed transition is 1 + boost (unchanged: 1).
        maxq_boost: f64 = 1.0, Check::Range(0.0, 1e6);
        /// Bucketed: share of each minibatch from the positive, zero and negative reward buffers.
        bucket_ratios: Vec<f64> = vec![0.25, 0.5, 0.25], Check::Any;
        /// Prioritized by td, in the DQN loop (actor thread or processes): a new transition's priority is the |TD error| its actor computed with its local weights (actor, Ape-X) or the largest priority so far (max, Schaul et al.). The drone DQN uses the actor's with n_step = 1, else max (an actor's one-step TD error does not fit an n-step transition).
        initial_priority: String = "actor".into(), Check::OneOf(INITIAL_PRIORITIES);
    }
}

config_section! {
    /// The cart double pendulum of `env = "CartDoublePendulum-v0"`: task, physics, reward coefficients
    /// and domain randomisation (see `common/src/env/cart_double_pendulum.rs` for the equations).
    pub struct DoublePendulumConfig in "double_pendulum" {
        /// balance (start near upright, end when a link falls) or swing_up (start hanging down).
        task: String = "balance".into(), Check::OneOf(PENDULUM_TASKS);
        /// Mass of the cart, kg.
        cart_mass: f64 = 1.0, Check::AboveRange(0.0, 1e9);
        /// Masses of the two links (uniform rods), kg.
        link_masses: Vec<f64> = vec![0.25, 0.25], Check::Any;
        /// Lengths of the two links, m.
        link_lengths: Vec<f64> = vec![0.5, 0.5], Check::Any;
        /// Gravity, m/s^2.
        gravity: f64 = 9.81, Check::Range(0.0, 1e3);
        /// Viscous friction of the cart on the rail, N s/m.
        cart_friction: f64 = 0.1, Check::Range(0.0, 1e6);
        /// Viscous damping of the two joints (cart-link 1, link 1-link 2), N m s/rad.
        joint_damping: Vec<f64> = vec![0.005, 0.005], Check::Any;
        /// Force on the cart for an action of 1 (actions are clipped to [-1, 1]), N.
        force_scale: f64 = 20.0, Check::AboveRange(0.0, 1e6);
        /// Half length of the rail: the episode terminates when the cart leaves it, m.
        x_limit: f64 = 2.4, Check::AboveRange(0.0, 1e6);
        /// balance: a link further than this from upright terminates the episode, rad.
        fall_angle: f64 = 0.6, Check::AboveRange(0.0, 3.15);
        /// Every start angle and velocity is perturbed uniformly within +-this.
        init_noise: f64 = 0.05, Check::Range(0.0, 10.0);
        /// Control steps (60 Hz) per episode before truncation.
        episode_steps: usize = 500, Check::Range(1.0, 1e9);
        /// Added to every step's reward; swing_up needs it >= 2 * up_weight, or ending the episode early pays (hanging costs -2 * up_weight a step).
        alive_bonus: f64 = 0.0, Check::Range(-1e6, 1e6);
        /// Reward per link of up_weight * cos(angle from upright).
        up_weight: f64 = 1.0, Check::Range(-1e6, 1e6);
        /// Penalty on the cart's squared velocity.
        cart_vel_weight: f64 = 0.01, Check::Range(0.0, 1e6);
        /// Penalty on the links' squared angular velocities.
        ang_vel_weight: f64 = 0.005, Check::Range(0.0, 1e6);
        /// Penalty on the squared action.
        action_weight: f64 = 0.001, Check::Range(0.0, 1e6);
        /// Penalty on the squared change of the action since the last step (smooth motion).
        jerk_weight: f64 = 0.01, Check::Range(0.0, 1e6);
        /// Added to the reward of a terminal step (the cart off the rail, or a link fallen in balance).
        termination_reward: f64 = -10.0, Check::Range(-1e9, 1e9);
        /// Domain randomisation: draw masses, lengths, friction and sensor noise per episode.
        randomize: bool = false, Check::Any;
        /// Randomisation: range of the factor every mass is scaled by.
        mass_range: Vec<f64> = vec![0.8, 1.2], Check::Any;
        /// Randomisation: range of the factor every link length is scaled by.
        length_range: Vec<f64> = vec![0.9, 1.1], Check::Any;
        /// Randomisation: range of the factor the friction and damping are scaled by.
        friction_range: Vec<f64> = vec![0.5, 1.5], Check::Any;
        /// Randomisation: the observation noise's standard deviation is drawn from [0, this].
        sensor_noise: f64 = 0.0, Check::Range(0.0, 1e3);
    }
}

impl ReplayConfig {
    /// Whether actors send each transition's |TD error| as its initial priority (Ape-X): prioritized
    /// replay with TD priorities and `initial_priority = "actor"`.
    pub fn actor_priorities(&self) -> bool {
        self.kind.starts_with("prioritized") && self.priority == "td" && self.initial_priority == "actor"
    }
}

/// A whole experiment, every value checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    pub run: RunConfig,
    pub ppo: PpoConfig,
    pub ppo_cma: PpoCmaConfig,
    pub cmaes: CmaesConfig,
    pub dqn: DqnConfig,
    pub drone: DroneConfig,
    pub drone_train: DroneTrainConfig,
    pub replay: ReplayConfig,
    pub fps: FpsConfig,
    pub double_pendulum: DoublePendulumConfig,
    /// `[[curriculum.stage]]`, in order; empty: the run has one stage, the config itself.
    pub curriculum: Vec<curriculum::Stage>,
}

/// Every key of every section, in the order `hive config keys` prints them.
pub fn all_keys() -> Vec<KeyDoc> {
    let mut keys = RunConfig::keys();
    keys.extend(PpoConfig::keys());
    keys.extend(PpoCmaConfig::keys());
    keys.extend(CmaesConfig::keys());
    keys.extend(DqnConfig::keys());
    keys.extend(DroneConfig::keys());
    keys.extend(DroneTrainConfig::keys());
    keys.extend(ReplayConfig::keys());
    keys.extend(FpsConfig::keys());
    keys.extend(DoublePendulumConfig::keys());
    keys.extend(curriculum::keys());
    keys
}

impl Config {
    /// The built-in default experiment (PPO on CartPole-v1 with the defaults above).
    pub fn defaults() -> Config {
        Config {
            run: RunConfig::default(),
            ppo: PpoConfig::default(),
            ppo_cma: PpoCmaConfig::default(),
            cmaes: CmaesConfig::default(),
            dqn: DqnConfig::default(),
            drone: DroneConfig::default(),
            drone_train: DroneTrainConfig::default(),
            replay: ReplayConfig::default(),
            fps: FpsConfig::default(),
            double_pendulum: DoublePendulumConfig::default(),
            curriculum: Vec::new(),
        }
    }

    /// Check a flattened document: first that every key is known, then every value; then that every
    /// curriculum stage makes a config of its own that the run can train on.
    pub fn from_flat(flat: &Flat) -> Result<Config, ConfigError> {
        let mut base = flat.clone();
        let stages = curriculum::take(&mut base)?;
        let mut config = Config::without_curriculum(&base)?;
        config.curriculum = stages;
        config.check_curriculum()?;
        Ok(config)
    }

    /// [`Self::from_flat`] for a document without `curriculum` keys.
    fn without_curriculum(flat: &Flat) -> Result<Config, ConfigError> {
        let keys = all_keys();
        for key in flat.keys() {
            if !keys.iter().any(|k| &k.name == key) {
                let section = key.rsplit_once('.').map(|(s, _)| s).unwrap_or("");
                let mut section_keys: Vec<String> = keys
                    .iter()
                    .filter(|k| k.name.rsplit_once('.').map(|(s, _)| s).unwrap_or("") == section)
                    .map(|k| k.name.clone())
                    .collect();
                if section_keys.is_empty() {
                    section_keys = vec![
                        "sections: (top level), ppo, ppo_cma, cmaes, dqn, drone, drone_train, replay, double_pendulum, fps, [[curriculum.stage]]"
                            .into(),
                    ];
                }
                return Err(ConfigError::UnknownKey {
                    key: key.clone(),
                    closest: schema::closest(key, keys.iter().map(|k| k.name.as_str())),
                    section_keys,
                });
            }
        }
        let config = Config {
            run: RunConfig::from_flat(flat)?,
            ppo: PpoConfig::from_flat(flat)?,
            ppo_cma: PpoCmaConfig::from_flat(flat)?,
            cmaes: CmaesConfig::from_flat(flat)?,
            dqn: DqnConfig::from_flat(flat)?,
            drone: DroneConfig::from_flat(flat)?,
            drone_train: DroneTrainConfig::from_flat(flat)?,
            replay: ReplayConfig::from_flat(flat)?,
            fps: FpsConfig::from_flat(flat)?,
            double_pendulum: DoublePendulumConfig::from_flat(flat)?,
            curriculum: Vec::new(),
        };
        config.check_consistency()?;
        Ok(config)
    }

    /// The curriculum's rules: PPO only, every stage's config loads (its keys checked as the keys
    /// themselves) and keeps the env's observation and action spaces (the network carries over),
    /// every stage but the last ends, and the last runs to `total_steps`.
    fn check_curriculum(&self) -> Result<(), ConfigError> {
        let n = self.curriculum.len();
        if n > 0 && self.run.algo != "ppo" {
            return Err(ConfigError::Invalid {
                key: "curriculum".into(),
                message: format!(
                    "a curriculum trains with algo = \"ppo\" (its actors rebuild their envs per stage), this run is {}",
                    self.run.algo
                ),
            });
        }
        let spaces = |params: &crate::env::EnvParams| {
            crate::env::registry::make(&self.run.env, params)
                .map(|e| (e.observation_space(), e.action_space()))
                .ok()
        };
        let base = spaces(&self.env_params());
        for (i, stage) in self.curriculum.iter().enumerate() {
            let at = |e: ConfigError| e.in_stage(i + 1);
            let c = self.with_keys(&stage.set).map_err(at)?;
            if spaces(&c.env_params()) != base {
                return Err(at(ConfigError::Invalid {
                    key: "curriculum.stage.set".into(),
                    message: format!(
                        "{:?} gives {} other observations or actions than the run's: a stage keeps the network",
                        stage.set, self.run.env
                    ),
                }));
            }
            let last = i + 1 == n;
            if last && stage.has_end() {
                return Err(at(ConfigError::Invalid {
                    key: "curriculum.stage".into(),
                    message: "the last stage runs to total_steps: it takes no until_return, until_success or max_steps".into(),
                }));
            }
            if !last && !stage.has_end() {
                return Err(at(ConfigError::Invalid {
                    key: "curriculum.stage".into(),
                    message: "a stage before the last needs an end: until_return, until_success or max_steps"
                        .into(),
                }));
            }
        }
        Ok(())
    }

    /// This config with `set` (dotted keys) applied, checked whole; its curriculum stays.
    fn with_keys(&self, set: &Flat) -> Result<Config, ConfigError> {
        let mut flat = Flat::new();
        schema::flatten("", &self.table_without_curriculum(), &mut flat);
        flat.extend(set.iter().map(|(k, v)| (k.clone(), v.clone())));
        let mut c = Config::without_curriculum(&flat)?;
        c.curriculum = self.curriculum.clone();
        Ok(c)
    }

    /// The config of curriculum stage `stage` (from 0): this one with the stage's keys set; the last
    /// stage for an index beyond it, and this config itself without a curriculum.
    pub fn stage(&self, stage: usize) -> Config {
        match self.curriculum.get(stage).or(self.curriculum.last()) {
            // every stage's config was checked when this one was made (`check_curriculum`)
            Some(s) => self.with_keys(&s.set).unwrap_or_else(|_| self.clone()),
            None => self.clone(),
        }
    }

    /// What the envs of curriculum stage `stage` are built from ([`Self::env_params`] without a
    /// curriculum).
    pub fn stage_env_params(&self, stage: usize) -> crate::env::EnvParams {
        if self.curriculum.is_empty() {
            return self.env_params();
        }
        self.stage(stage).env_params()
    }

    /// What a trained policy is evaluated on: the last stage's envs (the task the curriculum leads to).
    pub fn final_env_params(&self) -> crate::env::EnvParams {
        self.stage_env_params(self.curriculum.len().saturating_sub(1))
    }

    /// Relations between keys that a single key's check cannot see.
    fn check_consistency(&self) -> Result<(), ConfigError> {
        if self.run.algo == "ppo" {
            let rollout = self.run.actors * self.run.num_envs * self.ppo.n_steps;
            if !rollout.is_multiple_of(self.ppo.minibatch_size) || self.ppo.minibatch_size > rollout {
                return Err(ConfigError::Invalid {
                    key: "ppo.minibatch_size".into(),
                    message: format!(
                        "{} must divide the batch of one update, actors * num_envs * n_steps = {} * {} * {} = {rollout}",
                        self.ppo.minibatch_size, self.run.actors, self.run.num_envs, self.ppo.n_steps
                    ),
                });
            }
        }
        // Both set the learning rate of every update (annealing from learning_rate, the KL rule from the
        // last rate): one would silently overwrite the other.
        if self.ppo.anneal_lr && self.ppo.kl_adaptive_lr {
            return Err(ConfigError::Invalid {
                key: "ppo.kl_adaptive_lr".into(),
                message: "ppo.anneal_lr and ppo.kl_adaptive_lr both set the learning rate of each update: \
                          set one of them to false"
                    .into(),
            });
        }
        // Pixels reach the network as u8 (scaled by 1/255 in its input packing): there is no f32 frame
        // to normalise.
        if (self.run.algo == "ppo" || self.run.algo == "ppo_cma")
            && self.ppo.norm_obs
            && crate::env::make(&self.run.env).is_ok_and(|e| e.obs_dtype() == crate::env::ObsDtype::U8)
        {
            return Err(ConfigError::Invalid {
                key: "ppo.norm_obs".into(),
                message: format!(
                    "{} has u8 (pixel) observations, which are not normalised: set ppo.norm_obs = false",
                    self.run.env
                ),
            });
        }
        self.check_ppo_cma()?;
        for (key, hidden) in [
            ("ppo.hidden", &self.ppo.hidden),
            ("ppo_cma.hidden", &self.ppo_cma.hidden),
            ("cmaes.hidden", &self.cmaes.hidden),
            ("dqn.hidden", &self.dqn.hidden),
        ] {
            if hidden.iter().any(|&h| h == 0 || h > 65536) {
                return Err(ConfigError::Invalid {
                    key: key.into(),
                    message: format!("{hidden:?}: every layer size must be in [1, 65536]"),
                });
            }
        }
        self.check_drone()?;
        self.double_pendulum_params()?;
        Ok(())
    }

    /// PPO-CMA collects like sync PPO and computes its advantages by GAE: the [ppo] keys that would
    /// change that are refused with it.
    fn check_ppo_cma(&self) -> Result<(), ConfigError> {
        if self.run.algo != "ppo_cma" {
            return Ok(());
        }
        let p = &self.ppo;
        for (key, set, fix) in [
            ("ppo.mode", p.mode != "sync", "ppo.mode = \"sync\""),
            ("ppo.vtrace", p.vtrace, "ppo.vtrace = false"),
            ("ppo.norm_value", p.norm_value, "ppo.norm_value = false"),
            ("ppo.network", p.network != "mlp", "ppo.network = \"mlp\""),
        ] {
            if set {
                return Err(ConfigError::Invalid {
                    key: key.into(),
                    message: format!("algo = \"ppo_cma\" collects like sync PPO with GAE on MLPs: set {fix}"),
                });
            }
        }
        let c = &self.ppo_cma;
        if c.init_std > c.max_std {
            return Err(ConfigError::Invalid {
                key: "ppo_cma.init_std".into(),
                message: format!("{} is above ppo_cma.max_std = {}", c.init_std, c.max_std),
            });
        }
        Ok(())
    }

    /// The drone world's relations (grid vs targets, fixed layouts, peaks) and the replay's ratios.
    fn check_drone(&self) -> Result<(), ConfigError> {
        let r = &self.replay.bucket_ratios;
        if r.len() != 3 || r.iter().any(|x| x.is_nan() || *x < 0.0) || r.iter().sum::<f64>() <= 0.0 {
            return Err(ConfigError::Invalid {
                key: "replay.bucket_ratios".into(),
                message: format!(
                    "{r:?}: expected 3 non-negative shares (positive, zero, negative rewards), not all 0"
                ),
            });
        }
        if let Err(e) = self.drone_params().check() {
            let key = match &e {
                crate::env::drone::DroneError::Invalid { field, .. } => format!("drone.{field}"),
                _ => "drone".into(),
            };
            return Err(ConfigError::Invalid {
                key,
                message: e.to_string(),
            });
        }
        Ok(())
    }

    /// What the env registry builds this config's env from (`hive_common::env::registry::make`).
    pub fn env_params(&self) -> crate::env::EnvParams {
        crate::env::EnvParams {
            drone: self.drone_params(),
            // checked when the config was made (`check_consistency`)
            double_pendulum: self.double_pendulum_params().unwrap_or_default(),
            fps: self.fps_params(),
        }
    }

    /// The FPS levels these keys describe (`fps.difficulty` is one of its values: checked with the key).
    pub fn fps_params(&self) -> crate::env::fps::FpsParams {
        let f = &self.fps;
        crate::env::fps::FpsParams {
            frame_skip: f.frame_skip,
            frame_stack: f.frame_stack,
            time_limit: f.time_limit,
            difficulty: crate::env::fps::Difficulty::parse(&f.difficulty).unwrap_or_default(),
            corridor: crate::env::fps::CorridorRewards {
                flag: f.corridor_flag,
                death: f.corridor_death,
                out_of_ammo: f.corridor_out_of_ammo,
                progress: f.corridor_progress,
                damage: f.corridor_damage,
                hit: f.corridor_hit,
                ammo: f.corridor_ammo,
            },
        }
    }

    /// The cart double pendulum these keys describe; a list of the wrong length or a value out of
    /// range is refused naming its key.
    pub fn double_pendulum_params(&self) -> Result<crate::env::DoublePendulumParams, ConfigError> {
        use crate::env::cart_double_pendulum::{Physics, Task};
        let d = &self.double_pendulum;
        let pair = |key: &str, v: &[f64]| -> Result<[f64; 2], ConfigError> {
            match v {
                [a, b] if a.is_finite() && b.is_finite() && *a >= 0.0 && *b >= 0.0 => Ok([*a, *b]),
                _ => Err(ConfigError::Invalid {
                    key: format!("double_pendulum.{key}"),
                    message: format!("{v:?}: expected two finite, non-negative numbers"),
                }),
            }
        };
        let p = crate::env::DoublePendulumParams {
            task: Task::parse(&d.task).unwrap_or(Task::Balance),
            physics: Physics {
                cart_mass: d.cart_mass,
                masses: pair("link_masses", &d.link_masses)?,
                lengths: pair("link_lengths", &d.link_lengths)?,
                gravity: d.gravity,
                cart_friction: d.cart_friction,
                joint_damping: pair("joint_damping", &d.joint_damping)?,
            },
            force_scale: d.force_scale,
            x_limit: d.x_limit,
            fall_angle: d.fall_angle,
            init_noise: d.init_noise,
            episode_steps: d.episode_steps,
            alive_bonus: d.alive_bonus,
            up_weight: d.up_weight,
            cart_vel_weight: d.cart_vel_weight,
            ang_vel_weight: d.ang_vel_weight,
            action_weight: d.action_weight,
            jerk_weight: d.jerk_weight,
            termination_reward: d.termination_reward,
            randomize: d.randomize,
            mass_range: pair("mass_range", &d.mass_range)?,
            length_range: pair("length_range", &d.length_range)?,
            friction_range: pair("friction_range", &d.friction_range)?,
            sensor_noise: d.sensor_noise,
        };
        p.check().map_err(|(field, message)| {
            let key = match field {
                "masses" => "link_masses",
                "lengths" => "link_lengths",
                f => f,
            };
            ConfigError::Invalid {
                key: format!("double_pendulum.{key}"),
                message,
            }
        })?;
        Ok(p)
    }

    /// The drone world these keys describe.
    pub fn drone_params(&self) -> crate::env::DroneParams {
        let d = &self.drone;
        crate::env::DroneParams {
            grid: d.grid,
            drones: d.drones,
            targets: d.targets,
            peaks: d.peaks.clone(),
            spread: d.spread,
            reveal_radius: d.reveal_radius,
            episode_steps: d.episode_steps,
            target_reward: d.target_reward,
            proportional_reward: d.proportional_reward,
            overlap_malus: d.overlap_malus,
            leave_malus: d.leave_malus,
            simultaneous: d.simultaneous,
            shared_map: d.shared_map,
            fixed_targets: d.fixed_targets.clone(),
            fixed_starts: d.fixed_starts.clone(),
            joint_reward: if d.joint_reward == "min" {
                crate::env::drone::JointReward::Min
            } else {
                crate::env::drone::JointReward::Mean
            },
            max_joint_actions: d.max_joint_actions,
            shaping: d.shaping,
            shaping_gamma: self.dqn.gamma,
        }
    }

    /// The resolved config as TOML, every key present: written as a run's `config.toml`.
    pub fn to_toml(&self) -> String {
        let mut top = self.table_without_curriculum();
        if !self.curriculum.is_empty() {
            let stages = self.curriculum.iter().map(curriculum::Stage::to_value).collect();
            let mut c = toml::Table::new();
            c.insert("stage".into(), toml::Value::Array(stages));
            top.insert("curriculum".into(), toml::Value::Table(c));
        }
        toml::to_string(&top).unwrap_or_default()
    }

    /// Every section but the curriculum, as TOML.
    fn table_without_curriculum(&self) -> toml::Table {
        let mut top = self.run.to_table();
        top.insert("ppo".into(), toml::Value::Table(self.ppo.to_table()));
        top.insert("ppo_cma".into(), toml::Value::Table(self.ppo_cma.to_table()));
        top.insert("cmaes".into(), toml::Value::Table(self.cmaes.to_table()));
        top.insert("dqn".into(), toml::Value::Table(self.dqn.to_table()));
        top.insert("drone".into(), toml::Value::Table(self.drone.to_table()));
        top.insert(
            "drone_train".into(),
            toml::Value::Table(self.drone_train.to_table()),
        );
        top.insert("replay".into(), toml::Value::Table(self.replay.to_table()));
        top.insert("fps".into(), toml::Value::Table(self.fps.to_table()));
        top.insert(
            "double_pendulum".into(),
            toml::Value::Table(self.double_pendulum.to_table()),
        );
        top
    }
}

/// Parse `key=value` into a dotted key and a TOML value (a bare word is taken as a string).
pub fn parse_set(arg: &str) -> Result<(String, toml::Value), ConfigError> {
    let (key, raw) = arg
        .split_once('=')
        .ok_or_else(|| ConfigError::BadSet { arg: arg.to_string() })?;
    let key = key.trim();
    if key.is_empty() {
        return Err(ConfigError::BadSet { arg: arg.to_string() });
    }
    let raw = raw.trim();
    let value = format!("v = {raw}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_string()));
    Ok((key.to_string(), value))
}

/// Read a config from TOML text, apply `--set` overrides, check everything.
pub fn from_str(text: &str, origin: &str, sets: &[String]) -> Result<Config, ConfigError> {
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| ConfigError::Syntax {
        path: origin.into(),
        message: e.to_string(),
    })?;
    let mut flat = Flat::new();
    schema::flatten("", &table, &mut flat);
    for s in sets {
        let (k, v) = parse_set(s)?;
        flat.insert(k, v);
    }
    let mut config = Config::from_flat(&flat)?;
    if config.run.name.is_empty() {
        config.run.name = std::path::Path::new(origin)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run".into());
    }
    Ok(config)
}

/// Read a config file (see [`from_str`]).
pub fn load(path: &std::path::Path, sets: &[String]) -> Result<Config, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    from_str(&text, &path.display().to_string(), sets)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_resolve_and_round_trip() {
        let c = from_str("", "default.toml", &[]).unwrap();
        assert_eq!(c.run.name, "default");
        let again = from_str(&c.to_toml(), "x.toml", &[]).unwrap();
        assert_eq!(c, again);
        // Every section is written (a run's config.toml is what its actor processes and `hive eval`
        // read back): a value off its default in each survives the round trip.
        let sets: Vec<String> = [
            "ppo.gamma=0.5",
            "ppo_cma.history=3",
            "cmaes.sigma0=0.3",
            "dqn.gamma=0.5",
            "drone.grid=7",
            "drone_train.eps_final=0.5",
            "replay.alpha=0.5",
            "fps.frame_skip=3",
            "double_pendulum.task=\"swing_up\"",
        ]
        .map(String::from)
        .to_vec();
        let c = from_str("", "c.toml", &sets).unwrap();
        assert_eq!(from_str(&c.to_toml(), "x.toml", &[]).unwrap(), c);
        let sections = c.to_toml().lines().filter(|l| l.starts_with('[')).count();
        assert_eq!(sections, 9, "{}", c.to_toml());
    }

    #[test]
    fn unknown_key_names_the_closest() {
        let e = from_str("[ppo]\nlearnig_rate = 0.1\n", "c.toml", &[]).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("`ppo.learnig_rate`"), "{msg}");
        assert!(msg.contains("did you mean `ppo.learning_rate`"), "{msg}");
        assert!(msg.contains("ppo.clip_coef"), "lists the section's keys: {msg}");
    }

    #[test]
    fn wrong_type_and_range_are_refused() {
        let e = from_str("[ppo]\ngamma = \"high\"\n", "c.toml", &[]).unwrap_err();
        assert!(
            matches!(e, ConfigError::WrongType { ref key, .. } if key == "ppo.gamma"),
            "{e}"
        );
        let e = from_str("[ppo]\ngamma = 1.5\n", "c.toml", &[]).unwrap_err();
        assert!(e.to_string().contains("expected a float in [0, 1]"), "{e}");
        let e = from_str("algo = \"sac\"\n", "c.toml", &[]).unwrap_err();
        assert!(e.to_string().contains("one of ppo, dqn"), "{e}");
        let e = from_str("[ppo]\nlearning_rate = 0\n", "c.toml", &[]).unwrap_err();
        assert!(matches!(e, ConfigError::OutOfRange { .. }), "{e}");
    }

    #[test]
    fn every_shipped_config_loads() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                load(&path, &[]).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                n += 1;
            }
        }
        assert!(n >= 10, "only {n} configs in {}", dir.display());
    }

    #[test]
    fn the_double_pendulum_section_reaches_the_env_and_bad_values_name_their_key() {
        let c = from_str(
            "env = \"CartDoublePendulum-v0\"\n[double_pendulum]\ntask = \"swing_up\"\nlink_masses = [0.3, 0.1]\n",
            "c.toml",
            &[],
        )
        .unwrap();
        let p = c.env_params().double_pendulum;
        assert_eq!(p.task, crate::env::cart_double_pendulum::Task::SwingUp);
        assert_eq!(p.physics.masses, [0.3, 0.1]);
        for (doc, key) in [
            ("link_masses = [0.3]", "double_pendulum.link_masses"),
            ("link_lengths = [0.0, 0.5]", "double_pendulum.link_lengths"),
            ("mass_range = [1.2, 0.8]", "double_pendulum.mass_range"),
            ("task = \"hover\"", "double_pendulum.task"),
        ] {
            let e = from_str(&format!("[double_pendulum]\n{doc}\n"), "c.toml", &[]).unwrap_err();
            assert!(e.to_string().contains(key), "{doc}: {e}");
        }
        let e = from_str("[double_pendulum]\ntask = \"hover\"\n", "c.toml", &[]).unwrap_err();
        assert!(
            e.to_string().contains("swing_up"),
            "names the allowed values: {e}"
        );
    }

    #[test]
    fn set_overrides_file() {
        let sets = ["ppo.gamma=0.5".to_string(), "env=Acrobot-v1".to_string()];
        let c = from_str("[ppo]\ngamma = 0.9\n", "c.toml", &sets).unwrap();
        assert_eq!(c.ppo.gamma, 0.5);
        assert_eq!(c.run.env, "Acrobot-v1");
        assert!(matches!(parse_set("nokey"), Err(ConfigError::BadSet { .. })));
    }

    #[test]
    fn fps_keys_reach_the_levels_and_a_wrong_one_names_the_allowed_values() {
        let c = from_str(
            "[fps]\nframe_skip = 4\ndifficulty = \"easy\"\ncorridor_hit = 0\n",
            "f.toml",
            &["fps.time_limit=50".into()],
        )
        .unwrap();
        let p = c.env_params().fps;
        assert_eq!((p.frame_skip, p.time_limit), (4, 50));
        assert_eq!(p.difficulty, crate::env::fps::Difficulty::Easy);
        assert_eq!((p.corridor.hit, p.corridor.flag), (0.0, 1000.0));
        assert_eq!(
            Config::defaults().fps_params(),
            crate::env::fps::FpsParams::default()
        );
        let e = from_str("[fps]\ndifficulty = \"extreme\"\n", "f.toml", &[]).unwrap_err();
        assert!(
            e.to_string().contains("fps.difficulty") && e.to_string().contains("easy, medium, hard"),
            "{e}"
        );
        let e = from_str("[fps]\nframe_skip = 0\n", "f.toml", &[]).unwrap_err();
        assert!(e.to_string().contains("fps.frame_skip"), "{e}");
        let e = from_str("[fps]\nframeskip = 2\n", "f.toml", &[]).unwrap_err();
        assert!(e.to_string().contains("did you mean `fps.frame_skip`"), "{e}");
    }

    #[test]
    fn drone_keys_are_checked_together() {
        let c = from_str(
            "[drone]\ndrones = 2\ntargets = 3\npeaks = [0.4, 0.8]\n",
            "d.toml",
            &[],
        )
        .unwrap();
        assert_eq!(c.drone_params().peaks, vec![0.4, 0.8]);
        let e = from_str("[drone]\ngrid = 2\ntargets = 9\n", "d.toml", &[]).unwrap_err();
        assert!(e.to_string().contains("drone.targets"), "{e}");
        let e = from_str("[replay]\nbucket_ratios = [1.0, 2.0]\n", "d.toml", &[]).unwrap_err();
        assert!(e.to_string().contains("replay.bucket_ratios"), "{e}");
        let e = from_str("[drone]\noverlap_malis = -1\n", "d.toml", &[]).unwrap_err();
        assert!(
            e.to_string().contains("did you mean `drone.overlap_malus`"),
            "{e}"
        );
    }

    #[test]
    fn minibatch_must_divide_rollout() {
        let e = from_str(
            "num_envs = 3\n[ppo]\nn_steps = 10\nminibatch_size = 7\n",
            "c.toml",
            &[],
        )
        .unwrap_err();
        assert!(e.to_string().contains("must divide"), "{e}");
    }
    #[test]
    fn anneal_lr_with_kl_adaptive_lr_is_refused_naming_both() {
        let e = from_str("[ppo]\nanneal_lr = true\nkl_adaptive_lr = true\n", "c.toml", &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("ppo.anneal_lr") && e.contains("ppo.kl_adaptive_lr"),
            "{e}"
        );
        for one in ["anneal_lr", "kl_adaptive_lr"] {
            assert!(from_str(&format!("[ppo]\n{one} = true\n"), "c.toml", &[]).is_ok());
        }
    }

    #[test]
    fn async_ppo_runs_over_either_transport() {
        for transport in ["threads", "processes"] {
            let toml = format!("ppo.mode = \"async\"\ntransport = \"{transport}\"\n");
            assert_eq!(from_str(&toml, "t", &[]).unwrap().ppo.mode, "async");
        }
        let e = from_str("ppo.mode = \"later\"\n", "t", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("sync") && e.contains("async"), "{e}");
    }

    #[test]
    fn actors_set_initial_priorities_only_for_td_prioritized_replay() {
        let c = from_str("[replay]\nkind = \"prioritized\"\n", "t", &[]).unwrap();
        assert_eq!(c.replay.initial_priority, "actor");
        assert!(c.replay.actor_priorities());
        let sets = ["replay.initial_priority=max".to_string()];
        assert!(
            !from_str("[replay]\nkind = \"prioritized\"\n", "t", &sets)
                .unwrap()
                .replay
                .actor_priorities()
        );
        assert!(!Config::defaults().replay.actor_priorities(), "uniform replay");
        let sets = ["replay.priority=maxq".to_string()];
        assert!(
            !from_str("[replay]\nkind = \"prioritized_bucketed\"\n", "t", &sets)
                .unwrap()
                .replay
                .actor_priorities()
        );
        let e = from_str("[replay]\ninitial_priority = \"td\"\n", "t", &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("replay.initial_priority") && e.contains("actor, max"),
            "{e}"
        );
    }
}

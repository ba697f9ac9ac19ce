//! The learner: PPO, DQN, GAE, replay, checkpoints.

//! The actor: steps K envs, runs batched inference on the newest weights, fills rollouts.

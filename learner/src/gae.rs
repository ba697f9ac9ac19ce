//! Generalised advantage estimation (Schulman et al. 2016), with Gymnasium's two kinds of episode end.
//!
//! A *terminated* step ends the episode for real: nothing follows, so no bootstrap. A *truncated* step
//! (time limit) only stops the recording: the state after it still had value, so the TD target
//! bootstraps from V(true final observation), which the actor evaluated before the auto-reset. Either
//! way the advantage recursion stops there, because the next row of the rollout is a new episode.

/// One rollout, time-major: index `t * num_envs + e`.
pub struct GaeInput<'a> {
    pub num_envs: usize,
    pub rewards: &'a [f32],
    pub values: &'a [f32],
    /// 1 where the episode ended in a terminal state (the shared-memory rollout's `u8` flags).
    pub terminated: &'a [u8],
    /// 1 where the episode was cut by the time limit.
    pub truncated: &'a [u8],
    /// V(final observation) for truncated steps; ignored elsewhere.
    pub truncated_values: &'a [f32],
    /// V(observation after the last step), per env.
    pub last_values: &'a [f32],
    pub gamma: f32,
    pub lambda: f32,
}

/// Write advantages and returns (advantage + value, the value target) for every step.
pub fn gae(input: &GaeInput<'_>, advantages: &mut [f32], returns: &mut [f32]) {
    let e_n = input.num_envs;
    let n = input.rewards.len();
    assert!(n.is_multiple_of(e_n) && input.values.len() == n && advantages.len() == n && returns.len() == n);
    let steps = n / e_n;
    let (g, l) = (input.gamma, input.lambda);
    for e in 0..e_n {
        let mut last_gae = 0.0f32;
        for t in (0..steps).rev() {
            let i = t * e_n + e;
            let next_value = if t + 1 == steps {
                input.last_values[e]
            } else {
                input.values[i + e_n]
            };
            let delta = if input.terminated[i] != 0 {
                last_gae = 0.0;
                input.rewards[i] - input.values[i]
            } else if input.truncated[i] != 0 {
                last_gae = 0.0;
                input.rewards[i] + g * input.truncated_values[i] - input.values[i]
            } else {
                input.rewards[i] + g * next_value - input.values[i]
            };
            last_gae = delta + g * l * last_gae;
            advantages[i] = last_gae;
            returns[i] = last_gae + input.values[i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One env, 5 steps: a truncation at t=1 and a termination at t=3, worked by hand.
    #[test]
    fn matches_hand_computed_example() {
        let rewards = [1.0, 2.0, 3.0, 4.0, 5.0];
        let values = [0.5, 1.0, 1.5, 2.0, 2.5];
        let terminated = [0, 0, 0, 1, 0];
        let truncated = [0, 1, 0, 0, 0];
        let truncated_values = [0.0, 10.0, 0.0, 0.0, 0.0];
        let last_values = [3.0];
        let (g, l) = (0.9f32, 0.5f32);
        let input = GaeInput {
            num_envs: 1,
            rewards: &rewards,
            values: &values,
            terminated: &terminated,
            truncated: &truncated,
            truncated_values: &truncated_values,
            last_values: &last_values,
            gamma: g,
            lambda: l,
        };
        let mut adv = [0.0; 5];
        let mut ret = [0.0; 5];
        gae(&input, &mut adv, &mut ret);
        // t=4: delta = 5 + 0.9*3 - 2.5 = 5.2
        let a4 = 5.2f32;
        // t=3 terminated: delta = 4 - 2 = 2, no continuation
        let a3 = 2.0f32;
        // t=2: delta = 3 + 0.9*2.0 - 1.5 = 3.3; a2 = 3.3 + 0.45*a3 = 4.2
        let a2 = 3.3 + 0.45 * a3;
        // t=1 truncated: delta = 2 + 0.9*10 - 1 = 10, no continuation
        let a1 = 10.0f32;
        // t=0: delta = 1 + 0.9*1.0 - 0.5 = 1.4; a0 = 1.4 + 0.45*10 = 5.9
        let a0 = 1.4 + 0.45 * a1;
        let expect = [a0, a1, a2, a3, a4];
        for t in 0..5 {
            assert!(
                (adv[t] - expect[t]).abs() < 1e-5,
                "t={t}: {} vs {}",
                adv[t],
                expect[t]
            );
            assert!((ret[t] - (expect[t] + values[t])).abs() < 1e-5);
        }
    }

    /// Two envs interleaved time-major give the same as each alone.
    #[test]
    fn envs_are_independent() {
        let rewards = [1.0, -1.0, 0.5, 2.0];
        let values = [0.1, 0.2, 0.3, 0.4];
        let f = [0u8; 4];
        let input = GaeInput {
            num_envs: 2,
            rewards: &rewards,
            values: &values,
            terminated: &f,
            truncated: &f,
            truncated_values: &[0.0; 4],
            last_values: &[1.0, -1.0],
            gamma: 0.99,
            lambda: 0.95,
        };
        let (mut adv, mut ret) = ([0.0; 4], [0.0; 4]);
        gae(&input, &mut adv, &mut ret);
        let env1 = GaeInput {
            num_envs: 1,
            rewards: &[-1.0, 2.0],
            values: &[0.2, 0.4],
            terminated: &[0; 2],
            truncated: &[0; 2],
            truncated_values: &[0.0; 2],
            last_values: &[-1.0],
            gamma: 0.99,
            lambda: 0.95,
        };
        let (mut a1, mut r1) = ([0.0; 2], [0.0; 2]);
        gae(&env1, &mut a1, &mut r1);
        assert_eq!([adv[1], adv[3]], a1);
    }
}

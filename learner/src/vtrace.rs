//! V-trace (Espeholt et al. 2018, IMPALA, section 4.1): value targets and advantages for rollouts that
//! an older policy μ collected, corrected towards the current policy π with truncated importance
//! weights.
//!
//! With ρ_t = min(ρ̄, π/μ) and c_t = λ min(c̄, π/μ):
//!
//! ```text
//! δ_t  = ρ_t (r_t + γ V(x_{t+1}) − V(x_t))
//! v_t  = V(x_t) + δ_t + γ c_t (v_{t+1} − V(x_{t+1}))        (the value target)
//! A_t  = ρ_t (r_t + γ v_{t+1} − V(x_t))                      (the policy-gradient advantage)
//! ```
//!
//! V is the *current* value network. Episode ends are the ones GAE knows (see [`crate::gae`]): nothing
//! follows a terminated step; a truncated step bootstraps from V(true final observation) with no
//! correction beyond it; the rollout's last step bootstraps from V(next observation). On-policy
//! (π = μ, ρ̄ and c̄ at least 1) the value targets are exactly GAE(λ)'s returns.

use crate::gae::GaeInput;

/// Write V-trace value targets into `returns` and advantages into `advantages`. `input.values` must
/// be V of the current network; `log_rhos[i]` = log π(a_i|x_i) − log μ(a_i|x_i).
pub fn vtrace(
    input: &GaeInput<'_>,
    log_rhos: &[f32],
    rho_bar: f32,
    c_bar: f32,
    advantages: &mut [f32],
    returns: &mut [f32],
) {
    let e_n = input.num_envs;
    let n = input.rewards.len();
    assert!(
        n.is_multiple_of(e_n)
            && input.values.len() == n
            && log_rhos.len() == n
            && advantages.len() == n
            && returns.len() == n
    );
    let steps = n / e_n;
    let g = input.gamma;
    for e in 0..e_n {
        for t in (0..steps).rev() {
            let i = t * e_n + e;
            let ratio = log_rhos[i].exp();
            let (rho, c) = (ratio.min(rho_bar), input.lambda * ratio.min(c_bar));
            // V(x_{t+1}) and v_{t+1}: equal wherever no correction comes from beyond this step.
            let (next_v, next_vs) = if input.terminated[i] != 0 {
                (0.0, 0.0)
            } else if input.truncated[i] != 0 {
                (input.truncated_values[i], input.truncated_values[i])
            } else if t + 1 == steps {
                (input.last_values[e], input.last_values[e])
            } else {
                (input.values[i + e_n], returns[i + e_n])
            };
            let v = input.values[i];
            let delta = rho * (input.rewards[i] + g * next_v - v);
            returns[i] = v + delta + g * c * (next_vs - next_v);
            advantages[i] = rho * (input.rewards[i] + g * next_vs - v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gae::gae;

    fn input<'a>(
        rewards: &'a [f32],
        values: &'a [f32],
        terminated: &'a [u8],
        truncated: &'a [u8],
        truncated_values: &'a [f32],
        last_values: &'a [f32],
    ) -> GaeInput<'a> {
        GaeInput {
            num_envs: 1,
            rewards,
            values,
            terminated,
            truncated,
            truncated_values,
            last_values,
            gamma: 0.9,
            lambda: 0.5,
        }
    }

    /// On-policy, the value targets are GAE's returns, through a truncation and a termination.
    #[test]
    fn on_policy_value_targets_are_gae_returns() {
        let values = [0.5, 1.0, 1.5, 2.0, 2.5];
        let inp = input(
            &[1.0, 2.0, 3.0, 4.0, 5.0],
            &values,
            &[0, 0, 0, 1, 0],
            &[0, 1, 0, 0, 0],
            &[0.0, 10.0, 0.0, 0.0, 0.0],
            &[3.0],
        );
        let (mut adv, mut ret) = ([0.0; 5], [0.0; 5]);
        gae(&inp, &mut adv, &mut ret);
        let (mut vadv, mut vs) = ([0.0; 5], [0.0; 5]);
        vtrace(&inp, &[0.0; 5], 1.0, 1.0, &mut vadv, &mut vs);
        for t in 0..5 {
            assert!((vs[t] - ret[t]).abs() < 1e-5, "t={t}: {} vs {}", vs[t], ret[t]);
        }
        // A_t = r_t + γ v_{t+1} − V(x_t); at t=0: 1 + 0.9 * vs[1] − 0.5
        assert!((vadv[0] - (1.0 + 0.9 * vs[1] - 0.5)).abs() < 1e-5);
        // terminated t=3: r − V
        assert!((vadv[3] - (4.0 - 2.0)).abs() < 1e-6);
    }

    /// Off-policy by hand: two steps, ratios 2 (clipped to 1) and 0.5, λ = 0.5, γ = 0.9.
    #[test]
    fn truncated_importance_weights_by_hand() {
        let inp = input(&[1.0, 2.0], &[0.5, 1.0], &[0, 0], &[0, 0], &[0.0, 0.0], &[4.0]);
        let log_rhos = [2.0f32.ln(), 0.5f32.ln()];
        let (mut adv, mut vs) = ([0.0; 2], [0.0; 2]);
        vtrace(&inp, &log_rhos, 1.0, 1.0, &mut adv, &mut vs);
        // t=1: ρ = 0.5; δ = 0.5 (2 + 0.9*4 − 1) = 2.3; v1 = 1 + 2.3 = 3.3; A1 = 0.5 (2 + 3.6 − 1) = 2.3
        assert!(
            (vs[1] - 3.3).abs() < 1e-5 && (adv[1] - 2.3).abs() < 1e-5,
            "{vs:?} {adv:?}"
        );
        // t=0: ρ = min(1, 2) = 1, c = 0.5 * 1; δ = 1 + 0.9*1 − 0.5 = 1.4;
        //      v0 = 0.5 + 1.4 + 0.9*0.5*(3.3 − 1) = 2.935; A0 = 1 + 0.9*3.3 − 0.5 = 3.47
        assert!(
            (vs[0] - 2.935).abs() < 1e-5 && (adv[0] - 3.47).abs() < 1e-5,
            "{vs:?} {adv:?}"
        );
    }
}

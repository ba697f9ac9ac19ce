//! The categorical distribution over `num_actions` logits per row (a batch is `batch × num_actions`,
//! row-major), with the gradients PPO needs. Backward functions *add* to `d_logits`.

use rand::Rng;

use super::NnError;
use super::init::uniform;

/// Rows in `logits`, which must be a whole number of `num_actions`-long rows.
fn rows(logits: &[f32], num_actions: usize) -> Result<usize, NnError> {
    if num_actions == 0 {
        return Err(NnError::ZeroSize { what: "num_actions" });
    }
    if !logits.len().is_multiple_of(num_actions) {
        let expected = logits.len().next_multiple_of(num_actions);
        return Err(NnError::Len {
            what: "logits",
            expected,
            got: logits.len(),
        });
    }
    Ok(logits.len() / num_actions)
}

fn check_actions(actions: &[usize], num_actions: usize) -> Result<(), NnError> {
    match actions.iter().position(|&a| a >= num_actions) {
        Some(row) => Err(NnError::BadAction {
            row,
            action: actions[row],
            num_actions,
        }),
        None => Ok(()),
    }
}

/// `log Σ exp(z)` of one row, stable for large logits.
fn log_sum_exp(z: &[f32]) -> f32 {
    let m = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    m + z.iter().map(|&v| (v - m).exp()).sum::<f32>().ln()
}

/// Draws one action per row from `softmax(logits)`.
pub fn sample<R: Rng + ?Sized>(
    logits: &[f32],
    num_actions: usize,
    rng: &mut R,
    actions: &mut [usize],
) -> Result<(), NnError> {
    let batch = rows(logits, num_actions)?;
    NnError::check_len("actions", batch, actions.len())?;
    for (z, a) in logits.chunks_exact(num_actions).zip(actions.iter_mut()) {
        let lse = log_sum_exp(z);
        let u = uniform(rng) as f32;
        let mut cdf = 0.0;
        // Falls back to the last action if rounding (or a NaN) keeps the cdf below u.
        *a = num_actions - 1;
        for (i, &v) in z.iter().enumerate() {
            cdf += (v - lse).exp();
            if u < cdf {
                *a = i;
                break;
            }
        }
    }
    Ok(())
}

/// The most probable action of each row (the first one on ties).
pub fn argmax(logits: &[f32], num_actions: usize, actions: &mut [usize]) -> Result<(), NnError> {
    let batch = rows(logits, num_actions)?;
    NnError::check_len("actions", batch, actions.len())?;
    for (z, a) in logits.chunks_exact(num_actions).zip(actions.iter_mut()) {
        *a = z
            .iter()
            .enumerate()
            .fold(0, |best, (i, &v)| if v > z[best] { i } else { best });
    }
    Ok(())
}

/// `out[r] = log softmax(logits[r])[actions[r]]`.
pub fn log_prob(
    logits: &[f32],
    num_actions: usize,
    actions: &[usize],
    out: &mut [f32],
) -> Result<(), NnError> {
    let batch = rows(logits, num_actions)?;
    NnError::check_len("actions", batch, actions.len())?;
    NnError::check_len("log_prob output", batch, out.len())?;
    check_actions(actions, num_actions)?;
    for ((z, &a), o) in logits.chunks_exact(num_actions).zip(actions).zip(out.iter_mut()) {
        *o = z[a] - log_sum_exp(z);
    }
    Ok(())
}

/// `out[r] = -Σ p log p` of each row.
pub fn entropy(logits: &[f32], num_actions: usize, out: &mut [f32]) -> Result<(), NnError> {
    let batch = rows(logits, num_actions)?;
    NnError::check_len("entropy output", batch, out.len())?;
    for (z, o) in logits.chunks_exact(num_actions).zip(out.iter_mut()) {
        let lse = log_sum_exp(z);
        *o = -z.iter().map(|&v| (v - lse).exp() * (v - lse)).sum::<f32>();
    }
    Ok(())
}

/// `d_logits[r] += d_log_prob[r] · (onehot(actions[r]) - softmax(logits[r]))`.
pub fn log_prob_backward(
    logits: &[f32],
    num_actions: usize,
    actions: &[usize],
    d_log_prob: &[f32],
    d_logits: &mut [f32],
) -> Result<(), NnError> {
    let batch = rows(logits, num_actions)?;
    NnError::check_len("actions", batch, actions.len())?;
    NnError::check_len("d_log_prob", batch, d_log_prob.len())?;
    NnError::check_len("d_logits", logits.len(), d_logits.len())?;
    check_actions(actions, num_actions)?;
    let rows = logits
        .chunks_exact(num_actions)
        .zip(d_logits.chunks_exact_mut(num_actions));
    for (((z, dz), &a), &g) in rows.zip(actions).zip(d_log_prob) {
        let lse = log_sum_exp(z);
        for (v, d) in z.iter().zip(dz.iter_mut()) {
            *d -= g * (v - lse).exp();
        }
        dz[a] += g;
    }
    Ok(())
}

/// `d_logits[r] += d_entropy[r] · dH/dlogits`, where `dH/dz_j = -p_j (log p_j + H)`.
pub fn entropy_backward(
    logits: &[f32],
    num_actions: usize,
    d_entropy: &[f32],
    d_logits: &mut [f32],
) -> Result<(), NnError> {
    let batch = rows(logits, num_actions)?;
    NnError::check_len("d_entropy", batch, d_entropy.len())?;
    NnError::check_len("d_logits", logits.len(), d_logits.len())?;
    let rows = logits
        .chunks_exact(num_actions)
        .zip(d_logits.chunks_exact_mut(num_actions));
    for ((z, dz), &g) in rows.zip(d_entropy) {
        let lse = log_sum_exp(z);
        let h = -z.iter().map(|&v| (v - lse).exp() * (v - lse)).sum::<f32>();
        for (v, d) in z.iter().zip(dz.iter_mut()) {
            let logp = v - lse;
            *d -= g * logp.exp() * (logp + h);
        }
    }
    Ok(())
}

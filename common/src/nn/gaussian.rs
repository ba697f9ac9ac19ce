//! The diagonal Gaussian with a state-independent, learned log-std (one value per action dimension, part of
//! the flat parameter vector; see [`ActorCritic::log_std`](super::ActorCritic::log_std)). The log-std is
//! clipped to `[LOG_STD_MIN, LOG_STD_MAX]`; outside that range its gradient is zero (as `torch.clamp`).
//! Means and actions are `batch × dims`, row-major, `dims = log_std.len()`. Backward functions *add*.
//! The deterministic (evaluation) action is the mean itself.

use rand::Rng;

use super::NnError;
use super::init::normal;

pub const LOG_STD_MIN: f32 = -20.0;
pub const LOG_STD_MAX: f32 = 2.0;
const HALF_LOG_2PI: f64 = 0.918_938_533_204_672_8;

fn batch_of(mean: &[f32], log_std: &[f32]) -> Result<usize, NnError> {
    if log_std.is_empty() {
        return Err(NnError::ZeroSize {
            what: "log_std (action dims)",
        });
    }
    if !mean.len().is_multiple_of(log_std.len()) {
        let expected = mean.len().next_multiple_of(log_std.len());
        return Err(NnError::Len {
            what: "mean",
            expected,
            got: mean.len(),
        });
    }
    Ok(mean.len() / log_std.len())
}

/// The log-std actually used, and whether the gradient passes the clip.
fn clipped(raw: f32) -> (f64, bool) {
    (
        raw.clamp(LOG_STD_MIN, LOG_STD_MAX) as f64,
        (LOG_STD_MIN..=LOG_STD_MAX).contains(&raw),
    )
}

/// `actions = mean + exp(log_std) · N(0, 1)`.
pub fn sample<R: Rng + ?Sized>(
    mean: &[f32],
    log_std: &[f32],
    rng: &mut R,
    actions: &mut [f32],
) -> Result<(), NnError> {
    batch_of(mean, log_std)?;
    sample_strided(mean, log_std, 0, log_std.len(), rng, actions)
}

/// [`sample`] with a log-std of its own for every row (`batch × dims`, as `mean`): a variance network's
/// output (PPO-CMA, [`ActorCritic::variance`](super::ActorCritic::variance)).
pub fn sample_per_row<R: Rng + ?Sized>(
    mean: &[f32],
    log_std: &[f32],
    dims: usize,
    rng: &mut R,
    actions: &mut [f32],
) -> Result<(), NnError> {
    per_row(mean, log_std, dims)?;
    sample_strided(mean, log_std, dims, dims, rng, actions)
}

/// Row `r`'s log-std is `log_std[r · stride..][..dims]`: stride 0 shares one vector over the batch.
fn sample_strided<R: Rng + ?Sized>(
    mean: &[f32],
    log_std: &[f32],
    stride: usize,
    dims: usize,
    rng: &mut R,
    actions: &mut [f32],
) -> Result<(), NnError> {
    NnError::check_len("actions", mean.len(), actions.len())?;
    for (r, (mr, ar)) in mean
        .chunks_exact(dims)
        .zip(actions.chunks_exact_mut(dims))
        .enumerate()
    {
        let ls_row = &log_std[r * stride..r * stride + dims];
        for ((&m, a), &ls) in mr.iter().zip(ar.iter_mut()).zip(ls_row) {
            *a = (m as f64 + clipped(ls).0.exp() * normal(rng)) as f32;
        }
    }
    Ok(())
}

/// `out[r] = Σ_d log N(actions[r,d]; mean[r,d], exp(log_std[d]))`.
pub fn log_prob(mean: &[f32], log_std: &[f32], actions: &[f32], out: &mut [f32]) -> Result<(), NnError> {
    batch_of(mean, log_std)?;
    log_prob_strided(mean, log_std, 0, log_std.len(), actions, out)
}

/// [`log_prob`] with a log-std of its own for every row (`batch × dims`, as `mean`).
pub fn log_prob_per_row(
    mean: &[f32],
    log_std: &[f32],
    dims: usize,
    actions: &[f32],
    out: &mut [f32],
) -> Result<(), NnError> {
    per_row(mean, log_std, dims)?;
    log_prob_strided(mean, log_std, dims, dims, actions, out)
}

fn log_prob_strided(
    mean: &[f32],
    log_std: &[f32],
    stride: usize,
    dims: usize,
    actions: &[f32],
    out: &mut [f32],
) -> Result<(), NnError> {
    let batch = mean.len() / dims;
    NnError::check_len("actions", mean.len(), actions.len())?;
    NnError::check_len("log_prob output", batch, out.len())?;
    let rows = mean.chunks_exact(dims).zip(actions.chunks_exact(dims));
    for (r, ((mr, ar), o)) in rows.zip(out.iter_mut()).enumerate() {
        let ls_row = &log_std[r * stride..r * stride + dims];
        let mut s = 0.0;
        for ((&m, &a), &ls) in mr.iter().zip(ar).zip(ls_row) {
            let ls = clipped(ls).0;
            let z = (a as f64 - m as f64) * (-ls).exp();
            s += -0.5 * z * z - ls - HALF_LOG_2PI;
        }
        *o = s as f32;
    }
    Ok(())
}

/// A per-row log-std must match the means row for row.
fn per_row(mean: &[f32], log_std: &[f32], dims: usize) -> Result<(), NnError> {
    if dims == 0 {
        return Err(NnError::ZeroSize { what: "action dims" });
    }
    if !mean.len().is_multiple_of(dims) {
        let expected = mean.len().next_multiple_of(dims);
        return Err(NnError::Len {
            what: "mean",
            expected,
            got: mean.len(),
        });
    }
    NnError::check_len("per-row log_std", mean.len(), log_std.len())
}

/// Entropy of one row (the same for every row): `Σ_d (0.5 + 0.5 ln 2π + log_std[d])`.
pub fn entropy(log_std: &[f32]) -> f32 {
    log_std
        .iter()
        .map(|&ls| 0.5 + HALF_LOG_2PI + clipped(ls).0)
        .sum::<f64>() as f32
}

/// `d_mean[r,d] += g_r (a - μ)/σ²`, `d_log_std[d] += Σ_r g_r ((a - μ)²/σ² - 1)` with `g = d_log_prob`.
pub fn log_prob_backward(
    mean: &[f32],
    log_std: &[f32],
    actions: &[f32],
    d_log_prob: &[f32],
    d_mean: &mut [f32],
    d_log_std: &mut [f32],
) -> Result<(), NnError> {
    let batch = batch_of(mean, log_std)?;
    NnError::check_len("actions", mean.len(), actions.len())?;
    NnError::check_len("d_log_prob", batch, d_log_prob.len())?;
    NnError::check_len("d_mean", mean.len(), d_mean.len())?;
    NnError::check_len("d_log_std", log_std.len(), d_log_std.len())?;
    let d = log_std.len();
    let rows = mean
        .chunks_exact(d)
        .zip(actions.chunks_exact(d))
        .zip(d_mean.chunks_exact_mut(d));
    for (((mr, ar), dm), &g) in rows.zip(d_log_prob) {
        for (j, ((&m, &a), dmj)) in mr.iter().zip(ar).zip(dm.iter_mut()).enumerate() {
            let (ls, pass) = clipped(log_std[j]);
            let inv_var = (-2.0 * ls).exp();
            let diff = a as f64 - m as f64;
            *dmj += (g as f64 * diff * inv_var) as f32;
            if pass {
                d_log_std[j] += (g as f64 * (diff * diff * inv_var - 1.0)) as f32;
            }
        }
    }
    Ok(())
}

/// `d_log_std[d] += d_entropy` (inside the clip), where `d_entropy` is d(loss)/d(per-row entropy) summed
/// over the rows (e.g. `-ent_coef` for a loss `-ent_coef · mean_r H`).
pub fn entropy_backward(log_std: &[f32], d_entropy: f32, d_log_std: &mut [f32]) -> Result<(), NnError> {
    NnError::check_len("d_log_std", log_std.len(), d_log_std.len())?;
    for (d, &ls) in d_log_std.iter_mut().zip(log_std) {
        if clipped(ls).1 {
            *d += d_entropy;
        }
    }
    Ok(())
}

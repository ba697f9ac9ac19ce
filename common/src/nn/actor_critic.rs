//! PPO's actor-critic: a policy and a value function over one flat parameter vector, either sharing a trunk
//! (`trunk → policy head`, `trunk → value head`) or as two separate networks (an empty trunk).
//!
//! Parameter layout: `[trunk | policy | value | log_std | variance]`; `log_std` (one per action dimension)
//! exists only for a Gaussian policy without a variance network and starts at 0; `variance` only for one
//! with (PPO-CMA's state-dependent std, [`VarianceNet`]).

use std::ops::Range;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::fnv::Fnv1a;
use super::input::Input;
use super::{Activation, Gains, NnError, Shape, Spec, Workspace};

/// What the policy network outputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum PolicyHead {
    /// Logits of a [`categorical`](super::categorical) distribution over `actions` choices.
    Categorical { actions: usize },
    /// Means of a diagonal [`gaussian`](super::gaussian) over `dims` dimensions, with a learned log-std.
    Gaussian { dims: usize },
}

impl PolicyHead {
    /// Policy outputs per sample.
    pub fn size(&self) -> usize {
        match *self {
            PolicyHead::Categorical { actions } => actions,
            PolicyHead::Gaussian { dims } => dims,
        }
    }
    /// Floats one action takes in a rollout: a discrete index is stored as one `f32`.
    pub fn action_len(&self) -> usize {
        match *self {
            PolicyHead::Categorical { .. } => 1,
            PolicyHead::Gaussian { dims } => dims,
        }
    }
    fn log_std_len(&self) -> usize {
        match *self {
            PolicyHead::Categorical { .. } => 0,
            PolicyHead::Gaussian { dims } => dims,
        }
    }
}

/// The three specs of an actor-critic (four with a variance network) and where each sits in the flat
/// parameter vector.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ActorCritic {
    trunk: Spec,
    policy: Spec,
    value: Spec,
    head: PolicyHead,
    /// Boxed: most actor-critics have none, and the enums that hold one stay small.
    variance: Option<Box<VarianceNet>>,
}

/// A Gaussian policy's state-dependent std as a network of its own, beside the mean (the policy spec):
/// PPO-CMA (Hämäläinen et al. 2018) trains mean and variance separately. Its raw output `z` (one per
/// action dimension) is soft-clipped into each dimension's range, `log σ = lo + (hi − lo) sigmoid(z)`,
/// as the paper's code clips log σ² (a sigmoid rather than a hard clip, so no bound zeroes the
/// gradient). The actor samples with it, so it is part of the actor-critic and its weights.
#[derive(Clone, Debug, PartialEq)]
pub struct VarianceNet {
    pub spec: Spec,
    /// Per action dimension, ln(min σ) and ln(max σ): finite, min below max.
    pub log_std_min: Vec<f32>,
    pub log_std_max: Vec<f32>,
}

/// The bounds are finite ([`ActorCritic::with_variance`] checks), so equality is reflexive.
impl Eq for VarianceNet {}

impl VarianceNet {
    /// `out = lo + (hi − lo) sigmoid(z)` per row of `z` (`batch × dims`).
    pub fn log_std(&self, z: &[f32], out: &mut [f32]) {
        let d = self.log_std_min.len();
        for (i, (o, &z)) in out.iter_mut().zip(z).enumerate() {
            let (lo, hi) = (self.log_std_min[i % d], self.log_std_max[i % d]);
            *o = lo + (hi - lo) * sigmoid(z);
        }
    }

    /// d(loss)/dz from d(loss)/d(log σ) (`batch × dims` each).
    pub fn log_std_backward(&self, z: &[f32], d_log_std: &[f32], d_z: &mut [f32]) {
        let d = self.log_std_min.len();
        for (i, ((g, &z), &dl)) in d_z.iter_mut().zip(z).zip(d_log_std).enumerate() {
            let (lo, hi, s) = (self.log_std_min[i % d], self.log_std_max[i % d], sigmoid(z));
            *g = dl * (hi - lo) * s * (1.0 - s);
        }
    }

    /// The raw output whose log-std in dimension `d` is `log_std` (clamped inside the range): the
    /// output bias that starts the network at a given std.
    pub fn raw_for(&self, d: usize, log_std: f32) -> f32 {
        let (lo, hi) = (self.log_std_min[d], self.log_std_max[d]);
        let u = ((log_std - lo) / (hi - lo)).clamp(1e-6, 1.0 - 1e-6);
        (u / (1.0 - u)).ln()
    }
}

fn sigmoid(z: f32) -> f32 {
    1.0 / (1.0 + (-z).exp())
}

impl ActorCritic {
    /// A shared trunk feeding a policy head (output `head.size()`) and a value head (output 1).
    pub fn shared(
        trunk: Spec,
        policy_head: Spec,
        value_head: Spec,
        head: PolicyHead,
    ) -> Result<Self, NnError> {
        let bad = |index, reason: String| Err(NnError::BadLayer { index, reason });
        for (name, h) in [("policy head", &policy_head), ("value head", &value_head)] {
            if h.input() != trunk.output() {
                return bad(
                    0,
                    format!(
                        "{name} input {:?} differs from the trunk output {:?}",
                        h.input(),
                        trunk.output()
                    ),
                );
            }
        }
        if policy_head.output_size() != head.size() {
            let n = policy_head.output_size();
            return bad(
                policy_head.layers().len(),
                format!("policy outputs {n} values, the head needs {}", head.size()),
            );
        }
        if head.size() == 0 {
            return Err(NnError::ZeroSize {
                what: "policy actions/dims",
            });
        }
        if value_head.output_size() != 1 {
            let n = value_head.output_size();
            return bad(
                value_head.layers().len(),
                format!("value network outputs {n} values, expected 1"),
            );
        }
        Ok(ActorCritic {
            trunk,
            policy: policy_head,
            value: value_head,
            head,
            variance: None,
        })
    }

    /// This actor-critic with `variance` as its Gaussian policy's std (instead of the state-independent
    /// log-std): refused unless the policy is Gaussian, the variance network reads the observation and
    /// outputs one value per action dimension, and every bound is finite with min below max.
    pub fn with_variance(mut self, variance: VarianceNet) -> Result<Self, NnError> {
        let bad = |reason: String| {
            Err(NnError::BadLayer {
                index: variance.spec.layers().len(),
                reason,
            })
        };
        let PolicyHead::Gaussian { dims } = self.head else {
            return bad("a variance network needs a Gaussian policy".into());
        };
        if variance.spec.input() != self.trunk.input() || variance.spec.output_size() != dims {
            return bad(format!(
                "the variance network maps {:?} to {} values; the policy needs {:?} to {dims}",
                variance.spec.input(),
                variance.spec.output_size(),
                self.trunk.input()
            ));
        }
        let bounds = variance.log_std_min.iter().zip(&variance.log_std_max);
        if variance.log_std_min.len() != dims
            || variance.log_std_max.len() != dims
            || bounds
                .clone()
                .any(|(lo, hi)| !(lo.is_finite() && hi.is_finite() && lo < hi))
        {
            return bad(format!(
                "log-std bounds {:?} to {:?}: need {dims} finite pairs, min below max",
                variance.log_std_min, variance.log_std_max
            ));
        }
        self.variance = Some(Box::new(variance));
        Ok(self)
    }

    /// Separate policy and value networks over the same observation.
    pub fn separate(policy: Spec, value: Spec, head: PolicyHead) -> Result<Self, NnError> {
        let trunk = Spec::new(policy.input()).build()?;
        Self::shared(trunk, policy, value, head)
    }

    /// MLPs over `obs` features with `act` after every hidden layer: with `shared`, the hidden layers form the
    /// trunk and each head is one linear layer; otherwise policy and value each get their own hidden layers.
    pub fn mlp(
        obs: usize,
        hidden: &[usize],
        act: Activation,
        head: PolicyHead,
        shared: bool,
    ) -> Result<Self, NnError> {
        if shared {
            let mut t = Spec::new(Shape::flat(obs));
            for &h in hidden {
                t = t.linear(h).act(act);
            }
            let trunk = t.build()?;
            let feat = trunk.output();
            let p = Spec::new(feat).linear(head.size()).build()?;
            let v = Spec::new(feat).linear(1).build()?;
            Self::shared(trunk, p, v, head)
        } else {
            let p = Spec::mlp(obs, hidden, head.size(), act)?;
            let v = Spec::mlp(obs, hidden, 1, act)?;
            Self::separate(p, v, head)
        }
    }

    pub fn trunk(&self) -> &Spec {
        &self.trunk
    }
    pub fn policy(&self) -> &Spec {
        &self.policy
    }
    pub fn value(&self) -> &Spec {
        &self.value
    }
    pub fn head(&self) -> PolicyHead {
        self.head
    }
    /// The variance network, when the policy's std depends on the state.
    pub fn variance(&self) -> Option<&VarianceNet> {
        self.variance.as_deref()
    }
    /// Whether policy and value share a trunk.
    pub fn is_shared(&self) -> bool {
        !self.trunk.layers().is_empty()
    }
    /// Values per observation.
    pub fn obs_size(&self) -> usize {
        self.trunk.input_size()
    }

    pub fn trunk_params(&self) -> Range<usize> {
        0..self.trunk.num_params()
    }
    pub fn policy_params(&self) -> Range<usize> {
        let s = self.trunk_params().end;
        s..s + self.policy.num_params()
    }
    pub fn value_params(&self) -> Range<usize> {
        let s = self.policy_params().end;
        s..s + self.value.num_params()
    }
    pub fn log_std_params(&self) -> Range<usize> {
        let s = self.value_params().end;
        match self.variance {
            Some(_) => s..s,
            None => s..s + self.head.log_std_len(),
        }
    }
    pub fn variance_params(&self) -> Range<usize> {
        let s = self.log_std_params().end;
        s..s + self.variance.as_ref().map_or(0, |v| v.spec.num_params())
    }
    pub fn num_params(&self) -> usize {
        self.variance_params().end
    }

    /// The network as one line: `actor-critic obs 4: trunk 4x1x1 [] policy 4x1x1 [linear 64, …] value …
    /// head Categorical { actions: 2 }` (see [`Spec::describe`]).
    pub fn describe(&self) -> String {
        let variance = match &self.variance {
            Some(v) => format!(
                " variance {} log-std {:?} to {:?}",
                v.spec.describe(),
                v.log_std_min,
                v.log_std_max
            ),
            None => String::new(),
        };
        format!(
            "actor-critic obs {}: trunk {} policy {} value {} head {:?}{variance}",
            self.obs_size(),
            self.trunk.describe(),
            self.policy.describe(),
            self.value.describe(),
            self.head
        )
    }

    /// A stable 64-bit hash of the trunk, both heads and the policy head's kind and action size (see
    /// [`Spec::spec_hash`]); never 0.
    pub fn spec_hash(&self) -> u64 {
        let h = Fnv1a::new().bytes(b"actor-critic");
        let h = self
            .value
            .hash_into(self.policy.hash_into(self.trunk.hash_into(h)));
        let h = match self.head {
            PolicyHead::Categorical { actions } => h.u64(1).usize(actions),
            PolicyHead::Gaussian { dims } => h.u64(2).usize(dims),
        };
        let h = match &self.variance {
            Some(v) => {
                let h = v.spec.hash_into(h.bytes(b"variance"));
                let bounds = v.log_std_min.iter().chain(&v.log_std_max);
                bounds.fold(h, |h, x| h.u64(x.to_bits() as u64))
            }
            None => h,
        };
        h.finish()
    }

    /// The Gaussian log-std (before clipping) inside `params`; empty for a categorical policy.
    pub fn log_std<'a>(&self, params: &'a [f32]) -> &'a [f32] {
        &params[self.log_std_params()]
    }

    /// Fresh parameters: orthogonal with gain sqrt(2) in hidden layers, 0.01 on the policy (and variance)
    /// output, 1 on the value output; zero biases and log-std. Deterministic given `seed`.
    pub fn init(&self, seed: u64) -> Vec<f32> {
        let mut p = vec![0.0; self.num_params()];
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.trunk
            .init_with(&mut rng, Gains::HIDDEN, &mut p[self.trunk_params()]);
        self.policy
            .init_with(&mut rng, Gains::POLICY, &mut p[self.policy_params()]);
        self.value
            .init_with(&mut rng, Gains::VALUE, &mut p[self.value_params()]);
        if let Some(v) = &self.variance {
            v.spec
                .init_with(&mut rng, Gains::POLICY, &mut p[self.variance_params()]);
        }
        p
    }
}

/// The buffers of an [`ActorCritic`]'s forward and backward passes.
#[derive(Clone, Debug)]
pub struct ActorCriticWorkspace {
    trunk: Workspace,
    policy: Workspace,
    value: Workspace,
    variance: Option<Workspace>,
    d_feat: Vec<f32>,
}

impl ActorCriticWorkspace {
    pub fn new(ac: &ActorCritic) -> Self {
        ActorCriticWorkspace {
            trunk: Workspace::new(&ac.trunk),
            policy: Workspace::new(&ac.policy),
            value: Workspace::new(&ac.value),
            variance: ac.variance.as_ref().map(|v| Workspace::new(&v.spec)),
            d_feat: Vec::new(),
        }
    }

    /// The variance network's log-stds of `batch` observations into `out` (`batch × dims`): what a
    /// Gaussian policy with a [`VarianceNet`] samples with. Refused for an actor-critic without one.
    pub fn log_std_rows(
        &mut self,
        ac: &ActorCritic,
        params: &[f32],
        obs: &[f32],
        batch: usize,
        out: &mut [f32],
    ) -> Result<(), NnError> {
        NnError::check_len("params", ac.num_params(), params.len())?;
        let (Some(v), Some(ws)) = (&ac.variance, &mut self.variance) else {
            return Err(NnError::ZeroSize {
                what: "variance network",
            });
        };
        let z = ws.forward(&v.spec, &params[ac.variance_params()], obs, batch)?;
        NnError::check_len("log-std rows", z.len(), out.len())?;
        v.log_std(z, out);
        Ok(())
    }

    /// Runs `batch` observations (`batch × obs_size`) and returns `(policy outputs, values)`: logits or means
    /// `batch × head.size()`, and `batch` values.
    pub fn forward(
        &mut self,
        ac: &ActorCritic,
        params: &[f32],
        obs: &[f32],
        batch: usize,
    ) -> Result<(&[f32], &[f32]), NnError> {
        self.forward_input(ac, params, Input::F32(obs), batch)
    }

    /// [`forward`](Self::forward) on `u8` pixel observations, read as `x / 255` while the first layer
    /// packs them (see [`Workspace::forward_u8`]).
    pub fn forward_u8(
        &mut self,
        ac: &ActorCritic,
        params: &[f32],
        obs: &[u8],
        batch: usize,
    ) -> Result<(&[f32], &[f32]), NnError> {
        self.forward_input(ac, params, Input::U8(obs), batch)
    }

    fn forward_input(
        &mut self,
        ac: &ActorCritic,
        params: &[f32],
        obs: Input<'_>,
        batch: usize,
    ) -> Result<(&[f32], &[f32]), NnError> {
        NnError::check_len("params", ac.num_params(), params.len())?;
        // The trunk's features may stay feature-major (batch along the vector lanes) for the heads, which
        // then run on them without a transpose (see `Workspace::forward_input`).
        let heads_in = if ac.is_shared() {
            let tp = &params[ac.trunk_params()];
            match self.trunk.forward_input(&ac.trunk, tp, obs, batch, true)? {
                (feat, true) => Input::F32FeatureMajor(feat),
                (feat, false) => Input::F32(feat),
            }
        } else {
            obs
        };
        let pp = &params[ac.policy_params()];
        let (p, _) = self
            .policy
            .forward_input(&ac.policy, pp, heads_in, batch, false)?;
        let vp = &params[ac.value_params()];
        let (v, _) = self.value.forward_input(&ac.value, vp, heads_in, batch, false)?;
        Ok((p, v))
    }

    /// Adds the gradient of the loss to `grads` given d(loss)/d(policy outputs) (`batch × head.size()`) and
    /// d(loss)/d(values) (`batch`) for the last forward pass. The log-std's gradient is not touched here:
    /// [`gaussian::log_prob_backward`](super::gaussian::log_prob_backward) and
    /// [`gaussian::entropy_backward`](super::gaussian::entropy_backward) add it into
    /// `&mut grads[ac.log_std_params()]`.
    pub fn backward(
        &mut self,
        ac: &ActorCritic,
        params: &[f32],
        d_policy: &[f32],
        d_value: &[f32],
        grads: &mut [f32],
    ) -> Result<(), NnError> {
        NnError::check_len("params", ac.num_params(), params.len())?;
        NnError::check_len("grads", ac.num_params(), grads.len())?;
        let (pp, vp) = (&params[ac.policy_params()], &params[ac.value_params()]);
        let (gt, rest) = grads.split_at_mut(ac.policy_params().start);
        let (gp, rest) = rest.split_at_mut(ac.policy.num_params());
        let gv = &mut rest[..ac.value.num_params()];
        if !ac.is_shared() {
            self.policy.backward(&ac.policy, pp, d_policy, gp)?;
            return self.value.backward(&ac.value, vp, d_value, gv);
        }
        // The heads read the trunk's features in place on the feature-major path; their backward
        // passes need a copy.
        let (feat, _) = self.trunk.last_output();
        self.policy.restore_input(feat);
        self.value.restore_input(feat);
        let dp = self.policy.backward_input(&ac.policy, pp, d_policy, gp)?;
        self.d_feat.clear();
        self.d_feat.extend_from_slice(dp);
        let dv = self.value.backward_input(&ac.value, vp, d_value, gv)?;
        self.d_feat.iter_mut().zip(dv).for_each(|(a, b)| *a += b);
        self.trunk
            .backward(&ac.trunk, &params[ac.trunk_params()], &self.d_feat, gt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_hash_is_stable_and_tells_actor_critics_of_one_size_apart() {
        let net = |act, shared| {
            ActorCritic::mlp(4, &[64, 64], act, PolicyHead::Categorical { actions: 2 }, shared).unwrap()
        };
        let tanh = net(Activation::Tanh, false);
        assert_eq!(tanh.spec_hash(), net(Activation::Tanh, false).spec_hash());
        assert_ne!(tanh.spec_hash(), 0);
        let relu = net(Activation::Relu, false);
        assert_eq!(relu.num_params(), tanh.num_params());
        assert_ne!(relu.spec_hash(), tanh.spec_hash());
        assert_ne!(net(Activation::Tanh, true).spec_hash(), tanh.spec_hash());
        // The policy alone is not the actor-critic.
        assert_ne!(tanh.policy().spec_hash(), tanh.spec_hash());
        // Same layers, another head kind.
        let p = Spec::mlp(4, &[8], 2, Activation::Tanh).unwrap();
        let v = Spec::mlp(4, &[8], 1, Activation::Tanh).unwrap();
        let cat = ActorCritic::separate(p.clone(), v.clone(), PolicyHead::Categorical { actions: 2 });
        let gauss = ActorCritic::separate(p, v, PolicyHead::Gaussian { dims: 2 });
        assert_ne!(cat.unwrap().spec_hash(), gauss.unwrap().spec_hash());
        assert_eq!(
            tanh.describe(),
            "actor-critic obs 4: trunk 4x1x1 [] policy 4x1x1 [linear 64, tanh, linear 64, tanh, linear 2] \
             value 4x1x1 [linear 64, tanh, linear 64, tanh, linear 1] head Categorical { actions: 2 }"
        );
    }
}

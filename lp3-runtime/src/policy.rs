//! The policy π(a|s,ε) over a validated model.

use crate::error::{ActError, PreferenceError, SelfTestError};
use crate::kernels;
use crate::preference::{Preference, PreferenceSelector};
use lp3_model_format::{
    decode, ClipRule, FormatError, GaussianHead, Layer, LinearView, Model, PreferenceEncoding, Weights,
};

/// A policy ready to evaluate: a model that passed validation, plus the sizes derived from it.
///
/// Holds the model by value; the model borrows the file's bytes (flash, a static, a buffer), so
/// building a `Policy` copies no weight.
#[derive(Debug, Clone)]
pub struct Policy<'a> {
    model: Model<'a>,
    widest: usize,
    obs_dim: usize,
    action_dim: usize,
}

impl<'a> Policy<'a> {
    /// Decodes and validates a model file in place.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, FormatError> {
        Self::new(decode(bytes)?)
    }

    /// Wraps a model, validating it first (a [`Model`] can be built by hand).
    pub fn new(model: Model<'a>) -> Result<Self, FormatError> {
        lp3_model_format::validate(&model)?;
        let obs_dim = model.observation.dim as usize;
        let mut widest = obs_dim + model.preference.inputs.len();
        for layer in model.network.layers.iter() {
            if let Some(linear) = layer.linear() {
                widest = widest.max(linear.output as usize);
            }
        }
        let action_dim = model.action.dim as usize;
        Ok(Policy {
            model,
            widest,
            obs_dim,
            action_dim,
        })
    }

    /// The validated model.
    pub fn model(&self) -> &Model<'a> {
        &self.model
    }

    /// Whether the learned p(ε) was certified before export: true only when every
    /// distribution's probability sits on support points whose policy met its constraints by
    /// the trainer's margin ([`lp3_model_format::Certification::Held`]). False for a failed check, and for
    /// a policy that was never checked; [`Policy::certification`] tells these apart.
    pub fn certified(&self) -> bool {
        self.model.certification.certified()
    }

    /// What the trainer's certification found (version-4 files; `NotChecked` for earlier ones).
    pub fn certification(&self) -> lp3_model_format::Certification {
        self.model.certification
    }

    /// Number of observation values `act` takes.
    pub fn observation_dim(&self) -> usize {
        self.obs_dim
    }

    /// Number of action values `act` writes.
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// Number of objectives (the length of every ε).
    pub fn objective_count(&self) -> usize {
        self.model.objectives.len()
    }

    /// `f32` values of scratch space every evaluation needs: twice the widest layer.
    pub fn scratch_len(&self) -> usize {
        2 * self.widest
    }

    /// Validates a direct preference ε (see [`Preference::new`]).
    pub fn preference(&self, eps: &[f32]) -> Result<Preference, PreferenceError> {
        Preference::new(&self.model, eps)
    }

    /// A selector over the learned p(ε), every distribution at its median.
    pub fn selector(&self) -> PreferenceSelector<'_, 'a> {
        PreferenceSelector::new(&self.model)
    }

    /// The deterministic action: the Gaussian mean, made to lie within the action bounds by the
    /// model's clip rule. On success every value of `out` is finite and within bounds; on error
    /// `out` is left untouched.
    pub fn act(
        &self,
        obs: &[f32],
        preference: &Preference,
        scratch: &mut [f32],
        out: &mut [f32],
    ) -> Result<(), ActError> {
        self.act_from(obs.iter().copied(), obs.len(), preference, scratch, out)
    }

    /// Mean and standard deviation of π(·|s,ε), unclipped, for stochastic use.
    pub fn gaussian(
        &self,
        obs: &[f32],
        preference: &Preference,
        scratch: &mut [f32],
        mean: &mut [f32],
        std: &mut [f32],
    ) -> Result<(), ActError> {
        self.check_output(mean.len())?;
        self.check_output(std.len())?;
        let raw = self.forward(obs.iter().copied(), obs.len(), preference, scratch)?;
        let (means, rest) = raw.split_at_checked(self.action_dim).unwrap_or((&[], &[]));
        mean.copy_from_slice_checked(means);
        match self.model.head {
            GaussianHead::FixedLogStd { log_std } => {
                for (s, l) in std.iter_mut().zip(log_std.iter()) {
                    *s = libm::expf(l);
                }
            }
            GaussianHead::StateDependentScale {
                init_scale,
                min_scale,
            } => {
                let unit = init_scale / kernels::softplus(0.0);
                for (s, &x) in std.iter_mut().zip(rest.iter()) {
                    *s = kernels::softplus(x) * unit + min_scale;
                }
            }
        }
        Ok(())
    }

    fn check_output(&self, found: usize) -> Result<(), ActError> {
        if found != self.action_dim {
            return Err(ActError::OutputLength {
                expected: self.action_dim,
                found,
            });
        }
        Ok(())
    }

    pub(crate) fn act_from(
        &self,
        obs: impl Iterator<Item = f32>,
        obs_len: usize,
        preference: &Preference,
        scratch: &mut [f32],
        out: &mut [f32],
    ) -> Result<(), ActError> {
        self.check_output(out.len())?;
        let raw = self.forward(obs, obs_len, preference, scratch)?;
        let means = raw.get(..self.action_dim).unwrap_or(&[]);
        if let Some(index) = means.iter().position(|m| m.is_nan()) {
            return Err(ActError::NonFiniteNetworkOutput { index });
        }
        let action = &self.model.action;
        let bounds = action.low.iter().zip(action.high.iter());
        for ((o, &m), (low, high)) in out.iter_mut().zip(means.iter()).zip(bounds) {
            let m = match action.clip {
                ClipRule::Clamp => m,
                ClipRule::TanhRescale => low + ((libm::tanhf(m) + 1.0) * 0.5) * (high - low),
            };
            *o = if m < low {
                low
            } else if m > high {
                high
            } else {
                m
            };
        }
        Ok(())
    }

    /// Runs the network and returns its raw outputs (a view into `scratch`).
    fn forward<'s>(
        &self,
        obs: impl Iterator<Item = f32>,
        obs_len: usize,
        preference: &Preference,
        scratch: &'s mut [f32],
    ) -> Result<&'s [f32], ActError> {
        if obs_len != self.obs_dim {
            return Err(ActError::ObservationLength {
                expected: self.obs_dim,
                found: obs_len,
            });
        }
        let eps = preference.values();
        if eps.len() != self.objective_count() {
            return Err(ActError::PreferenceLength {
                expected: self.objective_count(),
                found: eps.len(),
            });
        }
        let needed = self.scratch_len();
        if scratch.len() < needed {
            return Err(ActError::ScratchTooSmall {
                needed,
                found: scratch.len(),
            });
        }
        let (mut a, mut b) = scratch
            .split_at_mut_checked(self.widest)
            .unwrap_or((&mut [], &mut []));
        // Input features: normalized observation, then encoded preference inputs.
        let spec = &self.model.observation;
        let (features, prefs) = a.split_at_mut_checked(self.obs_dim).unwrap_or((&mut [], &mut []));
        let norm = spec.offset.iter().zip(spec.scale.iter());
        for (index, ((slot, o), (offset, scale))) in features.iter_mut().zip(obs).zip(norm).enumerate() {
            if !o.is_finite() {
                return Err(ActError::NonFiniteObservation { index });
            }
            *slot = (o - offset) * scale;
        }
        for (slot, input) in prefs.iter_mut().zip(self.model.preference.inputs.iter()) {
            let e = eps.get(input.objective as usize).copied().unwrap_or(0.0);
            let g = match input.encoding {
                PreferenceEncoding::Linear => e,
                PreferenceEncoding::Log => libm::logf(e),
            };
            *slot = (g - input.offset) * input.scale;
        }
        let mut width = self.obs_dim + self.model.preference.inputs.len();
        for layer in self.model.network.layers.iter() {
            match *layer {
                Layer::Linear { .. } | Layer::LinearF16 { .. } => {
                    let Some(linear) = layer.linear() else { continue };
                    width = linear_layer(&mut a, &mut b, width, linear);
                }
                Layer::LayerNorm {
                    epsilon,
                    scale,
                    offset,
                    ..
                } => kernels::layer_norm(a.get_mut(..width).unwrap_or(&mut []), epsilon, scale, offset),
                Layer::Tanh => kernels::tanh(a.get_mut(..width).unwrap_or(&mut [])),
                Layer::Elu => kernels::elu(a.get_mut(..width).unwrap_or(&mut [])),
                Layer::Relu => kernels::relu(a.get_mut(..width).unwrap_or(&mut [])),
            }
        }
        Ok(a.get(..width).unwrap_or(&[]))
    }

    /// Evaluates every golden case stored in the file and compares the action bits.
    ///
    /// Returns the number of cases checked, or the first failure. `scratch` must hold
    /// [`scratch_len`](Self::scratch_len) values and `out` one value per action dimension.
    pub fn self_test(&self, scratch: &mut [f32], out: &mut [f32]) -> Result<usize, SelfTestError> {
        let k = self.objective_count();
        let record = self.obs_dim + k + self.action_dim;
        let golden = self.model.golden;
        let mut checked = 0;
        for (case, row) in golden.cases.rows(record).take(golden.count as usize).enumerate() {
            let mut values = row.iter();
            let obs = values.by_ref().take(self.obs_dim);
            let preference = Preference::from_iter(&self.model, row.iter().skip(self.obs_dim).take(k), k)
                .map_err(|error| SelfTestError::Preference { case, error })?;
            self.act_from(obs, self.obs_dim, &preference, scratch, out)
                .map_err(|error| SelfTestError::Act { case, error })?;
            let expected = row.iter().skip(self.obs_dim + k).map(f32::to_bits);
            for (index, (e, o)) in expected.zip(out.iter()).enumerate() {
                if e != o.to_bits() {
                    return Err(SelfTestError::Mismatch {
                        case,
                        index,
                        expected: e,
                        found: o.to_bits(),
                    });
                }
            }
            checked += 1;
        }
        Ok(checked)
    }
}

/// `copy_from_slice` without its length-mismatch panic: copies the common prefix.
trait CopyChecked {
    fn copy_from_slice_checked(&mut self, src: &[f32]);
}

impl CopyChecked for [f32] {
    fn copy_from_slice_checked(&mut self, src: &[f32]) {
        for (d, s) in self.iter_mut().zip(src.iter()) {
            *d = *s;
        }
    }
}

/// Evaluates `linear` on `a[..width]` into `b`, then swaps the halves so that `a` holds its
/// output; returns the output width.
///
/// Each arm slices for itself, so the compiler sends the layer's tag straight to its kernel:
/// slicing first and then branching on the precision cost 2 to 5 instructions a layer on the
/// Cortex-M4F, and 8 bytes of stack.
#[inline(always)]
fn linear_layer<'s>(
    a: &mut &'s mut [f32],
    b: &mut &'s mut [f32],
    width: usize,
    linear: LinearView<'_>,
) -> usize {
    let out = linear.output as usize;
    match linear.weights {
        Weights::F32(w) => kernels::linear(head(a, width), w, linear.bias, head_mut(b, out)),
        Weights::F16(w) => kernels::linear_f16(head(a, width), w, linear.bias, head_mut(b, out)),
    }
    core::mem::swap(a, b);
    out
}

fn head(v: &[f32], n: usize) -> &[f32] {
    v.get(..n).unwrap_or(&[])
}

fn head_mut(v: &mut [f32], n: usize) -> &mut [f32] {
    v.get_mut(..n).unwrap_or(&mut [])
}

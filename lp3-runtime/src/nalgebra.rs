//! nalgebra vectors at the runtime's edge (feature `nalgebra`, `no_std` like the rest).
//!
//! [`SizedPolicy`] fixes the observation and action sizes in the type (`SVector<f32, O>` in,
//! `SVector<f32, A>` out) and checks them against the file once, when it is made, so a control
//! loop written against nalgebra types cannot pass a vector of the wrong length. Each call
//! goes through the slice API ([`Policy::act`], [`Policy::gaussian`]) on the vectors' storage,
//! so the bits are the slice API's.
//!
//! ```
//! use lp3_runtime::nalgebra::SizedPolicy;
//! use lp3_runtime::Policy;
//! use nalgebra::SVector;
//!
//! /// One control step of a 5-observation, 1-action policy (a cartpole), at the 90th
//! /// percentile of each learned p(ε).
//! fn step(policy: &Policy<'_>, obs: &SVector<f32, 5>) -> Option<SVector<f32, 1>> {
//!     let sized = SizedPolicy::<5, 1>::new(policy).ok()?; // checked once; keep it around
//!     let mut selector = policy.selector();
//!     for d in &policy.model().preference.distributions {
//!         selector.set_percentile(d.objective as usize, 0.9).ok()?;
//!     }
//!     let mut scratch = [0.0f32; 1024]; // >= policy.scratch_len()
//!     sized.act(obs, selector.preference(), &mut scratch).ok()
//! }
//! # let _ = step;
//! ```

use crate::{ActError, Policy, Preference};
use nalgebra::SVector;

/// The sizes a [`SizedPolicy`] was asked for do not match the file's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SizeMismatch {
    /// (the type's observation size, the file's).
    pub observation: (usize, usize),
    /// (the type's action size, the file's).
    pub action: (usize, usize),
}

impl core::fmt::Display for SizeMismatch {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "the policy takes {} observation values and gives {} action values; the vectors hold {} and {}",
            self.observation.1, self.action.1, self.observation.0, self.action.0
        )
    }
}

/// A [`Policy`] evaluated on `SVector<f32, O>` observations into `SVector<f32, A>` actions.
#[derive(Debug, Clone, Copy)]
pub struct SizedPolicy<'p, 'a, const O: usize, const A: usize> {
    policy: &'p Policy<'a>,
}

impl<'p, 'a, const O: usize, const A: usize> SizedPolicy<'p, 'a, O, A> {
    /// `policy` with its sizes checked against `O` and `A`.
    pub fn new(policy: &'p Policy<'a>) -> Result<Self, SizeMismatch> {
        if policy.observation_dim() != O || policy.action_dim() != A {
            return Err(SizeMismatch {
                observation: (O, policy.observation_dim()),
                action: (A, policy.action_dim()),
            });
        }
        Ok(SizedPolicy { policy })
    }

    /// The policy underneath.
    pub fn policy(&self) -> &'p Policy<'a> {
        self.policy
    }

    /// The deterministic action ([`Policy::act`]).
    pub fn act(
        &self,
        obs: &SVector<f32, O>,
        preference: &Preference,
        scratch: &mut [f32],
    ) -> Result<SVector<f32, A>, ActError> {
        let mut out = SVector::<f32, A>::zeros();
        self.policy
            .act(obs.as_slice(), preference, scratch, out.as_mut_slice())?;
        Ok(out)
    }

    /// The Gaussian's mean and standard deviation, unclipped ([`Policy::gaussian`]).
    pub fn gaussian(
        &self,
        obs: &SVector<f32, O>,
        preference: &Preference,
        scratch: &mut [f32],
    ) -> Result<(SVector<f32, A>, SVector<f32, A>), ActError> {
        let (mut mean, mut std) = (SVector::<f32, A>::zeros(), SVector::<f32, A>::zeros());
        self.policy.gaussian(
            obs.as_slice(),
            preference,
            scratch,
            mean.as_mut_slice(),
            std.as_mut_slice(),
        )?;
        Ok((mean, std))
    }
}

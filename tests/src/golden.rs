//! Golden cases: inputs chosen to stress the arithmetic, and their actions computed by
//! `lp3-runtime` so that any target can prove it reproduces the host bit for bit.

use crate::reference::OwnedModel;
use crate::rng::SplitMix64;
use lp3_runtime::Policy;

/// One golden input.
#[derive(Debug, Clone, PartialEq)]
pub struct Case {
    /// Observation.
    pub obs: Vec<f32>,
    /// Full preference ε.
    pub eps: Vec<f32>,
}

/// `count` inputs cycling through six kinds: zeros, ordinary values, large magnitudes (up to
/// 1e6), subnormals, actions pushed to just inside a bound (by bisection on the observation's
/// scale), and mixtures of all of these. Preferences are support points or values between them.
pub fn stress_cases(owned: &OwnedModel, count: usize, seed: u64) -> Vec<Case> {
    let bytes = owned.encode();
    let policy = Policy::from_bytes(&bytes).expect("valid model");
    let mut rng = SplitMix64::new(seed);
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut out = vec![0.0; policy.action_dim()];
    let n = policy.observation_dim();
    let mut cases = Vec::with_capacity(count);
    let mut attempt = 0usize;
    while cases.len() < count {
        attempt += 1;
        let kind = attempt % 6;
        let eps = preference(&policy, &mut rng);
        let obs: Vec<f32> = match kind {
            0 => vec![0.0; n],
            1 => (0..n).map(|_| rng.uniform(-3.0, 3.0)).collect(),
            2 => (0..n)
                .map(|_| rng.uniform(-1.0, 1.0) * 10f32.powi(rng.below(7) as i32))
                .collect(),
            3 => (0..n)
                .map(|_| {
                    let bits = 1 + (rng.next_u64() % 0x007f_ffff) as u32;
                    let v = f32::from_bits(bits);
                    if rng.below(2) == 0 {
                        v
                    } else {
                        -v
                    }
                })
                .collect(),
            4 => near_bound(&policy, &eps, &mut rng, &mut scratch, &mut out),
            _ => (0..n)
                .map(|_| match rng.below(4) {
                    0 => 0.0,
                    1 => f32::from_bits(1 + rng.below(1000) as u32),
                    2 => rng.uniform(-1e4, 1e4),
                    _ => rng.uniform(-1.0, 1.0),
                })
                .collect(),
        };
        let pref = policy
            .preference(&eps)
            .expect("generated preferences are in range");
        if policy.act(&obs, &pref, &mut scratch, &mut out).is_ok() {
            cases.push(Case { obs, eps });
        }
    }
    cases
}

fn preference(policy: &Policy<'_>, rng: &mut SplitMix64) -> Vec<f32> {
    let model = policy.model();
    let mut eps: Vec<f32> = model.preference.base.iter().collect();
    for d in model.preference.distributions.iter() {
        let support: Vec<f32> = d.support.iter().collect();
        let i = rng.below(support.len());
        let value = if rng.below(2) == 0 || i + 1 == support.len() {
            support[i]
        } else {
            support[i] + rng.unit() * (support[i + 1] - support[i])
        };
        eps[d.objective as usize] = value;
    }
    eps
}

/// An observation along a random direction whose first action lies just inside its upper (or
/// lower) bound: bisection on the scale between an unclipped and a clipped point.
fn near_bound(
    policy: &Policy<'_>,
    eps: &[f32],
    rng: &mut SplitMix64,
    scratch: &mut [f32],
    out: &mut [f32],
) -> Vec<f32> {
    let dir: Vec<f32> = (0..policy.observation_dim())
        .map(|_| rng.uniform(-1.0, 1.0))
        .collect();
    let pref = policy.preference(eps).expect("in range");
    let high = policy.model().action.high.get(0).unwrap_or(1.0);
    let low = policy.model().action.low.get(0).unwrap_or(-1.0);
    let mut first = |t: f32| -> f32 {
        let obs: Vec<f32> = dir.iter().map(|d| d * t).collect();
        match policy.act(&obs, &pref, scratch, out) {
            Ok(()) => out[0],
            Err(_) => f32::NAN,
        }
    };
    let at_bound = |a: f32| a >= high || a <= low;
    let (mut lo, mut hi) = (0.0f32, 64.0f32);
    if at_bound(first(lo)) || !at_bound(first(hi)) {
        return dir;
    }
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if at_bound(first(mid)) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    dir.iter().map(|d| d * lo).collect()
}

/// Computes each case's action with `lp3-runtime` and stores the records in `owned`.
pub fn attach_golden(owned: &mut OwnedModel, cases: &[Case]) {
    owned.golden.clear();
    owned.golden_count = 0;
    let bytes = owned.encode();
    let policy = Policy::from_bytes(&bytes).expect("valid model");
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut out = vec![0.0; policy.action_dim()];
    let mut records = Vec::new();
    for case in cases {
        let pref = policy.preference(&case.eps).expect("golden preference in range");
        policy
            .act(&case.obs, &pref, &mut scratch, &mut out)
            .expect("golden cases are evaluable");
        for v in case.obs.iter().chain(case.eps.iter()).chain(out.iter()) {
            records.extend_from_slice(&v.to_le_bytes());
        }
    }
    owned.golden = records;
    owned.golden_count = cases.len() as u32;
}

/// A reference model of `shape` with `cases` golden cases, encoded.
pub fn reference_file(shape: crate::reference::Shape, seed: u64, cases: usize) -> Vec<u8> {
    let owned = crate::reference::reference_model(shape, seed);
    with_golden(owned, cases, seed)
}

/// [`reference_file`] with binary16 weights (the same draws, rounded), golden cases computed on
/// the rounded model.
pub fn reference_file_f16(shape: crate::reference::Shape, seed: u64, cases: usize) -> Vec<u8> {
    let owned = crate::reference::reference_model(shape, seed).with_f16_weights();
    with_golden(owned, cases, seed)
}

fn with_golden(mut owned: OwnedModel, cases: usize, seed: u64) -> Vec<u8> {
    let inputs = stress_cases(&owned, cases, seed.wrapping_add(1));
    attach_golden(&mut owned, &inputs);
    owned.encode()
}

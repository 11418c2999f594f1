//! `lp3_runtime::nalgebra::SizedPolicy` (feature `nalgebra`): sizes checked once against the
//! file, and the slice API's bits for actions and Gaussians on the three reference shapes.

use lp3_runtime::nalgebra::{SizeMismatch, SizedPolicy};
use lp3_runtime::Policy;
use lp3_tests::golden::reference_file;
use lp3_tests::reference::Shape;
use nalgebra::SVector;

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Actions and Gaussians through `SizedPolicy<O, A>` equal the slice API's, bit for bit, on 32
/// observations at three percentiles of every learned p(ε).
fn agrees<const O: usize, const A: usize>(shape: Shape) {
    let file = reference_file(shape, 11, 1);
    let policy = Policy::from_bytes(&file).unwrap();
    let sized = SizedPolicy::<O, A>::new(&policy).unwrap();
    let mut scratch = vec![0.0; policy.scratch_len()];
    for q in [0.1f32, 0.5, 0.9] {
        let mut selector = policy.selector();
        for d in &policy.model().preference.distributions {
            selector.set_percentile(d.objective as usize, q).unwrap();
        }
        let pref = selector.preference();
        for case in 0..32 {
            let obs = SVector::<f32, O>::from_fn(|i, _| ((case * 7 + i * 3) % 17) as f32 / 4.0 - 2.0);
            let mut action = vec![0.0; A];
            policy
                .act(obs.as_slice(), pref, &mut scratch, &mut action)
                .unwrap();
            let via = sized.act(&obs, pref, &mut scratch).unwrap();
            assert_eq!(bits(via.as_slice()), bits(&action), "{shape:?} q {q} case {case}");
            let (mut mean, mut std) = (vec![0.0; A], vec![0.0; A]);
            policy
                .gaussian(obs.as_slice(), pref, &mut scratch, &mut mean, &mut std)
                .unwrap();
            let (m, s) = sized.gaussian(&obs, pref, &mut scratch).unwrap();
            assert_eq!(bits(m.as_slice()), bits(&mean), "{shape:?} mean");
            assert_eq!(bits(s.as_slice()), bits(&std), "{shape:?} std");
        }
    }
}

#[test]
fn sized_policies_give_the_slice_apis_bits_on_every_reference_shape() {
    agrees::<2, 2>(Shape::Tiny);
    agrees::<5, 1>(Shape::Cartpole);
    agrees::<67, 21>(Shape::Humanoid);
}

#[test]
fn wrong_sizes_are_refused_when_the_sized_policy_is_made() {
    let file = reference_file(Shape::Cartpole, 11, 1);
    let policy = Policy::from_bytes(&file).unwrap();
    let err = SizedPolicy::<4, 1>::new(&policy).unwrap_err();
    assert_eq!(
        err,
        SizeMismatch {
            observation: (4, 5),
            action: (1, 1)
        }
    );
    assert_eq!(
        err.to_string(),
        "the policy takes 5 observation values and gives 1 action values; the vectors hold 4 and 1"
    );
    assert!(SizedPolicy::<5, 2>::new(&policy).is_err());
}

#[test]
fn a_non_finite_observation_is_refused_as_by_the_slice_api() {
    let file = reference_file(Shape::Tiny, 11, 1);
    let policy = Policy::from_bytes(&file).unwrap();
    let sized = SizedPolicy::<2, 2>::new(&policy).unwrap();
    let mut scratch = vec![0.0; policy.scratch_len()];
    let obs = SVector::<f32, 2>::new(0.5, f32::NAN);
    let pref = *policy.selector().preference();
    let slice = policy
        .act(obs.as_slice(), &pref, &mut scratch, &mut [0.0; 2])
        .unwrap_err();
    assert_eq!(sized.act(&obs, &pref, &mut scratch).unwrap_err(), slice);
}

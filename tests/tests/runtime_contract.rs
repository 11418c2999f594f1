//! The runtime's contract on the reference models: input errors, preference rules, bounds,
//! and the format's validation rules and byte layout.

use lp3_model_format::{
    decode, encode, ClipRule, FormatError, Layer, PreferenceDistribution, Role, DATA_ALIGN, FORMAT_VERSION,
    MAGIC,
};
use lp3_runtime::{percentile_point, ActError, Policy, PreferenceError};
use lp3_tests::golden::reference_file;
use lp3_tests::reference::{reference_model, Shape, SUPPORT};

#[test]
fn encoding_is_deterministic_and_round_trips() {
    let a = reference_file(Shape::Cartpole, 5, 8);
    let b = reference_file(Shape::Cartpole, 5, 8);
    assert_eq!(a, b, "same seed must give the same bytes");
    let model = decode(&a).unwrap();
    assert_eq!(encode(&model).unwrap(), a);
    assert_ne!(reference_file(Shape::Cartpole, 6, 8), a);
}

#[test]
fn header_and_data_section_layout() {
    // f32 weights are written as version 2 (readable by version-2 readers), binary16 weights
    // as version 3; version 4 (FORMAT_VERSION) only with a certification record
    // (`certification_record.rs`).
    assert_eq!(FORMAT_VERSION, 4);
    for (file, version) in [
        (reference_file(Shape::Tiny, 1, 2), 2),
        (lp3_tests::golden::reference_file_f16(Shape::Tiny, 1, 2), 3),
    ] {
        assert_eq!(file[0..4], MAGIC);
        assert_eq!(u16::from_le_bytes([file[4], file[5]]), version);
        assert_eq!(u16::from_le_bytes([file[6], file[7]]), 0);
        let body_len = u32::from_le_bytes(file[8..12].try_into().unwrap()) as usize;
        assert!(12 + body_len < file.len());
        let mut model = decode(&file).unwrap();
        model
            .for_each_array_mut(|field, array| {
                let at = array.as_bytes().as_ptr() as usize - file.as_ptr() as usize;
                assert_eq!(at % DATA_ALIGN, 0, "{field} starts at {at}");
                assert!(at >= 12 + body_len);
                Ok::<(), ()>(())
            })
            .unwrap();
    }
}

#[test]
fn act_refuses_bad_inputs_with_typed_errors() {
    let file = reference_file(Shape::Tiny, 1, 0);
    let policy = Policy::from_bytes(&file).unwrap();
    let pref = *policy.selector().preference();
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut out = [7.0f32; 2];
    assert_eq!(
        policy.act(&[0.0; 3], &pref, &mut scratch, &mut out),
        Err(ActError::ObservationLength {
            expected: 2,
            found: 3
        })
    );
    assert_eq!(
        policy.act(&[0.0, f32::NAN], &pref, &mut scratch, &mut out),
        Err(ActError::NonFiniteObservation { index: 1 })
    );
    assert_eq!(
        policy.act(&[f32::NEG_INFINITY, 0.0], &pref, &mut scratch, &mut out),
        Err(ActError::NonFiniteObservation { index: 0 })
    );
    assert_eq!(
        policy.act(&[0.0; 2], &pref, &mut scratch[..3], &mut out),
        Err(ActError::ScratchTooSmall { needed: 32, found: 3 })
    );
    assert_eq!(
        policy.act(&[0.0; 2], &pref, &mut scratch, &mut out[..1]),
        Err(ActError::OutputLength {
            expected: 2,
            found: 1
        })
    );
    assert_eq!(out, [7.0; 2], "nothing is written on error");
    let other = reference_file(Shape::Humanoid, 1, 0);
    let other = Policy::from_bytes(&other).unwrap();
    let foreign = *other.selector().preference();
    assert_eq!(
        policy.act(&[0.0; 2], &foreign, &mut scratch, &mut out),
        Err(ActError::PreferenceLength {
            expected: 2,
            found: 4
        })
    );
}

#[test]
fn actions_are_finite_and_within_bounds_for_extreme_observations() {
    let file = reference_file(Shape::Cartpole, 2, 0);
    let policy = Policy::from_bytes(&file).unwrap();
    let pref = *policy.selector().preference();
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut out = [0.0f32; 1];
    let mut refused = 0;
    for magnitude in [0.0f32, 1e-40, 1.0, 1e3, 1e10, 1e20, 1e30, f32::MAX] {
        for sign in [1.0f32, -1.0] {
            let obs = [sign * magnitude, magnitude, -magnitude, 0.5 * magnitude, 0.0];
            match policy.act(&obs, &pref, &mut scratch, &mut out) {
                Ok(()) => assert!(out[0].is_finite() && (-1.0..=1.0).contains(&out[0]), "{out:?}"),
                Err(ActError::NonFiniteNetworkOutput { .. }) => refused += 1,
                Err(e) => panic!("unexpected {e:?}"),
            }
        }
    }
    // Overflow to NaN needs the largest magnitudes; ordinary ones must all evaluate.
    assert!(refused <= 4, "{refused} refusals");
}

#[test]
fn tanh_rescale_keeps_actions_inside_the_bounds() {
    let owned = reference_model(Shape::Tiny, 4);
    let mut model = owned.model();
    model.action.clip = ClipRule::TanhRescale;
    let policy = Policy::new(model).unwrap();
    let pref = *policy.selector().preference();
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut out = [0.0f32; 2];
    policy.act(&[3.0, -2.0], &pref, &mut scratch, &mut out).unwrap();
    assert!(out.iter().all(|a| (-1.0..=1.0).contains(a)));
    let mut mean = [0.0f32; 2];
    let mut std = [0.0f32; 2];
    policy
        .gaussian(&[3.0, -2.0], &pref, &mut scratch, &mut mean, &mut std)
        .unwrap();
    assert_eq!(
        out[0],
        (-1.0 + (libm_tanh(mean[0]) + 1.0) * 0.5 * 2.0).clamp(-1.0, 1.0)
    );
    // exp(log_std) with log_std = -0.5 (libm's expf, within an ulp of std's).
    assert!(std.iter().all(|s| (s - (-0.5f32).exp()).abs() < 1e-7), "{std:?}");
}

/// tanh as the runtime computes it (libm's tanhf).
fn libm_tanh(x: f32) -> f32 {
    let mut v = [x];
    lp3_runtime::kernels::tanh(&mut v);
    v[0]
}

#[test]
fn direct_preferences_are_checked_against_the_learned_support() {
    let file = reference_file(Shape::Tiny, 1, 0);
    let policy = Policy::from_bytes(&file).unwrap();
    assert!(policy.preference(&[0.1, 0.05]).is_ok());
    assert_eq!(
        policy.preference(&[0.1]),
        Err(PreferenceError::Length {
            expected: 2,
            found: 1
        })
    );
    assert_eq!(
        policy.preference(&[0.1, 0.5]),
        Err(PreferenceError::OutOfSupport {
            objective: 1,
            value: 0.5,
            min: SUPPORT[0],
            max: SUPPORT[7]
        })
    );
    assert_eq!(
        policy.preference(&[0.1, f32::NAN]),
        Err(PreferenceError::NonFinite { objective: 1 })
    );
    // Objective 0 has no distribution but is log-encoded: it must be positive.
    assert_eq!(
        policy.preference(&[0.0, 0.05]),
        Err(PreferenceError::NotPositive { objective: 0 })
    );
}

#[test]
fn percentiles_follow_the_documented_rule() {
    let support: Vec<u8> = [1.0f32, 2.0, 3.0, 4.0]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let probs: Vec<u8> = [0.0f32, 0.25, 0.25, 0.5]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let d = PreferenceDistribution {
        objective: 1,
        support: lp3_model_format::F32s::from_le_bytes(&support),
        probabilities: lp3_model_format::F32s::from_le_bytes(&probs),
    };
    let cases = [
        (0.0, 2.0),
        (0.25, 2.0),
        (0.26, 3.0),
        (0.5, 3.0),
        (0.51, 4.0),
        (1.0, 4.0),
    ];
    for (q, expected) in cases {
        assert_eq!(percentile_point(&d, q), expected, "q = {q}");
    }
}

#[test]
fn the_selector_moves_one_objective_and_names_bad_requests() {
    let file = reference_file(Shape::Humanoid, 1, 0);
    let policy = Policy::from_bytes(&file).unwrap();
    let model = policy.model();
    let mut selector = policy.selector();
    let median: Vec<f32> = selector.preference().values().to_vec();
    assert_eq!(
        median[0], 0.1,
        "objectives without a distribution keep their base value"
    );
    selector.set_percentile(2, 0.0).unwrap();
    assert_eq!(selector.preference().values()[2], SUPPORT[0]);
    assert_eq!(selector.preference().values()[1], median[1]);
    selector.set_percentile_by_name("upright", 1.0).unwrap();
    assert_eq!(selector.preference().values()[3], SUPPORT[7]);
    assert_eq!(
        selector.set_percentile(1, 1.5),
        Err(PreferenceError::BadPercentile { objective: 1 })
    );
    assert_eq!(
        selector.set_percentile(1, f32::NAN),
        Err(PreferenceError::BadPercentile { objective: 1 })
    );
    assert_eq!(
        selector.set_percentile(0, 0.5),
        Err(PreferenceError::NoDistribution { objective: 0 })
    );
    assert_eq!(
        selector.set_percentile_by_name("nope", 0.5),
        Err(PreferenceError::UnknownObjective)
    );
    assert!(matches!(model.objectives[0].role, Role::Task));
}

#[test]
fn validation_names_what_is_wrong() {
    let owned = reference_model(Shape::Tiny, 1);
    let check = |edit: &dyn Fn(&mut lp3_model_format::Model<'_>), expected: FormatError| {
        let mut m = owned.model();
        edit(&mut m);
        assert_eq!(encode(&m), Err(expected));
        assert_eq!(Policy::new(m).err(), Some(expected));
    };
    check(
        &|m| {
            if let Layer::Linear { input, .. } = &mut m.network.layers[2] {
                *input = 15;
            }
        },
        FormatError::LayerDimMismatch {
            layer: 2,
            expected: 16,
            found: 15,
        },
    );
    check(
        &|m| m.action.dim = 3,
        FormatError::LengthMismatch {
            field: lp3_model_format::Field::LogStd,
            expected: 3,
            found: 2,
        },
    );
    check(
        &|m| m.objectives[0].role = m.objectives[1].role.clone(),
        FormatError::NoTaskObjective,
    );
    check(
        &|m| {
            let d = m.preference.distributions[0];
            m.preference.distributions.push(d).unwrap();
        },
        FormatError::DuplicateObjective { index: 1 },
    );
    check(
        &|m| m.preference.distributions[0].probabilities = m.preference.distributions[0].support,
        FormatError::BadDistribution { objective: 1 },
    );
    check(&|m| m.network.layers.clear(), FormatError::EmptyNetwork);
    check(
        &|m| {
            m.network.layers.pop();
        },
        FormatError::HeadDimMismatch {
            expected: 2,
            found: 16,
        },
    );
    check(
        &|m| std::mem::swap(&mut m.action.low, &mut m.action.high),
        FormatError::BadActionBounds { index: 0 },
    );
}

/// The oldest file every reader must read (`lp3-model-format/tests/data/version-1.lp3`, written
/// before format version 2) is not only decoded: the runtime evaluates it and reproduces all of
/// its golden actions bit for bit, and its dial reads as never certified.
#[test]
fn the_version_1_file_evaluates_to_its_golden_actions() {
    let bytes = include_bytes!("../../lp3-model-format/tests/data/version-1.lp3");
    let policy = Policy::from_bytes(bytes).unwrap();
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut out = vec![0.0; policy.action_dim()];
    assert_eq!(policy.self_test(&mut scratch, &mut out).unwrap(), 16);
    assert_eq!(
        policy.certification(),
        lp3_model_format::Certification::NotChecked
    );
}

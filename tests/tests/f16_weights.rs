//! Binary16 weights (format version 3): what the file records, what older versions refuse, and
//! that evaluation is exactly `Linear` on the widened weights.
//! (The cross-target tests check the same files bit for bit on every build and target.)

use lp3_model_format::{decode, f32_bytes, half, FormatError, Layer, CRC, CRC_LEN};
use lp3_runtime::Policy;
use lp3_tests::golden::{attach_golden, reference_file_f16, stress_cases};
use lp3_tests::reference::{reference_model, OwnedLayer, OwnedModel, Shape};

fn repair_crc(bytes: &mut [u8]) {
    let n = bytes.len() - CRC_LEN;
    let crc = CRC.checksum(&bytes[..n]);
    bytes[n..].copy_from_slice(&crc.to_le_bytes());
}

fn actions(bytes: &[u8], model_for_inputs: &OwnedModel) -> Vec<u32> {
    let policy = Policy::from_bytes(bytes).unwrap();
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut out = vec![0.0; policy.action_dim()];
    let mut bits = Vec::new();
    for case in stress_cases(model_for_inputs, 64, 3) {
        let pref = policy.preference(&case.eps).unwrap();
        policy.act(&case.obs, &pref, &mut scratch, &mut out).unwrap();
        bits.extend(out.iter().map(|v| v.to_bits()));
    }
    bits
}

#[test]
fn f16_files_are_version_3_and_f32_files_stay_version_2() {
    for shape in Shape::ALL {
        let f32_file = reference_model(shape, 1).encode();
        let f16_file = reference_model(shape, 1).with_f16_weights().encode();
        assert_eq!(u16::from_le_bytes([f32_file[4], f32_file[5]]), 2);
        assert_eq!(u16::from_le_bytes([f16_file[4], f16_file[5]]), 3);
        let model = decode(&f16_file).unwrap();
        assert!(model.has_f16_weights());
        assert!(model
            .network
            .layers
            .iter()
            .all(|l| !matches!(l, Layer::Linear { .. })));
        // Weights take two bytes instead of four.
        let weight_bytes = |bytes: &[u8]| -> usize {
            decode(bytes)
                .unwrap()
                .network
                .layers
                .iter()
                .map(|l| match l {
                    Layer::Linear { weights, .. } => weights.as_bytes().len(),
                    Layer::LinearF16 { weights, .. } => weights.as_bytes().len(),
                    _ => 0,
                })
                .sum()
        };
        assert_eq!(weight_bytes(&f16_file) * 2, weight_bytes(&f32_file), "{shape:?}");
    }
}

#[test]
fn a_file_older_than_version_3_may_not_hold_f16_weights() {
    let mut bytes = reference_file_f16(Shape::Tiny, 4, 2);
    bytes[4..6].copy_from_slice(&2u16.to_le_bytes());
    repair_crc(&mut bytes);
    assert_eq!(
        decode(&bytes).unwrap_err(),
        FormatError::LayerNeedsNewerVersion {
            layer: 0,
            version: 2,
            needs: 3
        }
    );
}

/// The f16 model acts bit for bit like the f32 model whose weights are the widened halves.
#[test]
fn evaluation_is_linear_on_the_widened_weights() {
    for shape in Shape::ALL {
        let half_model = reference_model(shape, 9).with_f16_weights();
        let mut widened = reference_model(shape, 9);
        for (layer, half_layer) in widened.layers.iter_mut().zip(&half_model.layers) {
            if let (OwnedLayer::Linear(_, _, w, _), OwnedLayer::LinearF16(_, _, h, _)) = (layer, half_layer) {
                let values: Vec<f32> = h
                    .chunks_exact(2)
                    .map(|c| half::f16_to_f32(u16::from_le_bytes([c[0], c[1]])))
                    .collect();
                *w = f32_bytes(&values);
            }
        }
        assert_eq!(
            actions(&half_model.encode(), &widened),
            actions(&widened.encode(), &widened),
            "{shape:?}"
        );
    }
}

/// A weight array with an odd number of halves (a byte length that is not a multiple of 4) is
/// valid; its golden cases hold.
#[test]
fn an_odd_number_of_f16_weights_is_valid() {
    let mut owned = reference_model(Shape::Tiny, 5);
    // ... -> linear 16x3 -> tanh -> linear 3x1: three weights in the last layer.
    let last = owned.layers.len() - 1;
    owned.layers.truncate(last);
    owned.layers.push(OwnedLayer::Linear(
        16,
        3,
        f32_bytes(&[0.01; 48]),
        f32_bytes(&[0.0; 3]),
    ));
    owned.layers.push(OwnedLayer::Tanh);
    owned.layers.push(OwnedLayer::Linear(
        3,
        1,
        f32_bytes(&[0.5, -0.25, 0.125]),
        f32_bytes(&[0.1]),
    ));
    owned.action_dim = 1;
    owned.low = f32_bytes(&[-1.0]);
    owned.high = f32_bytes(&[1.0]);
    owned.log_std = f32_bytes(&[-0.5]);
    let mut owned = owned.with_f16_weights();
    let cases = stress_cases(&owned, 8, 1);
    attach_golden(&mut owned, &cases);
    let bytes = owned.encode();
    let model = decode(&bytes).unwrap();
    let Layer::LinearF16 { weights, .. } = model.network.layers[model.network.layers.len() - 1] else {
        panic!("the last layer has f16 weights");
    };
    assert_eq!(weights.as_bytes().len(), 6);
    assert_eq!(weights.iter().collect::<Vec<_>>(), [0.5, -0.25, 0.125]);
    let policy = Policy::from_bytes(&bytes).unwrap();
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut out = [0.0];
    assert_eq!(policy.self_test(&mut scratch, &mut out), Ok(8));
}

#[test]
fn non_finite_f16_weights_are_refused() {
    for (bits, what) in [(0x7e00u16, "NaN"), (0x7c00, "+inf"), (0xfc00, "-inf")] {
        let mut owned = reference_model(Shape::Tiny, 6).with_f16_weights();
        if let OwnedLayer::LinearF16(_, _, w, _) = &mut owned.layers[0] {
            w[6..8].copy_from_slice(&bits.to_le_bytes());
        }
        assert_eq!(
            lp3_model_format::encode(&owned.model()),
            Err(FormatError::NonFiniteWeight { layer: 0, index: 3 }),
            "{what}"
        );
    }
}

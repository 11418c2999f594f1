//! Bad input: every single-bit flip and every truncation of a model file is refused, and random
//! mutations (with and without a repaired CRC, so the parser itself is reached) never panic.

use lp3_model_format::{decode, FormatError, CRC, CRC_LEN};
use lp3_tests::golden::reference_file;
use lp3_tests::reference::Shape;
use proptest::prelude::*;

fn tiny() -> Vec<u8> {
    reference_file(Shape::Tiny, 3, 4)
}

/// Recomputes the CRC trailer so a mutated file gets past the checksum.
fn repair_crc(bytes: &mut [u8]) {
    if bytes.len() < CRC_LEN {
        return;
    }
    let n = bytes.len() - CRC_LEN;
    let crc = CRC.checksum(&bytes[..n]);
    bytes[n..].copy_from_slice(&crc.to_le_bytes());
}

#[test]
fn the_reference_file_decodes() {
    assert!(decode(&tiny()).is_ok());
}

#[test]
fn every_single_bit_flip_is_rejected() {
    let file = tiny();
    let mut flipped = file.clone();
    for byte in 0..file.len() {
        for bit in 0..8 {
            flipped[byte] ^= 1 << bit;
            assert!(
                decode(&flipped).is_err(),
                "flip of bit {bit} in byte {byte} was accepted"
            );
            flipped[byte] ^= 1 << bit;
        }
    }
}

#[test]
fn every_truncation_is_rejected() {
    let file = tiny();
    for len in 0..file.len() {
        let err = decode(&file[..len]).expect_err("a truncated file was accepted");
        if len < 16 {
            assert_eq!(err, FormatError::Truncated { len });
        }
    }
}

#[test]
fn header_errors_are_named_before_the_body_is_read() {
    let file = tiny();
    let mut bad = file.clone();
    bad[0] = b'X';
    assert!(matches!(decode(&bad), Err(FormatError::BadMagic { found }) if found == *b"XP3M"));
    let mut bad = file.clone();
    bad[4] = 5;
    assert_eq!(
        decode(&bad),
        Err(FormatError::UnsupportedVersion {
            found: 5,
            supported: 4
        })
    );
    let mut bad = file.clone();
    let last = bad.len() - 1;
    bad[last] ^= 0xff;
    assert!(matches!(decode(&bad), Err(FormatError::BadCrc { .. })));
    let mut bad = file.clone();
    bad[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
    repair_crc(&mut bad);
    assert_eq!(
        decode(&bad),
        Err(FormatError::BadBodyLength {
            body_len: u32::MAX as usize
        })
    );
}

#[test]
fn a_non_finite_weight_is_named_with_its_layer_and_index() {
    let mut owned = lp3_tests::reference::reference_model(Shape::Tiny, 3);
    let file = owned.encode();
    // Find the first linear layer's weights in the file and poison weight 5 with NaN.
    let model = decode(&file).unwrap();
    let lp3_model_format::Layer::Linear { weights, .. } = model.network.layers[0] else {
        panic!("tiny starts with a linear layer")
    };
    let start = weights.as_bytes().as_ptr() as usize - file.as_ptr() as usize;
    let mut bad = file.clone();
    bad[start + 20..start + 24].copy_from_slice(&f32::NAN.to_le_bytes());
    repair_crc(&mut bad);
    assert_eq!(
        decode(&bad),
        Err(FormatError::NonFiniteWeight { layer: 0, index: 5 })
    );
    // And encoding refuses such a model too.
    if let lp3_tests::reference::OwnedLayer::Linear(_, _, w, _) = &mut owned.layers[0] {
        w[20..24].copy_from_slice(&f32::INFINITY.to_le_bytes());
    }
    assert_eq!(
        lp3_model_format::encode(&owned.model()),
        Err(FormatError::NonFiniteWeight { layer: 0, index: 5 })
    );
}

/// The CRC-repaired mutations really reach the parser and the validator: over a fixed sample
/// they produce several distinct errors, and some edits (to names, say) still decode.
#[test]
fn crc_repaired_mutations_reach_every_phase() {
    let file = tiny();
    let mut rng = lp3_tests::rng::SplitMix64::new(11);
    let mut kinds = std::collections::BTreeSet::new();
    let mut accepted = 0;
    for _ in 0..20_000 {
        let mut m = file.clone();
        let at = 12 + rng.below(160);
        m[at] = rng.next_u64() as u8;
        repair_crc(&mut m);
        match decode(&m) {
            Ok(_) => accepted += 1,
            Err(e) => {
                kinds.insert(format!("{e:?}").split([' ', '{', '(']).next().unwrap().to_owned());
            }
        };
    }
    assert!(kinds.len() >= 5, "only {kinds:?}");
    assert!(
        kinds.contains("BadBody") && kinds.contains("ArrayOutOfBounds"),
        "{kinds:?}"
    );
    assert!(accepted > 0);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 100_000, failure_persistence: None, .. ProptestConfig::default() })]

    /// Random byte edits anywhere, the CRC left as is: refused or accepted, never a panic.
    #[test]
    fn random_mutations_never_panic(edits in prop::collection::vec((any::<usize>(), any::<u8>()), 1..8)) {
        let mut file = TINY.with(|t| t.clone());
        for (at, value) in edits {
            let n = file.len();
            file[at % n] = value;
        }
        let _ = decode(&file);
    }

    /// Random edits with the CRC repaired, so the postcard body and validation see them; also
    /// random truncation and extension. Whatever decodes must also be evaluable.
    #[test]
    fn crc_repaired_mutations_never_panic(
        edits in prop::collection::vec((any::<usize>(), any::<u8>()), 1..6),
        resize in -64i64..64,
    ) {
        let mut file = TINY.with(|t| t.clone());
        let body_end = file.len() - CRC_LEN;
        for (at, value) in edits {
            // Bias edits toward the postcard body (after the 12-byte header, before the data).
            let at = 12 + at % 160.min(body_end - 12);
            file[at] = value;
        }
        let new_len = (file.len() as i64 + resize).max(0) as usize;
        file.resize(new_len, 0);
        repair_crc(&mut file);
        let decoded = lp3_runtime::Policy::from_bytes(&file);
        if let Ok(policy) = &decoded {
            let mut scratch = vec![0.0; policy.scratch_len()];
            let mut out = vec![0.0; policy.action_dim()];
            let _ = policy.self_test(&mut scratch, &mut out);
            let obs = vec![0.5; policy.observation_dim()];
            let selector = policy.selector();
            if policy.act(&obs, selector.preference(), &mut scratch, &mut out).is_ok() {
                let action = &policy.model().action;
                for ((a, lo), hi) in out.iter().zip(action.low.iter()).zip(action.high.iter()) {
                    prop_assert!(a.is_finite() && *a >= lo && *a <= hi);
                }
            }
        }
    }
}

thread_local! {
    static TINY: Vec<u8> = tiny();
}

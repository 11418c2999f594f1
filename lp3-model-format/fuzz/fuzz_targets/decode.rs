//! Decoder fuzz target: any bytes, raw and with the CRC trailer repaired (so the fuzzer gets
//! past the checksum into the postcard body and validation). Whatever decodes must evaluate
//! without panicking and give finite, in-bounds actions.
#![no_main]

use libfuzzer_sys::fuzz_target;
use lp3_model_format::{CRC, CRC_LEN};
use lp3_runtime::Policy;

fn exercise(bytes: &[u8]) {
    let Ok(policy) = Policy::from_bytes(bytes) else {
        return;
    };
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut out = vec![0.0; policy.action_dim()];
    let _ = policy.self_test(&mut scratch, &mut out);
    let obs = vec![0.25; policy.observation_dim()];
    if policy
        .act(&obs, policy.selector().preference(), &mut scratch, &mut out)
        .is_ok()
    {
        let a = &policy.model().action;
        for ((v, lo), hi) in out.iter().zip(a.low.iter()).zip(a.high.iter()) {
            assert!(v.is_finite() && *v >= lo && *v <= hi);
        }
    }
}

fuzz_target!(|data: &[u8]| {
    exercise(data);
    if data.len() >= CRC_LEN {
        let mut repaired = data.to_vec();
        let n = repaired.len() - CRC_LEN;
        let crc = CRC.checksum(&repaired[..n]);
        repaired[n..].copy_from_slice(&crc.to_le_bytes());
        exercise(&repaired);
    }
});

//! # lp3-pil
//!
//! The frames of a processor-in-the-loop (PIL) link: the plant runs on the host, the controller
//! (lp3-runtime on a microcontroller) on the other end of a serial line, one exchange per
//! control step.
//!
//! - the host sends [`ToController`]: an observation, or a command that moves the preference
//!   dial (the percentile of each learned p(ε));
//! - the controller answers every observation with [`ToHost`]: the action, whether it is the
//!   policy's or the safe action held after a fault, the dial, the fault counts and the
//!   instructions the evaluation took.
//!
//! On the wire a frame is its postcard encoding followed by a CRC-32 (iSCSI polynomial) of
//! those bytes, all COBS-encoded and ended by one zero byte. COBS leaves no zero inside a frame,
//! so a receiver that lost bytes resynchronizes at the next zero; the CRC catches corrupted
//! bytes. [`encode`] and [`decode`] are the only ways in and out, and neither allocates:
//! `no_std`, for the firmware and the host alike.
#![no_std]
#![forbid(unsafe_code)]

use crc::{Crc, CRC_32_ISCSI};
use heapless::Vec;
use postcard::ser_flavors::{crc::CrcModifier, Cobs, Slice};
use serde::{Deserialize, Serialize};

/// The most observation values a frame carries (humanoid's 67 fit).
pub const MAX_OBSERVATION: usize = 96;
/// The most action values a frame carries (humanoid's 21 fit).
pub const MAX_ACTION: usize = 32;
/// A buffer of this many bytes holds any encoded frame, delimiter included.
pub const MAX_FRAME: usize = 512;

const CRC32: Crc<u32> = Crc::<u32>::new(&CRC_32_ISCSI);

/// Where the host places the model for the controller before it starts (the top MiB of the
/// MPS2 boards' code memory, which the firmware image leaves free): a 16-byte [`image_header`],
/// then the model file from `MODEL_ADDR + MODEL_OFFSET`.
pub const MODEL_ADDR: u32 = 0x0030_0000;
/// Offset of the model file from [`MODEL_ADDR`] (16-byte aligned).
pub const MODEL_OFFSET: u32 = 16;
/// The largest model file the region holds, bytes.
pub const MODEL_MAX: usize = 0x0010_0000 - MODEL_OFFSET as usize;

/// The header before the model: its length and the controller's deadline for an observation
/// (ms of the controller's clock), each a `u32` little-endian, then 8 reserved zero bytes.
pub fn image_header(model_len: u32, deadline_ms: u32) -> [u8; MODEL_OFFSET as usize] {
    let mut header = [0u8; MODEL_OFFSET as usize];
    header[..4].copy_from_slice(&model_len.to_le_bytes());
    header[4..8].copy_from_slice(&deadline_ms.to_le_bytes());
    header
}

/// Host → controller.
// Boxing the observation would need a heap; the controller has none, and one frame at a time
// on its stack is what it can afford.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ToController {
    /// The observation of control step `step`; the controller answers with that step's action.
    Observation {
        step: u32,
        values: Vec<f32, MAX_OBSERVATION>,
    },
    /// Evaluate from now on at this percentile (in [0, 1]) of each learned p(ε); the next
    /// action frame acknowledges it.
    Dial { percentile: f32 },
}

/// Faults the controller has counted since boot.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Faults {
    /// Frames that failed their COBS decoding, CRC or body.
    pub corrupt: u32,
    /// Control ticks that passed without an observation frame.
    pub missing: u32,
    /// Observation frames for another step than the one expected (late or repeated).
    pub out_of_order: u32,
}

/// Controller → host: the answer to one observation frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ToHost {
    /// The step of the observation this answers.
    pub step: u32,
    /// The action to apply.
    pub action: Vec<f32, MAX_ACTION>,
    /// `true`: the action is the documented safe action, held because of a fault, not the
    /// policy's.
    pub held: bool,
    /// The dial's percentile in force for this action.
    pub percentile: f32,
    /// What became of a [`ToController::Dial`] command received since the previous answer.
    pub dial: DialState,
    /// The controller's fault counts.
    pub faults: Faults,
    /// Instructions of this step's policy evaluation (0 for a held action).
    pub instructions: u32,
}

/// The acknowledgement of a dial command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum DialState {
    /// No dial command since the previous answer.
    Unchanged,
    /// The percentile took effect for this answer.
    Applied,
    /// The command was refused (the model has no learned p(ε), or the percentile is outside
    /// [0, 1]); the previous percentile stays.
    Refused,
}

/// Why a frame could not be encoded or decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameError {
    /// The buffer is too small for the encoded frame.
    TooLong,
    /// The bytes are not a COBS frame.
    Framing,
    /// The frame is shorter than its CRC, or its CRC does not match its bytes.
    Crc,
    /// The CRC matched but the bytes are not a frame of the expected type.
    Body,
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            FrameError::TooLong => "the frame does not fit its buffer",
            FrameError::Framing => "the bytes are not a COBS frame",
            FrameError::Crc => "the frame's CRC does not match its bytes",
            FrameError::Body => "the frame's bytes are not a frame of the expected type",
        })
    }
}

/// Encodes `frame` into `buf`: postcard, CRC-32, COBS, then the zero delimiter. Returns the
/// number of bytes written.
pub fn encode<T: Serialize>(frame: &T, buf: &mut [u8]) -> Result<usize, FrameError> {
    let cobs = Cobs::try_new(Slice::new(buf)).map_err(|_| FrameError::TooLong)?;
    let flavor = CrcModifier::new(cobs, CRC32.digest());
    postcard::serialize_with_flavor(frame, flavor)
        .map(|written: &mut [u8]| written.len())
        .map_err(|_| FrameError::TooLong)
}

/// Decodes one frame from `bytes`, its COBS-encoded bytes with or without the zero delimiter
/// (decoded in place: `bytes` is overwritten).
pub fn decode<'a, T: Deserialize<'a>>(bytes: &'a mut [u8]) -> Result<T, FrameError> {
    let end = bytes.iter().position(|b| *b == 0).unwrap_or(bytes.len());
    let len = cobs::decode_in_place(&mut bytes[..end]).map_err(|_| FrameError::Framing)?;
    let body = &bytes[..len];
    if body.len() < 4 {
        return Err(FrameError::Crc);
    }
    let (payload, crc) = body.split_at(body.len() - 4);
    let expected = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
    if CRC32.checksum(payload) != expected {
        return Err(FrameError::Crc);
    }
    postcard::from_bytes(payload).map_err(|_| FrameError::Body)
}

/// Gathers the bytes of a serial stream into frames: [`Receiver::push`] each byte as it
/// arrives; at a zero byte it returns the frame's bytes, ready for [`decode`]. A frame longer
/// than the buffer is dropped whole (its bytes up to the next zero are discarded) and reported
/// as [`FrameError::TooLong`].
#[derive(Debug)]
pub struct Receiver {
    buf: [u8; MAX_FRAME],
    len: usize,
    overflowed: bool,
}

impl Default for Receiver {
    fn default() -> Self {
        Receiver {
            buf: [0; MAX_FRAME],
            len: 0,
            overflowed: false,
        }
    }
}

impl Receiver {
    /// Takes one byte; at a frame's end, returns its bytes (an empty frame, two zeros in a row,
    /// is skipped).
    pub fn push(&mut self, byte: u8) -> Option<Result<&mut [u8], FrameError>> {
        if byte != 0 {
            if self.len < MAX_FRAME {
                self.buf[self.len] = byte;
                self.len += 1;
            } else {
                self.overflowed = true;
            }
            return None;
        }
        let (len, overflowed) = (self.len, self.overflowed);
        self.len = 0;
        self.overflowed = false;
        if overflowed {
            return Some(Err(FrameError::TooLong));
        }
        (len > 0).then(|| Ok(&mut self.buf[..len]))
    }

    /// Forgets a partly received frame.
    pub fn reset(&mut self) {
        self.len = 0;
        self.overflowed = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn observation(step: u32, n: usize) -> ToController {
        ToController::Observation {
            step,
            values: (0..n).map(|i| i as f32 * 0.25 - 1.0).collect(),
        }
    }

    fn action() -> ToHost {
        ToHost {
            step: 7,
            action: [0.5f32, -0.25].into_iter().collect(),
            held: false,
            percentile: 0.9,
            dial: DialState::Applied,
            faults: Faults {
                corrupt: 1,
                missing: 2,
                out_of_order: 3,
            },
            instructions: 123_456,
        }
    }

    #[test]
    fn frames_round_trip_and_end_in_their_only_zero() {
        let mut buf = [0u8; MAX_FRAME];
        for frame in [
            observation(3, 5),
            observation(u32::MAX, MAX_OBSERVATION),
            ToController::Dial { percentile: 0.1 },
        ] {
            let n = encode(&frame, &mut buf).unwrap();
            assert_eq!(buf[n - 1], 0, "the delimiter ends the frame");
            assert!(!buf[..n - 1].contains(&0), "COBS leaves no zero inside");
            assert_eq!(decode::<ToController>(&mut buf[..n]).unwrap(), frame);
        }
        let n = encode(&action(), &mut buf).unwrap();
        assert_eq!(decode::<ToHost>(&mut buf[..n]).unwrap(), action());
    }

    #[test]
    fn the_largest_frame_fits_the_buffer() {
        let mut buf = [0u8; MAX_FRAME];
        let values: Vec<f32, MAX_OBSERVATION> = (0..MAX_OBSERVATION).map(|_| f32::MIN).collect();
        let frame = ToController::Observation {
            step: u32::MAX,
            values,
        };
        assert!(encode(&frame, &mut buf).is_ok());
        let mut small = [0u8; 16];
        assert_eq!(encode(&frame, &mut small), Err(FrameError::TooLong));
    }

    #[test]
    fn every_single_byte_corruption_is_refused() {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(&observation(9, 5), &mut buf).unwrap();
        for at in 0..n - 1 {
            for flip in [0x01u8, 0x80, 0xff] {
                let mut bad = buf;
                bad[at] ^= flip;
                let result = decode::<ToController>(&mut bad[..n]);
                assert!(result.is_err(), "byte {at} ^ {flip:#x} passed as {result:?}");
            }
        }
    }

    #[test]
    fn a_truncated_frame_is_refused() {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(&observation(9, 5), &mut buf).unwrap();
        for len in 0..n - 1 {
            let mut part = buf;
            assert!(
                decode::<ToController>(&mut part[..len]).is_err(),
                "{len} of {n} bytes"
            );
        }
    }

    #[test]
    fn the_receiver_splits_a_stream_and_resynchronizes_after_garbage() {
        let mut wire = [0u8; 3 * MAX_FRAME];
        let mut at = 0;
        for b in [0x13u8, 0x37, 0x00] {
            wire[at] = b; // a garbage frame: not a valid frame, refused by decode
            at += 1;
        }
        at += encode(&observation(1, 5), &mut wire[at..]).unwrap();
        at += encode(&ToController::Dial { percentile: 0.5 }, &mut wire[at..]).unwrap();
        let mut rx = Receiver::default();
        let mut decoded = [None, None, None];
        let mut count = 0;
        for b in &wire[..at] {
            if let Some(frame) = rx.push(*b) {
                decoded[count] = Some(frame.and_then(decode::<ToController>));
                count += 1;
            }
        }
        assert_eq!(count, 3);
        assert!(decoded[0].as_ref().unwrap().is_err());
        assert_eq!(decoded[1].clone().unwrap(), Ok(observation(1, 5)));
        assert_eq!(
            decoded[2].clone().unwrap(),
            Ok(ToController::Dial { percentile: 0.5 })
        );
    }

    #[test]
    fn an_overlong_frame_is_dropped_whole() {
        let mut rx = Receiver::default();
        for _ in 0..MAX_FRAME + 10 {
            assert!(rx.push(1).is_none());
        }
        assert_eq!(rx.push(0).map(|r| r.map(|_| ())), Some(Err(FrameError::TooLong)));
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(&observation(2, 3), &mut buf).unwrap();
        let mut last = None;
        for b in &buf[..n] {
            if let Some(f) = rx.push(*b) {
                last = Some(f.and_then(decode::<ToController>));
            }
        }
        assert_eq!(last, Some(Ok(observation(2, 3))));
    }
}

//! Little-endian `f32` arrays read in place from the file's bytes.

use core::fmt;
use serde::de::{Deserialize, Deserializer, Error as _, Visitor};
use serde::ser::{Serialize, Serializer};

/// A borrowed array of little-endian IEEE-754 `f32` values.
///
/// On the wire it is a postcard byte string (varint length in bytes, then the bytes), so a
/// decoded model points into the file and copies nothing. Elements are read with
/// [`f32::from_le_bytes`], which needs no alignment.
#[derive(Clone, Copy, PartialEq, Eq, Default)]
pub struct F32s<'a> {
    bytes: &'a [u8],
}

impl<'a> F32s<'a> {
    /// Wraps raw little-endian bytes. The length is checked by model validation, not here.
    pub const fn from_le_bytes(bytes: &'a [u8]) -> Self {
        F32s { bytes }
    }

    /// An empty array.
    pub const fn empty() -> Self {
        F32s { bytes: &[] }
    }

    /// The raw bytes.
    pub const fn as_bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// Number of whole `f32` values.
    pub const fn len(&self) -> usize {
        self.bytes.len() / 4
    }

    /// True when the array holds no value.
    pub const fn is_empty(&self) -> bool {
        self.bytes.len() < 4
    }

    /// True when the byte length is a multiple of 4.
    pub const fn is_aligned(&self) -> bool {
        self.bytes.len() % 4 == 0
    }

    /// The value at `index`, or `None` past the end.
    #[inline]
    pub fn get(&self, index: usize) -> Option<f32> {
        let start = index.checked_mul(4)?;
        match self.bytes.get(start..start.checked_add(4)?) {
            Some(&[a, b, c, d]) => Some(f32::from_le_bytes([a, b, c, d])),
            _ => None,
        }
    }

    /// Iterates over the values in order.
    #[inline]
    pub fn iter(&self) -> impl Iterator<Item = f32> + 'a {
        self.bytes.chunks_exact(4).map(read_f32)
    }

    /// Splits into consecutive rows of `width` values each (the last partial row is dropped).
    #[inline]
    pub fn rows(&self, width: usize) -> impl Iterator<Item = F32s<'a>> + 'a {
        self.bytes
            .chunks_exact(width.saturating_mul(4).max(4))
            .map(F32s::from_le_bytes)
    }
}

/// Reads one little-endian `f32` from a 4-byte chunk (0.0 for any other length, which
/// `chunks_exact(4)` never yields).
#[inline(always)]
pub fn read_f32(chunk: &[u8]) -> f32 {
    match *chunk {
        [a, b, c, d] => f32::from_le_bytes([a, b, c, d]),
        _ => 0.0,
    }
}

impl fmt::Debug for F32s<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

impl Serialize for F32s<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_bytes(self.bytes)
    }
}

impl<'de: 'a, 'a> Deserialize<'de> for F32s<'a> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct BorrowedBytes;
        impl<'de> Visitor<'de> for BorrowedBytes {
            type Value = &'de [u8];
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("borrowed bytes")
            }
            fn visit_borrowed_bytes<E: serde::de::Error>(self, v: &'de [u8]) -> Result<Self::Value, E> {
                Ok(v)
            }
            fn visit_bytes<E: serde::de::Error>(self, _: &[u8]) -> Result<Self::Value, E> {
                Err(E::custom("f32 arrays must be borrowed from the input"))
            }
        }
        deserializer
            .deserialize_bytes(BorrowedBytes)
            .map(F32s::from_le_bytes)
            .map_err(|e: D::Error| D::Error::custom(e))
    }
}

/// Little-endian bytes of a slice of `f32`, for building model files.
#[cfg(feature = "alloc")]
pub fn f32_bytes(values: &[f32]) -> alloc::vec::Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

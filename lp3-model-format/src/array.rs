//! Little-endian `f32` arrays read in place from the file's bytes.

use core::fmt;
use serde::de::{Deserialize, Deserializer};
use serde::ser::{Serialize, Serializer};

/// A borrowed array of little-endian IEEE-754 `f32` values.
///
/// On the wire it is a span `(offset, len)` (two postcard varints, in bytes) into the file's
/// data section, where every array starts on a 16-byte boundary of the file. A decoded model
/// points into the file and copies nothing. Elements are read with [`f32::from_le_bytes`], which
/// needs no alignment; [`F32s::as_aligned`] gives an `&[f32]` view when the bytes are aligned.
#[derive(Clone, Copy, Default)]
pub struct F32s<'a> {
    bytes: &'a [u8],
    /// Offset in the data section: set by decoding, and by encoding's layout pass.
    offset: u32,
    /// Byte length on the wire; equals `bytes.len()` once bound.
    wire_len: u32,
}

impl PartialEq for F32s<'_> {
    fn eq(&self, other: &Self) -> bool {
        self.bytes == other.bytes
    }
}

impl<'a> F32s<'a> {
    /// Wraps raw little-endian bytes. The length is checked by model validation, not here.
    pub const fn from_le_bytes(bytes: &'a [u8]) -> Self {
        F32s {
            bytes,
            offset: 0,
            wire_len: bytes.len() as u32,
        }
    }

    /// The span `(offset, len)` in bytes this array has (or will have) in the data section.
    pub const fn span(&self) -> (u32, u32) {
        (self.offset, self.wire_len)
    }

    /// Points the array at `data[offset .. offset + len]` of a decoded file's data section.
    pub(crate) fn bind(&mut self, data: &'a [u8]) -> bool {
        let start = self.offset as usize;
        match start
            .checked_add(self.wire_len as usize)
            .and_then(|end| data.get(start..end))
        {
            Some(bytes) => {
                self.bytes = bytes;
                true
            }
            None => false,
        }
    }

    /// Sets the data-section offset (encoding's layout pass).
    #[cfg(feature = "alloc")]
    pub(crate) fn set_offset(&mut self, offset: u32) {
        self.offset = offset;
        self.wire_len = self.bytes.len() as u32;
    }

    /// The values as `&[f32]` when the bytes are 4-byte aligned in memory (on a little-endian
    /// target), so kernels can use plain float loads; `None` otherwise.
    #[inline]
    pub fn as_aligned(&self) -> Option<&'a [f32]> {
        if cfg!(target_endian = "little") {
            bytemuck::try_cast_slice(self.bytes).ok()
        } else {
            None
        }
    }

    /// An empty array.
    pub const fn empty() -> Self {
        F32s {
            bytes: &[],
            offset: 0,
            wire_len: 0,
        }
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
        self.bytes.len().is_multiple_of(4)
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
    pub fn iter(&self) -> F32Iter<'a> {
        F32Iter { rest: self.bytes }
    }

    /// Splits into consecutive rows of `width` values each (the last partial row is dropped).
    #[inline]
    pub fn rows(&self, width: usize) -> impl Iterator<Item = F32s<'a>> + 'a {
        ByteRows::new(self.bytes, width.saturating_mul(4)).map(F32s::from_le_bytes)
    }
}

/// A borrowed array of little-endian IEEE 754 binary16 values, each widened exactly to `f32`
/// when read ([`crate::half::f16_to_f32`]).
///
/// On the wire it is the same span as an [`F32s`], in bytes, two per value.
#[derive(Clone, Copy, Default, PartialEq)]
pub struct F16s<'a> {
    raw: F32s<'a>,
}

impl<'a> F16s<'a> {
    /// Wraps raw little-endian binary16 bytes. The length is checked by model validation.
    pub const fn from_le_bytes(bytes: &'a [u8]) -> Self {
        F16s {
            raw: F32s::from_le_bytes(bytes),
        }
    }

    /// The byte span, bound and laid out like an [`F32s`]'s.
    pub(crate) fn raw_mut(&mut self) -> &mut F32s<'a> {
        &mut self.raw
    }

    /// The raw bytes.
    pub const fn as_bytes(&self) -> &'a [u8] {
        self.raw.as_bytes()
    }

    /// Number of whole values.
    pub const fn len(&self) -> usize {
        self.raw.as_bytes().len() / 2
    }

    /// True when the array holds no value.
    pub const fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The bits as `&[u16]` when the bytes are 2-byte aligned in memory (on a little-endian
    /// target); `None` otherwise.
    #[inline]
    pub fn as_aligned(&self) -> Option<&'a [u16]> {
        if cfg!(target_endian = "little") {
            bytemuck::try_cast_slice(self.raw.as_bytes()).ok()
        } else {
            None
        }
    }

    /// Iterates over the values in order, widened to `f32`.
    #[inline]
    pub fn iter(&self) -> impl Iterator<Item = f32> + 'a {
        self.raw.as_bytes().chunks_exact(2).map(|c| match *c {
            [a, b] => crate::half::f16_to_f32(u16::from_le_bytes([a, b])),
            _ => 0.0,
        })
    }
}

impl fmt::Debug for F16s<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

impl Serialize for F16s<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        self.raw.serialize(serializer)
    }
}

impl<'de> Deserialize<'de> for F16s<'_> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        Ok(F16s {
            raw: F32s::deserialize(deserializer)?,
        })
    }
}

/// Little-endian binary16 bytes of `values`, each rounded to the nearest half.
#[cfg(feature = "alloc")]
pub fn f16_bytes(values: &[f32]) -> alloc::vec::Vec<u8> {
    values
        .iter()
        .flat_map(|v| crate::half::f32_to_f16(*v).to_le_bytes())
        .collect()
}

/// Iterator over the values of an [`F32s`].
///
/// Splits four bytes at a time and never divides, so zipping it adds no panic path.
#[derive(Debug, Clone)]
pub struct F32Iter<'a> {
    rest: &'a [u8],
}

impl Iterator for F32Iter<'_> {
    type Item = f32;
    #[inline]
    fn next(&mut self) -> Option<f32> {
        let (word, rest) = self.rest.split_first_chunk::<4>()?;
        self.rest = rest;
        Some(f32::from_le_bytes(*word))
    }

    #[inline]
    fn size_hint(&self) -> (usize, Option<usize>) {
        let n = self.rest.len() / 4;
        (n, Some(n))
    }
}

impl ExactSizeIterator for F32Iter<'_> {}

/// Consecutive `width`-element rows of a slice (a trailing partial row is dropped).
///
/// Unlike `chunks_exact(width)` with a run-time width, it divides nothing, so it has no
/// division-by-zero panic path (`panic-never` relies on that) and yields nothing for width 0.
#[derive(Debug, Clone)]
pub struct Rows<'a, T> {
    rest: &'a [T],
    width: usize,
}

/// [`Rows`] of bytes.
pub type ByteRows<'a> = Rows<'a, u8>;

impl<'a, T> Rows<'a, T> {
    /// Rows of `width` elements over `items`.
    #[inline]
    pub const fn new(items: &'a [T], width: usize) -> Self {
        Rows { rest: items, width }
    }
}

impl<'a, T> Iterator for Rows<'a, T> {
    type Item = &'a [T];
    #[inline]
    fn next(&mut self) -> Option<&'a [T]> {
        if self.width == 0 {
            return None;
        }
        let (row, rest) = self.rest.split_at_checked(self.width)?;
        self.rest = rest;
        Some(row)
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

/// The wire form of an [`F32s`].
#[derive(serde::Serialize, serde::Deserialize)]
struct Span {
    offset: u32,
    len: u32,
}

impl Serialize for F32s<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        Span {
            offset: self.offset,
            len: self.wire_len,
        }
        .serialize(serializer)
    }
}

impl<'de> Deserialize<'de> for F32s<'_> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let span = Span::deserialize(deserializer)?;
        Ok(F32s {
            bytes: &[],
            offset: span.offset,
            wire_len: span.len,
        })
    }
}

/// Little-endian bytes of a slice of `f32`, for building model files.
#[cfg(feature = "alloc")]
pub fn f32_bytes(values: &[f32]) -> alloc::vec::Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

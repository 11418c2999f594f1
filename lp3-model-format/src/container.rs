//! The file frame: magic, version, flags, postcard body, CRC-32 trailer.

use crate::error::FormatError;
use crate::schema::Model;
use crate::validate::validate;

/// The first four bytes of every model file.
pub const MAGIC: [u8; 4] = *b"LP3M";
/// The format version this crate reads and writes.
pub const FORMAT_VERSION: u16 = 1;
/// Bytes of framing around the body: magic (4), version (2), flags (2), CRC (4).
pub const FRAME_LEN: usize = 12;

/// The CRC used by the trailer: CRC-32/ISO-HDLC (the zlib/PNG CRC-32).
pub const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Parses and fully validates a model file, borrowing from `bytes`.
///
/// Checks happen in this order, so the first error is the most basic one: length, magic,
/// version, flags, CRC, postcard body, trailing bytes, then every rule of [`validate`].
/// Nothing is allocated and no weight is copied.
pub fn decode(bytes: &[u8]) -> Result<Model<'_>, FormatError> {
    let body = unframe(bytes)?;
    let (model, rest) =
        postcard::take_from_bytes::<Model<'_>>(body).map_err(|_| FormatError::BadBody)?;
    if !rest.is_empty() {
        return Err(FormatError::TrailingBytes { count: rest.len() });
    }
    validate(&model)?;
    Ok(model)
}

/// Checks the frame and returns the body bytes.
fn unframe(bytes: &[u8]) -> Result<&[u8], FormatError> {
    let (header, rest) = match bytes.split_first_chunk::<8>() {
        Some(split) if bytes.len() >= FRAME_LEN => split,
        _ => return Err(FormatError::Truncated { len: bytes.len() }),
    };
    let [m0, m1, m2, m3, v0, v1, f0, f1] = *header;
    let magic = [m0, m1, m2, m3];
    if magic != MAGIC {
        return Err(FormatError::BadMagic { found: magic });
    }
    let version = u16::from_le_bytes([v0, v1]);
    if version != FORMAT_VERSION {
        return Err(FormatError::UnsupportedVersion {
            found: version,
            supported: FORMAT_VERSION,
        });
    }
    let flags = u16::from_le_bytes([f0, f1]);
    if flags != 0 {
        return Err(FormatError::UnknownFlags { found: flags });
    }
    let (body, trailer) = match rest.split_last_chunk::<4>() {
        Some(split) => split,
        None => return Err(FormatError::Truncated { len: bytes.len() }),
    };
    let stored = u32::from_le_bytes(*trailer);
    let covered = bytes.get(..bytes.len() - 4).unwrap_or(&[]);
    let computed = CRC.checksum(covered);
    if stored != computed {
        return Err(FormatError::BadCrc { stored, computed });
    }
    Ok(body)
}

/// Validates `model` and writes it as a complete file.
#[cfg(feature = "alloc")]
pub fn encode(model: &Model<'_>) -> Result<alloc::vec::Vec<u8>, FormatError> {
    validate(model)?;
    let mut out = alloc::vec::Vec::with_capacity(1024);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes());
    let body = postcard::to_allocvec(model).map_err(|_| FormatError::BadBody)?;
    out.extend_from_slice(&body);
    let crc = CRC.checksum(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    Ok(out)
}

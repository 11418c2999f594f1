//! The file frame: header, postcard body, aligned data section, CRC-32 trailer.

use crate::error::FormatError;
use crate::schema::{Certification, Model, Role};
use crate::validate::validate;
use crate::ConstraintKind;

/// The first four bytes of every model file.
pub const MAGIC: [u8; 4] = *b"LP3M";
/// The newest format version this crate reads and writes. Version 2 added union-of-intervals
/// constraints ([`crate::ConstraintKind::AnyOf`]); version 3 added binary16 weights
/// ([`crate::Layer::LinearF16`]); version 4 added the certification record
/// ([`crate::Certification`]). [`encode`] writes the oldest version that holds the model
/// ([`Model::needed_version`]), so a reader of version 2 reads every uncertified `f32` file.
pub const FORMAT_VERSION: u16 = 4;
/// The oldest format version this crate reads.
pub const OLDEST_VERSION: u16 = 1;
/// Bytes of the fixed header: magic (4), version (2), flags (2), body length (4).
pub const HEADER_LEN: usize = 12;
/// Bytes of the CRC trailer.
pub const CRC_LEN: usize = 4;
/// Alignment, relative to the start of the file, of the data section and of every array in it.
pub const DATA_ALIGN: usize = 16;

/// The CRC used by the trailer: CRC-32/ISO-HDLC (the zlib/PNG CRC-32).
pub const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Parses and fully validates a model file, borrowing from `bytes`.
///
/// Checks happen in this order, so the first error is the most basic one: length, magic,
/// version, flags, CRC, body length, postcard body, padding, array spans, then every rule of
/// [`validate`]. Nothing is allocated and no weight is copied. When `bytes` starts on a 4-byte
/// boundary, every array is 4-byte aligned in memory too (see [`crate::F32s::as_aligned`]).
pub fn decode(bytes: &[u8]) -> Result<Model<'_>, FormatError> {
    let Regions {
        version,
        body,
        padding,
        data,
    } = unframe(bytes)?;
    let (mut model, mut rest) =
        postcard::take_from_bytes::<Model<'_>>(body).map_err(|_| FormatError::BadBody)?;
    if version >= 4 {
        let (certification, after) =
            postcard::take_from_bytes::<Certification>(rest).map_err(|_| FormatError::BadBody)?;
        model.certification = certification;
        rest = after;
    }
    if !rest.is_empty() {
        return Err(FormatError::TrailingBytes { count: rest.len() });
    }
    if padding.iter().any(|&b| b != 0) {
        return Err(FormatError::BadPadding);
    }
    model.for_each_array_mut(|field, array| {
        let (offset, len) = array.span();
        if !(offset as usize).is_multiple_of(DATA_ALIGN)
            || !(len as usize).is_multiple_of(field.element_bytes())
        {
            return Err(FormatError::MisalignedArray { field });
        }
        if !array.bind(data) {
            return Err(FormatError::ArrayOutOfBounds { field });
        }
        Ok(())
    })?;
    if version < 2 {
        let union = model.objectives.iter().position(
            |o| matches!(&o.role, Role::Constrained(c) if matches!(c.kind, ConstraintKind::AnyOf(_))),
        );
        if let Some(i) = union {
            return Err(FormatError::BadConstraint { objective: i as u8 });
        }
    }
    if version < 3 {
        let half = model
            .network
            .layers
            .iter()
            .position(|l| matches!(l, crate::Layer::LinearF16 { .. }));
        if let Some(i) = half {
            return Err(FormatError::LayerNeedsNewerVersion {
                layer: i as u8,
                version,
                needs: 3,
            });
        }
    }
    validate(&model)?;
    Ok(model)
}

/// The three regions inside a checked frame.
struct Regions<'a> {
    version: u16,
    body: &'a [u8],
    padding: &'a [u8],
    data: &'a [u8],
}

/// Checks the frame and returns its regions.
fn unframe(bytes: &[u8]) -> Result<Regions<'_>, FormatError> {
    let truncated = FormatError::Truncated { len: bytes.len() };
    let (header, rest) = match bytes.split_first_chunk::<HEADER_LEN>() {
        Some(split) if bytes.len() >= HEADER_LEN + CRC_LEN => split,
        _ => return Err(truncated),
    };
    let [m0, m1, m2, m3, v0, v1, f0, f1, l0, l1, l2, l3] = *header;
    let magic = [m0, m1, m2, m3];
    if magic != MAGIC {
        return Err(FormatError::BadMagic { found: magic });
    }
    let version = u16::from_le_bytes([v0, v1]);
    if !(OLDEST_VERSION..=FORMAT_VERSION).contains(&version) {
        return Err(FormatError::UnsupportedVersion {
            found: version,
            supported: FORMAT_VERSION,
        });
    }
    let flags = u16::from_le_bytes([f0, f1]);
    if flags != 0 {
        return Err(FormatError::UnknownFlags { found: flags });
    }
    let (contents, trailer) = rest.split_last_chunk::<CRC_LEN>().ok_or(truncated)?;
    let stored = u32::from_le_bytes(*trailer);
    let covered = bytes.get(..bytes.len() - CRC_LEN).unwrap_or(&[]);
    let computed = CRC.checksum(covered);
    if stored != computed {
        return Err(FormatError::BadCrc { stored, computed });
    }
    let body_len = u32::from_le_bytes([l0, l1, l2, l3]) as usize;
    let data_start = align_up(HEADER_LEN.saturating_add(body_len)) - HEADER_LEN;
    let bad_len = FormatError::BadBodyLength { body_len };
    let (body, after) = contents.split_at_checked(body_len).ok_or(bad_len)?;
    let (padding, data) = after
        .split_at_checked(data_start.saturating_sub(body_len))
        .ok_or(bad_len)?;
    Ok(Regions {
        version,
        body,
        padding,
        data,
    })
}

/// Rounds up to a multiple of [`DATA_ALIGN`] (saturating).
const fn align_up(n: usize) -> usize {
    match n.checked_add(DATA_ALIGN - 1) {
        Some(m) => m / DATA_ALIGN * DATA_ALIGN,
        None => usize::MAX / DATA_ALIGN * DATA_ALIGN,
    }
}

/// Validates `model` and writes it as a complete file.
#[cfg(feature = "alloc")]
pub fn encode(model: &Model<'_>) -> Result<alloc::vec::Vec<u8>, FormatError> {
    use alloc::vec::Vec;
    validate(model)?;
    // Lay out the data section: every array on a DATA_ALIGN boundary, in file order.
    let mut laid_out = model.clone();
    let mut data: Vec<u8> = Vec::new();
    laid_out.for_each_array_mut(|_, array| {
        data.resize(align_up(data.len()), 0);
        let offset = u32::try_from(data.len()).map_err(|_| FormatError::TooLarge)?;
        array.set_offset(offset);
        data.extend_from_slice(array.as_bytes());
        Ok(())
    })?;
    let version = model.needed_version();
    let mut body = postcard::to_allocvec(&laid_out).map_err(|_| FormatError::BadBody)?;
    if version >= 4 {
        let record = postcard::to_allocvec(&model.certification).map_err(|_| FormatError::BadBody)?;
        body.extend_from_slice(&record);
    }
    let body_len = u32::try_from(body.len()).map_err(|_| FormatError::TooLarge)?;
    let mut out = Vec::with_capacity(HEADER_LEN + body.len() + DATA_ALIGN + data.len() + CRC_LEN);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&version.to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes());
    out.extend_from_slice(&body_len.to_le_bytes());
    out.extend_from_slice(&body);
    out.resize(align_up(out.len()), 0);
    out.extend_from_slice(&data);
    let crc = CRC.checksum(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    Ok(out)
}

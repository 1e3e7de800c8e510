//! The remote wire form: an 8-byte envelope, then bincode 2.
//!
//! Every message starts with the magic `b"CGTJ"`, the schema version ([`SCHEMA_VERSION`], u16
//! little endian), a message kind byte and a reserved zero byte. The body is bincode 2 with fixed
//! width little-endian integers. The decoder checks the envelope, refuses messages larger than
//! [`MAX_MESSAGE_BYTES`], and requires the body to be consumed exactly, so a truncated, oversized
//! or foreign payload gives a [`DecodeError`], never a panic.
//!
//! This module is the only place that names bincode: replacing the codec touches nothing else.
//! [`encode_file_value`] / [`decode_file_value`] use the same envelope and codec for files.
//!
//! ```
//! use cogtraj_proto::{codec, PredictionSet};
//!
//! let set = PredictionSet::default();
//! let bytes = codec::encode_prediction_set(set.view());
//! assert_eq!(codec::decode_prediction_set(&bytes).unwrap(), set);
//! assert!(codec::decode_prediction_set(&bytes[..bytes.len() - 1]).is_err());
//! ```

use crate::{
    AGENT_CAPACITY, BehaviourScores, FUTURE_STEPS, GaussianStep, MAX_MODES, PredictionHeader, PredictionSet,
    PredictionSetView, SafetyScores, TargetPrediction,
};

/// First four bytes of every cogtraj message.
pub const MAGIC: [u8; 4] = *b"CGTJ";

/// Version of the body layout; bumped whenever a wire type changes.
pub const SCHEMA_VERSION: u16 = 1;

/// Bytes of the envelope in front of the body.
pub const ENVELOPE_BYTES: usize = 8;

/// Largest message accepted: a full frame of [`AGENT_CAPACITY`] targets plus headroom.
pub const MAX_MESSAGE_BYTES: usize =
    ENVELOPE_BYTES + 1024 + AGENT_CAPACITY * (std::mem::size_of::<TargetPrediction>() + 64);

/// What a message body holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum MessageKind {
    /// A [`PredictionSet`].
    PredictionSet = 1,
    /// A dataset of windows (`cogtraj-models` cache files).
    Dataset = 2,
}

/// Largest file [`decode_file_value`] accepts: 4 GiB.
pub const MAX_FILE_BYTES: usize = 4 << 30;

fn file_config() -> impl bincode::config::Config {
    bincode::config::standard().with_little_endian().with_fixed_int_encoding().with_limit::<MAX_FILE_BYTES>()
}

/// Why a value could not be encoded.
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    /// The writer failed.
    #[error("writing failed: {0}")]
    Io(#[from] std::io::Error),
    /// The value does not encode (too large, say).
    #[error("encoding failed: {0}")]
    Codec(#[from] bincode::error::EncodeError),
}

/// Encodes any serde value as a file body of `kind` (envelope included) into `out`. Used for
/// caches that live on disk: the same envelope and codec as the wire, with a larger size limit.
///
/// # Errors
/// [`EncodeError`] when the value exceeds [`MAX_FILE_BYTES`] or the writer fails.
pub fn encode_file_value<T: serde::Serialize>(
    kind: MessageKind,
    value: &T,
    out: &mut impl std::io::Write,
) -> Result<(), EncodeError> {
    out.write_all(&envelope(kind))?;
    bincode::serde::encode_into_std_write(value, out, file_config())?;
    Ok(())
}

/// Decodes a file body written by [`encode_file_value`].
///
/// # Errors
/// [`DecodeError`] for a foreign, truncated, other-version or other-kind file.
pub fn decode_file_value<T: serde::de::DeserializeOwned>(kind: MessageKind, bytes: &[u8]) -> Result<T, DecodeError> {
    if bytes.len() > MAX_FILE_BYTES {
        return Err(DecodeError::Oversized { len: bytes.len() });
    }
    let body = check_envelope(bytes, kind)?;
    let (value, used): (T, usize) = bincode::serde::decode_from_slice(body, file_config())?;
    if used != body.len() {
        return Err(DecodeError::TrailingBytes { extra: body.len() - used });
    }
    Ok(value)
}

/// Why a payload was refused.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// Shorter than the envelope.
    #[error("payload of {len} bytes is shorter than the {ENVELOPE_BYTES}-byte cogtraj envelope")]
    Truncated {
        /// Bytes received.
        len: usize,
    },
    /// The magic bytes are wrong: not a cogtraj message.
    #[error("payload does not start with the cogtraj magic (found {found:02x?})")]
    Foreign {
        /// The first four bytes received.
        found: [u8; 4],
    },
    /// Written by another schema version.
    #[error("payload has schema version {found}, this build reads version {SCHEMA_VERSION}")]
    UnsupportedVersion {
        /// The version in the envelope.
        found: u16,
    },
    /// A different kind of message than expected.
    #[error("payload holds message kind {found}, expected {expected:?}")]
    WrongKind {
        /// The kind byte in the envelope.
        found: u8,
        /// The kind the caller asked for.
        expected: MessageKind,
    },
    /// Larger than [`MAX_MESSAGE_BYTES`].
    #[error("payload of {len} bytes exceeds the limit of {MAX_MESSAGE_BYTES} bytes")]
    Oversized {
        /// Bytes received.
        len: usize,
    },
    /// The body does not decode (cut short, or not this layout).
    #[error("payload body is malformed: {0}")]
    Malformed(#[from] bincode::error::DecodeError),
    /// The body decoded but bytes were left over.
    #[error("payload body has {extra} trailing bytes")]
    TrailingBytes {
        /// Bytes after the decoded body.
        extra: usize,
    },
    /// The body decoded but contradicts itself.
    #[error("payload is inconsistent: {0}")]
    Inconsistent(&'static str),
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_little_endian().with_fixed_int_encoding().with_limit::<MAX_MESSAGE_BYTES>()
}

fn envelope(kind: MessageKind) -> [u8; ENVELOPE_BYTES] {
    let v = SCHEMA_VERSION.to_le_bytes();
    [MAGIC[0], MAGIC[1], MAGIC[2], MAGIC[3], v[0], v[1], kind as u8, 0]
}

/// Checks magic, version and kind; returns the body.
fn check_envelope(bytes: &[u8], expected: MessageKind) -> Result<&[u8], DecodeError> {
    if bytes.len() < ENVELOPE_BYTES {
        return Err(DecodeError::Truncated { len: bytes.len() });
    }
    let found = [bytes[0], bytes[1], bytes[2], bytes[3]];
    if found != MAGIC {
        return Err(DecodeError::Foreign { found });
    }
    let version = u16::from_le_bytes([bytes[4], bytes[5]]);
    if version != SCHEMA_VERSION {
        return Err(DecodeError::UnsupportedVersion { found: version });
    }
    if bytes[6] != expected as u8 {
        return Err(DecodeError::WrongKind { found: bytes[6], expected });
    }
    Ok(&bytes[ENVELOPE_BYTES..])
}

/// Checks the envelope and the message size limit; returns the body.
fn open_envelope(bytes: &[u8], expected: MessageKind) -> Result<&[u8], DecodeError> {
    let body = check_envelope(bytes, expected)?;
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(DecodeError::Oversized { len: bytes.len() });
    }
    Ok(body)
}

/// Bytes of one [`TargetPrediction`] in the body: every field is a 4-byte number, so bincode's
/// fixed-width encoding of it is its fields in declaration order, 4,572 bytes.
pub const TARGET_BYTES: usize = 4 * (2 + MAX_MODES + MAX_MODES * FUTURE_STEPS * 5 + 4 + 3);

/// Appends the bincode (fixed-width, little-endian) encoding of `t`, field by field.
///
/// bincode through serde spends about 4 ns per float on the 1,143 numbers of a target; this
/// writes the same bytes (a test checks them against bincode) at memory speed.
fn write_target(t: &TargetPrediction, out: &mut Vec<u8>) {
    out.extend_from_slice(&t.agent_id.to_le_bytes());
    out.extend_from_slice(&t.mode_count.to_le_bytes());
    let mut put = |x: f32| out.extend_from_slice(&x.to_le_bytes());
    t.probabilities.iter().for_each(|&p| put(p));
    for step in t.modes.iter().flatten() {
        [step.mu_s, step.mu_d, step.sigma_s, step.sigma_d, step.rho].into_iter().for_each(&mut put);
    }
    let (s, b) = (&t.safety, &t.behaviour);
    [s.inverse_ttc, s.tet_s, s.tit_s2, s.rti, b.bmi, b.bti, b.bci].into_iter().for_each(put);
}

/// Reads what [`write_target`] wrote; `bytes` is exactly [`TARGET_BYTES`] long.
fn read_target(bytes: &[u8]) -> TargetPrediction {
    let mut words = bytes.chunks_exact(4).map(|w| [w[0], w[1], w[2], w[3]]);
    let mut u = || u32::from_le_bytes(words.next().unwrap_or_default());
    let agent_id = u();
    let mode_count = u();
    let mut f = || f32::from_bits(u());
    let probabilities = std::array::from_fn(|_| f());
    let modes = std::array::from_fn(|_| {
        std::array::from_fn(|_| GaussianStep { mu_s: f(), mu_d: f(), sigma_s: f(), sigma_d: f(), rho: f() })
    });
    let safety = SafetyScores { inverse_ttc: f(), tet_s: f(), tit_s2: f(), rti: f() };
    let behaviour = BehaviourScores { bmi: f(), bti: f(), bci: f() };
    TargetPrediction { agent_id, mode_count, probabilities, modes, safety, behaviour }
}

/// Encodes a prediction set, envelope included, appending to `out` (cleared first), so a caller
/// can reuse one buffer for every frame. The body is bincode: the header through serde, then the
/// target count (u64) and the targets field by field ([`TARGET_BYTES`] each).
pub fn encode_prediction_set_into(set: PredictionSetView<'_>, out: &mut Vec<u8>) {
    out.clear();
    out.reserve(prediction_set_capacity(set.targets.len()));
    out.extend_from_slice(&envelope(MessageKind::PredictionSet));
    // Writing into a Vec cannot fail and the header is a few fixed-size numbers, far below the
    // size limit: the encoder has no error left to report.
    if let Err(error) = bincode::serde::encode_into_std_write(set.header, out, config()) {
        unreachable!("encoding a prediction header into memory failed: {error}");
    }
    out.extend_from_slice(&(set.targets.len() as u64).to_le_bytes());
    for t in set.targets {
        write_target(t, out);
    }
}

/// Bytes enough for an encoded set of `targets` targets (a buffer of this capacity never grows
/// while encoding one).
pub fn prediction_set_capacity(targets: usize) -> usize {
    ENVELOPE_BYTES + 96 + targets * TARGET_BYTES
}

/// Encodes a prediction set into a new buffer, envelope included.
pub fn encode_prediction_set(set: PredictionSetView<'_>) -> Vec<u8> {
    let mut out = Vec::new();
    encode_prediction_set_into(set, &mut out);
    out
}

/// Decodes a prediction set.
///
/// # Errors
/// A [`DecodeError`] naming what is wrong with the payload.
pub fn decode_prediction_set(bytes: &[u8]) -> Result<PredictionSet, DecodeError> {
    let body = open_envelope(bytes, MessageKind::PredictionSet)?;
    let (header, used): (PredictionHeader, usize) = bincode::serde::decode_from_slice(body, config())?;
    let rest = &body[used..];
    let Some((count, targets)) = rest.split_first_chunk::<8>() else {
        return Err(DecodeError::Malformed(bincode::error::DecodeError::UnexpectedEnd { additional: 8 - rest.len() }));
    };
    let count = u64::from_le_bytes(*count);
    if count > AGENT_CAPACITY as u64 {
        return Err(DecodeError::Inconsistent("more targets than an agent frame can hold"));
    }
    let expected = count as usize * TARGET_BYTES;
    if targets.len() < expected {
        let additional = expected - targets.len();
        return Err(DecodeError::Malformed(bincode::error::DecodeError::UnexpectedEnd { additional }));
    }
    if targets.len() > expected {
        return Err(DecodeError::TrailingBytes { extra: targets.len() - expected });
    }
    if u64::from(header.target_count) != count {
        return Err(DecodeError::Inconsistent("header target count differs from the targets sent"));
    }
    Ok(PredictionSet { header, targets: targets.chunks_exact(TARGET_BYTES).map(read_target).collect() })
}

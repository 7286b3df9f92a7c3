//! The envelope every message travels in, around a bincode 2 body.
//!
//! | field | bytes |
//! |---|---|
//! | magic `MAGZ` | 4 |
//! | protocol version (u16, little-endian) | 2 |
//! | message kind (u8) | 1 |
//! | reserved, zero (u8) | 1 |
//! | body length (u32, little-endian) | 4 |
//! | CRC32 of the body (u32, little-endian) | 4 |
//! | body: bincode 2, standard config | length |
//!
//! Error policy: decoding never panics and never allocates from a length it has not checked
//! against the bytes present and the caller's limit; every failure is a [`CodecError`] that says
//! what was wrong, so receivers can drop the message and count it by reason. bincode is used only
//! here, so the body format can change without touching the messages.

use serde::Serialize;
use serde::de::DeserializeOwned;

/// The protocol version this build speaks and writes. Bump it on any change of a message or of
/// the observation layout, and raise the [`Message::SINCE`] of the messages that changed.
///
/// 3: `Credit` carries the learner's policy version; `Ledger`; `Control::LeaseExpired`.
/// 4: a policy's `Head::StateDependent` (gSDE); earlier policies read the same.
/// 5: a policy's `memory` (an LSTM); policy files of earlier versions are read as feed-forward.
pub const PROTOCOL_VERSION: u16 = 5;
/// Bodies larger than this are refused unless a caller gives another limit (bytes).
pub const DEFAULT_LIMIT: usize = 64 << 20;
/// Size of the envelope header (bytes).
pub const HEADER_LEN: usize = 16;

const MAGIC: &[u8; 4] = b"MAGZ";

/// What a message is, as written in its envelope.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    Hello = 1,
    Rejection = 2,
    Trajectory = 3,
    PolicyUpdate = 4,
    ScoreRequest = 5,
    ScoreReply = 6,
    Control = 7,
    PolicySnapshot = 8,
    Credit = 9,
    Ledger = 10,
}

/// A message type and its kind.
pub trait Message: Serialize + DeserializeOwned {
    const KIND: Kind;
    /// The oldest protocol version whose encoding of this message this build reads: the one
    /// since which its layout has not changed, or whose older layout [`Message::decode_body`]
    /// still reads (policy files of version 2 still load).
    const SINCE: u16;

    /// Decodes a body written by protocol `version` (`SINCE..=PROTOCOL_VERSION`), returning the
    /// message and the bytes it used. A message that still reads an older layout overrides it.
    fn decode_body(version: u16, body: &[u8]) -> Result<(Self, usize), CodecError> {
        let _ = version;
        decode_serde(body)
    }
}

/// A serde value from the front of `body`, with the bytes it used. Every length bincode reads
/// is bounded by [`DEFAULT_LIMIT`], whatever the body claims.
pub(crate) fn decode_serde<T: DeserializeOwned>(body: &[u8]) -> Result<(T, usize), CodecError> {
    let cfg = config().with_limit::<{ DEFAULT_LIMIT }>();
    bincode::serde::decode_from_slice::<T, _>(body, cfg).map_err(|e| CodecError::Body(e.to_string()))
}

/// Why bytes did not decode into the expected message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CodecError {
    #[error("bad magic bytes: not a mag message")]
    BadMagic,
    #[error("protocol version {found} is not supported (this build speaks version {supported})")]
    UnsupportedVersion { found: u16, supported: u16 },
    #[error("reserved header byte is {found:#04x}, not zero")]
    Reserved { found: u8 },
    #[error("message kind {found} where {expected:?} was expected")]
    WrongKind { expected: Kind, found: u8 },
    #[error("body of {len} bytes exceeds the limit of {limit}")]
    TooLarge { len: usize, limit: usize },
    #[error("truncated: {needed} bytes needed, {found} present")]
    Truncated { needed: usize, found: usize },
    #[error("{extra} bytes after the body")]
    TrailingBytes { extra: usize },
    #[error("checksum mismatch (stored {stored:#010x}, computed {computed:#010x})")]
    Checksum { stored: u32, computed: u32 },
    #[error("body does not decode: {0}")]
    Body(String),
    #[error("body does not encode: {0}")]
    Encode(String),
}

impl CodecError {
    /// A short, stable name for counting drops by reason.
    pub fn reason(&self) -> &'static str {
        match self {
            CodecError::BadMagic => "bad_magic",
            CodecError::UnsupportedVersion { .. } => "version",
            CodecError::Reserved { .. } => "reserved",
            CodecError::WrongKind { .. } => "wrong_kind",
            CodecError::TooLarge { .. } => "too_large",
            CodecError::Truncated { .. } => "truncated",
            CodecError::TrailingBytes { .. } => "trailing_bytes",
            CodecError::Checksum { .. } => "checksum",
            CodecError::Body(_) => "body",
            CodecError::Encode(_) => "encode",
        }
    }
}

fn config() -> bincode::config::Configuration<
    bincode::config::LittleEndian,
    bincode::config::Varint,
    bincode::config::NoLimit,
> {
    bincode::config::standard()
}

/// Encodes a message in its envelope.
pub fn encode<M: Message>(msg: &M) -> Result<Vec<u8>, CodecError> {
    let mut out = vec![0u8; HEADER_LEN];
    bincode::serde::encode_into_std_write(msg, &mut out, config())
        .map_err(|e| CodecError::Encode(e.to_string()))?;
    let len = out.len() - HEADER_LEN;
    let len32 = u32::try_from(len).map_err(|_| CodecError::TooLarge { len, limit: u32::MAX as usize })?;
    let crc = crc32fast::hash(&out[HEADER_LEN..]);
    out[0..4].copy_from_slice(MAGIC);
    out[4..6].copy_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    out[6] = M::KIND as u8;
    out[7] = 0;
    out[8..12].copy_from_slice(&len32.to_le_bytes());
    out[12..16].copy_from_slice(&crc.to_le_bytes());
    Ok(out)
}

struct Header {
    version: u16,
    kind: u8,
    len: usize,
    crc: u32,
}

fn header(bytes: &[u8]) -> Result<Header, CodecError> {
    if bytes.len() < HEADER_LEN {
        if bytes.len() >= 4 && &bytes[..4] != MAGIC {
            return Err(CodecError::BadMagic);
        }
        return Err(CodecError::Truncated { needed: HEADER_LEN, found: bytes.len() });
    }
    if &bytes[..4] != MAGIC {
        return Err(CodecError::BadMagic);
    }
    if bytes[7] != 0 {
        return Err(CodecError::Reserved { found: bytes[7] });
    }
    let len = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize;
    let crc = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]);
    Ok(Header { version: u16::from_le_bytes([bytes[4], bytes[5]]), kind: bytes[6], len, crc })
}

/// Decodes a message of type `M`, refusing bodies over `limit` bytes.
pub fn decode_with_limit<M: Message>(bytes: &[u8], limit: usize) -> Result<M, CodecError> {
    let h = header(bytes)?;
    if !(M::SINCE..=PROTOCOL_VERSION).contains(&h.version) {
        return Err(CodecError::UnsupportedVersion { found: h.version, supported: PROTOCOL_VERSION });
    }
    if h.kind != M::KIND as u8 {
        return Err(CodecError::WrongKind { expected: M::KIND, found: h.kind });
    }
    if h.len > limit {
        return Err(CodecError::TooLarge { len: h.len, limit });
    }
    let present = bytes.len() - HEADER_LEN;
    if present < h.len {
        return Err(CodecError::Truncated { needed: HEADER_LEN + h.len, found: bytes.len() });
    }
    if present > h.len {
        return Err(CodecError::TrailingBytes { extra: present - h.len });
    }
    let body = &bytes[HEADER_LEN..];
    let computed = crc32fast::hash(body);
    // Under the fuzzer the checksum is not enforced, so that it reaches the body decoder.
    if computed != h.crc && !cfg!(fuzzing) {
        return Err(CodecError::Checksum { stored: h.crc, computed });
    }
    let (msg, used) = M::decode_body(h.version, body)?;
    if used != body.len() {
        return Err(CodecError::TrailingBytes { extra: body.len() - used });
    }
    Ok(msg)
}

/// Decodes a message of type `M` with the default size limit.
pub fn decode<M: Message>(bytes: &[u8]) -> Result<M, CodecError> {
    decode_with_limit(bytes, DEFAULT_LIMIT)
}

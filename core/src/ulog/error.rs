//! What can be wrong with a ULog file, always with the byte offset of the message.

use std::fmt;

/// The one-byte type of a ULog message (`'D'`, `'A'`, …), shown as its letter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MsgType(pub u8);

impl fmt::Display for MsgType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.is_ascii_graphic() {
            write!(f, "'{}'", self.0 as char)
        } else {
            write!(f, "{:#04x}", self.0)
        }
    }
}

/// A problem at a byte offset of the file. Returned as the error when the file cannot be
/// read at all; collected in [`Ulog::issues`](super::Ulog::issues) when the reader could
/// step over it (data-section damage, a cut-off last message).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("ULog offset {offset}: {kind}")]
pub struct UlogError {
    /// Byte offset of the message (or of the header) at fault.
    pub offset: u64,
    /// What is wrong.
    pub kind: UlogErrorKind,
}

/// What is wrong (see [`UlogError`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UlogErrorKind {
    /// Fewer than the 16 header bytes.
    #[error("the file has {len} bytes, fewer than the 16-byte ULog header")]
    HeaderTooShort {
        /// File length.
        len: usize,
    },
    /// The magic bytes are not `ULog\x01\x12\x35`.
    #[error("not a ULog file (the magic bytes do not match)")]
    BadMagic,
    /// An incompatibility flag this reader does not know (the spec says: refuse).
    #[error(
        "incompat_flags[{index}] = {value:#04x} marks a format change this reader does not know"
    )]
    IncompatibleFlags {
        /// Byte index in `incompat_flags`.
        index: usize,
        /// Its value.
        value: u8,
    },
    /// The file ends before the data section starts.
    #[error("the file ends inside the definitions section (no data section)")]
    NoDataSection,
    /// A message runs past the end of the file (or of its appended section).
    #[error("{msg_type} message cut off: it needs {needed} bytes, {available} remain")]
    Truncated {
        /// The message's type.
        msg_type: MsgType,
        /// Bytes the message header announces, header included.
        needed: usize,
        /// Bytes left.
        available: usize,
    },
    /// A message's contents do not follow the format.
    #[error("malformed {msg_type} message: {reason}")]
    Malformed {
        /// The message's type.
        msg_type: MsgType,
        /// What is wrong with it.
        reason: String,
    },
    /// An appended-data offset of the flag-bits message points nowhere sensible.
    #[error("appended-data offset {appended} is invalid: {reason}")]
    BadAppendedOffset {
        /// The offset.
        appended: u64,
        /// Why it is refused.
        reason: &'static str,
    },
    /// A data message names a msg_id no subscription announced (reported once per id).
    #[error("data message for msg_id {msg_id}, which no subscription announced")]
    UnknownMsgId {
        /// The msg_id.
        msg_id: u16,
    },
    /// A data message's size does not fit its format; the message is skipped.
    #[error(
        "data message for `{topic}` (msg_id {msg_id}) has {size} bytes, its format needs {min_size} to {full_size}"
    )]
    DataSize {
        /// Topic name.
        topic: String,
        /// The msg_id.
        msg_id: u16,
        /// Record bytes in the message.
        size: usize,
        /// Least record size (without trailing padding).
        min_size: usize,
        /// Full record size.
        full_size: usize,
    },
    /// A subscription that cannot be decoded; its data messages are skipped.
    #[error("subscription of `{topic}` (msg_id {msg_id}) ignored: {reason}")]
    BadSubscription {
        /// Topic name.
        topic: String,
        /// The msg_id.
        msg_id: u16,
        /// Why.
        reason: String,
    },
    /// A msg_id announced twice; the second subscription is ignored.
    #[error(
        "msg_id {msg_id} subscribed again (as `{second}`, first as `{first}`); the second is ignored"
    )]
    DuplicateMsgId {
        /// The msg_id.
        msg_id: u16,
        /// The first topic.
        first: String,
        /// The second topic.
        second: String,
    },
    /// A corrupt message header; reading went on after the next sync message.
    #[error(
        "corrupt message header (type {msg_type}); skipped {skipped} bytes to the next sync message"
    )]
    Resynced {
        /// The type byte found.
        msg_type: MsgType,
        /// Bytes skipped.
        skipped: usize,
    },
    /// A corrupt message header with no sync message after it.
    #[error(
        "corrupt message header (type {msg_type}) and no sync message after it: the last {skipped} bytes of this section are unreadable"
    )]
    Unrecoverable {
        /// The type byte found.
        msg_type: MsgType,
        /// Bytes lost.
        skipped: usize,
    },
}

//! A reader of PX4's ULog files (`.ulg`), from bytes: `Ulog::parse(&[u8])`.
//!
//! It follows the format as PX4 documents it (`docs/en/dev_log/ulog_file_format.md`): the
//! 16-byte header, the definitions section (flag bits, formats, information, multi
//! information, parameters, default parameters) and the data section (subscriptions, data,
//! logged and tagged logged strings, dropouts, sync, parameter changes), with appended
//! data sections (crash data written after a log that may end mid-message). Where the
//! spec leaves room, it does what pyulog (PX4's reference reader) does, so the two agree
//! value for value (`core/tests/ulog_pyulog.rs` checks every field of every topic):
//! - formats are flattened to pyulog's field names (`output[3]`, `current.vx`), nested
//!   types and arrays of them included; `_padding…` fields are not shown, and a record
//!   may omit trailing padding ([`format`](mod@format));
//! - a parameter change and a dropout are dated by the newest data timestamp before it;
//! - a message cut off by an appended-data offset or by the end of the file is discarded.
//!
//! # Damage
//!
//! Nothing panics and memory stays proportional to the file. A file that cannot be a
//! ULog (short or wrong header, unknown incompatibility flags, a flag-bits message out of
//! place, a definitions section cut off or with no data section after it, appended
//! offsets into the definitions or not increasing) is an [`UlogError`] naming the offset
//! and the message. Other damage does not lose the rest of the flight: it is stepped over
//! and listed in [`Ulog::issues`] with its offset — a malformed definition (what it
//! defines is missing), a cut-off last message (the usual end of a log when power is
//! lost) or missing appended data, a data message of the wrong size or for an unknown
//! msg_id (skipped), a subscription whose format cannot be flattened (its data skipped),
//! and a corrupt message header, after which reading resumes behind the next sync message
//! (the purpose the spec gives them).
//!
//! # Why not a crate
//!
//! The three ULog crates were read and run (truncations and bit flips of pyulog's
//! `sample_appended_multiple.ulg`, and both of pyulog's small test logs):
//! - `px4-ulog` 0.6.1 (PX4's own, MIT, only `byteorder`, maintained): the closest fit,
//!   but it panics on corrupt input (6 of 300 files with bits flipped: an unchecked
//!   slice by a parameter message's key length), its errors carry no offset, and its whole-log
//!   reader opens a path itself; only its callback parser takes bytes.
//! - `ulog-rs` 0.0.4: fails on both of pyulog's test logs (refuses the appended-data flag,
//!   refuses an `int16_t[8]` field), and its library depends on clap and dirs.
//! - `yule_log` 0.4.0: reads both logs, but depends on env_logger, regex and lazy_static,
//!   prints to stdout while parsing, and does not use the appended-data offsets (a message
//!   cut before appended data would derail it).
//!
//! A reader of bytes with no I/O is also what the pure core may hold, and the format is
//! small; so this module implements it (facts from the spec and pyulog, no code from
//! either).

mod dataset;
mod error;
pub mod format;
mod reader;
mod records;

use std::collections::BTreeMap;

pub use dataset::{Column, Dataset};
pub use error::{MsgType, UlogError, UlogErrorKind};
pub use format::{BasicType, FlatField, MessageFormat};
pub use records::{
    DefaultParameter, Dropout, Info, InfoValue, LoggedString, ParamValue, ParameterChange,
};

/// Most issues kept in [`Ulog::issues`]; [`Ulog::issue_count`] counts them all.
pub const MAX_ISSUES: usize = 1000;

/// A parsed ULog file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Ulog {
    /// File format version from the header.
    pub version: u8,
    /// When logging started (header), µs.
    pub start_timestamp_us: u64,
    /// The newest data timestamp in the file (the start if there is no data), µs.
    pub last_timestamp_us: u64,
    /// Compatible flag bits (flag-bits message; zeros if absent).
    pub compat_flags: [u8; 8],
    /// Incompatible flag bits (only the appended-data bit can be set in a readable file).
    pub incompat_flags: [u8; 8],
    /// File offsets where appended data sections start.
    pub appended_offsets: Vec<u64>,
    /// Format definitions by name.
    pub formats: BTreeMap<String, MessageFormat>,
    /// Information messages by key (a later one with the same key wins).
    pub info: BTreeMap<String, Info>,
    /// Multi information by key: one list per message that is not a continuation.
    pub multi_info: BTreeMap<String, Vec<Vec<InfoValue>>>,
    /// Parameter values at the start of logging.
    pub initial_parameters: BTreeMap<String, ParamValue>,
    /// Parameter changes during the log, in file order.
    pub changed_parameters: Vec<ParameterChange>,
    /// Default parameter values, in file order.
    pub default_parameters: Vec<DefaultParameter>,
    /// Logged strings, tagged and untagged, in file order.
    pub logged_messages: Vec<LoggedString>,
    /// Dropout marks, in file order.
    pub dropouts: Vec<Dropout>,
    /// Sync messages seen.
    pub sync_count: usize,
    datasets: Vec<Dataset>,
    issues: Vec<UlogError>,
    issue_count: usize,
}

impl Ulog {
    /// Every subscription (topic instance), sorted by name and `multi_id`; some may hold
    /// no records.
    pub fn datasets(&self) -> &[Dataset] {
        &self.datasets
    }

    /// The subscription of `name` with instance `multi_id` that holds the most records.
    pub fn dataset(&self, name: &str, multi_id: u8) -> Option<&Dataset> {
        self.datasets
            .iter()
            .filter(|d| d.name() == name && d.multi_id() == multi_id)
            .max_by_key(|d| d.len())
    }

    /// Damage the reader stepped over, in file order (at most [`MAX_ISSUES`]).
    pub fn issues(&self) -> &[UlogError] {
        &self.issues
    }

    /// How many issues there were, including those beyond [`MAX_ISSUES`].
    pub fn issue_count(&self) -> usize {
        self.issue_count
    }
}

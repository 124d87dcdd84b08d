//! The non-data contents of a log: information, parameters, logged strings, dropouts.

/// The value of an information (`'I'`, `'M'`) message, by the type its key declares.
#[derive(Debug, Clone, PartialEq)]
pub enum InfoValue {
    /// `char[n]`: text (invalid UTF-8 replaced by U+FFFD).
    Text(String),
    /// A signed integer type, widened.
    Int(i64),
    /// An unsigned integer type, widened.
    UInt(u64),
    /// `float`
    Float(f32),
    /// `double`
    Double(f64),
    /// `bool`
    Bool(bool),
    /// Any other type (arrays other than `char[n]`, `char`): the raw bytes.
    Bytes(Vec<u8>),
}

/// One information value with its declared type (`"char[5]"`, `"uint32_t"`).
#[derive(Debug, Clone, PartialEq)]
pub struct Info {
    /// The type part of the key.
    pub type_name: String,
    /// The value.
    pub value: InfoValue,
}

/// A parameter value (the spec allows `int32_t` and `float`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    /// `int32_t`
    Int32(i32),
    /// `float`
    Float(f32),
}

/// A parameter change logged in the data section.
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterChange {
    /// The newest data timestamp before the change (as pyulog dates it), µs.
    pub timestamp_us: u64,
    /// Parameter name.
    pub name: String,
    /// New value.
    pub value: ParamValue,
}

/// A default parameter value (`'Q'` message).
#[derive(Debug, Clone, PartialEq)]
pub struct DefaultParameter {
    /// Bit 0: system-wide default; bit 1: default of the current configuration.
    pub default_types: u8,
    /// Parameter name.
    pub name: String,
    /// Default value.
    pub value: ParamValue,
}

/// A logged string (`'L'`, or `'C'` with a tag).
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedString {
    /// Level, `b'0'` (emergency) to `b'7'` (debug).
    pub level: u8,
    /// The tag of a tagged string (`'C'`), `None` for `'L'`.
    pub tag: Option<u16>,
    /// Timestamp, µs.
    pub timestamp_us: u64,
    /// The text (invalid UTF-8 replaced by U+FFFD).
    pub message: String,
}

/// A logging dropout: messages lost for `duration_ms`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dropout {
    /// The newest data timestamp before the dropout mark (as pyulog dates it), µs.
    pub timestamp_us: u64,
    /// Duration of the dropout, ms.
    pub duration_ms: u16,
}

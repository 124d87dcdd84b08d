//! Format definitions (`'F'` messages) and their flattening into fixed-offset fields.
//!
//! A format is `name:type field;type[n] field;…` where a type is a basic type or the name
//! of another format (nesting, arrays of nested formats allowed, no cycles). A subscribed
//! format is flattened depth-first into basic fields named the way pyulog names them
//! (`output[3]`, `current.vx`, `esc[5].esc_rpm`), each at its byte offset in the record.
//! Fields named `_padding…` keep their bytes in the layout but are not exposed; trailing
//! top-level padding may be left out of a logged record, so a record's size lies between
//! [`Layout::min_size`] and [`Layout::full_size`].

use std::collections::{BTreeMap, HashMap};

/// Largest record a data message can carry: the 16-bit message size minus the msg_id.
pub const MAX_RECORD_BYTES: usize = u16::MAX as usize - 2;

/// A basic field type of the ULog format (little endian).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BasicType {
    /// `int8_t`
    Int8,
    /// `uint8_t`
    UInt8,
    /// `int16_t`
    Int16,
    /// `uint16_t`
    UInt16,
    /// `int32_t`
    Int32,
    /// `uint32_t`
    UInt32,
    /// `int64_t`
    Int64,
    /// `uint64_t`
    UInt64,
    /// `float` (IEEE 754 binary32)
    Float,
    /// `double` (IEEE 754 binary64)
    Double,
    /// `bool` (one byte, non-zero is true)
    Bool,
    /// `char` (one byte)
    Char,
}

impl BasicType {
    /// The type for its ULog name (`"float"`, `"uint64_t"`, …).
    pub fn from_name(name: &str) -> Option<BasicType> {
        Some(match name {
            "int8_t" => BasicType::Int8,
            "uint8_t" => BasicType::UInt8,
            "int16_t" => BasicType::Int16,
            "uint16_t" => BasicType::UInt16,
            "int32_t" => BasicType::Int32,
            "uint32_t" => BasicType::UInt32,
            "int64_t" => BasicType::Int64,
            "uint64_t" => BasicType::UInt64,
            "float" => BasicType::Float,
            "double" => BasicType::Double,
            "bool" => BasicType::Bool,
            "char" => BasicType::Char,
            _ => return None,
        })
    }

    /// The ULog name of the type.
    pub fn name(self) -> &'static str {
        match self {
            BasicType::Int8 => "int8_t",
            BasicType::UInt8 => "uint8_t",
            BasicType::Int16 => "int16_t",
            BasicType::UInt16 => "uint16_t",
            BasicType::Int32 => "int32_t",
            BasicType::UInt32 => "uint32_t",
            BasicType::Int64 => "int64_t",
            BasicType::UInt64 => "uint64_t",
            BasicType::Float => "float",
            BasicType::Double => "double",
            BasicType::Bool => "bool",
            BasicType::Char => "char",
        }
    }

    /// Size in bytes.
    pub fn size_bytes(self) -> usize {
        match self {
            BasicType::Int8 | BasicType::UInt8 | BasicType::Bool | BasicType::Char => 1,
            BasicType::Int16 | BasicType::UInt16 => 2,
            BasicType::Int32 | BasicType::UInt32 | BasicType::Float => 4,
            BasicType::Int64 | BasicType::UInt64 | BasicType::Double => 8,
        }
    }
}

/// The type of one field of a format: basic, or another format by name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FieldKind {
    /// A basic type.
    Basic(BasicType),
    /// A nested format, by name.
    Nested(String),
}

/// One field of a format definition.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FormatField {
    /// Its type.
    pub kind: FieldKind,
    /// `Some(n)` for a fixed-size array `type[n]` (n ≥ 1).
    pub array_len: Option<usize>,
    /// Its name.
    pub name: String,
}

/// A format definition: a message name and its fields in order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MessageFormat {
    /// The message (format) name.
    pub name: String,
    /// The fields, in record order.
    pub fields: Vec<FormatField>,
}

impl MessageFormat {
    /// Parses the text of an `'F'` message. The reason for a refusal is returned as text;
    /// the reader wraps it with the message's offset.
    pub fn parse(text: &str) -> Result<MessageFormat, String> {
        let (name, body) = text
            .split_once(':')
            .ok_or_else(|| format!("format `{text}` has no `:`"))?;
        if name.is_empty() {
            return Err("format has an empty message name".into());
        }
        let mut fields = Vec::new();
        for field in body.split(';').filter(|f| !f.trim().is_empty()) {
            fields.push(parse_field(field.trim()).map_err(|e| format!("format `{name}`: {e}"))?);
        }
        if fields.is_empty() {
            return Err(format!("format `{name}` has no fields"));
        }
        Ok(MessageFormat {
            name: name.to_string(),
            fields,
        })
    }
}

fn parse_field(text: &str) -> Result<FormatField, String> {
    let (type_str, name) = text
        .split_once(' ')
        .ok_or_else(|| format!("field `{text}` is not `type name`"))?;
    let name = name.trim();
    if name.is_empty() {
        return Err(format!("field `{text}` has no name"));
    }
    let (base, array_len) = match type_str.split_once('[') {
        None => (type_str, None),
        Some((base, rest)) => {
            let len_text = rest
                .strip_suffix(']')
                .ok_or_else(|| format!("field `{text}`: unclosed `[`"))?;
            let n: usize = len_text.parse().map_err(|_| {
                format!("field `{text}`: array length `{len_text}` is not a number")
            })?;
            if n == 0 {
                return Err(format!("field `{text}`: array length 0"));
            }
            (base, Some(n))
        }
    };
    if base.is_empty() {
        return Err(format!("field `{text}` has an empty type"));
    }
    let kind = match BasicType::from_name(base) {
        Some(t) => FieldKind::Basic(t),
        None => FieldKind::Nested(base.to_string()),
    };
    Ok(FormatField {
        kind,
        array_len,
        name: name.to_string(),
    })
}

/// One basic field of a flattened format.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FlatField {
    /// Flattened name, as pyulog names it (`x`, `output[3]`, `current.vx`).
    pub name: String,
    /// Its type.
    pub ty: BasicType,
    /// Byte offset in the record (the record excludes the 2-byte msg_id).
    pub offset: usize,
}

/// A subscribed format flattened to fixed-offset basic fields.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    /// The fields a reader shows: every basic field except padding.
    pub fields: Vec<FlatField>,
    /// Record size with all padding, bytes.
    pub full_size: usize,
    /// Record size without trailing top-level padding (the least a data message holds).
    pub min_size: usize,
    /// Offset of the top-level `uint64_t timestamp` field, if the format has one.
    pub timestamp_offset: Option<usize>,
}

/// Why a format cannot be flattened.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FlattenError {
    /// A type is neither basic nor defined.
    #[error("type `{0}` is not defined")]
    UnknownType(String),
    /// Formats nest each other in a cycle.
    #[error("formats nest in a cycle through `{0}`")]
    Cycle(String),
    /// The record would not fit in a data message.
    #[error("record larger than {MAX_RECORD_BYTES} bytes")]
    TooLarge,
}

/// Flattens the format `name` using the defined `formats`.
pub fn flatten(
    name: &str,
    formats: &BTreeMap<String, MessageFormat>,
) -> Result<Layout, FlattenError> {
    // Sizes first (cycle and size checks), so flattening below is bounded by the size.
    let mut sizes = HashMap::new();
    let full_size = format_size(name, formats, &mut sizes, &mut Vec::new())?;
    let mut all = Vec::new();
    push_fields(name, "", 0, formats, &sizes, &mut all);
    // Trailing top-level padding may be left out of logged records (pyulog's rule: strip
    // every trailing field whose flattened name starts with `_padding`).
    let mut min_size = full_size;
    for (field, _) in all.iter().rev() {
        if field.name.starts_with("_padding") {
            min_size = field.offset;
        } else {
            break;
        }
    }
    let timestamp_offset = all
        .iter()
        .find(|(f, _)| f.name == "timestamp" && f.ty == BasicType::UInt64)
        .map(|(f, _)| f.offset);
    let fields = all
        .into_iter()
        .filter(|(_, padding)| !padding)
        .map(|(f, _)| f)
        .collect();
    Ok(Layout {
        fields,
        full_size,
        min_size,
        timestamp_offset,
    })
}

fn format_size(
    name: &str,
    formats: &BTreeMap<String, MessageFormat>,
    sizes: &mut HashMap<String, usize>,
    stack: &mut Vec<String>,
) -> Result<usize, FlattenError> {
    if let Some(&s) = sizes.get(name) {
        return Ok(s);
    }
    if stack.iter().any(|s| s == name) {
        return Err(FlattenError::Cycle(name.to_string()));
    }
    let format = formats
        .get(name)
        .ok_or_else(|| FlattenError::UnknownType(name.to_string()))?;
    stack.push(name.to_string());
    let mut total: usize = 0;
    for field in &format.fields {
        let element = match &field.kind {
            FieldKind::Basic(t) => t.size_bytes(),
            FieldKind::Nested(inner) => format_size(inner, formats, sizes, stack)?,
        };
        let size = element
            .checked_mul(field.array_len.unwrap_or(1))
            .ok_or(FlattenError::TooLarge)?;
        total = total.checked_add(size).ok_or(FlattenError::TooLarge)?;
        if total > MAX_RECORD_BYTES {
            return Err(FlattenError::TooLarge);
        }
    }
    stack.pop();
    sizes.insert(name.to_string(), total);
    Ok(total)
}

/// Appends the basic fields of `name` at `base` with `prefix`; the flag marks padding.
/// Every format reached here has a size in `sizes` (checked by `format_size`).
fn push_fields(
    name: &str,
    prefix: &str,
    base: usize,
    formats: &BTreeMap<String, MessageFormat>,
    sizes: &HashMap<String, usize>,
    out: &mut Vec<(FlatField, bool)>,
) -> usize {
    let Some(format) = formats.get(name) else {
        return base;
    };
    let mut offset = base;
    for field in &format.fields {
        let padding = field.name.starts_with("_padding");
        let full = format!("{prefix}{}", field.name);
        match &field.kind {
            FieldKind::Basic(ty) => match field.array_len {
                None => {
                    out.push((
                        FlatField {
                            name: full,
                            ty: *ty,
                            offset,
                        },
                        padding,
                    ));
                    offset += ty.size_bytes();
                }
                Some(n) => {
                    for i in 0..n {
                        out.push((
                            FlatField {
                                name: format!("{full}[{i}]"),
                                ty: *ty,
                                offset,
                            },
                            padding,
                        ));
                        offset += ty.size_bytes();
                    }
                }
            },
            FieldKind::Nested(inner) => match field.array_len {
                None => {
                    offset = push_fields(inner, &format!("{full}."), offset, formats, sizes, out);
                }
                Some(n) => {
                    for i in 0..n {
                        offset = push_fields(
                            inner,
                            &format!("{full}[{i}]."),
                            offset,
                            formats,
                            sizes,
                            out,
                        );
                    }
                }
            },
        }
    }
    debug_assert_eq!(Some(offset - base), sizes.get(name).copied());
    offset
}

#[cfg(test)]
mod tests {
    use super::*;

    fn formats(texts: &[&str]) -> BTreeMap<String, MessageFormat> {
        texts
            .iter()
            .map(|t| {
                let f = MessageFormat::parse(t).unwrap();
                (f.name.clone(), f)
            })
            .collect()
    }

    #[test]
    fn parses_fields_and_arrays() {
        let f = MessageFormat::parse("topic:uint64_t timestamp;float[3] v;inner[2] in;").unwrap();
        assert_eq!(f.name, "topic");
        assert_eq!(f.fields.len(), 3);
        assert_eq!(f.fields[1].kind, FieldKind::Basic(BasicType::Float));
        assert_eq!(f.fields[1].array_len, Some(3));
        assert_eq!(f.fields[2].kind, FieldKind::Nested("inner".into()));
        for bad in [
            "nocolon",
            ":float x;",
            "t:",
            "t:float;",
            "t:float[x] a;",
            "t:float[0] a;",
            "t:float[2 a;",
        ] {
            assert!(MessageFormat::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn flattens_nested_arrays_with_offsets_and_padding() {
        // `inner` is used before it is defined, as the spec allows.
        let f = formats(&[
            "outer:uint64_t timestamp;inner[2] in;uint8_t flag;uint8_t[3] _padding0;",
            "inner:float a;uint8_t b;uint8_t[3] _padding0;",
        ]);
        let layout = flatten("outer", &f).unwrap();
        let names: Vec<_> = layout
            .fields
            .iter()
            .map(|f| (f.name.as_str(), f.offset))
            .collect();
        assert_eq!(
            names,
            [
                ("timestamp", 0),
                ("in[0].a", 8),
                ("in[0].b", 12),
                ("in[1].a", 16),
                ("in[1].b", 20),
                ("flag", 24)
            ]
        );
        assert_eq!(layout.full_size, 28);
        assert_eq!(layout.min_size, 25);
        assert_eq!(layout.timestamp_offset, Some(0));
    }

    #[test]
    fn refuses_cycles_unknown_types_and_huge_records() {
        let cyc = formats(&["a:uint64_t timestamp;b x;", "b:a[2] y;"]);
        assert_eq!(flatten("a", &cyc), Err(FlattenError::Cycle("a".into())));
        let unknown = formats(&["a:uint64_t timestamp;nothing x;"]);
        assert_eq!(
            flatten("a", &unknown),
            Err(FlattenError::UnknownType("nothing".into()))
        );
        // 2^60 elements would overflow a naive multiplication; nesting explodes otherwise.
        let huge = formats(&[
            "a:uint64_t timestamp;b[1000] x;",
            "b:c[1000] y;",
            "c:double[1152921504606846976] z;",
        ]);
        assert_eq!(flatten("a", &huge), Err(FlattenError::TooLarge));
    }
}

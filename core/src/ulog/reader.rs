//! The message loop: header, definitions section, data section and appended data.

use std::collections::{HashMap, HashSet};

use super::dataset::Dataset;
use super::error::{MsgType, UlogError, UlogErrorKind};
use super::format::{BasicType, Layout, MessageFormat, flatten};
use super::records::{
    DefaultParameter, Dropout, Info, InfoValue, LoggedString, ParamValue, ParameterChange,
};
use super::{MAX_ISSUES, Ulog};

impl Ulog {
    /// Parses a whole file (see the module docs for what is an error and what an issue).
    pub fn parse(bytes: &[u8]) -> Result<Ulog, UlogError> {
        parse(bytes)
    }
}

const MAGIC: [u8; 7] = [0x55, 0x4c, 0x6f, 0x67, 0x01, 0x12, 0x35];
const SYNC_MAGIC: [u8; 8] = [0x2f, 0x73, 0x13, 0x20, 0x25, 0x0c, 0xbb, 0x12];
const HEADER_BYTES: usize = 16;
/// Message header: `uint16_t msg_size; uint8_t msg_type`.
const MSG_HEADER_BYTES: usize = 3;
/// Flag bits payload: 8 + 8 compat/incompat bytes and three `uint64_t` offsets.
const FLAG_BITS_BYTES: usize = 40;

/// One framed message.
struct Message<'a> {
    offset: usize,
    msg_type: u8,
    payload: &'a [u8],
}

/// Where a subscription's data goes.
enum Subscription {
    Dataset(usize),
    /// A subscription that could not be decoded (reported once, data skipped silently).
    Ignored,
}

pub(super) fn parse(bytes: &[u8]) -> Result<Ulog, UlogError> {
    let mut reader = Reader {
        bytes,
        ulog: Ulog::default(),
        subscriptions: HashMap::new(),
        layouts: HashMap::new(),
        unknown_reported: HashSet::new(),
        in_data: false,
    };
    reader.header()?;
    let data_start = reader.definitions()?;
    let appended = reader.ulog.appended_offsets.clone();
    // Data section up to the first appended offset, then each appended section; a message
    // cut by an appended offset is discarded (the spec's rule for appended crash data).
    let mut start = data_start;
    for &appended_at in &appended {
        let offset = usize::try_from(appended_at).unwrap_or(usize::MAX);
        if offset > bytes.len() {
            // The file was cut before its appended data: read what there is.
            reader.issue(
                16,
                UlogErrorKind::BadAppendedOffset {
                    appended: appended_at,
                    reason: "it points past the end of the file (the appended data is missing)",
                },
            );
            break;
        }
        if offset < start {
            return Err(UlogError {
                offset: 16,
                kind: UlogErrorKind::BadAppendedOffset {
                    appended: appended_at,
                    reason: if offset < data_start {
                        "it points into the definitions section"
                    } else {
                        "the offsets do not increase"
                    },
                },
            });
        }
        reader.data_section(start, offset);
        start = offset;
    }
    reader.data_section(start, bytes.len());
    let mut ulog = reader.ulog;
    ulog.datasets.sort_by(|a, b| {
        (a.name(), a.multi_id(), a.msg_id()).cmp(&(b.name(), b.multi_id(), b.msg_id()))
    });
    Ok(ulog)
}

struct Reader<'a> {
    bytes: &'a [u8],
    ulog: Ulog,
    subscriptions: HashMap<u16, Subscription>,
    layouts: HashMap<String, Result<Layout, String>>,
    unknown_reported: HashSet<u16>,
    /// Set once the data section starts: a `'P'` message from then on is a change.
    in_data: bool,
}

impl<'a> Reader<'a> {
    fn header(&mut self) -> Result<(), UlogError> {
        let b = self.bytes;
        if b.len() < HEADER_BYTES {
            return Err(UlogError {
                offset: 0,
                kind: UlogErrorKind::HeaderTooShort { len: b.len() },
            });
        }
        if b[..7] != MAGIC {
            return Err(UlogError {
                offset: 0,
                kind: UlogErrorKind::BadMagic,
            });
        }
        self.ulog.version = b[7];
        self.ulog.start_timestamp_us = le_u64(&b[8..16]);
        self.ulog.last_timestamp_us = self.ulog.start_timestamp_us;
        Ok(())
    }

    /// Frames the message at `offset` within `end`, or says how it is cut off.
    fn frame(&self, offset: usize, end: usize) -> Result<Message<'a>, UlogErrorKind> {
        let available = end - offset;
        if available < MSG_HEADER_BYTES {
            return Err(UlogErrorKind::Truncated {
                msg_type: MsgType(self.bytes.get(offset + 2).copied().unwrap_or(0)),
                needed: MSG_HEADER_BYTES,
                available,
            });
        }
        let b = self.bytes;
        let size = usize::from(u16::from_le_bytes([b[offset], b[offset + 1]]));
        let msg_type = b[offset + 2];
        let needed = MSG_HEADER_BYTES + size;
        if available < needed {
            return Err(UlogErrorKind::Truncated {
                msg_type: MsgType(msg_type),
                needed,
                available,
            });
        }
        Ok(Message {
            offset,
            msg_type,
            payload: &b[offset + MSG_HEADER_BYTES..offset + needed],
        })
    }

    /// Reads the definitions section; returns the offset where the data section starts.
    fn definitions(&mut self) -> Result<usize, UlogError> {
        let mut pos = HEADER_BYTES;
        loop {
            if pos == self.bytes.len() {
                return Err(UlogError {
                    offset: pos as u64,
                    kind: UlogErrorKind::NoDataSection,
                });
            }
            let msg = self
                .frame(pos, self.bytes.len())
                .map_err(|kind| UlogError {
                    offset: pos as u64,
                    kind,
                })?;
            let at = |kind| UlogError {
                offset: pos as u64,
                kind,
            };
            match msg.msg_type {
                b'A' | b'L' | b'C' => return Ok(pos),
                b'B' => {
                    if pos != HEADER_BYTES {
                        return Err(at(malformed(
                            b'B',
                            "the flag-bits message must follow the header directly",
                        )));
                    }
                    self.flag_bits(&msg).map_err(at)?;
                }
                // A malformed definition loses only what it defines (a topic whose
                // format is missing is reported at its subscription); the framing holds.
                b'F' => match format_message(msg.payload) {
                    Ok(format) => {
                        self.ulog.formats.insert(format.name.clone(), format);
                    }
                    Err(kind) => self.issue(pos, kind),
                },
                b'I' | b'M' | b'P' | b'Q' => {
                    if let Err(kind) = self.shared_message(&msg) {
                        self.issue(pos, kind);
                    }
                }
                // The spec: a parser must ignore unknown messages.
                _ => {}
            }
            pos += MSG_HEADER_BYTES + msg.payload.len();
        }
    }

    fn flag_bits(&mut self, msg: &Message) -> Result<(), UlogErrorKind> {
        let p = msg.payload;
        if p.len() < FLAG_BITS_BYTES {
            return Err(malformed(
                b'B',
                format!("{} bytes, the flag bits need {FLAG_BITS_BYTES}", p.len()),
            ));
        }
        self.ulog.compat_flags.copy_from_slice(&p[0..8]);
        self.ulog.incompat_flags.copy_from_slice(&p[8..16]);
        // Bit 0 of incompat_flags[0] is DATA_APPENDED; any other bit is unknown.
        for (index, &value) in self.ulog.incompat_flags.iter().enumerate() {
            let unknown = if index == 0 { value & !1 } else { value };
            if unknown != 0 {
                return Err(UlogErrorKind::IncompatibleFlags { index, value });
            }
        }
        if self.ulog.incompat_flags[0] & 1 != 0 {
            self.ulog.appended_offsets = (0..3)
                .map(|i| le_u64(&p[16 + 8 * i..24 + 8 * i]))
                .filter(|&o| o != 0)
                .collect();
        }
        Ok(())
    }

    /// `'I'`, `'M'`, `'P'`, `'Q'`: allowed in both sections.
    fn shared_message(&mut self, msg: &Message) -> Result<(), UlogErrorKind> {
        let t = msg.msg_type;
        let p = msg.payload;
        match t {
            b'I' => {
                let (type_name, key, value) = key_value(t, p)?;
                let value = info_value(t, type_name, value)?;
                self.ulog.info.insert(
                    key.to_string(),
                    Info {
                        type_name: type_name.to_string(),
                        value,
                    },
                );
            }
            b'M' => {
                let (&continued, rest) = p
                    .split_first()
                    .ok_or_else(|| malformed(t, "empty message"))?;
                let (type_name, key, value) = key_value(t, rest)?;
                let value = info_value(t, type_name, value)?;
                let lists = self.ulog.multi_info.entry(key.to_string()).or_default();
                match lists.last_mut() {
                    Some(last) if continued != 0 => last.push(value),
                    _ => lists.push(vec![value]),
                }
            }
            b'P' => {
                let (type_name, key, value) = key_value(t, p)?;
                let value = param_value(t, type_name, value)?;
                if self.in_data {
                    self.ulog.changed_parameters.push(ParameterChange {
                        timestamp_us: self.ulog.last_timestamp_us,
                        name: key.to_string(),
                        value,
                    });
                } else {
                    self.ulog.initial_parameters.insert(key.to_string(), value);
                }
            }
            b'Q' => {
                let (&default_types, rest) = p
                    .split_first()
                    .ok_or_else(|| malformed(t, "empty message"))?;
                let (type_name, key, value) = key_value(t, rest)?;
                let value = param_value(t, type_name, value)?;
                self.ulog.default_parameters.push(DefaultParameter {
                    default_types,
                    name: key.to_string(),
                    value,
                });
            }
            _ => {}
        }
        Ok(())
    }

    fn issue(&mut self, offset: usize, kind: UlogErrorKind) {
        self.ulog.issue_count += 1;
        if self.ulog.issues.len() < MAX_ISSUES {
            self.ulog.issues.push(UlogError {
                offset: offset as u64,
                kind,
            });
        }
    }

    /// Reads data-section messages in `[start, end)`. Damage is recorded as an issue and
    /// stepped over; a message cut by `end` is discarded.
    fn data_section(&mut self, start: usize, end: usize) {
        self.in_data = true;
        let mut pos = start;
        while pos < end {
            let msg = match self.frame(pos, end) {
                Ok(msg) => msg,
                Err(kind) => {
                    self.issue(pos, kind);
                    return;
                }
            };
            let size = MSG_HEADER_BYTES + msg.payload.len();
            let plausible = msg.msg_type.is_ascii_alphabetic() && !msg.payload.is_empty();
            if !plausible {
                // A zero size or a non-letter type: the framing is lost. Recover at the
                // next sync message, as the spec intends them to be used.
                match find(&self.bytes[pos + 1..end], &SYNC_MAGIC) {
                    Some(i) => {
                        let next = pos + 1 + i + SYNC_MAGIC.len();
                        self.issue(
                            pos,
                            UlogErrorKind::Resynced {
                                msg_type: MsgType(msg.msg_type),
                                skipped: next - pos,
                            },
                        );
                        self.ulog.sync_count += 1;
                        pos = next;
                    }
                    None => {
                        self.issue(
                            pos,
                            UlogErrorKind::Unrecoverable {
                                msg_type: MsgType(msg.msg_type),
                                skipped: end - pos,
                            },
                        );
                        return;
                    }
                }
                continue;
            }
            if let Err(kind) = self.data_message(&msg) {
                self.issue(pos, kind);
            }
            pos += size;
        }
    }

    fn data_message(&mut self, msg: &Message) -> Result<(), UlogErrorKind> {
        let t = msg.msg_type;
        let p = msg.payload;
        match t {
            b'A' => {
                if p.len() < 4 {
                    return Err(malformed(t, "shorter than multi_id, msg_id and a name"));
                }
                let multi_id = p[0];
                let msg_id = u16::from_le_bytes([p[1], p[2]]);
                let name = std::str::from_utf8(&p[3..])
                    .map_err(|_| malformed(t, "topic name is not UTF-8"))?
                    .to_string();
                self.subscribe(msg.offset, multi_id, msg_id, name);
            }
            b'D' => {
                if p.len() < 2 {
                    return Err(malformed(t, "shorter than its msg_id"));
                }
                let msg_id = u16::from_le_bytes([p[0], p[1]]);
                let record = &p[2..];
                match self.subscriptions.get(&msg_id) {
                    Some(Subscription::Dataset(index)) => {
                        let dataset = &mut self.ulog.datasets[*index];
                        let layout = dataset.layout();
                        if record.len() < layout.min_size || record.len() > layout.full_size {
                            return Err(UlogErrorKind::DataSize {
                                topic: dataset.name().to_string(),
                                msg_id,
                                size: record.len(),
                                min_size: layout.min_size,
                                full_size: layout.full_size,
                            });
                        }
                        if let Some(o) = layout.timestamp_offset {
                            let ts = le_u64(&record[o..o + 8]);
                            self.ulog.last_timestamp_us = self.ulog.last_timestamp_us.max(ts);
                        }
                        dataset.push_record(record);
                    }
                    Some(Subscription::Ignored) => {}
                    None => {
                        if self.unknown_reported.insert(msg_id) {
                            return Err(UlogErrorKind::UnknownMsgId { msg_id });
                        }
                    }
                }
            }
            b'L' | b'C' => {
                let (tag, head) = if t == b'C' { (true, 11) } else { (false, 9) };
                if p.len() < head {
                    return Err(malformed(t, format!("shorter than its {head}-byte header")));
                }
                let (tag, ts_at) = if tag {
                    (Some(u16::from_le_bytes([p[1], p[2]])), 3)
                } else {
                    (None, 1)
                };
                self.ulog.logged_messages.push(LoggedString {
                    level: p[0],
                    tag,
                    timestamp_us: le_u64(&p[ts_at..ts_at + 8]),
                    message: String::from_utf8_lossy(&p[head..]).into_owned(),
                });
            }
            b'O' => {
                if p.len() < 2 {
                    return Err(malformed(t, "shorter than its duration"));
                }
                self.ulog.dropouts.push(Dropout {
                    timestamp_us: self.ulog.last_timestamp_us,
                    duration_ms: u16::from_le_bytes([p[0], p[1]]),
                });
            }
            b'S' => self.ulog.sync_count += 1,
            b'I' | b'M' | b'P' | b'Q' => self.shared_message(msg)?,
            // 'R' (unsubscription, unused by PX4) and unknown letters: ignored, as the
            // spec asks of a parser.
            _ => {}
        }
        Ok(())
    }

    fn subscribe(&mut self, offset: usize, multi_id: u8, msg_id: u16, name: String) {
        if let Some(existing) = self.subscriptions.get(&msg_id) {
            let first = match existing {
                Subscription::Dataset(i) => self.ulog.datasets[*i].name().to_string(),
                Subscription::Ignored => "an ignored subscription".to_string(),
            };
            self.issue(
                offset,
                UlogErrorKind::DuplicateMsgId {
                    msg_id,
                    first,
                    second: name,
                },
            );
            return;
        }
        let formats = &self.ulog.formats;
        let layout = self
            .layouts
            .entry(name.clone())
            .or_insert_with(|| flatten(&name, formats).map_err(|e| e.to_string()))
            .clone();
        match layout {
            Ok(layout) => {
                self.ulog
                    .datasets
                    .push(Dataset::new(name, multi_id, msg_id, layout));
                self.subscriptions
                    .insert(msg_id, Subscription::Dataset(self.ulog.datasets.len() - 1));
            }
            Err(reason) => {
                self.subscriptions.insert(msg_id, Subscription::Ignored);
                self.issue(
                    offset,
                    UlogErrorKind::BadSubscription {
                        topic: name,
                        msg_id,
                        reason,
                    },
                );
            }
        }
    }
}

fn format_message(payload: &[u8]) -> Result<MessageFormat, UlogErrorKind> {
    let text =
        std::str::from_utf8(payload).map_err(|_| malformed(b'F', "format text is not UTF-8"))?;
    MessageFormat::parse(text).map_err(|reason| malformed(b'F', reason))
}

fn malformed(msg_type: u8, reason: impl Into<String>) -> UlogErrorKind {
    UlogErrorKind::Malformed {
        msg_type: MsgType(msg_type),
        reason: reason.into(),
    }
}

fn le_u64(b: &[u8]) -> u64 {
    let mut a = [0; 8];
    a.copy_from_slice(&b[..8]);
    u64::from_le_bytes(a)
}

fn find(haystack: &[u8], needle: &[u8]) -> Option<usize> {
    haystack.windows(needle.len()).position(|w| w == needle)
}

/// Splits `uint8_t key_len; char key[key_len]; value` with the key `"type name"`.
fn key_value(t: u8, p: &[u8]) -> Result<(&str, &str, &[u8]), UlogErrorKind> {
    let (&key_len, rest) = p
        .split_first()
        .ok_or_else(|| malformed(t, "empty message"))?;
    let key_len = usize::from(key_len);
    if rest.len() < key_len {
        return Err(malformed(
            t,
            format!("key length {key_len} exceeds the {} bytes left", rest.len()),
        ));
    }
    let key =
        std::str::from_utf8(&rest[..key_len]).map_err(|_| malformed(t, "key is not UTF-8"))?;
    let (type_name, name) = key
        .split_once(' ')
        .ok_or_else(|| malformed(t, format!("key `{key}` is not `type name`")))?;
    Ok((type_name, name, &rest[key_len..]))
}

fn info_value(t: u8, type_name: &str, v: &[u8]) -> Result<InfoValue, UlogErrorKind> {
    if type_name.starts_with("char[") {
        return Ok(InfoValue::Text(String::from_utf8_lossy(v).into_owned()));
    }
    let Some(ty) = BasicType::from_name(type_name) else {
        return Ok(InfoValue::Bytes(v.to_vec()));
    };
    if v.len() != ty.size_bytes() {
        return Err(malformed(
            t,
            format!(
                "a `{type_name}` value needs {} bytes, found {}",
                ty.size_bytes(),
                v.len()
            ),
        ));
    }
    let mut b = [0u8; 8];
    b[..v.len()].copy_from_slice(v);
    Ok(match ty {
        BasicType::Int8 => InfoValue::Int(i64::from(v[0] as i8)),
        BasicType::Int16 => InfoValue::Int(i64::from(i16::from_le_bytes([v[0], v[1]]))),
        BasicType::Int32 => InfoValue::Int(i64::from(i32::from_le_bytes([v[0], v[1], v[2], v[3]]))),
        BasicType::Int64 => InfoValue::Int(i64::from_le_bytes(b)),
        BasicType::UInt8 | BasicType::UInt16 | BasicType::UInt32 | BasicType::UInt64 => {
            InfoValue::UInt(u64::from_le_bytes(b))
        }
        BasicType::Float => InfoValue::Float(f32::from_le_bytes([v[0], v[1], v[2], v[3]])),
        BasicType::Double => InfoValue::Double(f64::from_le_bytes(b)),
        BasicType::Bool => InfoValue::Bool(v[0] != 0),
        BasicType::Char => InfoValue::Bytes(v.to_vec()),
    })
}

fn param_value(t: u8, type_name: &str, v: &[u8]) -> Result<ParamValue, UlogErrorKind> {
    let bytes: [u8; 4] = v.try_into().map_err(|_| {
        malformed(
            t,
            format!("a parameter value needs 4 bytes, found {}", v.len()),
        )
    })?;
    match type_name {
        "int32_t" => Ok(ParamValue::Int32(i32::from_le_bytes(bytes))),
        "float" => Ok(ParamValue::Float(f32::from_le_bytes(bytes))),
        other => Err(malformed(
            t,
            format!("parameter type `{other}` (only int32_t and float are allowed)"),
        )),
    }
}

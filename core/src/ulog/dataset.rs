//! One topic instance's logged records and their typed columns.

use super::format::{BasicType, FlatField, Layout};

/// All records of one subscription (topic name + `multi_id`), stored raw and decoded per
/// field on request, so memory stays at the size of the logged bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    name: String,
    multi_id: u8,
    msg_id: u16,
    layout: Layout,
    /// Records of `layout.min_size` bytes each (trailing padding cut off).
    data: Vec<u8>,
}

/// The values of one field over all records, in its logged type.
#[derive(Debug, Clone, PartialEq)]
pub enum Column {
    /// `int8_t`
    Int8(Vec<i8>),
    /// `uint8_t`
    UInt8(Vec<u8>),
    /// `int16_t`
    Int16(Vec<i16>),
    /// `uint16_t`
    UInt16(Vec<u16>),
    /// `int32_t`
    Int32(Vec<i32>),
    /// `uint32_t`
    UInt32(Vec<u32>),
    /// `int64_t`
    Int64(Vec<i64>),
    /// `uint64_t`
    UInt64(Vec<u64>),
    /// `float`
    Float(Vec<f32>),
    /// `double`
    Double(Vec<f64>),
    /// `bool` (a byte, non-zero is true)
    Bool(Vec<bool>),
    /// `char` (the raw byte)
    Char(Vec<u8>),
}

impl Column {
    /// Number of values.
    pub fn len(&self) -> usize {
        match self {
            Column::Int8(v) => v.len(),
            Column::UInt8(v) | Column::Char(v) => v.len(),
            Column::Int16(v) => v.len(),
            Column::UInt16(v) => v.len(),
            Column::Int32(v) => v.len(),
            Column::UInt32(v) => v.len(),
            Column::Int64(v) => v.len(),
            Column::UInt64(v) => v.len(),
            Column::Float(v) => v.len(),
            Column::Double(v) => v.len(),
            Column::Bool(v) => v.len(),
        }
    }

    /// True when there are no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The values as `f64`: exact for every type except 64-bit integers beyond 2^53
    /// (rounded to the nearest `f64`); `bool` is 0 or 1.
    pub fn to_f64(&self) -> Vec<f64> {
        match self {
            Column::Int8(v) => v.iter().map(|&x| f64::from(x)).collect(),
            Column::UInt8(v) | Column::Char(v) => v.iter().map(|&x| f64::from(x)).collect(),
            Column::Int16(v) => v.iter().map(|&x| f64::from(x)).collect(),
            Column::UInt16(v) => v.iter().map(|&x| f64::from(x)).collect(),
            Column::Int32(v) => v.iter().map(|&x| f64::from(x)).collect(),
            Column::UInt32(v) => v.iter().map(|&x| f64::from(x)).collect(),
            Column::Int64(v) => v.iter().map(|&x| x as f64).collect(),
            Column::UInt64(v) => v.iter().map(|&x| x as f64).collect(),
            Column::Float(v) => v.iter().map(|&x| f64::from(x)).collect(),
            Column::Double(v) => v.clone(),
            Column::Bool(v) => v.iter().map(|&x| f64::from(u8::from(x))).collect(),
        }
    }
}

impl Dataset {
    pub(super) fn new(name: String, multi_id: u8, msg_id: u16, layout: Layout) -> Dataset {
        Dataset {
            name,
            multi_id,
            msg_id,
            layout,
            data: Vec::new(),
        }
    }

    /// Appends one record; the caller has checked `record.len() >= min_size`.
    pub(super) fn push_record(&mut self, record: &[u8]) {
        self.data.extend_from_slice(&record[..self.layout.min_size]);
    }

    pub(super) fn layout(&self) -> &Layout {
        &self.layout
    }

    /// Topic (format) name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Instance of the topic (0 for the first).
    pub fn multi_id(&self) -> u8 {
        self.multi_id
    }

    /// The subscription's message id in the file.
    pub fn msg_id(&self) -> u16 {
        self.msg_id
    }

    /// The fields (flattened, padding left out), in record order.
    pub fn fields(&self) -> &[FlatField] {
        &self.layout.fields
    }

    /// Number of records.
    pub fn len(&self) -> usize {
        match self.layout.min_size {
            0 => 0,
            size => self.data.len() / size,
        }
    }

    /// True when nothing was logged.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The field called `name` (flattened name, e.g. `velocity[0]`).
    pub fn field(&self, name: &str) -> Option<&FlatField> {
        self.layout.fields.iter().find(|f| f.name == name)
    }

    /// The values of the field `name`, or `None` if the format has no such field.
    pub fn column(&self, name: &str) -> Option<Column> {
        self.field(name).map(|f| self.decode(f))
    }

    /// The values of the field `name` as `f64` (see [`Column::to_f64`]).
    pub fn f64_column(&self, name: &str) -> Option<Vec<f64>> {
        self.column(name).map(|c| c.to_f64())
    }

    /// The `uint64_t timestamp` of every record, µs, or `None` if the format has none.
    pub fn timestamps_us(&self) -> Option<Vec<u64>> {
        let offset = self.layout.timestamp_offset?;
        Some(self.records().map(|r| le_u64(r, offset)).collect())
    }

    fn records(&self) -> impl Iterator<Item = &[u8]> + '_ {
        self.data.chunks_exact(self.layout.min_size.max(1))
    }

    fn decode(&self, field: &FlatField) -> Column {
        let o = field.offset;
        let bytes = |n: usize| self.records().map(move |r| &r[o..o + n]);
        match field.ty {
            BasicType::Int8 => Column::Int8(bytes(1).map(|b| b[0] as i8).collect()),
            BasicType::UInt8 => Column::UInt8(bytes(1).map(|b| b[0]).collect()),
            BasicType::Char => Column::Char(bytes(1).map(|b| b[0]).collect()),
            BasicType::Bool => Column::Bool(bytes(1).map(|b| b[0] != 0).collect()),
            BasicType::Int16 => {
                Column::Int16(bytes(2).map(|b| i16::from_le_bytes(arr(b))).collect())
            }
            BasicType::UInt16 => {
                Column::UInt16(bytes(2).map(|b| u16::from_le_bytes(arr(b))).collect())
            }
            BasicType::Int32 => {
                Column::Int32(bytes(4).map(|b| i32::from_le_bytes(arr(b))).collect())
            }
            BasicType::UInt32 => {
                Column::UInt32(bytes(4).map(|b| u32::from_le_bytes(arr(b))).collect())
            }
            BasicType::Int64 => {
                Column::Int64(bytes(8).map(|b| i64::from_le_bytes(arr(b))).collect())
            }
            BasicType::UInt64 => {
                Column::UInt64(bytes(8).map(|b| u64::from_le_bytes(arr(b))).collect())
            }
            BasicType::Float => {
                Column::Float(bytes(4).map(|b| f32::from_le_bytes(arr(b))).collect())
            }
            BasicType::Double => {
                Column::Double(bytes(8).map(|b| f64::from_le_bytes(arr(b))).collect())
            }
        }
    }
}

/// The first `N` bytes of a slice the layout guarantees is long enough.
fn arr<const N: usize>(b: &[u8]) -> [u8; N] {
    let mut out = [0; N];
    out.copy_from_slice(&b[..N]);
    out
}

fn le_u64(record: &[u8], offset: usize) -> u64 {
    u64::from_le_bytes(arr(&record[offset..offset + 8]))
}

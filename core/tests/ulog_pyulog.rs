//! The ULog reader against pyulog, PX4's reference reader: every field of every topic,
//! information, parameters, strings and dropouts must come out identical (floats to the
//! bit), on pyulog's own appended-data test log, on a log pyulog's writer makes with every
//! type, nesting, padding and message kind, and on that log cut mid-message with data
//! appended after the cut.

#![allow(clippy::unwrap_used)]

mod ulog_support;

use cloudpilot_core::ulog::{Column, Ulog, UlogErrorKind};
use serde_json::{Value, json};
use ulog_support::{assert_same_as_pyulog, fixtures, pyulog_dump, pyulog_write, scratch};

#[test]
fn pyulogs_appended_data_sample_reads_the_same() {
    let path = fixtures().join("sample_appended_multiple.ulg");
    let ours = Ulog::parse(&std::fs::read(&path).unwrap()).unwrap();
    let dump = pyulog_dump(&path);
    let compared = assert_same_as_pyulog(&ours, &dump);
    assert_eq!(compared.datasets, 20);
    assert!(compared.values > 90_000, "{compared:?}");
    assert_eq!(ours.appended_offsets, [434369, 451825, 469281]);
    // The hard-fault dump lives in the appended sections as multi information.
    assert!(!ours.multi_info["hardfault_plain"].is_empty());
    // Multi-instance topic and array fields.
    let outputs1 = ours.dataset("actuator_outputs", 1).unwrap();
    assert_eq!(outputs1.len(), 96);
    assert!(outputs1.field("output[15]").is_some());
    // The topics the flight import reads.
    let lpos = ours.dataset("vehicle_local_position", 0).unwrap();
    assert_eq!(lpos.len(), 95);
    assert!(matches!(lpos.column("xy_valid"), Some(Column::Bool(_))));
    assert!(ours.dataset("vehicle_land_detected", 0).is_some());
    assert!(ours.issues().is_empty(), "{:?}", ours.issues());
}

fn bits32(x: f32) -> u32 {
    x.to_bits()
}

fn bits64(x: f64) -> u64 {
    x.to_bits()
}

const KITCHEN_FIELDS: [&str; 21] = [
    "timestamp",
    "i8",
    "u8",
    "i16",
    "u16",
    "i32",
    "u32",
    "i64",
    "u64",
    "f",
    "d",
    "b",
    "c",
    "v[0]",
    "v[1]",
    "v[2]",
    "pairs[0].a",
    "pairs[0].b",
    "pairs[1].a",
    "pairs[1].b",
    "flag",
];

/// A log with every basic type, arrays, nested formats (used before defined), padding in
/// the middle, inside nested types and at the end, two instances of a topic, and every
/// message kind pyulog writes.
fn kitchen_sink_spec() -> Value {
    let specials32 = [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        -0.0,
        f32::from_bits(1),
        f32::MAX,
        1.0 / 3.0,
    ];
    let specials64 = [
        f64::NAN,
        f64::NEG_INFINITY,
        -0.0,
        f64::from_bits(1),
        f64::MIN_POSITIVE,
        std::f64::consts::PI,
    ];
    let rows = |instance: i64| -> Vec<Value> {
        (0..40i64)
            .map(|k| {
                let f =
                    specials32[k as usize % specials32.len()] * if k % 2 == 0 { 1.0 } else { 0.5 };
                let d = specials64[k as usize % specials64.len()];
                json!([
                    1_000_000 + 10_000 * k + instance,
                    ([-128, 127, -1, 0][k as usize % 4]),
                    (k * 37 + instance) % 256,
                    ([i16::MIN as i64, i16::MAX as i64, -7][k as usize % 3]),
                    65535 - k,
                    ([i32::MIN as i64, i32::MAX as i64, -123456][k as usize % 3]),
                    4_294_967_295u64 - k as u64,
                    ([i64::MIN, i64::MAX, -42][k as usize % 3]),
                    ([u64::MAX, 0, 1 << 63][k as usize % 3]),
                    bits32(f),
                    bits64(d),
                    k % 2,
                    (b'A' as i64) + k % 26,
                    bits32(k as f32 * 0.1),
                    bits32(-(k as f32)),
                    bits32(1e-30 * k as f32),
                    bits32(0.25 * k as f32),
                    -(k * 100),
                    bits32(f32::NAN),
                    k * 3,
                    k % 3,
                ])
            })
            .collect()
    };
    json!({
        "start_timestamp": 999_000,
        "formats": [
            "kitchen:uint64_t timestamp;int8_t i8;uint8_t u8;int16_t i16;uint16_t u16;int32_t i32;uint32_t u32;int64_t i64;uint64_t u64;float f;double d;bool b;char c;float[3] v;uint8_t[2] _padding0;pair[2] pairs;uint8_t flag;uint8_t[5] _padding1;",
            "pair:float a;int16_t b;uint8_t[2] _padding0;",
            "simple:uint64_t timestamp;float x;",
        ],
        "info": [
            ["char[5]", "sys_name", "Cloud"],
            ["uint32_t", "ver_sw_release", 0x010e00ff],
            ["int32_t", "time_ref_utc", -3600],
            ["float", "some_float", bits32(2.5)],
        ],
        "multi_info": [
            ["char[3]", "boot", ["abc", "def"]],
            ["char[3]", "boot", ["ghi"]],
        ],
        "params": [
            ["int32_t", "SYS_AUTOSTART", 4001],
            ["float", "MPC_XY_VEL_MAX", bits32(12.0)],
        ],
        "default_params": [
            [0, "int32_t", "SYS_AUTOSTART", 0],
            [1, "float", "MPC_XY_VEL_MAX", bits32(10.0)],
        ],
        "changed_params": [[1_200_005, "float", "MPC_XY_VEL_MAX", bits32(5.0)]],
        "topics": [
            {"name": "kitchen", "multi_id": 0, "msg_id": 0, "fields": KITCHEN_FIELDS, "rows": rows(0)},
            {"name": "kitchen", "multi_id": 1, "msg_id": 1, "fields": KITCHEN_FIELDS, "rows": rows(1)},
            {"name": "simple", "multi_id": 0, "msg_id": 2, "fields": ["timestamp", "x"],
             "rows": (0..25).map(|k| json!([1_000_500 + 20_000 * k, bits32(k as f32)])).collect::<Vec<_>>()},
        ],
        "logged": [[b'6', 1_100_000, "Takeoff detected"], [b'3', 1_300_000, "error: ü"]],
        "tagged": [[b'4', 7, 1_150_000, "tagged warning"], [b'6', 9, 1_160_000, "other tag"]],
        "dropouts": [[1_250_003, 35]],
    })
}

#[test]
fn pyulog_written_log_with_every_type_and_message_kind_reads_the_same() {
    let dir = scratch("kitchen");
    let path = dir.join("kitchen.ulg");
    pyulog_write(&kitchen_sink_spec(), &path);
    let ours = Ulog::parse(&std::fs::read(&path).unwrap()).unwrap();
    let compared = assert_same_as_pyulog(&ours, &pyulog_dump(&path));
    assert_eq!(compared.datasets, 3);
    assert_eq!(compared.fields, 2 * KITCHEN_FIELDS.len() + 2);
    // Independently of pyulog: the values the spec wrote.
    let k1 = ours.dataset("kitchen", 1).unwrap();
    assert_eq!(
        k1.column("i64"),
        Some(Column::Int64(
            (0..40).map(|k| [i64::MIN, i64::MAX, -42][k % 3]).collect()
        ))
    );
    assert_eq!(
        k1.column("pairs[1].b").unwrap(),
        Column::Int16((0..40).map(|k| k * 3).collect())
    );
    assert!(k1.field("_padding0[0]").is_none() && k1.field("pairs[0]._padding0[0]").is_none());
    let f = k1.column("f").unwrap();
    let Column::Float(f) = f else { panic!("{f:?}") };
    assert!(f[0].is_nan() && f[1] == f32::INFINITY && f[3].to_bits() == (-0.0f32).to_bits());
    assert_eq!(ours.logged_messages.len(), 4);
    assert_eq!(ours.dropouts.len(), 1);
    assert_eq!(ours.dropouts[0].duration_ms, 35);
    assert!(ours.issues().is_empty(), "{:?}", ours.issues());
}

/// Offsets of the data messages (`'D'`) in a log.
fn data_message_offsets(bytes: &[u8]) -> Vec<usize> {
    let mut pos = 16;
    let mut out = Vec::new();
    while pos + 3 <= bytes.len() {
        let size = u16::from_le_bytes([bytes[pos], bytes[pos + 1]]) as usize;
        if bytes[pos + 2] == b'D' {
            out.push(pos);
        }
        pos += 3 + size;
    }
    out
}

fn message(msg_type: u8, payload: &[u8]) -> Vec<u8> {
    let mut m = (payload.len() as u16).to_le_bytes().to_vec();
    m.push(msg_type);
    m.extend_from_slice(payload);
    m
}

/// The kitchen-sink log written by pyulog in `dir`, and the offsets of its data messages.
fn kitchen_sink_log(dir: &std::path::Path) -> (Vec<u8>, Vec<usize>) {
    let base = dir.join("base.ulg");
    pyulog_write(&kitchen_sink_spec(), &base);
    let bytes = std::fs::read(&base).unwrap();
    let offsets = data_message_offsets(&bytes);
    (bytes, offsets)
}

/// The kitchen-sink log cut 5 bytes into its 60th data message, as a crash would, with
/// an appended section holding `appended` (and the flag bits saying so).
fn cut_and_append(bytes: &[u8], offsets: &[usize], appended: &[u8]) -> (Vec<u8>, usize) {
    let cut = offsets[60] + 5;
    let mut log = bytes[..cut].to_vec();
    // Flag bits (payload at 19): DATA_APPENDED and the first appended offset.
    log[19 + 8] |= 1;
    log[19 + 16..19 + 24].copy_from_slice(&(cut as u64).to_le_bytes());
    log.extend_from_slice(appended);
    (log, cut)
}

/// A new subscription (msg_id 7 of `simple`) with three records and a logged string.
fn appended_messages() -> Vec<u8> {
    let mut out = Vec::new();
    let mut sub = vec![0u8];
    sub.extend_from_slice(&7u16.to_le_bytes());
    sub.extend_from_slice(b"simple");
    out.extend(message(b'A', &sub));
    for k in 0..3u64 {
        let mut d = 7u16.to_le_bytes().to_vec();
        d.extend_from_slice(&(5_000_000 + k).to_le_bytes());
        d.extend_from_slice(&(k as f32 * -2.0).to_le_bytes());
        out.extend(message(b'D', &d));
    }
    let mut l = vec![b'0'];
    l.extend_from_slice(&5_000_100u64.to_le_bytes());
    l.extend_from_slice(b"hardfault");
    out.extend(message(b'L', &l));
    out
}

#[test]
fn data_appended_after_a_cut_message_reads_the_same() {
    let dir = scratch("appended");
    let (bytes, offsets) = kitchen_sink_log(&dir);
    let (log, cut) = cut_and_append(&bytes, &offsets, &appended_messages());
    let path = dir.join("appended.ulg");
    std::fs::write(&path, &log).unwrap();

    let ours = Ulog::parse(&log).unwrap();
    assert_same_as_pyulog(&ours, &pyulog_dump(&path));
    assert_eq!(ours.appended_offsets, [cut as u64]);
    let appended = ours.datasets().iter().find(|d| d.msg_id() == 7).unwrap();
    assert_eq!(appended.len(), 3);
    // The cut message is the one issue, reported at its offset.
    assert_eq!(ours.issues().len(), 1, "{:?}", ours.issues());
    assert_eq!(ours.issues()[0].offset, offsets[60] as u64);
    assert!(matches!(
        ours.issues()[0].kind,
        UlogErrorKind::Truncated { .. }
    ));
}

/// The spec: appended data "must be treated as if it was part of the regular Data
/// section", so records of a subscription made before the cut still count. pyulog 1.3.0
/// closes its subscriptions at the appended offset and drops them ("no subscription found
/// for message id"); this is the one place the reader departs from it.
#[test]
fn appended_records_of_earlier_subscriptions_are_kept() {
    let dir = scratch("appended-old-ids");
    let (bytes, offsets) = kitchen_sink_log(&dir);
    let mut copies = Vec::new();
    for &o in &offsets[10..13] {
        let size = u16::from_le_bytes([bytes[o], bytes[o + 1]]) as usize;
        copies.extend_from_slice(&bytes[o..o + 3 + size]);
    }
    let (log, _) = cut_and_append(&bytes, &offsets, &copies);
    let path = dir.join("appended.ulg");
    std::fs::write(&path, &log).unwrap();
    let ours = Ulog::parse(&log).unwrap();
    let dump = pyulog_dump(&path);
    let records = |v: &Value| -> usize {
        v["datasets"]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| d["fields"][0]["values"].as_array().unwrap().len())
            .sum()
    };
    let ours_total: usize = ours.datasets().iter().map(|d| d.len()).sum();
    assert_eq!(ours_total, records(&dump) + 3);
    assert_eq!(ours.issues().len(), 1, "{:?}", ours.issues());
}

//! Damaged ULog files: each refusal names the offset and the message, damage in the data
//! section is stepped over without losing the rest, and no truncation or bit flip of a
//! real log makes the reader panic.

#![allow(clippy::unwrap_used)]

use std::path::Path;

use cloudpilot_core::ulog::{Ulog, UlogErrorKind};

fn fixture() -> Vec<u8> {
    std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/ulog/sample_appended_multiple.ulg"),
    )
    .unwrap()
}

fn message(msg_type: u8, payload: &[u8]) -> Vec<u8> {
    let mut m = (payload.len() as u16).to_le_bytes().to_vec();
    m.push(msg_type);
    m.extend_from_slice(payload);
    m
}

const SYNC: [u8; 8] = [0x2f, 0x73, 0x13, 0x20, 0x25, 0x0c, 0xbb, 0x12];

/// Header, flag bits, the format `t:uint64_t timestamp;float x;`, a subscription.
fn small_log(incompat0: u8, appended: u64) -> Vec<u8> {
    let mut b = vec![0x55, 0x4c, 0x6f, 0x67, 0x01, 0x12, 0x35, 1];
    b.extend_from_slice(&1000u64.to_le_bytes());
    let mut flags = vec![0u8; 40];
    flags[8] = incompat0;
    flags[16..24].copy_from_slice(&appended.to_le_bytes());
    b.extend(message(b'B', &flags));
    b.extend(message(b'F', b"t:uint64_t timestamp;float x;"));
    b.extend(message(b'A', b"\x00\x00\x00t"));
    b
}

fn data(msg_id: u16, ts: u64, x: f32) -> Vec<u8> {
    let mut p = msg_id.to_le_bytes().to_vec();
    p.extend_from_slice(&ts.to_le_bytes());
    p.extend_from_slice(&x.to_le_bytes());
    message(b'D', &p)
}

fn err(bytes: &[u8]) -> (u64, UlogErrorKind, String) {
    let e = Ulog::parse(bytes).unwrap_err();
    (e.offset, e.kind.clone(), e.to_string())
}

#[test]
fn unreadable_files_are_refused_with_offset_and_reason() {
    let (offset, kind, text) = err(b"ULog");
    assert_eq!(
        (offset, kind),
        (0, UlogErrorKind::HeaderTooShort { len: 4 })
    );
    assert_eq!(
        text,
        "ULog offset 0: the file has 4 bytes, fewer than the 16-byte ULog header"
    );
    let mut bad = small_log(0, 0);
    bad[3] = b'X';
    assert_eq!(err(&bad).1, UlogErrorKind::BadMagic);
    assert_eq!(
        err(&small_log(0b10, 0)).1,
        UlogErrorKind::IncompatibleFlags { index: 0, value: 2 }
    );
    // The definitions section cut in the format message (at offset 16 + 43 = 59).
    let log = small_log(0, 0);
    let (offset, kind, text) = err(&log[..70]);
    assert_eq!(offset, 59);
    assert!(
        matches!(
            kind,
            UlogErrorKind::Truncated {
                needed: 32,
                available: 11,
                ..
            }
        ),
        "{kind:?}"
    );
    assert!(text.contains("'F' message cut off"), "{text}");
    // No data section at all.
    assert_eq!(err(&log[..91]).1, UlogErrorKind::NoDataSection);
    // A malformed format loses its topic only, both reported with their offsets.
    let mut bad = log[..59].to_vec();
    bad.extend(message(b'F', b"t:uint64_t timestamp;float[x] y;"));
    bad.extend(message(b'A', b"\x00\x00\x00t"));
    let ulog = Ulog::parse(&bad).unwrap();
    let issues: Vec<_> = ulog
        .issues()
        .iter()
        .map(|i| (i.offset, i.to_string()))
        .collect();
    assert_eq!(issues.len(), 2, "{issues:?}");
    assert_eq!(issues[0].0, 59);
    assert!(issues[0].1.contains("malformed 'F' message: format `t`: field `float[x] y`: array length `x` is not a number"), "{issues:?}");
    assert_eq!(issues[1].0, 94);
    assert!(
        issues[1]
            .1
            .contains("subscription of `t` (msg_id 0) ignored: type `t` is not defined"),
        "{issues:?}"
    );
    // An appended offset into the definitions section.
    let (_, kind, _) = err(&small_log(1, 20));
    assert!(
        matches!(kind, UlogErrorKind::BadAppendedOffset { appended: 20, .. }),
        "{kind:?}"
    );
    // Past the end of the file: the appended data was cut off; the rest is read.
    let mut cut = small_log(1, 10_000);
    cut.extend(data(0, 2000, 1.0));
    let ulog = Ulog::parse(&cut).unwrap();
    assert_eq!(ulog.dataset("t", 0).unwrap().len(), 1);
    assert!(matches!(
        ulog.issues()[0].kind,
        UlogErrorKind::BadAppendedOffset {
            appended: 10_000,
            ..
        }
    ));
}

#[test]
fn data_section_damage_is_stepped_over_and_listed() {
    let mut log = small_log(0, 0);
    log.extend(data(0, 2000, 1.0));
    let unknown_at = log.len();
    log.extend(data(5, 2100, 9.0));
    let short_at = log.len();
    log.extend(message(b'D', &[0, 0, 1, 2, 3]));
    // A corrupt header (type 0x00), garbage, then a sync message and good data.
    let corrupt_at = log.len();
    log.extend_from_slice(&[7, 0, 0, 0xde, 0xad, 0xbe, 0xef]);
    log.extend(message(b'S', &SYNC));
    log.extend(data(0, 3000, 2.0));
    // A last message cut off.
    let cut_at = log.len();
    log.extend_from_slice(&data(0, 4000, 3.0)[..9]);

    let ulog = Ulog::parse(&log).unwrap();
    let t = ulog.dataset("t", 0).unwrap();
    assert_eq!(t.f64_column("x").unwrap(), [1.0, 2.0]);
    assert_eq!(t.timestamps_us().unwrap(), [2000, 3000]);
    let issues: Vec<_> = ulog
        .issues()
        .iter()
        .map(|i| (i.offset as usize, i.kind.clone()))
        .collect();
    assert_eq!(issues.len(), 4, "{issues:?}");
    assert_eq!(
        issues[0],
        (unknown_at, UlogErrorKind::UnknownMsgId { msg_id: 5 })
    );
    assert!(
        matches!(&issues[1], (o, UlogErrorKind::DataSize { size: 3, min_size: 12, .. }) if *o == short_at)
    );
    assert!(
        matches!(&issues[2], (o, UlogErrorKind::Resynced { skipped: 18, .. }) if *o == corrupt_at)
    );
    assert!(matches!(&issues[3], (o, UlogErrorKind::Truncated { .. }) if *o == cut_at));
    assert_eq!(ulog.issue_count(), 4);
}

#[test]
fn a_cyclic_or_undefined_format_loses_only_its_topic() {
    let mut log = small_log(0, 0);
    let defs_end = log.len() - 7; // before the subscription message
    log.truncate(defs_end);
    log.extend(message(b'F', b"loop:uint64_t timestamp;loop2 x;"));
    log.extend(message(b'F', b"loop2:loop y;"));
    log.extend(message(b'A', b"\x00\x00\x00t"));
    log.extend(message(b'A', b"\x00\x01\x00loop"));
    log.extend(message(b'A', b"\x00\x02\x00nothing"));
    log.extend(data(0, 2000, 1.0));
    log.extend(data(1, 2000, 1.0));
    let ulog = Ulog::parse(&log).unwrap();
    assert_eq!(ulog.dataset("t", 0).unwrap().len(), 1);
    let reasons: Vec<_> = ulog.issues().iter().map(|i| i.to_string()).collect();
    assert_eq!(reasons.len(), 2, "{reasons:?}");
    assert!(
        reasons[0].contains("`loop` (msg_id 1) ignored: formats nest in a cycle"),
        "{reasons:?}"
    );
    assert!(reasons[1].contains("`nothing` (msg_id 2) ignored: type `nothing` is not defined"));
}

#[test]
fn every_truncation_keeps_the_prefix_and_never_panics() {
    let full = fixture();
    let whole = Ulog::parse(&full).unwrap();
    let lpos_total = whole.dataset("vehicle_local_position", 0).unwrap().len();
    let mut previous = 0;
    let mut data_cuts = 0;
    for len in (0..full.len()).step_by(487) {
        match Ulog::parse(&full[..len]) {
            Ok(u) => {
                data_cuts += 1;
                let n = u
                    .dataset("vehicle_local_position", 0)
                    .map_or(0, |d| d.len());
                assert!(
                    n >= previous && n <= lpos_total,
                    "cut at {len}: {n} records"
                );
                previous = n;
                assert!(u.issues().iter().all(|i| i.offset <= len as u64));
            }
            Err(e) => {
                assert!(e.offset <= len as u64, "cut at {len}: {e}");
                assert_eq!(
                    data_cuts, 0,
                    "a cut in the data section at {len} was refused: {e}"
                );
            }
        }
    }
    assert!(data_cuts > 800, "{data_cuts}");
    assert_eq!(previous, lpos_total);
}

#[test]
fn bit_flips_never_panic_and_stay_bounded() {
    let full = fixture();
    let mut state: u64 = 0x2545_f491_4f6c_dd1d;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let head = &full[..80_000];
    let (mut ok, mut refused) = (0, 0);
    for _ in 0..1500 {
        let mut bytes = head.to_vec();
        for _ in 0..1 + next() % 4 {
            let i = (next() % bytes.len() as u64) as usize;
            bytes[i] ^= 1 << (next() % 8);
        }
        match Ulog::parse(&bytes) {
            Ok(u) => {
                ok += 1;
                // Each record comes from one message of at least 3 + 2 + its size bytes.
                let records: usize = u.datasets().iter().map(|d| d.len()).sum();
                assert!(records <= bytes.len() / 5);
                assert!(u.issues().len() <= cloudpilot_core::ulog::MAX_ISSUES);
            }
            Err(e) => {
                refused += 1;
                assert!(e.offset < bytes.len() as u64, "{e}");
            }
        }
    }
    // Most flips land in the data section (the definitions are ~30 % of these bytes).
    assert!(ok > refused, "ok {ok}, refused {refused}");
}

//! pyulog as the reference for the ULog tests: runs its reader (`pyulog_dump.py`) and its
//! writer (`pyulog_write.py`) from `core/tests/fixtures/ulog/`, and compares what it read
//! with what `cloudpilot_core::ulog` read, field by field and to the bit.
//!
//! pyulog must be installed (`.ci/run` installs the pinned version); a missing pyulog
//! fails the test with the command to run, it does not skip it.

#![allow(clippy::unwrap_used, dead_code)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use cloudpilot_core::ulog::{Column, InfoValue, ParamValue, Ulog};
use serde_json::{Value, json};

pub const PYULOG_PIN: &str = "pyulog==1.3.0";

pub fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ulog")
}

/// A fresh scratch directory for one test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("ulog-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn python(script: &str, args: &[&Path]) {
    let out = Command::new("python3")
        .arg(fixtures().join(script))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}); pyulog is the reference reader"));
    assert!(
        out.status.success(),
        "{script} failed (is pyulog installed? `pip install {PYULOG_PIN}`, as .ci/run does):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// What pyulog reads from `ulg` (its dump goes to the build's scratch space, never next
/// to the log: the fixtures stay as shipped).
pub fn pyulog_dump(ulg: &Path) -> Value {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("ulog-pyulog-dumps");
    std::fs::create_dir_all(&dir).unwrap();
    // Named by the log's folder (one scratch folder per test) and name.
    let folder = ulg.parent().and_then(Path::file_name).unwrap_or_default();
    let stem = ulg.file_stem().unwrap_or_default();
    let out = dir.join(format!(
        "{}-{}.json",
        folder.to_string_lossy(),
        stem.to_string_lossy()
    ));
    python("pyulog_dump.py", &[ulg, &out]);
    serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap()
}

/// Writes `spec` (see `pyulog_write.py`) with pyulog's writer to `ulg`.
pub fn pyulog_write(spec: &Value, ulg: &Path) {
    let spec_path = ulg.with_extension("spec.json");
    std::fs::write(&spec_path, serde_json::to_string(spec).unwrap()).unwrap();
    python("pyulog_write.py", &[&spec_path, ulg]);
}

fn int(v: &Value) -> i128 {
    v.as_i64()
        .map(i128::from)
        .or_else(|| v.as_u64().map(i128::from))
        .unwrap_or_else(|| panic!("not an integer: {v}"))
}

/// A column as the integers pyulog_dump.py writes (floats as bit patterns).
pub fn column_ints(column: &Column) -> Vec<i128> {
    match column {
        Column::Int8(v) => v.iter().map(|&x| x.into()).collect(),
        Column::UInt8(v) | Column::Char(v) => v.iter().map(|&x| x.into()).collect(),
        Column::Int16(v) => v.iter().map(|&x| x.into()).collect(),
        Column::UInt16(v) => v.iter().map(|&x| x.into()).collect(),
        Column::Int32(v) => v.iter().map(|&x| x.into()).collect(),
        Column::UInt32(v) => v.iter().map(|&x| x.into()).collect(),
        Column::Int64(v) => v.iter().map(|&x| x.into()).collect(),
        Column::UInt64(v) => v.iter().map(|&x| x.into()).collect(),
        Column::Float(v) => v.iter().map(|&x| x.to_bits().into()).collect(),
        Column::Double(v) => v.iter().map(|&x| x.to_bits().into()).collect(),
        Column::Bool(v) => v.iter().map(|&x| i128::from(u8::from(x))).collect(),
    }
}

fn param_json(v: &ParamValue) -> Value {
    match v {
        ParamValue::Int32(i) => json!(["int32_t", i]),
        ParamValue::Float(f) => json!(["float", f.to_bits()]),
    }
}

fn info_json(v: &InfoValue) -> Value {
    match v {
        InfoValue::Text(s) => json!(["text", s]),
        InfoValue::Int(i) => json!(["int", i]),
        InfoValue::UInt(u) => json!(["int", u]),
        InfoValue::Float(f) => json!(["float", f.to_bits()]),
        InfoValue::Double(d) => json!(["double", d.to_bits()]),
        InfoValue::Bool(b) => json!(["int", u8::from(*b)]),
        InfoValue::Bytes(b) => json!(["bytes", b]),
    }
}

/// Counts of what was compared, so a test can check it compared something.
#[derive(Debug, Default)]
pub struct Compared {
    pub datasets: usize,
    pub fields: usize,
    pub values: usize,
}

/// Asserts that `ours` holds exactly what pyulog read (`dump`): header, flags, every field
/// of every non-empty topic instance, information, parameters, strings, dropouts.
pub fn assert_same_as_pyulog(ours: &Ulog, dump: &Value) -> Compared {
    assert_eq!(i128::from(ours.version), int(&dump["version"]), "version");
    assert_eq!(
        i128::from(ours.start_timestamp_us),
        int(&dump["start_timestamp"])
    );
    assert_eq!(
        i128::from(ours.last_timestamp_us),
        int(&dump["last_timestamp"]),
        "last timestamp"
    );
    assert_eq!(json!(ours.appended_offsets), dump["appended_offsets"]);
    assert_eq!(json!(ours.compat_flags), dump["compat_flags"]);
    assert_eq!(json!(ours.incompat_flags), dump["incompat_flags"]);
    assert_eq!(
        ours.sync_count as i128,
        int(&dump["sync_count"]),
        "sync count"
    );

    let mut compared = Compared::default();
    let theirs = dump["datasets"].as_array().unwrap();
    let non_empty: Vec<_> = ours.datasets().iter().filter(|d| !d.is_empty()).collect();
    assert_eq!(
        non_empty
            .iter()
            .map(|d| (d.name().to_string(), d.multi_id(), d.msg_id()))
            .collect::<Vec<_>>(),
        theirs
            .iter()
            .map(|d| (
                d["name"].as_str().unwrap().to_string(),
                int(&d["multi_id"]) as u8,
                int(&d["msg_id"]) as u16
            ))
            .collect::<Vec<_>>(),
        "topic instances"
    );
    for (d, t) in non_empty.iter().zip(theirs) {
        let fields = t["fields"].as_array().unwrap();
        let names: Vec<_> = d.fields().iter().map(|f| f.name.as_str()).collect();
        let their_names: Vec<_> = fields.iter().map(|f| f["name"].as_str().unwrap()).collect();
        assert_eq!(
            names,
            their_names,
            "fields of {}[{}]",
            d.name(),
            d.multi_id()
        );
        for (f, tf) in d.fields().iter().zip(fields) {
            assert_eq!(
                f.ty.name(),
                tf["type"].as_str().unwrap(),
                "type of {}",
                f.name
            );
            let ours = column_ints(&d.column(&f.name).unwrap());
            let want: Vec<i128> = tf["values"].as_array().unwrap().iter().map(int).collect();
            assert_eq!(
                ours.len(),
                want.len(),
                "{}[{}].{}: count",
                d.name(),
                d.multi_id(),
                f.name
            );
            if let Some(i) = (0..ours.len()).find(|&i| ours[i] != want[i]) {
                panic!(
                    "{}[{}].{} record {i}: ours {} (as bits/int), pyulog {}",
                    d.name(),
                    d.multi_id(),
                    f.name,
                    ours[i],
                    want[i]
                );
            }
            compared.fields += 1;
            compared.values += ours.len();
        }
        compared.datasets += 1;
    }

    let info: BTreeMap<_, _> = ours
        .info
        .iter()
        .map(|(k, v)| (k.clone(), info_json(&v.value)))
        .collect();
    assert_eq!(json!(info), dump["info"], "info messages");
    let multi: BTreeMap<_, _> = ours
        .multi_info
        .iter()
        .map(|(k, lists)| {
            let lists: Vec<Vec<Value>> = lists
                .iter()
                .map(|l| l.iter().map(info_json).collect())
                .collect();
            (k.clone(), lists)
        })
        .collect();
    assert_eq!(json!(multi), dump["multi_info"], "multi info");
    let params: BTreeMap<_, _> = ours
        .initial_parameters
        .iter()
        .map(|(k, v)| (k.clone(), param_json(v)))
        .collect();
    assert_eq!(
        json!(params),
        dump["initial_parameters"],
        "initial parameters"
    );
    let changed: Vec<_> = ours
        .changed_parameters
        .iter()
        .map(|c| json!([c.timestamp_us, c.name, param_json(&c.value)]))
        .collect();
    assert_eq!(
        json!(changed),
        dump["changed_parameters"],
        "changed parameters"
    );
    let mut defaults: BTreeMap<String, BTreeMap<String, Value>> = BTreeMap::new();
    for p in &ours.default_parameters {
        for bit in 0..8 {
            if p.default_types & (1 << bit) != 0 {
                defaults
                    .entry(bit.to_string())
                    .or_default()
                    .insert(p.name.clone(), param_json(&p.value));
            }
        }
    }
    assert_eq!(
        json!(defaults),
        dump["default_parameters"],
        "default parameters"
    );
    let logged: Vec<_> = ours
        .logged_messages
        .iter()
        .filter(|m| m.tag.is_none())
        .map(|m| json!([m.level, m.timestamp_us, m.message]))
        .collect();
    assert_eq!(json!(logged), dump["logged"], "logged strings");
    let mut tagged: BTreeMap<String, Vec<Value>> = BTreeMap::new();
    for m in &ours.logged_messages {
        if let Some(tag) = m.tag {
            tagged.entry(tag.to_string()).or_default().push(json!([
                m.level,
                m.timestamp_us,
                m.message
            ]));
        }
    }
    assert_eq!(json!(tagged), dump["tagged"], "tagged strings");
    let dropouts: Vec<_> = ours
        .dropouts
        .iter()
        .map(|d| json!([d.timestamp_us, d.duration_ms]))
        .collect();
    assert_eq!(json!(dropouts), dump["dropouts"], "dropouts");
    compared
}

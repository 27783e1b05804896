//! Reading Rerun recordings back with the Python reader (`tests/python/read_rrd.py`, .venv rerun-sdk 0.36.3).

use std::path::Path;
use std::process::Command;

use serde_json::Value;

/// The recording `rrd` as `read_rrd.py` summarises it (entities, their components and timelines), run with `py`.
pub fn read_back(py: &Path, rrd: &Path) -> Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/read_rrd.py");
    let out = Command::new(py).arg(&script).arg(rrd).output().expect("run read_rrd.py");
    assert!(out.status.success(), "read_rrd.py failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("read_rrd.py prints JSON")
}

/// One entity of a [`read_back`] summary; fails naming the entities there are when it is missing.
pub fn entity<'a>(rec: &'a Value, path: &str) -> &'a Value {
    let e = &rec["entities"][path];
    assert!(
        e.is_object(),
        "entity {path} missing; recording has {:?}",
        rec["entities"].as_object().map(|m| m.keys().collect::<Vec<_>>())
    );
    e
}

pub fn ints(v: &Value) -> Vec<i64> {
    v.as_array().expect("array").iter().map(|x| x.as_i64().expect("int")).collect()
}

pub fn floats(v: &Value) -> Vec<f64> {
    v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number")).collect()
}

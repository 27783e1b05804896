//! A second, independent MCAP reader: the Python `mcap` package (installed into `.venv` by `scripts/setup.sh`)
//! reads a log written by `s2sim convert` and checks its channel, schema, message count and JSON payloads
//! (`tests/python/read_mcap.py`). Without `.venv` the test skips loudly; `S2SIM_REQUIRE_PYTHON=1` makes that a failure.

use std::path::PathBuf;
use std::process::Command;

fn venv_python() -> Option<PathBuf> {
    let py = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".venv").join("bin").join("python");
    let ok = py.is_file()
        && Command::new(&py).args(["-c", "import mcap"]).output().map(|o| o.status.success()).unwrap_or(false);
    if ok {
        return Some(py);
    }
    if std::env::var("S2SIM_REQUIRE_PYTHON").as_deref() == Ok("1") {
        panic!(
            "S2SIM_REQUIRE_PYTHON=1 but {} (with the `mcap` package) is missing; run scripts/setup.sh",
            py.display()
        );
    }
    eprintln!(
        "\n\n!!!!! SKIPPED: {} with the Python `mcap` package is missing; run scripts/setup.sh (set S2SIM_REQUIRE_PYTHON=1 to fail instead) !!!!!\n",
        py.display()
    );
    None
}

#[test]
fn python_mcap_reads_our_scenario_log() {
    let Some(py) = venv_python() else { return };
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let scenes = root.join("scenarios").join("scenes");
    let d = std::env::temp_dir().join(format!("s2sim-it-pymcap-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let mcap = d.join("scenes.mcap");
    let out = Command::new(env!("CARGO_BIN_EXE_s2sim"))
        .args(["convert", "json", scenes.to_str().unwrap(), "--mcap", mcap.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let tokens: Vec<String> = scenarios::mcap_io::read_scenes(&mcap)
        .unwrap()
        .iter()
        .map(|m| sim::format::parse_scenario(&m.json).unwrap().token)
        .collect();
    assert!(!tokens.is_empty());
    let out = Command::new(&py)
        .arg(root.join("tests").join("python").join("read_mcap.py"))
        .arg(&mcap)
        .arg(tokens.len().to_string())
        .args(&tokens)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python reader failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON line");
    assert_eq!(summary["messages"], tokens.len());
    assert_eq!(summary["topics"], serde_json::json!(["/s2sim/scene"]));
    std::fs::remove_dir_all(&d).ok();
}

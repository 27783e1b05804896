//! Without the `viewer` feature, `s2sim view` and `score --rerun` refuse with a message naming the feature
//! (exit 2, before any scoring).
#![cfg(not(feature = "viewer"))]

use std::process::Command;

fn run(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_s2sim")).args(args).output().expect("run s2sim");
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn view_and_rerun_say_to_rebuild_with_the_feature() {
    let tmp = std::env::temp_dir().join(format!("s2sim-viewer-disabled-{}.rrd", std::process::id()));
    let rrd = tmp.to_str().unwrap();
    for args in [vec!["view", "no-such-scene.json", "--out", rrd], vec!["score", "no-such-scene.json", "--rerun", rrd]]
    {
        let (code, err) = run(&args);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert!(err.contains("--features viewer"), "{args:?}: {err}");
    }
    assert!(!tmp.exists(), "no recording is written");
}

/// `stress --rerun` in a build with `reactive` but without `viewer`: refused before any episode runs.
#[cfg(feature = "reactive")]
#[test]
fn stress_rerun_says_to_rebuild_with_the_viewer_feature() {
    let tmp = std::env::temp_dir().join(format!("s2sim-stress-rerun-disabled-{}.rrd", std::process::id()));
    let rrd = tmp.to_str().unwrap();
    let (code, err) = run(&["stress", "--env", "highway", "--episodes", "1", "--steps", "40", "--rerun", rrd]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--features \"reactive viewer\""), "{err}");
    assert!(!tmp.exists(), "no recording is written");
}

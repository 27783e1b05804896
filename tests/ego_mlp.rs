//! The learned ego-state planner end to end through the CLI: `s2sim train` on a small folder (log-disjoint split
//! written out, validation loss falls, deterministic for a seed), `score --planner ego-mlp --checkpoint`,
//! `compute-report`, and the run errors for a missing checkpoint. Needs `--features torch` (after
//! `bash scripts/setup.sh && source scripts/env.sh`); without it, `train` must say how to get it.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> TempDir {
        let dir = std::env::temp_dir().join(format!("s2sim-ego-mlp-cli-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
    fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn s2sim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_s2sim")).args(args).output().expect("run s2sim")
}

#[cfg(not(feature = "torch"))]
#[test]
fn without_the_torch_feature_train_says_how_to_get_it() {
    let dir = TempDir::new("nofeature");
    let out_path = dir.path().join("m.safetensors");
    let out = s2sim(&["train", "--scenes", dir.path().to_str().unwrap(), "--out", out_path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("built without the `torch` feature") && stderr.contains("scripts/setup.sh"), "{stderr}");
    let out = s2sim(&["compute-report", "--planner", "ego-mlp"]);
    assert_eq!(out.status.code(), Some(2));
}

/// `n` scenes on a wide straight road over 4 logs: the expert follows an arc whose curvature depends on the
/// command, at the current speed.
#[cfg(feature = "torch")]
fn write_scenes(dir: &Path, n: usize) {
    use serde_json::json;
    let cmds = ["left", "straight", "right"];
    for i in 0..n {
        let v = 2.0 + (i * 7 % 13) as f64;
        let cmd = cmds[i % 3];
        let kappa = match cmd {
            "left" => 0.03,
            "right" => -0.03,
            _ => 0.0,
        };
        let expert: Vec<[f64; 3]> = (1..=8)
            .map(|k| {
                let d = v * 0.5 * k as f64;
                if kappa == 0.0 {
                    [d, 0.0, 0.0]
                } else {
                    [(kappa * d).sin() / kappa, (1.0 - (kappa * d).cos()) / kappa, kappa * d]
                }
            })
            .collect();
        let hist: Vec<[f64; 3]> = (0..4).map(|k| [-((3 - k) as f64) * 0.5 * v, 0.0, 0.0]).collect();
        let frames: Vec<_> = (0..11).map(|k| json!({"time_s": k as f64 * 0.5, "boxes": []})).collect();
        let j = json!({
            "schema": "s2sim-scenario/1", "token": format!("s{i:03}"), "log_id": format!("log{}", i % 4),
            "ego": {"x": 0.0, "y": 0.0, "heading": 0.0, "vx": v, "vy": 0.0, "ax": 0.0, "ay": 0.0},
            "ego_history_xyh_2hz": hist,
            "driving_command": cmd,
            "map": {"drivable_areas": [{"id": "road", "type": "roadblock",
                                        "polygon": [[-100.0, -100.0], [200.0, -100.0], [200.0, 100.0], [-100.0, 100.0]]}],
                    "route_centerline": [[-100.0, 0.0], [200.0, 0.0]], "speed_limit_mps": 15.0},
            "agents": {"frames": frames},
            "candidates": [{"name": "expert", "interval_length": 0.5, "poses": expert}],
            "reference": {"mode": "pdm_closed"}
        });
        std::fs::write(dir.join(format!("s{i:03}.json")), j.to_string()).unwrap();
    }
}

#[cfg(feature = "torch")]
#[test]
fn train_then_score_and_report_through_the_cli() {
    let dir = TempDir::new("train");
    let scenes = dir.path().join("scenes");
    std::fs::create_dir_all(&scenes).unwrap();
    write_scenes(&scenes, 48);
    let ckpt = dir.path().join("m.safetensors");
    let (sc, ck) = (scenes.to_str().unwrap(), ckpt.to_str().unwrap());
    let train = |out: &str| {
        s2sim(&["train", "--scenes", sc, "--out", out, "--epochs", "60", "--seed", "3", "--val-fraction", "0.25", "--hidden-dim", "32", "--hidden-layers", "2"])
    };
    let out = train(ck);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(stderr.contains("(kept)"), "{stderr}");

    // The split: log-disjoint, every scene on one side, written next to the checkpoint.
    let split: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.path().join("m.split.json")).unwrap()).unwrap();
    assert_eq!(split["key"], "log_id");
    let logs = |k: &str| split[k].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect::<Vec<_>>();
    let (tl, vl) = (logs("train_logs"), logs("val_logs"));
    assert!(!tl.is_empty() && !vl.is_empty() && tl.iter().all(|l| !vl.contains(l)), "{split}");
    assert_eq!(logs("train_tokens").len() + logs("val_tokens").len(), 48);
    for t in logs("val_tokens") {
        let i: usize = t[1..].parse().unwrap();
        assert!(vl.contains(&format!("log{}", i % 4)), "{t} is in a validation log");
    }

    // The validation loss falls: the best epoch is far below the first.
    let hist = std::fs::read_to_string(dir.path().join("m.history.csv")).unwrap();
    let val: Vec<f64> = hist.lines().skip(1).map(|l| l.split(',').nth(2).unwrap().parse().unwrap()).collect();
    assert_eq!(val.len(), 60);
    let best = val.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(best < 0.5 * val[0], "validation L1 {} → best {best}", val[0]);

    // Same seed, same checkpoint (libtorch on 1 thread).
    let again = dir.path().join("again.safetensors");
    assert_eq!(train(again.to_str().unwrap()).status.code(), Some(0));
    assert_eq!(std::fs::read(&ckpt).unwrap(), std::fs::read(&again).unwrap(), "training is deterministic for a seed");

    // Scoring the planner: one valid row per scene, named ego-mlp.
    let out = s2sim(&["score", sc, "--planner", "ego-mlp", "--checkpoint", ck]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(stdout.lines().skip(1).filter(|l| l.contains(",ego-mlp,true,")).count(), 48, "{stdout}");

    // The compute report.
    let out = s2sim(&["compute-report", sc, "--planner", "ego-mlp", "--checkpoint", ck, "--iterations", "50", "--batch", "16"]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let report = String::from_utf8_lossy(&out.stdout);
    for want in ["| parameters | ", "batch-1 latency", "batch-1 throughput", "batch-16 throughput", "peak memory"] {
        assert!(report.contains(want), "{want} missing in\n{report}");
    }
    // 20 → 32 → 32 → 24.
    assert!(report.contains(&format!("| parameters | {} ", 20 * 32 + 32 + 32 * 32 + 32 + 32 * 24 + 24)), "{report}");

    // Run errors: no checkpoint, a missing one, a checkpoint for a planner that takes none.
    for (args, want) in [
        (vec!["score", sc, "--planner", "ego-mlp"], "planner `ego-mlp` needs a checkpoint: pass --checkpoint FILE"),
        (vec!["score", sc, "--planner", "ego-mlp", "--checkpoint", "/nonexistent/m.safetensors"], "checkpoint /nonexistent/m.safetensors: cannot read"),
        (vec!["score", sc, "--planner", "constant-velocity", "--checkpoint", ck], "planner `constant-velocity` takes no checkpoint"),
        (vec!["score", sc, "--planner", "ego-mlp", "--checkpoint", dir.path().join("m.split.json").to_str().unwrap()], "not a safetensors file"),
    ] {
        let out = s2sim(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(want), "{args:?}: {stderr}");
    }
}

//! `s2sim stress --rerun FILE.rrd` (features `reactive` and `viewer`): episodes logged to a Rerun recording, read
//! back with the independent Python reader `tests/python/read_rrd.py` (`.venv`, rerun-sdk 0.36.3).
//!
//! Needs highway-env and rerun-sdk in `.venv` (`bash scripts/setup.sh`); skips loudly without them unless
//! `S2SIM_REQUIRE_PYTHON=1`, when it fails.
#![cfg(all(feature = "reactive", feature = "viewer"))]

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::rrd::{entity, floats, ints, read_back};
use s2sim::reactive::rrd::{episode_root, EpisodeWriter};
use s2sim::reactive::{highway_env_installed, run_episode, EpisodeConfig};

/// `.venv/bin/python` with rerun-sdk 0.36.3 and highway-env, or `None` after a loud message.
fn python(test: &str) -> Option<PathBuf> {
    let py = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    let ok = py.is_file()
        && highway_env_installed()
        && Command::new(&py)
            .args(["-c", "import rerun, sys; sys.exit(0 if rerun.__version__ == '0.36.3' else 1)"])
            .status()
            .is_ok_and(|s| s.success());
    if ok {
        return Some(py);
    }
    if std::env::var("S2SIM_REQUIRE_PYTHON").as_deref() == Ok("1") {
        panic!(
            "{test}: S2SIM_REQUIRE_PYTHON=1 but .venv lacks rerun-sdk==0.36.3 or highway-env (run scripts/setup.sh)"
        );
    }
    use std::io::Write;
    let _ = writeln!(
        std::io::stderr(),
        "SKIPPED {test}: .venv lacks rerun-sdk==0.36.3 or highway-env; run `bash scripts/setup.sh`"
    );
    None
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("s2sim-stress-rerun-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn stress_rerun_logs_each_episode_on_the_sim_time_timeline() {
    let Some(py) = python("stress_rerun_logs_each_episode_on_the_sim_time_timeline") else { return };
    let dir = temp("cli");
    let rrd = dir.join("episodes.rrd");
    let out = Command::new(env!("CARGO_BIN_EXE_s2sim"))
        .args([
            "stress",
            "--env",
            "highway",
            "--planner",
            "pdm-closed",
            "--episodes",
            "2",
            "--seed",
            "3",
            "--steps",
            "40",
        ])
        .args(["--density", "1", "--rerun", rrd.to_str().unwrap()])
        .output()
        .expect("runs s2sim stress");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(stderr.contains("rerun: 2 episodes logged to"), "{stderr}");
    let rec = read_back(&py, &rrd);
    assert_eq!(rec["recordings"], 1, "one recording for the run");
    assert_eq!(rec["blueprints"], 1, "the layout is sent");
    for t in ["step", "sim_time"] {
        assert!(rec["timelines"].as_array().unwrap().iter().any(|v| v == t), "timeline {t} missing");
    }
    assert_eq!(ints(&rec["steps"]), (0..=40).collect::<Vec<i64>>());
    let all_times: Vec<f64> = (0..=40).map(|k| (k as f64 * 0.1 * 1e6).round() / 1e6).collect();
    for (index, seed) in [(0, 3), (1, 4)] {
        let root = format!("/episodes/highway/d1_a0/e{index}_s{seed}");
        // One ego footprint, one set of other vehicles and one speed sample per 0.1 s step, 0 … 4.0 s.
        for sub in ["world/ego", "world/vehicles", "plots/speed"] {
            let e = entity(&rec, &format!("{root}/{sub}"));
            assert_eq!(e["rows"], 41, "{root}/{sub}");
            assert_eq!(e["static"], false, "{root}/{sub}");
            assert_eq!(floats(&e["sim_time_s"]), all_times, "{root}/{sub}");
        }
        assert_eq!(entity(&rec, &format!("{root}/world/ego"))["labels"].as_array().unwrap().len(), 41);
        // The planner's trajectory at every replanning step (2 Hz: 0, 0.5, … 3.5 s).
        for sub in ["world/plan/reference", "world/plan/poses"] {
            let e = entity(&rec, &format!("{root}/{sub}"));
            assert_eq!(ints(&e["steps"]), (0..40).step_by(5).collect::<Vec<i64>>(), "{root}/{sub}");
        }
        // The window's map and route centerline at the window start; the path and metrics are static.
        for sub in ["world/map/lanes", "world/map/roadblocks", "world/map/route_centerline"] {
            assert_eq!(ints(&entity(&rec, &format!("{root}/{sub}"))["steps"]), vec![0], "{root}/{sub}");
        }
        for sub in ["world/ego_path", "metrics"] {
            assert_eq!(entity(&rec, &format!("{root}/{sub}"))["static"], true, "{root}/{sub}");
        }
        let vehicles = entity(&rec, &format!("{root}/world/vehicles"));
        assert!(vehicles["components"].as_array().unwrap().iter().any(|c| c.as_str().unwrap().ends_with(":strips")));
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_staged_collision_is_logged_at_the_scorers_step() {
    let Some(py) = python("a_staged_collision_is_logged_at_the_scorers_step") else { return };
    // As in tests/reactive.rs: a stopped car 100 m ahead; constant velocity at 25 m/s runs into it after ~3.8 s.
    let c = EpisodeConfig {
        env: "highway".into(),
        density: 1.0,
        aggressiveness: 0.0,
        seed: 1,
        steps: 60,
        replan_every: 5,
        fail_at_step: None,
        stage_obstacle_ahead_m: Some(100.0),
    };
    let p = planner::planner_by_name("constant-velocity").unwrap();
    let e = run_episode(&c, p.as_ref()).unwrap();
    let w = &e.windows[0];
    let first = w.collision_events.iter().find(|c| c.at_fault).expect("an at-fault collision in window 0");
    let ttc = w.ttc_violation_step.expect("TTC is violated before the collision");
    let dir = temp("lib");
    let rrd = dir.join("collision.rrd");
    let mut writer = EpisodeWriter::create(&rrd).unwrap();
    writer.log_episode(&c, 0, &e, "constant-velocity").unwrap();
    assert_eq!(writer.finish().unwrap(), 1);
    let rec = read_back(&py, &rrd);
    let root = format!("/{}", episode_root(&c, 0));
    assert_eq!(root, "/episodes/highway/d1_a0/e0_s1");
    let col = entity(&rec, &format!("{root}/world/events/collision"));
    let steps = ints(&col["steps"]);
    let contact = &w.collision_events[0];
    assert_eq!(steps[0], (w.start_step + contact.step) as i64, "the marker appears at the scorer's first contact");
    assert!(steps.contains(&((w.start_step + first.step) as i64)));
    let labels: Vec<&str> = col["labels"].as_array().unwrap().iter().map(|l| l.as_str().unwrap()).collect();
    let want = format!("at-fault collision {:.1} s: {} with {}", first.step as f64 * 0.1, first.kind, first.track);
    assert!(labels.contains(&want.as_str()), "{labels:?} lacks {want}");
    let t = entity(&rec, &format!("{root}/world/events/ttc"));
    assert_eq!(ints(&t["steps"])[0], ttc as i64);
    assert!(t["labels"][0].as_str().unwrap().starts_with("TTC violated"));
    // Two windows, [0, 40] and the tail [20, 60]: the map is logged at both starts.
    assert_eq!(ints(&entity(&rec, &format!("{root}/world/map/lanes"))["steps"]), vec![0, 20]);
    assert_eq!(entity(&rec, &format!("{root}/world/ego"))["rows"], 61);
    std::fs::remove_dir_all(&dir).ok();
}

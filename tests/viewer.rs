//! Rerun recordings (`s2sim view`, `score --rerun`), read back with an independent reader: the Python
//! `rerun-sdk` 0.36.3 (`tests/python/read_rrd.py`, `rerun.experimental.RrdReader`) from `.venv` (`scripts/setup.sh`).
//!
//! Needs `--features viewer`. Skips loudly without `.venv`/rerun-sdk unless `S2SIM_REQUIRE_PYTHON=1`, and without
//! `../shared` unless `S2SIM_REQUIRE_SHARED=1`.
#![cfg(feature = "viewer")]

use crate::common::{self, TempDir};

use std::path::{Path, PathBuf};
use std::process::Command;

use common::rrd::{entity, floats, ints, read_back};
use common::{read_json, shared_dir};
use s2sim::evaluate::evaluate_scene;
use sim::format::load_scenario;

const COLLISION_CASE: &str = "lead_vehicle_000"; // NC 0: at-fault collision at 2.4 s, TTC fails at 1.5 s
const OFF_ROAD_CASE: &str = "road_free_002"; // DAC 0
const PASSING_CASE: &str = "road_free_000"; // PDMS 1

/// `.venv/bin/python` with rerun-sdk 0.36.3, or `None` after a loud message.
fn python() -> Option<PathBuf> {
    let py = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    let ok = py.is_file()
        && Command::new(&py)
            .args(["-c", "import rerun, sys; sys.exit(0 if rerun.__version__ == '0.36.3' else 1)"])
            .status()
            .is_ok_and(|s| s.success());
    if ok {
        return Some(py);
    }
    if std::env::var("S2SIM_REQUIRE_PYTHON").as_deref() == Ok("1") {
        panic!("S2SIM_REQUIRE_PYTHON=1 but {} with rerun-sdk==0.36.3 is missing (run scripts/setup.sh)", py.display());
    }
    eprintln!(
        "\n\n!!!!! SKIPPED: {} with rerun-sdk==0.36.3 is missing; run scripts/setup.sh (set S2SIM_REQUIRE_PYTHON=1 to fail instead) !!!!!\n",
        py.display()
    );
    None
}

fn s2sim<S: AsRef<std::ffi::OsStr> + std::fmt::Debug>(args: &[S]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_s2sim")).args(args).output().expect("run s2sim");
    assert!(
        out.status.code().is_some_and(|c| c == 0),
        "s2sim {args:?} failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn scene_paths(token: &str) -> Vec<String> {
    let s = format!("/scenes/{token}");
    let c = format!("{s}/world/candidates/candidate");
    [
        format!("{s}/world/map/drivable/roadblocks"),
        format!("{s}/world/map/lanes"),
        format!("{s}/world/map/route_centerline"),
        format!("{s}/world/map/scorer_drivable_map/roadblock"),
        format!("{c}/poses"),
        format!("{c}/simulated_states"),
        format!("{c}/simulated_path"),
        format!("{c}/reference_states"),
        format!("{c}/ego"),
        format!("{s}/world/reference/ego"),
        format!("{s}/world/reference/simulated_path"),
        format!("{s}/world/reference/pdm_closed_trajectory"),
        format!("{s}/plots/speed/candidate"),
        format!("{s}/plots/lon_accel/candidate"),
        format!("{s}/plots/lon_jerk/candidate"),
        format!("{s}/plots/yaw_rate/candidate"),
        format!("{s}/metrics"),
    ]
    .into()
}

#[test]
fn view_writes_a_recording_the_python_reader_understands() {
    let Some(dir) = shared_dir("golden/navsim-v1.1") else { return };
    let Some(py) = python() else { return };
    let tmp = TempDir::new("view");
    let rrd = tmp.0.join("view.rrd");
    let case = |n: &str| dir.join(format!("{n}.json")).display().to_string();
    s2sim(&["view", &case(COLLISION_CASE), &case(OFF_ROAD_CASE), "--out", rrd.to_str().unwrap(), "--threads", "2"]);
    let rec = read_back(&py, &rrd);
    assert_eq!(rec["rerun_sdk"], "0.36.3");
    assert_eq!(rec["recordings"], 1, "one recording for the run");
    assert_eq!(rec["blueprints"], 1, "the layout is sent");
    for t in ["step", "sim_time"] {
        assert!(rec["timelines"].as_array().unwrap().iter().any(|v| v == t), "timeline {t} missing");
    }
    // 41 steps at 10 Hz: 0 … 40, 0.0 … 4.0 s.
    assert_eq!(ints(&rec["steps"]), (0..=40).collect::<Vec<i64>>());
    for token in [COLLISION_CASE, OFF_ROAD_CASE] {
        for p in scene_paths(token) {
            entity(&rec, &p);
        }
        let ego = entity(&rec, &format!("/scenes/{token}/world/candidates/candidate/ego"));
        assert_eq!(ego["rows"], 41, "{token}: one footprint per step");
        assert_eq!(ints(&ego["steps"]), (0..=40).collect::<Vec<i64>>());
        let t = floats(&ego["sim_time_s"]);
        assert_eq!(t.len(), 41);
        assert!((t[40] - 4.0).abs() < 1e-9, "{token}: last sim_time {}", t[40]);
        assert_eq!(entity(&rec, &format!("/scenes/{token}/metrics"))["static"], true);
    }
    entity(&rec, &format!("/scenes/{COLLISION_CASE}/world/agents/vehicle"));

    // The collision marker sits at the first at-fault collision: 2.4 s in the oracle's expected file.
    let exp = read_json(&dir.join(format!("{COLLISION_CASE}.expected.json")));
    let expected_s = exp["candidate"]["collision_time_s"].as_f64().expect("collision time");
    let marker = entity(&rec, &format!("/scenes/{COLLISION_CASE}/world/candidates/candidate/collision"));
    assert_eq!(marker["rows"], 1);
    assert_eq!(ints(&marker["steps"]), vec![(expected_s * 10.0).round() as i64]);
    let marker_s = floats(&marker["sim_time_s"]);
    assert!((marker_s[0] - expected_s).abs() < 1e-6, "collision marker at {marker_s:?}, expected {expected_s}");
    assert!(marker["labels"][0].as_str().unwrap_or("").contains("at-fault collision"), "{}", marker["labels"]);
    // TTC projections at the first TTC violation (1.5 s).
    let ttc_s = exp["candidate"]["ttc_infraction_time_s"].as_f64().expect("ttc time");
    let ttc = entity(&rec, &format!("/scenes/{COLLISION_CASE}/world/candidates/candidate/ttc_projection"));
    assert_eq!(ints(&ttc["steps"]), vec![(ttc_s * 10.0).round() as i64]);

    // Off-road markers at exactly the off-road steps (cleared in between), none in the collision case.
    let scenario = load_scenario(&dir.join(format!("{OFF_ROAD_CASE}.json"))).expect("scene");
    let ev = evaluate_scene(&scenario).expect("evaluates");
    let off: Vec<i64> = ev.candidates[0]
        .metrics
        .ego_areas
        .iter()
        .enumerate()
        .filter(|(_, a)| a.non_drivable_area)
        .map(|(i, _)| i as i64)
        .collect();
    assert!(!off.is_empty(), "{OFF_ROAD_CASE} leaves the road");
    let marker = entity(&rec, &format!("/scenes/{OFF_ROAD_CASE}/world/candidates/candidate/off_road"));
    let logged = ints(&marker["steps"]);
    assert!(off.iter().all(|s| logged.contains(s)), "off-road steps {off:?}, marker steps {logged:?}");
    assert!(rec["entities"].get(format!("/scenes/{OFF_ROAD_CASE}/world/candidates/candidate/collision")).is_none());
    assert!(rec["entities"].get(format!("/scenes/{COLLISION_CASE}/world/candidates/candidate/off_road")).is_none());
}

#[test]
fn score_rerun_logs_only_failed_scenes_unless_all() {
    let Some(dir) = shared_dir("golden/navsim-v1.1") else { return };
    let Some(py) = python() else { return };
    let tmp = TempDir::new("score");
    let case = |n: &str| dir.join(format!("{n}.json")).display().to_string();
    let cases = [case(COLLISION_CASE), case(OFF_ROAD_CASE), case(PASSING_CASE)];
    let scenes_in = |rrd: &Path| -> Vec<String> {
        let rec = read_back(&py, rrd);
        let mut tokens: Vec<String> = rec["entities"]
            .as_object()
            .unwrap()
            .keys()
            .filter_map(|p| p.strip_prefix("/scenes/"))
            .filter_map(|p| p.split('/').next())
            .map(String::from)
            .collect();
        tokens.sort();
        tokens.dedup();
        tokens
    };
    let failed = tmp.0.join("failed.rrd");
    let mut args: Vec<&str> = vec!["score"];
    args.extend(cases.iter().map(|s| s.as_str()));
    let with = |extra: &[&str]| -> Vec<String> { args.iter().chain(extra).map(|s| s.to_string()).collect() };
    let out = s2sim(&with(&["--rerun", failed.to_str().unwrap(), "--threads", "2"]));
    let csv = String::from_utf8_lossy(&out.stdout);
    assert!(csv.contains(PASSING_CASE), "rows are still written: {csv}");
    assert_eq!(scenes_in(&failed), vec![COLLISION_CASE.to_string(), OFF_ROAD_CASE.to_string()]);

    let all = tmp.0.join("all.rrd");
    s2sim(&with(&["--rerun", all.to_str().unwrap(), "--rerun-filter", "all", "--threads", "1"]));
    let mut expected = vec![COLLISION_CASE.to_string(), OFF_ROAD_CASE.to_string(), PASSING_CASE.to_string()];
    expected.sort();
    assert_eq!(scenes_in(&all), expected);

    // A threshold of 0 logs nothing (no PDMS is below 0): the file is still a valid, empty recording.
    let none = tmp.0.join("none.rrd");
    s2sim(&with(&["--rerun", none.to_str().unwrap(), "--rerun-threshold", "0"]));
    assert!(scenes_in(&none).is_empty());
}

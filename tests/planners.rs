//! Planners on hand-made scenes: constant velocity is exact and scores perfectly on an empty straight road, log
//! replay reproduces the expert, PDM-Closed as a planner follows its reference, and the submission round trip
//! (`plan` → file → `score --submission`) gives the same rows as `score --planner`.

use crate::common::TempDir;
use std::path::Path;
use std::process::{Command, Output};

use serde_json::{json, Value};

use s2sim::plan::{scene_rows_from, CandidateSource};
use s2sim::submission::{Submission, SUBMISSION_SCHEMA};
use sim::format::parse_scenario;
use sim::Scenario;

/// A straight road along the world heading `heading` (simple map form, 8 m wide, speed limit 15 m/s), ego at
/// `origin` with body-frame speed `v`; `lead` adds a car 25 m ahead at 6 m/s; `expert` adds an `expert` candidate
/// (braking gently) beside a `stop` candidate.
fn scene_json(token: &str, v: f64, heading: f64, lead: bool, expert: bool) -> Value {
    let (s, c) = heading.sin_cos();
    let origin = [100.0, -40.0];
    let w = |x: f64, y: f64| [origin[0] + x * c - y * s, origin[1] + x * s + y * c];
    let road = vec![w(-60.0, -4.0), w(250.0, -4.0), w(250.0, 4.0), w(-60.0, 4.0)];
    let frames: Vec<Value> = (0..11)
        .map(|k| {
            let t = k as f64 * 0.5;
            let boxes: Vec<Value> = if lead {
                let p = w(25.0 + 6.0 * t, 0.0);
                vec![json!({"id": "lead", "type": "vehicle", "x": p[0], "y": p[1], "heading": heading,
                            "length": 4.5, "width": 1.9, "height": 1.5, "vx": 6.0 * c, "vy": 6.0 * s})]
            } else {
                vec![]
            };
            json!({"time_s": t, "boxes": boxes})
        })
        .collect();
    let mut candidates = vec![json!({"name": "stop", "interval_length": 0.5, "poses": vec![[0.0, 0.0, 0.0]; 8]})];
    if expert {
        // x(t) = v t − 0.25 t², a slight drift left and yaw.
        let poses: Vec<[f64; 3]> =
            (1..=8).map(|k| k as f64 * 0.5).map(|t| [v * t - 0.25 * t * t, 0.01 * t * t, 0.002 * t]).collect();
        candidates.push(json!({"name": "expert", "interval_length": 0.5, "poses": poses}));
    }
    let o = w(0.0, 0.0);
    json!({
        "schema": "s2sim-scenario/1", "token": token, "log_id": "hand-made",
        "ego": {"x": o[0], "y": o[1], "heading": heading, "vx": v, "vy": 0.0, "ax": 0.0, "ay": 0.0},
        "ego_history_xyh_2hz": (0..4).map(|k| { let p = w(-(3 - k) as f64 * 0.5 * v, 0.0); [p[0], p[1], heading] }).collect::<Vec<_>>(),
        "driving_command": "straight",
        "map": {"drivable_areas": [{"id": "road", "type": "roadblock", "polygon": road}],
                "route_centerline": [w(-60.0, 0.0), w(250.0, 0.0)], "speed_limit_mps": 15.0},
        "agents": {"frames": frames},
        "candidates": candidates,
        "reference": {"mode": "pdm_closed"}
    })
}

fn scene(token: &str, v: f64, heading: f64, lead: bool, expert: bool) -> Scenario {
    parse_scenario(scene_json(token, v, heading, lead, expert).to_string().as_bytes()).expect("valid scene")
}

fn s2sim(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_s2sim")).args(args).output().expect("s2sim runs")
}

fn os<S: AsRef<std::ffi::OsStr> + ?Sized>(s: &S) -> &std::ffi::OsStr {
    s.as_ref()
}

/// Writes the test folder: an empty road, a lead car, both with the expert, and one scene without it.
fn write_scenes(dir: &Path) {
    for (name, v, heading, lead, expert) in
        [("a_empty", 10.0, 0.0, false, true), ("b_lead", 9.0, 1.1, true, true), ("c_no_expert", 8.0, -2.0, true, false)]
    {
        std::fs::write(dir.join(format!("{name}.json")), scene_json(name, v, heading, lead, expert).to_string())
            .unwrap();
    }
}

#[test]
fn constant_velocity_is_exact_and_scores_perfectly_on_an_empty_straight_road() {
    let cv = planner::planner_by_name("constant-velocity").unwrap();
    for heading in [0.0, 0.8, 3.0] {
        // At the speed limit (15 m/s): PDM-Closed, the EP reference, cannot go faster.
        let s = scene("empty", 15.0, heading, false, false);
        let t = planner::plan_scenario(cv.as_ref(), &s, None).unwrap();
        let want: Vec<[f64; 3]> = (0..8).map(|k| [(k + 1) as f64 * 0.5 * 15.0, 0.0, 0.0]).collect();
        let got: Vec<[f64; 3]> = t.poses.iter().map(|p| [p.x, p.y, p.heading]).collect();
        assert_eq!(got, want);
        assert_eq!(t.interval_length_s, 0.5);

        let rows = scene_rows_from(s, CandidateSource::Planner(cv.as_ref()), None, None);
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].candidate, "constant-velocity");
        let m = rows[0].result.as_ref().expect("valid row");
        assert_eq!((m.nc, m.dac, m.ddc, m.ttc, m.comfort), (1.0, 1.0, 1.0, 1.0, 1.0), "heading {heading}: {m:?}");
        // PDM-Closed brakes on its first step (phantom leader), so constant velocity progresses at least as far.
        assert_eq!(m.ep, 1.0, "{m:?}");
        assert_eq!(m.pdms, 1.0);
    }
}

#[test]
fn log_replay_reproduces_the_expert() {
    let lr = planner::planner_by_name("log-replay").unwrap();
    let s = scene("lead", 9.0, 1.1, true, true);
    let expert = s.candidates.iter().find(|c| c.name == "expert").unwrap().trajectory.clone();
    assert_eq!(planner::plan_scenario(lr.as_ref(), &s, None).unwrap(), expert);

    // Its row has the same scores as the file's own `expert` candidate.
    let own = scene_rows_from(s.clone(), CandidateSource::Files, None, None);
    let own = own.iter().find(|r| r.candidate == "expert").unwrap();
    let replay = scene_rows_from(s, CandidateSource::Planner(lr.as_ref()), None, None);
    assert_eq!(replay.len(), 1);
    assert_eq!(replay[0].candidate, "log-replay");
    assert_eq!(replay[0].result, own.result);

    // No expert: one invalid row naming what the scene has.
    let rows = scene_rows_from(scene("x", 8.0, 0.0, false, false), CandidateSource::Planner(lr.as_ref()), None, None);
    assert_eq!(rows.len(), 1);
    let e = rows[0].result.as_ref().unwrap_err();
    assert!(matches!(e, s2sim::EvalError::Planner { planner, .. } if planner == "log-replay"), "{e:?}");
    let e = e.to_string();
    assert!(
        e.starts_with("planner `log-replay`: log replay: the scene has no candidate named `expert` (it has: stop)"),
        "{e}"
    );
}

#[test]
fn pdm_closed_planner_follows_its_reference() {
    let pdm = planner::planner_by_name("pdm-closed").unwrap();
    for lead in [false, true] {
        let s = scene("p", 9.0, 1.1, lead, false);
        let prepared = sim::prepare::prepare(&s).unwrap();
        let reference = planner::pdm_closed(&s, &prepared).unwrap();
        let t = planner::plan_scenario(pdm.as_ref(), &s, Some(&prepared)).unwrap();
        for (k, p) in t.poses.iter().enumerate() {
            let w = s.ego.rear_axle.compose(p);
            let r = reference.trajectory_10hz[5 * (k + 1)];
            assert!((w.x - r.x).hypot(w.y - r.y) < 1e-9, "pose {k}: {w:?} vs {r:?}");
        }
        let rows = scene_rows_from(s, CandidateSource::Planner(pdm.as_ref()), None, None);
        let m = rows[0].result.as_ref().expect("valid row");
        assert_eq!((m.nc, m.dac), (1.0, 1.0), "lead {lead}: {m:?}");
        // Scored from 8 poses rather than from its 51 states, it progresses about as far as the reference does.
        assert!(m.ep > 0.97, "lead {lead}: {m:?}");
    }
}

#[test]
fn submission_round_trip_gives_the_same_rows_as_the_planner() {
    let dir = TempDir::new("roundtrip");
    let scenes = dir.path().join("scenes");
    std::fs::create_dir_all(&scenes).unwrap();
    write_scenes(&scenes);
    for (name, all_planned) in [("constant-velocity", true), ("log-replay", false), ("pdm-closed", true)] {
        let sub = dir.path().join(format!("{name}.json"));
        let out = s2sim(&[os("plan"), scenes.as_os_str(), os("--planner"), os(name), os("--out"), sub.as_os_str()]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(if all_planned { 0 } else { 1 }), "{name}: {stderr}");
        let submission = Submission::load(&sub).unwrap();
        assert_eq!(submission.schema, SUBMISSION_SCHEMA);
        assert_eq!(submission.planner, name);
        let tokens: Vec<&str> = submission.trajectories.keys().map(|s| s.as_str()).collect();
        if all_planned {
            assert_eq!(tokens, ["a_empty", "b_lead", "c_no_expert"]);
            assert!(submission.failures.is_empty());
        } else {
            assert_eq!(tokens, ["a_empty", "b_lead"]);
            assert!(submission.failures["c_no_expert"].contains("no candidate named `expert`"));
            assert!(stderr.contains("c_no_expert"), "{stderr}");
        }
        for t in submission.trajectories.values() {
            assert_eq!((t.interval_length, t.poses.len()), (0.5, 8));
        }

        let by_planner =
            s2sim(&[os("score"), scenes.as_os_str(), os("--planner"), os(name), os("--format"), os("json")]);
        let by_file =
            s2sim(&[os("score"), scenes.as_os_str(), os("--submission"), sub.as_os_str(), os("--format"), os("json")]);
        assert_eq!(by_planner.status.code(), Some(if all_planned { 0 } else { 1 }), "{name}");
        assert_eq!(by_file.status.code(), by_planner.status.code(), "{name}");
        assert!(!by_planner.stdout.is_empty());
        assert_eq!(String::from_utf8_lossy(&by_file.stdout), String::from_utf8_lossy(&by_planner.stdout), "{name}");
        let rows: Value = serde_json::from_slice(&by_file.stdout).unwrap();
        let rows = rows["rows"].as_array().unwrap();
        assert_eq!(rows.len(), 3);
        assert!(rows.iter().all(|r| r["candidate"] == name), "{name}: {rows:?}");
        assert!(!String::from_utf8_lossy(&by_file.stderr).contains("warning"));
    }
}

#[test]
fn submission_with_a_missing_and_an_extra_token() {
    let dir = TempDir::new("missing");
    let scenes = dir.path().join("scenes");
    std::fs::create_dir_all(&scenes).unwrap();
    write_scenes(&scenes);
    let poses: Vec<[f64; 3]> = (1..=8).map(|k| [k as f64 * 4.0, 0.0, 0.0]).collect();
    let sub = json!({"schema": "s2sim-submission/1", "planner": "external",
        "trajectories": {"a_empty": {"interval_length": 0.5, "poses": poses},
                         "c_no_expert": {"interval_length": 0.5, "poses": poses, "float32": true},
                         "zz_not_a_scene": {"interval_length": 0.5, "poses": poses}}});
    let path = dir.path().join("sub.json");
    std::fs::write(&path, sub.to_string()).unwrap();
    let out = s2sim(&[os("score"), scenes.as_os_str(), os("--submission"), path.as_os_str()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stdout}\n{stderr}");
    let lines: Vec<&str> = stdout.lines().collect();
    assert!(lines[1].starts_with("a_empty,external,true,"), "{stdout}");
    assert!(
        lines[2].starts_with("b_lead,external,false,")
            && lines[2].contains("no trajectory for scene `b_lead` (the submission does not hold this token)"),
        "{stdout}"
    );
    assert!(lines[3].starts_with("c_no_expert,external,true,"), "{stdout}");
    assert!(
        stderr.contains("warning: the submission holds 1 token(s) that no scored scene has (ignored): zz_not_a_scene"),
        "{stderr}"
    );

    // A trajectory that does not span 4 s invalidates its scene's row only.
    let mut bad = sub.clone();
    bad["trajectories"]["a_empty"]["poses"] = json!([[1.0, 0.0, 0.0]]);
    std::fs::write(&path, bad.to_string()).unwrap();
    let out = s2sim(&[os("score"), scenes.as_os_str(), os("--submission"), path.as_os_str()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.lines().nth(1).unwrap().contains("submission: trajectories.a_empty: 1 poses at 0.5 s span 0.5 s"),
        "{stdout}"
    );
    assert!(stdout.lines().nth(3).unwrap().starts_with("c_no_expert,external,true,"), "{stdout}");

    // A file that is not a submission is a run error.
    std::fs::write(&path, r#"{"schema": "s2sim-scenario/1", "planner": "x", "trajectories": {}}"#).unwrap();
    let out = s2sim(&[os("score"), scenes.as_os_str(), os("--submission"), path.as_os_str()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown schema `s2sim-scenario/1`"));
}

#[test]
fn unknown_planner_name_lists_the_valid_ones() {
    let dir = TempDir::new("unknown");
    write_scenes(dir.path());
    let valid = if cfg!(feature = "torch") {
        "constant-velocity, log-replay, pdm-closed, ego-mlp, s2planner"
    } else {
        "constant-velocity, log-replay, pdm-closed"
    };
    let want = &format!("unknown planner `no-such-planner`; valid names: {valid}");
    for args in [
        vec![os("score"), dir.path().as_os_str(), os("--planner"), os("no-such-planner")],
        vec![
            os("plan"),
            dir.path().as_os_str(),
            os("--planner"),
            os("no-such-planner"),
            os("--out"),
            os("/nonexistent/x.json"),
        ],
    ] {
        let out = s2sim(&args);
        assert_eq!(out.status.code(), Some(2));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(want), "{stderr}");
    }
    let e = planner::planner_by_name("no-such-planner").err().unwrap();
    assert_eq!(&e.to_string(), want);
    // --planner and --submission exclude each other.
    let out = s2sim(&[
        os("score"),
        dir.path().as_os_str(),
        os("--planner"),
        os("log-replay"),
        os("--submission"),
        os("x.json"),
    ]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn default_scores_the_files_candidates() {
    let dir = TempDir::new("default");
    write_scenes(dir.path());
    let out = s2sim(&[os("score"), dir.path().as_os_str()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let names: Vec<&str> =
        stdout.lines().skip(1).filter(|l| !l.starts_with("average")).map(|l| l.split(',').nth(1).unwrap()).collect();
    assert_eq!(names, ["stop", "expert", "stop", "expert", "stop"], "{stdout}");
}

#[test]
fn submission_file_reads_back_identically() {
    let mut s = Submission::new("p \"quoted\"");
    let t = sim::scenario::Trajectory {
        interval_length_s: 0.5,
        poses: (1..=8).map(|k| sim::Pose2::new(0.1 * k as f64, 1.0 / 3.0, -1e-17 * k as f64)).collect(),
    };
    s.trajectories.insert("b".into(), s2sim::submission::SubmittedTrajectory::from_trajectory(&t));
    s.trajectories.insert("a\nnewline".into(), s2sim::submission::SubmittedTrajectory::from_trajectory(&t));
    let bytes = s.to_json();
    let text = String::from_utf8(bytes.clone()).unwrap();
    assert_eq!(text.lines().count(), 8, "one line per token:\n{text}");
    let back = Submission::parse(&bytes).unwrap();
    assert_eq!(back, s);
    assert_eq!(back.trajectory_for("b").unwrap(), t);
    s.failures.insert("c".into(), "why".into());
    assert_eq!(Submission::parse(&s.to_json()).unwrap(), s);
    assert_eq!(Submission::parse(&Submission::new("empty").to_json()).unwrap(), Submission::new("empty"));
}

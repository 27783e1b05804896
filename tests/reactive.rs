//! `s2sim stress` (feature `reactive`): closed-loop episodes in highway-env through pyo3.
//!
//! Needs the Python side (`bash scripts/setup.sh`: `.venv` with highway-env). Without it every test here skips
//! loudly, unless `S2SIM_REQUIRE_PYTHON=1`, when it fails.
#![cfg(feature = "reactive")]

use s2sim::reactive::{highway_env_installed, run_episode, summarize, Episode, EpisodeConfig};
use sim::state::idx;

fn python_ready(test: &str) -> bool {
    if highway_env_installed() {
        return true;
    }
    if std::env::var("S2SIM_REQUIRE_PYTHON").as_deref() == Ok("1") {
        panic!("{test}: highway-env is not installed in .venv (S2SIM_REQUIRE_PYTHON=1); run `bash scripts/setup.sh`");
    }
    // Straight to the process's stderr, past libtest's capture, so the skip shows in a normal `cargo test`.
    use std::io::Write;
    let _ = writeln!(
        std::io::stderr(),
        "SKIPPED {test}: highway-env is not installed in .venv; run `bash scripts/setup.sh`"
    );
    false
}

fn config(env: &str, seed: u64, steps: usize) -> EpisodeConfig {
    EpisodeConfig {
        env: env.into(),
        density: 1.0,
        aggressiveness: 0.0,
        seed,
        steps,
        replan_every: 5,
        fail_at_step: None,
        stage_obstacle_ahead_m: None,
    }
}

fn episode(c: &EpisodeConfig, planner: &str) -> Episode {
    let p = planner::planner_by_name(planner).unwrap();
    run_episode(c, p.as_ref()).unwrap_or_else(|e| panic!("{} with {planner}: {e}", c.env))
}

/// The ego highway-env reports after every step is s2sim's simulated state (rear axle, s2sim frame).
fn assert_in_step(e: &Episode, what: &str) {
    assert_eq!(e.states.len(), e.env_ego.len(), "{what}");
    for (k, (s, h)) in e.states.iter().zip(&e.env_ego).enumerate() {
        let ours = [s[idx::X], s[idx::Y], s[idx::HEADING], s[idx::VELOCITY_X]];
        for c in 0..4 {
            assert!((ours[c] - h[c]).abs() < 1e-9, "{what}: step {k} column {c}: s2sim {ours:?} vs highway-env {h:?}");
        }
    }
}

#[test]
fn every_environment_runs_closed_loop_in_step_with_highway_env() {
    if !python_ready("every_environment_runs_closed_loop_in_step_with_highway_env") {
        return;
    }
    for env in ["highway", "merge", "roundabout", "intersection"] {
        for planner in ["constant-velocity", "pdm-closed"] {
            let c = config(env, 3, 45);
            let e = episode(&c, planner);
            let what = format!("{env}/{planner}");
            assert_eq!(e.states.len(), 46, "{what}");
            assert_in_step(&e, &what);
            // The ego moved (all four start the ego with speed > 0).
            let d = (e.states[45][idx::X] - e.states[0][idx::X]).hypot(e.states[45][idx::Y] - e.states[0][idx::Y]);
            assert!(d > 5.0, "{what}: the ego moved only {d} m");
            // Two windows: [0, 40] and the tail [5, 45].
            assert_eq!(e.windows.len(), 2, "{what}");
            let s = summarize(&e);
            for v in [s.nc, s.dac, s.ttc, s.comfort, s.ep, s.pdms, s.progress_m] {
                assert!(v.is_finite(), "{what}: {s:?}");
            }
            assert!(s.progress_m > 0.0, "{what}: {s:?}");
            // PDM-Closed follows the route centerline and stays on the lanes (constant velocity drives straight
            // into the roundabout's central island, off-road, as it should be scored).
            if planner == "pdm-closed" {
                assert_eq!(s.dac, 1.0, "{what}: PDM-Closed stays on highway-env's lanes: {s:?}");
            }
            eprintln!("{what}: {s:?}");
            for w in &e.windows {
                if let Some(k) = w.first_off_road_step {
                    let st = &e.states[w.start_step + k];
                    eprintln!("  off road at step {}: {:?}", w.start_step + k, &st[..4]);
                }
            }
        }
    }
}

#[test]
fn a_staged_collision_is_reported_by_the_scorer() {
    if !python_ready("a_staged_collision_is_reported_by_the_scorer") {
        return;
    }
    // A stopped car 100 m ahead (centre to centre); constant velocity at 25 m/s drives into it after ~3.8 s.
    let mut c = config("highway", 1, 60);
    c.stage_obstacle_ahead_m = Some(100.0);
    let e = episode(&c, "constant-velocity");
    assert_in_step(&e, "staged collision");
    let w = &e.windows[0];
    eprintln!("constant-velocity: {w:?}");
    assert!(w.at_fault_collisions >= 1, "{w:?}");
    assert_eq!(w.nc, 0.0, "{w:?}");
    assert_eq!(w.pdms, 0.0, "{w:?}");
    assert!(e.env_crashed, "highway-env saw the crash too");
    // The same staging with PDM-Closed runs in step too (whether it stops in time is what a sweep measures).
    let p = episode(&c, "pdm-closed");
    assert_in_step(&p, "staged collision, pdm-closed");
    eprintln!("pdm-closed: {:?}", p.windows);
}

#[test]
fn python_failures_end_the_episode_and_the_interpreter_keeps_working() {
    if !python_ready("python_failures_end_the_episode_and_the_interpreter_keeps_working") {
        return;
    }
    let p = planner::planner_by_name("constant-velocity").unwrap();
    let mut c = config("merge", 0, 40);
    c.fail_at_step = Some(7);
    let err = run_episode(&c, p.as_ref()).unwrap_err();
    assert!(err.contains("RuntimeError") && err.contains("injected failure at step 7"), "{err}");
    let bad = config("no-such-env", 0, 40);
    let err = run_episode(&bad, p.as_ref()).unwrap_err();
    assert!(err.contains("unknown environment"), "{err}");
    // The next episode runs normally.
    let e = episode(&config("merge", 0, 40), "constant-velocity");
    assert_in_step(&e, "after failures");
}

#[test]
fn same_seed_same_numbers() {
    if !python_ready("same_seed_same_numbers") {
        return;
    }
    let mut c = config("highway", 11, 50);
    c.density = 1.5;
    c.aggressiveness = 0.5;
    let a = episode(&c, "pdm-closed");
    let b = episode(&c, "pdm-closed");
    assert_eq!(a.states, b.states);
    let (sa, sb) = (summarize(&a), summarize(&b));
    assert_eq!(
        (sa.nc, sa.dac, sa.ttc, sa.comfort, sa.ep, sa.pdms),
        (sb.nc, sb.dac, sb.ttc, sb.comfort, sb.ep, sb.pdms)
    );
    let other = episode(&config("highway", 12, 50), "pdm-closed");
    assert_ne!(a.states, other.states, "another seed, another episode");
}

fn stress_cli(venv: Option<&str>, args: &[&str]) -> (Option<i32>, String, String) {
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_s2sim"));
    cmd.arg("stress").args(args);
    if let Some(v) = venv {
        cmd.env("S2SIM_VENV", v);
    }
    let out = cmd.output().expect("running s2sim stress");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn cli_sweep_goes_on_after_an_error_row() {
    if !python_ready("cli_sweep_goes_on_after_an_error_row") {
        return;
    }
    let (code, stdout, stderr) = stress_cli(
        None,
        &["--env", "no-such-env", "merge", "--planner", "constant-velocity", "--episodes", "1", "--steps", "40"],
    );
    assert_eq!(code, Some(1), "{stdout}\n{stderr}");
    let rows: Vec<&str> = stdout.lines().filter(|l| l.starts_with("no-such-env,") || l.starts_with("merge,")).collect();
    assert_eq!(rows.len(), 2, "{stdout}");
    assert!(rows[0].contains("unknown environment"), "{}", rows[0]);
    assert!(rows[1].ends_with(','), "the merge episode is valid: {}", rows[1]);
    assert!(stdout.contains("| merge | 1 | 0 | 1 | 0 |"), "{stdout}");
}

/// `PATH` without the folders of virtual environments (a `pyvenv.cfg` beside them): an embedded interpreter finds
/// its prefix through the `python3` on `PATH`, so with `.venv/bin` there (as `source scripts/env.sh` puts it) it
/// would use the venv whatever `S2SIM_VENV` says.
fn path_without_venvs() -> std::ffi::OsString {
    let path = std::env::var_os("PATH").unwrap_or_default();
    let kept: Vec<std::path::PathBuf> =
        std::env::split_paths(&path).filter(|d| !d.parent().is_some_and(|v| v.join("pyvenv.cfg").is_file())).collect();
    std::env::join_paths(kept).expect("PATH entries came from PATH")
}

#[test]
fn a_missing_python_package_gives_error_rows_not_a_crash() {
    // No venv at all, and none reachable through PATH, VIRTUAL_ENV or PYTHONPATH: the embedded interpreter is the
    // base one, without highway-env (`bash scripts/setup.sh` installs it only into .venv).
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_s2sim"))
        .args(["stress", "--env", "highway", "--planner", "constant-velocity", "--episodes", "2", "--steps", "40"])
        .env("S2SIM_VENV", "/nonexistent-s2sim-venv")
        .env("PATH", path_without_venvs())
        .env_remove("VIRTUAL_ENV")
        .env_remove("PYTHONPATH")
        .env_remove("PYTHONHOME")
        .env("PYTHONNOUSERSITE", "1")
        .output()
        .expect("running s2sim stress");
    let (code, stdout, stderr) =
        (out.status.code(), String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    // Should the base interpreter itself have highway-env, this test cannot check anything: say so, and fail
    // where the Python side is required (CI) instead of passing.
    if stdout.lines().any(|l| l.starts_with("highway,") && l.ends_with(',')) {
        let why = "the base interpreter (outside .venv) imports highway-env, so no package is missing";
        if std::env::var("S2SIM_REQUIRE_PYTHON").as_deref() == Ok("1") {
            panic!("a_missing_python_package_gives_error_rows_not_a_crash: {why}\n{stdout}");
        }
        use std::io::Write;
        let _ = writeln!(std::io::stderr(), "SKIPPED a_missing_python_package_gives_error_rows_not_a_crash: {why}");
        return;
    }
    assert_eq!(code, Some(1), "{stdout}\n{stderr}");
    let rows: Vec<&str> = stdout.lines().filter(|l| l.starts_with("highway,")).collect();
    assert_eq!(rows.len(), 2, "{stdout}");
    for r in rows {
        assert!(r.contains("ModuleNotFoundError") && r.contains("scripts/setup.sh"), "{r}");
    }
}

#[test]
fn roundabout_route_centerline_runs_through_the_entry_and_past_the_exit() {
    if !python_ready("roundabout_route_centerline_runs_through_the_entry_and_past_the_exit") {
        return;
    }
    // The ego starts 2.5 m before the end of the straight access lane `ser>ses`, then takes the sine entry
    // `ses>se`, the roundabout's outer lane and the exit `nx>nxs` (its planned route), which goes on as `nxs>nxr`.
    // Seeds 0 and 2: before the lane-linking fix the window-0 centerline ended 4.5 m ahead (PDM-Closed braked to
    // 3 m of progress in 4 s) and seed 2 left the road.
    for seed in [0, 2] {
        let e = episode(&config("roundabout", seed, 120), "pdm-closed");
        assert_in_step(&e, "roundabout");
        let w0 = &e.windows[0];
        let line = sim::Polyline::new(w0.centerline.clone());
        let s0 = &e.states[0];
        let ahead = line.length() - line.project(&sim::Point::new(s0[idx::X], s0[idx::Y]));
        assert!(ahead > 100.0, "seed {seed}: window-0 centerline ends {ahead:.1} m ahead of the ego");
        assert!(w0.raw_progress_m > 15.0, "seed {seed}: window 0 progress {:.1} m", w0.raw_progress_m);
        // The last window's centerline reaches past the exit node (y = 50 m, s2sim frame) onto `nxs>nxr`.
        let last = e.windows.last().unwrap();
        let far = last.centerline.iter().map(|p| p.y).fold(f64::MIN, f64::max);
        assert!(far > 100.0, "seed {seed}: the last window's centerline stops at y = {far:.1} m");
        let s = summarize(&e);
        assert_eq!(s.dac, 1.0, "seed {seed}: {s:?}");
    }
}

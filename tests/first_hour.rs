//! What a new user meets first (issue 19): a mistyped path, `score --out` with invalid rows, every `--help`'s
//! examples, `prepare`'s output, progress in a log file, the feature hints, where `rerun` is. Black-box tests of
//! the `s2sim` binary on the shipped scenes (`scenarios/scenes`).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};

/// A temporary folder, unique to this process and call, removed on drop.
struct Tmp(PathBuf);

impl Tmp {
    fn new(name: &str) -> Tmp {
        static N: AtomicUsize = AtomicUsize::new(0);
        let dir = std::env::temp_dir().join(format!(
            "s2sim-first-hour-{}-{}-{name}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Tmp(dir)
    }
}

impl Drop for Tmp {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn scenes() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios").join("scenes")
}

fn scene(name: &str) -> PathBuf {
    scenes().join(format!("{name}.json"))
}

fn s2sim(args: &[&str]) -> Output {
    s2sim_with(args, |_| {})
}

fn s2sim_with(args: &[&str], setup: impl FnOnce(&mut Command)) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_s2sim"));
    cmd.args(args);
    setup(&mut cmd);
    cmd.output().expect("s2sim runs")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn p(path: &Path) -> &str {
    path.to_str().expect("UTF-8 temp path")
}

#[test]
fn a_path_that_does_not_exist_is_a_run_error_naming_it() {
    let good = scene("highway_cut_in");
    let dir = Tmp::new("missing");
    let missing = dir.0.join("navsim-v1.1x");
    let cache = dir.0.join("cache");
    let out = dir.0.join("out.json");
    for args in [
        vec!["score", p(&good), p(&missing)],
        vec!["score", p(&missing), "--out", p(&out)],
        vec!["prepare", p(&missing), "--cache", p(&cache)],
        vec!["plan", p(&missing), "--planner", "constant-velocity", "--out", p(&out)],
        vec!["bench", p(&missing), "--iterations", "1"],
    ] {
        let o = s2sim(&args);
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(&format!("{}: no such file or folder", missing.display())), "{args:?}: {err}");
        assert!(o.stdout.is_empty(), "{args:?}: nothing is scored: {}", text(&o.stdout));
        assert!(!out.exists(), "{args:?}: no output written");
    }
    // Two missing paths: both named.
    let other = dir.0.join("also-missing");
    let o = s2sim(&["score", p(&missing), p(&other)]);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains(&missing.display().to_string()) && err.contains(&other.display().to_string()), "{err}");
}

#[test]
fn score_out_prints_the_first_invalid_reasons_on_stderr() {
    let dir = Tmp::new("invalid");
    let inputs = dir.0.join("in");
    std::fs::create_dir(&inputs).unwrap();
    std::fs::copy(scene("highway_cut_in"), inputs.join("a_good.json")).unwrap();
    for i in 0..7 {
        std::fs::write(inputs.join(format!("bad{i}.json")), "{ not json").unwrap();
    }
    let out = dir.0.join("rows.csv");
    let o = s2sim(&["score", p(&inputs), "--out", p(&out)]);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let shown: Vec<&str> = err.lines().filter(|l| l.starts_with("invalid: ")).collect();
    assert_eq!(shown.len(), 5, "{err}");
    for (i, l) in shown.iter().enumerate() {
        assert!(l.starts_with(&format!("invalid: bad{i} / *: ")) && l.contains(&format!("bad{i}.json")), "{l}");
    }
    assert!(err.contains(&format!("… and 2 more invalid rows in {}", out.display())), "{err}");
    assert!(err.contains(" valid, 7 invalid;"), "{err}");
    // Without --out the rows are on stdout and stderr keeps only the summary.
    let o = s2sim(&["score", p(&inputs)]);
    assert!(!text(&o.stderr).contains("invalid: "), "{}", text(&o.stderr));
}

/// Every subcommand (and each `convert` source) as typed before `--help`.
const SUBCOMMANDS: [&[&str]; 21] = [
    &[],
    &["score"],
    &["plan"],
    &["view"],
    &["prepare"],
    &["convert"],
    &["convert", "av2"],
    &["convert", "commonroad"],
    &["convert", "json"],
    &["convert", "mcap"],
    &["stress"],
    &["train"],
    &["compute-report"],
    &["compare"],
    &["render"],
    &["report"],
    &["convert", "navsim-cache"],
    &["convert", "openscene"],
    &["split"],
    &["bench"],
    &["help"],
];

#[test]
fn every_help_ends_with_examples() {
    for sub in SUBCOMMANDS.iter().filter(|s| s.first() != Some(&"help")) {
        for flag in ["--help", "-h"] {
            let mut args = sub.to_vec();
            args.push(flag);
            let o = s2sim(&args);
            let help = text(&o.stdout);
            assert_eq!(o.status.code(), Some(0), "{args:?}");
            let examples = help.rfind("Examples").unwrap_or_else(|| panic!("{args:?}: no examples in\n{help}"));
            let options = help.rfind("Options:").unwrap_or_else(|| panic!("{args:?}: no options in\n{help}"));
            assert!(examples > options, "{args:?}: the examples come last\n{help}");
            assert!(help[examples..].contains("s2sim "), "{args:?}: an example is a command\n{help}");
        }
    }
    // Every subcommand clap knows is covered above.
    let o = s2sim(&["--help"]);
    let top = text(&o.stdout);
    let listed: Vec<&str> = top
        .split("Commands:")
        .nth(1)
        .and_then(|t| t.split("Options:").next())
        .unwrap()
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    for name in &listed {
        assert!(SUBCOMMANDS.iter().any(|s| s.first() == Some(name)), "subcommand {name} has no help test");
    }
}

/// The help text of one option, from its flag to the next option.
fn option_help<'a>(help: &'a str, flag: &str) -> &'a str {
    let start = help.find(&format!("      {flag} ")).unwrap_or_else(|| panic!("{flag} not in\n{help}"));
    let rest = &help[start + flag.len() + 6..];
    let end = rest.find("\n      --").or_else(|| rest.find("\n  -")).unwrap_or(rest.len());
    &rest[..end]
}

#[test]
fn score_help_lists_both_learned_planners() {
    for sub in ["score", "plan"] {
        let help = text(&s2sim(&[sub, "--help"]).stdout);
        let planner = option_help(&help, "--planner");
        for name in ["constant-velocity", "log-replay", "pdm-closed", "ego-mlp", "s2planner", "--features torch"] {
            assert!(planner.contains(name), "{sub} --planner lacks {name}: {planner}");
        }
        let checkpoint = option_help(&help, "--checkpoint");
        assert!(checkpoint.contains("ego-mlp") && checkpoint.contains("s2planner"), "{sub} --checkpoint: {checkpoint}");
    }
}

#[test]
fn prepare_prints_a_summary_and_the_keys_only_on_request() {
    let dir = Tmp::new("prepare");
    let cache = dir.0.join("cache");
    let (a, b) = (scene("highway_cut_in"), scene("intersection_straight"));
    let o = s2sim(&["prepare", p(&a), p(&b), "--cache", p(&cache)]);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert_eq!(text(&o.stdout), "", "no key list by default");
    assert!(err.contains(&format!("prepare: 2 scenes, 2 references in {}, 0 failed", cache.display())), "{err}");
    assert!(err.contains("--print-keys"), "{err}");
    let json = |d: &std::path::Path| {
        std::fs::read_dir(d).unwrap().flatten().filter(|e| e.path().extension().is_some_and(|x| x == "json")).count()
    };
    assert_eq!(json(&cache), 2, "both reference entries stored");
    assert_eq!(std::fs::read_dir(cache.join("scenes")).unwrap().count(), 2, "both scene files stored");
    let o = s2sim(&["prepare", p(&a), p(&b), "--cache", p(&cache), "--print-keys"]);
    let keys = text(&o.stdout);
    let lines: Vec<&str> = keys.lines().collect();
    assert_eq!(lines.len(), 3, "{keys}");
    assert_eq!(lines[0], "token,key,reference_weighted_progress_m,error");
    assert!(lines[1].starts_with("highway_cut_in,") && lines[2].starts_with("intersection_straight,"), "{keys}");
    // A scene that cannot be prepared is named on stderr without --print-keys.
    let bad = dir.0.join("bad.json");
    std::fs::write(&bad, "{}").unwrap();
    let o = s2sim(&["prepare", p(&a), p(&bad), "--cache", p(&cache)]);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("error: bad: ") && err.contains("bad.json"), "{err}");
    assert!(err.contains("prepare: 2 scenes, 1 references in") && err.contains("1 failed"), "{err}");
}

/// `12.5` or `3` (at most one decimal) followed by ` files/s`.
fn one_decimal_rate(line: &str) -> bool {
    let Some(before) = line.split(" files/s").next().and_then(|s| s.rsplit(' ').next()) else { return false };
    let (int, frac) = before.split_once('.').unwrap_or((before, ""));
    !int.is_empty()
        && int.chars().all(|c| c.is_ascii_digit())
        && frac.len() <= 1
        && frac.chars().all(|c| c.is_ascii_digit())
}

#[test]
fn progress_goes_to_a_log_file_as_plain_lines() {
    let dir = Tmp::new("progress");
    let out = dir.0.join("rows.csv");
    // stderr is a pipe here, not a terminal; a zero interval prints a line per file.
    let o = s2sim_with(&["score", p(&scenes()), "--out", p(&out), "--threads", "2"], |c| {
        c.env("S2SIM_PROGRESS_EVERY_S", "0");
    });
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    let files = std::fs::read_dir(scenes())
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "json"))
        .count();
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("scoring: ")).collect();
    assert_eq!(lines.len(), files, "{err}");
    for (i, l) in lines.iter().enumerate() {
        assert!(l.starts_with(&format!("scoring: {}/{files} files, ", i + 1)), "{l}");
        assert!(one_decimal_rate(l), "rate with more than one decimal: {l}");
        assert!(!l.contains('\r') && !l.contains('\u{1b}'), "plain text: {l:?}");
    }
    assert!(lines[files - 1].contains("done"), "{err}");
    // The default interval (5 s) keeps a run this short quiet.
    let o = s2sim(&["score", p(&scenes()), "--out", p(&out)]);
    assert!(!text(&o.stderr).contains("scoring: "), "{}", text(&o.stderr));
    assert!(one_decimal_rate("scoring: 1/2 files, 12.5 files/s") && !one_decimal_rate("x, 12.3456 files/s"));
}

#[cfg(not(feature = "torch"))]
#[test]
fn a_learned_planner_in_a_build_without_torch_names_the_feature() {
    for name in ["ego-mlp", "s2planner"] {
        let o = s2sim(&["score", p(&scene("highway_cut_in")), "--planner", name, "--checkpoint", "m.safetensors"]);
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(&format!("planner `{name}` needs a build with the `torch` feature")), "{err}");
        assert!(err.contains("--features torch") && !err.contains("unknown planner"), "{err}");
    }
}

#[cfg(feature = "viewer")]
#[test]
fn view_names_the_rerun_that_is_installed() {
    let venv_rerun = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv").join("bin").join("rerun");
    if !venv_rerun.is_file() {
        if std::env::var("S2SIM_REQUIRE_PYTHON").as_deref() == Ok("1") {
            panic!("S2SIM_REQUIRE_PYTHON=1 but {} is missing (run scripts/setup.sh)", venv_rerun.display());
        }
        eprintln!(
            "\n\n!!!!! SKIPPED view_names_the_rerun_that_is_installed: {} is missing; run scripts/setup.sh !!!!!\n",
            venv_rerun.display()
        );
        return;
    }
    let dir = Tmp::new("view");
    let rrd = dir.0.join("v.rrd");
    // A shell without the venv on PATH, run outside the clone: the message names the clone's .venv/bin/rerun.
    let o = s2sim_with(&["view", p(&scene("highway_cut_in")), "--out", p(&rrd)], |c| {
        c.env("PATH", "/usr/bin:/bin").current_dir(&dir.0);
    });
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(err.contains(&format!("open with `{} {}`", venv_rerun.display(), rrd.display())), "{err}");
    // With it on PATH (what `source scripts/env.sh` does): plain `rerun`.
    let path = format!("{}:/usr/bin:/bin", venv_rerun.parent().unwrap().display());
    let o = s2sim_with(&["view", p(&scene("highway_cut_in")), "--out", p(&rrd)], |c| {
        c.env("PATH", path).current_dir(&dir.0);
    });
    let err = text(&o.stderr);
    assert!(err.contains(&format!("open with `rerun {}`", rrd.display())), "{err}");
}

/// `../shared/data`, or `None` after a loud message (`S2SIM_REQUIRE_SHARED=1`: a failure instead).
fn shared_data() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("shared");
    if dir.join("data").is_dir() {
        return Some(dir);
    }
    if std::env::var("S2SIM_REQUIRE_SHARED").as_deref() == Ok("1") {
        panic!("S2SIM_REQUIRE_SHARED=1 but {} is missing", dir.join("data").display());
    }
    eprintln!("\n\n!!!!! SKIPPED: {} is missing; this test needs ../shared (set S2SIM_REQUIRE_SHARED=1 to fail instead) !!!!!\n", dir.join("data").display());
    None
}

/// `scripts/planner_table.sh` regenerates the README's planner rows. The whole protocol (3 seeds × 3 learned
/// planners on ≈ 1,060 training scenes) takes ≈ 45 min on 2 cores, so by default it runs reduced — seed 0, one
/// epoch of S²Planner and the ego-state-only control — and every row that does not depend on those trainings (the
/// 333-scene table, the split, the protocol's baselines) must be in the README, the learned rows well formed.
/// `S2SIM_FULL_PROTOCOL=1` runs it whole and checks every row.
#[test]
fn readme_planner_rows_are_what_the_script_regenerates() {
    let Some(shared) = shared_data() else { return };
    let full = std::env::var("S2SIM_FULL_PROTOCOL").as_deref() == Ok("1");
    let dir = Tmp::new("planner-table");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut cmd = Command::new("bash");
    cmd.arg(root.join("scripts").join("planner_table.sh"))
        .arg(&dir.0)
        .env("S2SIM", env!("CARGO_BIN_EXE_s2sim"))
        .env("SHARED", &shared);
    if !full {
        cmd.env("PROTOCOL_SEEDS", "0").env("PROTOCOL_EPOCHS", "1");
    }
    let o = cmd.output().expect("bash runs");
    let table = text(&o.stdout);
    assert!(o.status.success(), "scripts/planner_table.sh failed:\n{table}\n{}", text(&o.stderr));
    let rows: Vec<&str> = table.lines().collect();
    // Three planners on the 333 scenes, the protocol's split line and its two baselines; where this build can
    // train them, ego-mlp (seed 0) on the 333 scenes, then on the protocol's test side the three learned planners
    // (mean ± std over the seeds), each seed against constant velocity and S²Planner against the ego-state-only
    // control.
    let seeds = if full { 3 } else { 1 };
    let learned_rows = if cfg!(feature = "torch") { 3 + 4 * seeds } else { 0 };
    let other_rows = if cfg!(feature = "torch") { 7 } else { 6 };
    assert_eq!(rows.len(), other_rows + learned_rows, "{table}");
    let learned = |r: &str| r.contains(", seed") || r.contains(" − ");
    assert_eq!(rows.iter().filter(|r| learned(r)).count(), learned_rows, "{table}");
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let stale: Vec<&str> =
        rows.iter().copied().filter(|r| full || !learned(r)).filter(|r| !readme.lines().any(|l| l == *r)).collect();
    assert!(
        stale.is_empty(),
        "README rows differ from scripts/planner_table.sh; put these in README.md:\n{}",
        stale.join("\n")
    );
}

/// `scripts/gpu_check.sh` on the CPU (the tests have no GPU): the tiny configuration for 3 optimiser steps of 2
/// scenes prints the step time, images per second and the memory lines, and writes its summary to the output
/// folder; a device this build cannot use fails with the trainer's own message.
#[cfg(feature = "torch")]
#[test]
fn gpu_check_script_reports_step_time_images_per_second_and_memory() {
    let Some(shared) = shared_data() else { return };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let run = |dir: &Path, device: &str, extra: &[&str]| {
        Command::new("bash")
            .arg(root.join("scripts").join("gpu_check.sh"))
            .args(["--device", device, "--config", "tiny", "--steps", "3", "--batch-size", "2", "--out"])
            .arg(dir)
            .args(extra)
            .env("S2SIM_BIN", env!("CARGO_BIN_EXE_s2sim"))
            .env("S2SIM_DATA", shared.join("data"))
            .output()
            .expect("bash runs")
    };
    let dir = Tmp::new("gpu-check");
    let o = run(&dir.0, "cpu", &["--checkpoint-vit-blocks"]);
    let out = text(&o.stdout);
    assert!(o.status.success(), "{out}\n{}", text(&o.stderr));
    for want in [
        "config tiny, device cpu, precision fp32, ViT blocks checkpointed, 3 steps × 2 scenes",
        "3 optimiser steps of 2 scenes: step time median ",
        "camera images/s",
        "peak host memory (VmHWM) ",
        "peak GPU memory n/a (--device cpu)",
    ] {
        assert!(out.contains(want), "`{want}` missing:\n{out}");
    }
    assert_eq!(std::fs::read_to_string(dir.0.join("gpu_check.txt")).unwrap(), out);
    let o = run(&dir.0, "cuda", &[]);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("training failed") && err.contains("cuda"), "{err}");
}

#[test]
fn bench_on_the_shipped_scenes_reports_every_stage_and_the_per_scene_spread() {
    let o = s2sim(&["bench", p(&scenes()), "--iterations", "1"]);
    let out = text(&o.stdout);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let n_scenes = std::fs::read_dir(scenes()).unwrap().count();
    assert!(out.starts_with(&format!("s2sim bench: {n_scenes} scenes")), "{out}");
    // A table cell's number: finite and positive.
    let cell = |row: &str, col: usize| -> f64 {
        let line = out.lines().find(|l| l.starts_with(row)).unwrap_or_else(|| panic!("no row {row:?}: {out}"));
        let v: f64 = line.split('|').nth(col).unwrap().trim().parse().unwrap_or_else(|e| panic!("{line}: {e}"));
        assert!(v.is_finite() && v > 0.0, "{line}");
        v
    };
    for row in ["| load (parse", "| load from the prepared-scene cache", "| prepare", "| simulate + score |"] {
        cell(row, 2);
    }
    cell("| PDM-Closed reference (15", 2);
    // Every shipped scene has candidates and a route, so each is in both per-scene rows; the worst is ≥ the median.
    cell("| simulate + score, right after the scene's reference", 2);
    for row in [
        "| simulate + score, per trajectory |",
        "| simulate + score, per trajectory, right after the reference |",
        "| PDM-Closed reference |",
    ] {
        assert_eq!(cell(row, 2), n_scenes as f64, "{row}");
        assert!(cell(row, 4) >= cell(row, 3), "{row}");
    }
}

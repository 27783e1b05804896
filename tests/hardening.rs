//! Issue #17, "nothing wrong gets through, nothing escapes, nothing hangs": one test per attack that used to work
//! (NaN scores on valid rows, unknown keys, symlink loops, FIFOs, unreadable sub-folders, path traversal in
//! `convert`, unbounded reads, `--out` replacing devices, closed pipes, the cache temp-name race, `--threads`,
//! CSV quoting, huge error cells, tampered cache entries). Black-box through the `s2sim` binary.

use crate::common::TempDir;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

fn scene_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios/scenes").join(format!("{name}.json"))
}

/// A shipped scene (PDM-Closed reference, several candidates) as JSON.
fn shipped(name: &str) -> Value {
    serde_json::from_slice(&std::fs::read(scene_path(name)).unwrap()).unwrap()
}

fn text(v: &Value) -> String {
    serde_json::to_string(v).unwrap()
}

fn s2sim(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_s2sim")).args(args).output().expect("s2sim runs")
}

fn os(s: &str) -> &std::ffi::OsStr {
    s.as_ref()
}

/// `s2sim score --format json EXTRA... PATHS...`: exit code, rows, stderr.
fn score_json(extra: &[&str], paths: &[&Path]) -> (i32, Vec<Value>, String) {
    let mut args: Vec<&std::ffi::OsStr> = vec![os("score"), os("--format"), os("json")];
    args.extend(extra.iter().map(|s| os(s)));
    args.extend(paths.iter().map(|p| p.as_os_str()));
    let out = s2sim(&args);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let doc: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!("stdout is not JSON ({e}): {}\nstderr: {stderr}", String::from_utf8_lossy(&out.stdout))
    });
    (out.status.code().expect("exit code"), doc["rows"].as_array().expect("rows").clone(), stderr)
}

/// Runs `cmd` with a deadline: a hang fails the test instead of blocking the suite.
fn output_within(mut cmd: Command, limit: Duration) -> Output {
    let mut child = cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("spawn");
    let start = Instant::now();
    loop {
        if child.try_wait().expect("wait").is_some() {
            return child.wait_with_output().expect("output");
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("s2sim did not finish within {limit:?} (hang)");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

// ------------------------------------------------------------------------------------------------------------
// 1. No valid row holds a non-finite number
// ------------------------------------------------------------------------------------------------------------

#[test]
fn a_huge_finite_coordinate_gives_an_invalid_row_not_a_valid_nan() {
    let dir = TempDir::new("huge");
    let mut v = shipped("highway_straight_free");
    v["map"]["roadblocks"][0]["lanes"][0]["centerline"][1][0] = serde_json::json!(1e300);
    let bad = dir.write("huge.json", text(&v));
    let (code, rows, _) = score_json(&[], &[&bad]);
    assert_eq!(code, 1, "{rows:#?}");
    for r in &rows {
        assert_eq!(r["valid"], false, "{r}");
        let e = r["error"].as_str().unwrap();
        assert!(e.contains("huge.json") && e.contains("centerline[1][0]") && e.contains("within"), "{e}");
    }
    // And in CSV: no NaN anywhere, the average row included.
    let out = s2sim(&[os("score"), bad.as_os_str()]);
    let csv = String::from_utf8_lossy(&out.stdout);
    assert!(!csv.contains("NaN") && !csv.contains("inf"), "{csv}");
}

// ------------------------------------------------------------------------------------------------------------
// 2. Unknown keys
// ------------------------------------------------------------------------------------------------------------

#[test]
fn unknown_keys_in_boxes_and_reference_are_rejected() {
    let dir = TempDir::new("keys");
    let mut v = shipped("highway_slower_lead");
    let boxes = v["agents"]["frames"][2]["boxes"].as_array_mut().unwrap();
    assert!(!boxes.is_empty(), "the scene has agents");
    let b = boxes[0].as_object_mut().unwrap();
    let vx = b.remove("vx").unwrap();
    b.insert("vX".into(), vx);
    let vel = dir.write("vel.json", text(&v));
    let mut v = shipped("highway_slower_lead");
    v["reference"]["comment"] = Value::from("ignored?");
    let reference = dir.write("reference.json", text(&v));
    let (code, rows, _) = score_json(&[], &[&vel, &reference]);
    assert_eq!(code, 1);
    assert_eq!(rows.len(), 2, "{rows:#?}");
    let e0 = rows[0]["error"].as_str().unwrap();
    assert!(
        e0.contains("vel.json") && e0.contains("agents.frames[2].boxes[0]") && e0.contains("unknown field `vX`"),
        "{e0}"
    );
    let e1 = rows[1]["error"].as_str().unwrap();
    assert!(e1.contains("reference.json") && e1.contains("reference") && e1.contains("comment"), "{e1}");
}

// ------------------------------------------------------------------------------------------------------------
// 3./4. The folder walker
// ------------------------------------------------------------------------------------------------------------

#[cfg(unix)]
#[test]
fn symlink_loops_are_not_followed_and_end_when_followed() {
    let dir = TempDir::new("links");
    std::fs::copy(scene_path("suburb_tight_corner"), dir.path().join("a.json")).unwrap();
    std::os::unix::fs::symlink(".", dir.path().join("self")).unwrap();
    std::fs::create_dir(dir.path().join("sub")).unwrap();
    std::os::unix::fs::symlink("..", dir.path().join("sub/loop")).unwrap();
    std::os::unix::fs::symlink("a.json", dir.path().join("b.json")).unwrap();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_s2sim"));
    cmd.args(["score", "--format", "json"]).arg(dir.path());
    let out = output_within(cmd, Duration::from_secs(120));
    let doc: Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = doc["rows"].as_array().unwrap();
    let scored: Vec<_> = rows.iter().filter(|r| r["valid"] == true).collect();
    assert_eq!(scored.len(), 4, "a.json scored once (4 candidates): {rows:#?}");
    // The links are named, not followed.
    let notes: Vec<&str> = rows.iter().filter_map(|r| r["error"].as_str()).collect();
    assert_eq!(notes.len(), 3, "{notes:#?}");
    assert!(notes.iter().all(|e| e.contains("symbolic link not followed")), "{notes:#?}");
    // --follow-symlinks: each folder once (the loops end), the file link is a second file.
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_s2sim"));
    cmd.args(["score", "--format", "json", "--follow-symlinks"]).arg(dir.path());
    let out = output_within(cmd, Duration::from_secs(120));
    let doc: Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = doc["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 8, "a.json and b.json, each folder once: {rows:#?}");
    assert!(rows.iter().all(|r| r["token"] == "suburb_tight_corner" && r["valid"] == true), "{rows:#?}");
}

#[cfg(unix)]
#[test]
fn a_fifo_named_json_does_not_block_and_names_are_matched_loosely() {
    let dir = TempDir::new("fifo");
    let fifo = dir.path().join("x.json");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    std::fs::copy(scene_path("suburb_tight_corner"), dir.path().join("UPPER.JSON")).unwrap();
    use std::os::unix::ffi::OsStrExt;
    let latin1 = dir.path().join(std::ffi::OsStr::from_bytes(b"caf\xe9.json"));
    std::fs::copy(scene_path("urban_stopped_car"), &latin1).unwrap();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_s2sim"));
    cmd.args(["score", "--format", "json"]).arg(dir.path());
    let out = output_within(cmd, Duration::from_secs(120));
    let doc: Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = doc["rows"].as_array().unwrap();
    let fifo_row = rows.iter().find(|r| r["token"] == "x").unwrap_or_else(|| panic!("{rows:#?}"));
    let e = fifo_row["error"].as_str().unwrap();
    assert!(e.contains("x.json") && e.contains("not a regular file (a FIFO)"), "{e}");
    assert!(rows.iter().any(|r| r["token"] == "suburb_tight_corner" && r["valid"] == true), "UPPER.JSON scored");
    assert!(rows.iter().any(|r| r["token"] == "urban_stopped_car" && r["valid"] == true), "non-UTF-8 name scored");
    // A FIFO named on the command line is refused too.
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_s2sim"));
    cmd.args(["score", "--format", "json"]).arg(&fifo);
    let out = output_within(cmd, Duration::from_secs(60));
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
}

#[cfg(unix)]
#[test]
fn an_unreadable_sub_folder_does_not_hide_readable_files() {
    use std::os::unix::fs::PermissionsExt;
    let dir = TempDir::new("unreadable");
    std::fs::copy(scene_path("suburb_tight_corner"), dir.path().join("a.json")).unwrap();
    let sub = dir.path().join("locked");
    std::fs::create_dir(&sub).unwrap();
    std::fs::copy(scene_path("urban_stopped_car"), sub.join("b.json")).unwrap();
    std::fs::set_permissions(&sub, std::fs::Permissions::from_mode(0o000)).unwrap();
    if std::fs::read_dir(&sub).is_ok() {
        eprintln!("running as root: permissions are not enforced, skipping the unreadable-folder check");
        return;
    }
    let (code, rows, _) = score_json(&[], &[dir.path()]);
    assert_eq!(code, 1);
    assert!(rows.iter().any(|r| r["token"] == "suburb_tight_corner" && r["valid"] == true), "{rows:#?}");
    let e = rows.iter().find_map(|r| r["error"].as_str()).unwrap();
    assert!(e.contains("locked") && e.contains("cannot read folder"), "{e}");
}

// ------------------------------------------------------------------------------------------------------------
// 4./8. The safe writer
// ------------------------------------------------------------------------------------------------------------

#[cfg(unix)]
#[test]
fn out_refuses_devices_fifos_links_and_unwritable_paths_before_scoring() {
    let dir = TempDir::new("out");
    let scene = scene_path("suburb_tight_corner");
    let fifo = dir.path().join("rows.fifo");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let target = dir.write("target.csv", "keep me");
    let link = dir.path().join("link.csv");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    let cases: [(PathBuf, &str); 4] = [
        (PathBuf::from("/dev/null"), "a device"),
        (fifo.clone(), "a FIFO"),
        (link.clone(), "a symbolic link"),
        (dir.path().join("no/such/folder/rows.csv"), "does not exist"),
    ];
    for (out, needle) in &cases {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_s2sim"));
        cmd.arg("score").arg(&scene).arg("--out").arg(out);
        let o = output_within(cmd, Duration::from_secs(60));
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{}: {stderr}", out.display());
        assert!(stderr.contains(needle) && stderr.contains("--out"), "{}: {stderr}", out.display());
        assert!(!stderr.contains("rows:"), "refused before scoring: {stderr}");
    }
    use std::os::unix::fs::FileTypeExt;
    assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
    assert_eq!(std::fs::read_to_string(&target).unwrap(), "keep me");
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
    // A regular file is replaced, and no temp file stays behind.
    let ok = dir.path().join("rows.csv");
    let o = s2sim(&[os("score"), scene.as_os_str(), os("--out"), ok.as_os_str()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

/// `convert mcap --out DIR` with hostile tokens: every file lands inside DIR, and one bad token does not stop the
/// scenes after it.
#[test]
fn convert_keeps_every_file_inside_out_and_goes_on_after_a_bad_token() {
    let dir = TempDir::new("traversal");
    let scenes = dir.path().join("scenes");
    std::fs::create_dir(&scenes).unwrap();
    let long = "t".repeat(300);
    let tokens = ["../../escaped", "/tmp/s2sim-absolute-escape", "a/b", "nul\u{0}byte", long.as_str(), "plain"];
    for (i, t) in tokens.iter().enumerate() {
        let mut v = shipped("suburb_tight_corner");
        v["token"] = Value::from(*t);
        std::fs::write(scenes.join(format!("s{i}.json")), text(&v)).unwrap();
    }
    let mcap = dir.path().join("all.mcap");
    let o = s2sim(&[os("convert"), os("json"), scenes.as_os_str(), os("--mcap"), mcap.as_os_str()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.path().join("deep/out");
    std::fs::create_dir_all(&out).unwrap();
    let o = s2sim(&[os("convert"), os("mcap"), mcap.as_os_str(), os("--out"), out.as_os_str()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let written: Vec<String> =
        std::fs::read_dir(&out).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(written.len(), tokens.len(), "{written:?}");
    assert!(written.iter().all(|n| n.ends_with(".json") && !n.starts_with('.')), "{written:?}");
    assert!(written.contains(&"plain.json".to_string()));
    assert!(!dir.path().join("deep/escaped.json").exists() && !dir.path().join("escaped.json").exists());
    assert!(!Path::new("/tmp/s2sim-absolute-escape.json").exists());
    // Two tokens that map to one name: the second is reported, not written over the first.
    let mut v = shipped("suburb_tight_corner");
    v["token"] = Value::from("a_b");
    std::fs::write(scenes.join("s9.json"), text(&v)).unwrap();
    std::fs::remove_file(&mcap).unwrap();
    let o = s2sim(&[os("convert"), os("json"), scenes.as_os_str(), os("--mcap"), mcap.as_os_str()]);
    assert_eq!(o.status.code(), Some(0));
    let out2 = dir.path().join("out2");
    let o = s2sim(&[os("convert"), os("mcap"), mcap.as_os_str(), os("--out"), out2.as_os_str()]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("a_b.json") && stderr.contains("not overwritten"), "{stderr}");
    assert_eq!(std::fs::read_dir(&out2).unwrap().count(), tokens.len());
}

// ------------------------------------------------------------------------------------------------------------
// 5. Size limits
// ------------------------------------------------------------------------------------------------------------

#[test]
fn files_over_the_size_limit_are_refused_before_reading() {
    let dir = TempDir::new("size");
    std::fs::copy(scene_path("suburb_tight_corner"), dir.path().join("a.json")).unwrap();
    // 10 GB of zeros, sparse (nothing is allocated on disk).
    let big = dir.path().join("zeros.json");
    std::fs::File::create(&big).unwrap().set_len(10 << 30).unwrap();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_s2sim"));
    cmd.args(["score", "--format", "json"]).arg(dir.path());
    let out = output_within(cmd, Duration::from_secs(60));
    let doc: Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = doc["rows"].as_array().unwrap();
    let e = rows.iter().find(|r| r["token"] == "zeros").unwrap()["error"].as_str().unwrap();
    assert!(e.contains("zeros.json") && e.contains("10240.0 MiB") && e.contains("size limit of 256.0 MiB"), "{e}");
    assert!(rows.iter().any(|r| r["token"] == "suburb_tight_corner" && r["valid"] == true));
    // The limit is configurable: flag and environment.
    let a = dir.path().join("a.json");
    let (code, rows, _) = score_json(&["--max-file-mb", "0"], &[&a]);
    assert_eq!(code, 1);
    assert!(rows[0]["error"].as_str().unwrap().contains("over the size limit"), "{rows:#?}");
    let o =
        Command::new(env!("CARGO_BIN_EXE_s2sim")).env("S2SIM_MAX_FILE_MB", "0").arg("score").arg(&a).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    #[cfg(unix)]
    {
        // A link to the zero device, followed: refused as a device, not read until memory runs out.
        let links = TempDir::new("zero");
        std::os::unix::fs::symlink("/dev/zero", links.path().join("z.json")).unwrap();
        let z = links.path().join("z.json");
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_s2sim"));
        cmd.args(["score", "--format", "json"]).arg(&z);
        let out = output_within(cmd, Duration::from_secs(60));
        let doc: Value = serde_json::from_slice(&out.stdout).unwrap();
        let e = doc["rows"][0]["error"].as_str().unwrap().to_string();
        assert!(e.contains("not a regular file (a device)"), "{e}");
    }
}

// ------------------------------------------------------------------------------------------------------------
// 6. Exit codes, threads, cache race, CSV quoting, small things
// ------------------------------------------------------------------------------------------------------------

#[cfg(unix)]
#[test]
fn closed_pipes_give_exit_codes_not_panics() {
    let scene = scene_path("suburb_tight_corner");
    // stdout closed: the rows cannot be written, so the run fails (status 2), it does not report success.
    let o = Command::new("sh")
        .arg("-c")
        .arg("exec \"$0\" score \"$1\" >&-")
        .arg(env!("CARGO_BIN_EXE_s2sim"))
        .arg(&scene)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    // stdout and stderr into a pipe closed after the first byte, with more rows than a pipe buffers (300
    // candidates with long names, ~200 kB): the rows cannot all be written, status 2 — never the panic's 101 from
    // reporting it on stderr.
    let dir = TempDir::new("pipes");
    let mut v = shipped("suburb_tight_corner");
    let first = v["candidates"][0].clone();
    v["candidates"] = (0..300)
        .map(|i| {
            let mut c = first.clone();
            c["name"] = Value::from(format!("c{i}_{}", "x".repeat(600)));
            c
        })
        .collect();
    let big = dir.write("big.json", text(&v));
    let o = Command::new("bash")
        .arg("-c")
        .arg("\"$0\" score \"$1\" 2>&1 | head -c 1 >/dev/null; echo \"${PIPESTATUS[0]}\"")
        .arg(env!("CARGO_BIN_EXE_s2sim"))
        .arg(&big)
        .output()
        .unwrap();
    let status: i32 = String::from_utf8_lossy(&o.stdout).trim().parse().unwrap();
    assert_eq!(status, 2, "{}", String::from_utf8_lossy(&o.stderr));
    // stderr alone closed as a pipe: the rows are complete and the status is the run's.
    let mut child = Command::new(env!("CARGO_BIN_EXE_s2sim"))
        .arg("score")
        .arg(&scene)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stderr.take());
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(0));
    assert_eq!(String::from_utf8_lossy(&o.stdout).lines().count(), 1 + 4 + 1);
}

#[test]
fn threads_are_bounded() {
    let scene = scene_path("suburb_tight_corner");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_s2sim"));
    cmd.arg("score").arg(&scene).args(["--threads", "100000"]);
    let o = output_within(cmd, Duration::from_secs(30));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("at most 1024"), "{stderr}");
}

#[test]
fn prepare_the_same_scene_twice_on_two_threads_and_quote_tokens() {
    let dir = TempDir::new("race");
    let mut v = shipped("suburb_tight_corner");
    v["token"] = Value::from("comma, \"quote\"\nnewline");
    let odd = dir.write("odd.json", text(&v));
    let cache = dir.path().join("cache");
    let mut args: Vec<&std::ffi::OsStr> =
        vec![os("prepare"), os("--threads"), os("2"), os("--print-keys"), os("--cache"), cache.as_os_str()];
    for _ in 0..6 {
        args.push(odd.as_os_str());
    }
    let o = s2sim(&args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{stderr}");
    let mut reader = csv::Reader::from_reader(&o.stdout[..]);
    let records: Vec<csv::StringRecord> = reader.records().map(|r| r.unwrap()).collect();
    assert_eq!(records.len(), 6, "{}", String::from_utf8_lossy(&o.stdout));
    for r in &records {
        assert_eq!(r.len(), 4);
        assert_eq!(&r[0], "comma, \"quote\"\nnewline");
        assert_eq!(&r[3], "");
    }
    let folders = [cache.join("scenes"), cache.join("scene-stamps")];
    let entries = std::fs::read_dir(&cache).unwrap().flatten().filter(|e| !folders.contains(&e.path())).count();
    assert_eq!(entries, 1, "one reference entry, no temp files left");
    let stamps = std::fs::read_dir(cache.join("scene-stamps")).unwrap().flatten().count();
    assert!(stamps <= 1, "at most one second name (the file may have settled meanwhile), no temp files left");
    let scenes = std::fs::read_dir(cache.join("scenes")).unwrap().flatten().count();
    assert_eq!(scenes, 1, "one scene entry (six times the same bytes), no temp files left");
}

#[test]
fn a_tampered_cache_entry_is_not_trusted() {
    let dir = TempDir::new("tamper");
    let scene = dir.write("a.json", std::fs::read(scene_path("highway_slower_lead")).unwrap());
    let cache = dir.path().join("cache");
    let plain = s2sim(&[os("score"), scene.as_os_str()]);
    let o = s2sim(&[os("prepare"), os("--cache"), cache.as_os_str(), scene.as_os_str()]);
    assert_eq!(o.status.code(), Some(0));
    // Without the prepared-scene entries (which `prepare` gives the reference's numbers too) the runs below read
    // the reference entry.
    for sub in ["scenes", "scene-stamps"] {
        std::fs::remove_dir_all(cache.join(sub)).unwrap();
    }
    let entry = std::fs::read_dir(&cache).unwrap().flatten().map(|e| e.path()).find(|p| p.is_file()).unwrap();
    let mut v: Value = serde_json::from_slice(&std::fs::read(&entry).unwrap()).unwrap();
    for (field, value) in [("weighted_progress_m", 1e308), ("raw_progress_m", 1e308), ("nc", 0.75)] {
        let mut t = v.clone();
        t[field] = Value::from(value);
        if field == "raw_progress_m" {
            t["weighted_progress_m"] = Value::from(1e308);
        }
        std::fs::write(&entry, text(&t)).unwrap();
        let cached = s2sim(&[os("score"), os("--cache"), cache.as_os_str(), scene.as_os_str()]);
        assert_eq!(cached.stdout, plain.stdout, "{field}: the tampered entry changed the scores");
    }
    v["unexpected"] = Value::from(1);
    std::fs::write(&entry, text(&v)).unwrap();
    let cached = s2sim(&[os("score"), os("--cache"), cache.as_os_str(), scene.as_os_str()]);
    assert_eq!(cached.stdout, plain.stdout);
}

#[test]
fn empty_candidates_and_huge_values_give_short_errors_naming_the_file() {
    let dir = TempDir::new("small");
    let mut v = shipped("suburb_tight_corner");
    v["candidates"] = Value::Array(vec![]);
    let empty = dir.write("empty.json", text(&v));
    let mut v = shipped("suburb_tight_corner");
    v["agents"]["frames"][0]["boxes"][0]["type"] = Value::from("x".repeat(3_000_000));
    let huge = dir.write("huge_type.json", text(&v));
    let (code, rows, _) = score_json(&[], &[&empty, &huge]);
    assert_eq!(code, 1);
    let e = rows[0]["error"].as_str().unwrap();
    assert!(e.contains("empty.json") && e.contains("candidates"), "{e}");
    let e = rows[1]["error"].as_str().unwrap();
    assert!(e.contains("huge_type.json") && e.contains("unknown variant") && e.len() < 2000, "{} bytes", e.len());
}

//! Black-box tests of `s2sim score` on bad inputs: every bad file or folder gives one invalid row (candidate `*`)
//! whose error names the file and the JSON field, the exit status is 1, and the rest of the batch still scores.

use crate::common::TempDir;
use std::path::Path;
use std::process::{Command, Output};

use serde_json::{json, Value};

/// A small valid native scene, scored against a poses reference (no PDM-Closed needed): a straight one-lane road,
/// the ego at 5.25 m/s, one lead car, 11 frames at 0.5 s, one candidate.
fn good_scene(token: &str) -> Value {
    let poses: Vec<Value> = (1..=8).map(|k| json!([5.25 * 0.5 * k as f64, 0.0, 0.0])).collect();
    let frames: Vec<Value> = (0..11)
        .map(|i| {
            let t = i as f64 * 0.5;
            json!({"time_s": t, "boxes": [{"id": "lead", "type": "vehicle", "x": 40.0 + 5.0 * t, "y": 0.0, "heading": 0.0,
                   "length": 4.7, "width": 1.9, "height": 1.6, "vx": 5.0, "vy": 0.0}]})
        })
        .collect();
    let centerline: Vec<Value> = (0..=100).map(|i| json!([-50.0 + 2.0 * i as f64, 0.0])).collect();
    json!({
        "schema": "s2sim-scenario/1",
        "token": token,
        "ego": {"x": 0.0, "y": 0.0, "heading": 0.0, "vx": 5.25, "vy": 0.0, "ax": 0.0, "ay": 0.0},
        "map": {
            "roadblocks": [{"id": "rb0", "connector": false, "polygon": [[-50.0, -1.75], [150.0, -1.75], [150.0, 1.75], [-50.0, 1.75]],
                            "lanes": [{"id": "l0", "polygon": [[-50.0, 1.75], [150.0, 1.75], [150.0, -1.75], [-50.0, -1.75]],
                                       "centerline": centerline, "speed_limit_mps": 13.89, "outgoing": []}]}],
            "route_roadblock_ids": ["rb0"]
        },
        "agents": {"frames": frames},
        "driving_command": "straight",
        "candidates": [{"name": "cruise", "interval_length": 0.5, "poses": poses.clone()}],
        "reference": {"mode": "poses", "interval_length": 0.5, "poses": poses}
    })
}

fn text(v: &Value) -> String {
    serde_json::to_string(v).unwrap()
}

fn run(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_s2sim")).arg("score").args(args).output().expect("s2sim runs")
}

/// Runs `s2sim score --format json PATHS...` and returns the exit code and the rows.
fn score(paths: &[&Path]) -> (i32, Vec<Value>) {
    let mut args: Vec<&std::ffi::OsStr> = vec!["--format".as_ref(), "json".as_ref()];
    args.extend(paths.iter().map(|p| p.as_os_str()));
    let out = run(&args);
    let doc: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "stdout is not JSON ({e}): {}\nstderr: {}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (out.status.code().expect("exit code"), doc["rows"].as_array().expect("rows").clone())
}

fn row<'a>(rows: &'a [Value], token: &str) -> &'a Value {
    rows.iter().find(|r| r["token"] == token).unwrap_or_else(|| panic!("no row for {token} in {rows:#?}"))
}

/// A folder holding the good scene and one bad file: checks the bad file's row (invalid, candidate `*`, error
/// naming the file and containing each of `needles`), the good row (valid) and exit status 1.
fn check_bad_file(case: &str, contents: impl AsRef<[u8]>, needles: &[&str]) {
    let dir = TempDir::new(case);
    dir.write("good.json", text(&good_scene("good")));
    let bad = dir.write(&format!("{case}.json"), contents);
    let (code, rows) = score(&[dir.path()]);
    assert_eq!(rows.len(), 2, "{case}: {rows:#?}");
    let good = row(&rows, "good");
    assert_eq!(good["valid"], true, "{case}: the good scene still scores: {good}");
    assert_eq!(good["candidate"], "cruise");
    let r = row(&rows, case);
    assert_eq!(r["valid"], false, "{case}: {r}");
    assert_eq!(r["candidate"], "*", "{case}: {r}");
    assert!(r["score"].is_null(), "{case}: {r}");
    let err = r["error"].as_str().unwrap_or_else(|| panic!("{case}: no error text: {r}"));
    assert!(err.contains(&bad.display().to_string()), "{case}: error does not name the file: {err}");
    for n in needles {
        assert!(err.contains(n), "{case}: error does not contain `{n}`: {err}");
    }
    assert_eq!(code, 1, "{case}: exit status");
}

/// The good scene with `edit` applied.
fn edited(edit: impl FnOnce(&mut Value)) -> String {
    let mut v = good_scene("bad");
    edit(&mut v);
    text(&v)
}

#[test]
fn the_good_scene_alone_is_valid_and_exits_0() {
    let dir = TempDir::new("good");
    let f = dir.write("good.json", text(&good_scene("good")));
    let (code, rows) = score(&[&f]);
    assert_eq!(code, 0, "{rows:#?}");
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0]["valid"], true, "{:#?}", rows[0]);
    assert!(rows[0]["error"].is_null());
}

#[test]
fn malformed_json() {
    let good = text(&good_scene("x"));
    // Cut short: reported at the path where the text ends.
    check_bad_file("truncated", &good[..good.len() / 2], &["malformed JSON", "EOF while parsing"]);
    check_bad_file("not_an_object", "\"a string\"", &["(file)", "invalid type: string \"a string\""]);
    check_bad_file("empty_file", "", &["(file)", "malformed JSON", "EOF while parsing"]);
    check_bad_file("not_utf8", b"\xff\xfe{}", &["malformed JSON"]);
}

/// A complete document followed by more text is not a JSON file (serde_json's `from_slice` rejects it with
/// "trailing characters").
#[test]
fn trailing_characters_after_the_document() {
    let good = text(&good_scene("x"));
    check_bad_file("trailing_garbage", format!("{good} }}"), &["(file)", "trailing characters"]);
    check_bad_file("two_documents", format!("{good}\n{good}\n"), &["(file)", "trailing characters"]);
}

#[test]
fn missing_field() {
    // serde names the enclosing object and the missing key: `ego: missing field `vx``.
    check_bad_file(
        "missing_vx",
        edited(|v| drop(v["ego"].as_object_mut().unwrap().remove("vx"))),
        &["ego", "missing field `vx`"],
    );
    check_bad_file(
        "missing_box_width",
        edited(|v| drop(v["agents"]["frames"][2]["boxes"][0].as_object_mut().unwrap().remove("width"))),
        &["agents.frames[2].boxes[0]", "missing field `width`"],
    );
}

/// The good scene with the number at `pointer` (a JSON pointer) written as the raw JSON text `raw`.
fn with_raw_number(pointer: &str, raw: &str) -> String {
    const MARKER: &str = "987654.125";
    let t = edited(|v| *v.pointer_mut(pointer).unwrap() = json!(987654.125));
    assert_eq!(t.matches(MARKER).count(), 1);
    t.replace(MARKER, raw)
}

#[test]
fn non_finite_and_out_of_range_numbers() {
    // NaN is not JSON: a syntax error at the value, reported at its path.
    check_bad_file("nan_literal", with_raw_number("/ego/vx", "NaN"), &["ego.vx", "malformed JSON"]);
    check_bad_file("infinity_literal", with_raw_number("/ego/ax", "Infinity"), &["ego.ax", "malformed JSON"]);
    // 1e999 overflows f64: serde_json refuses it ("number out of range").
    check_bad_file("overflow", with_raw_number("/ego/vx", "1e999"), &["ego.vx", "number out of range"]);
    check_bad_file(
        "overflow_in_map",
        with_raw_number("/map/roadblocks/0/polygon/1/0", "-1e999"),
        &["map.roadblocks[0].polygon[1][0]", "number out of range"],
    );
    check_bad_file(
        "overflow_in_box",
        with_raw_number("/agents/frames/4/boxes/0/vy", "2e400"),
        &["agents.frames[4].boxes[0].vy", "number out of range"],
    );
}

#[test]
fn wrong_pose_count() {
    check_bad_file(
        "seven_poses",
        edited(|v| drop(v["candidates"][0]["poses"].as_array_mut().unwrap().pop())),
        &["candidates[0].poses", "7 poses at 0.5 s span 3.5 s"],
    );
}

#[test]
fn unsorted_and_duplicated_frame_times() {
    check_bad_file(
        "unsorted_times",
        edited(|v| {
            let f = v["agents"]["frames"].as_array_mut().unwrap();
            f.swap(3, 4);
        }),
        &["agents.frames[4].time_s", "times not increasing: 1.5 s after 2 s"],
    );
    check_bad_file(
        "duplicated_times",
        edited(|v| v["agents"]["frames"][3]["time_s"] = json!(1.0)),
        &["agents.frames[3].time_s", "duplicated time 1 s"],
    );
}

#[test]
fn empty_and_self_intersecting_polygons() {
    check_bad_file(
        "empty_polygon",
        edited(|v| v["map"]["roadblocks"][0]["lanes"][0]["polygon"] = json!([])),
        &["map.roadblocks[0].lanes[0].polygon", "polygon is empty"],
    );
    // A bow-tie whose edges 0 and 2 cross properly at x = 40, with non-zero signed area (375 m²).
    check_bad_file(
        "bow_tie",
        edited(|v| {
            v["map"]["roadblocks"][0]["polygon"] = json!([[-50.0, -5.0], [100.0, 5.0], [100.0, -5.0], [-50.0, 10.0]])
        }),
        &["map.roadblocks[0].polygon", "self-intersecting"],
    );
}

#[test]
fn unknown_agent_type() {
    check_bad_file(
        "unknown_type",
        edited(|v| v["agents"]["frames"][0]["boxes"][0]["type"] = json!("spaceship")),
        &["agents.frames[0].boxes[0].type", "unknown variant `spaceship`"],
    );
}

#[test]
fn empty_folder() {
    let parent = TempDir::new("empty_folder");
    let good = parent.write("good.json", text(&good_scene("good")));
    let empty = parent.path().join("nothing_here");
    std::fs::create_dir(&empty).unwrap();
    let (code, rows) = score(&[&good, &empty]);
    assert_eq!(row(&rows, "good")["valid"], true);
    let r = row(&rows, "nothing_here");
    assert_eq!((r["valid"].clone(), r["candidate"].clone()), (json!(false), json!("*")), "{r}");
    let err = r["error"].as_str().unwrap();
    assert!(err.contains(&empty.display().to_string()) && err.contains("no scenario files"), "{err}");
    assert_eq!(code, 1);
}

/// An unreadable scene file. `chmod 000` where it blocks reading; where it does not (running as root, or with
/// CAP_DAC_OVERRIDE: detected by reading the file back) a dangling symlink `x.json` instead, which the folder
/// walk lists as a scene file and which then fails to open.
#[cfg(unix)]
#[test]
fn unreadable_file() {
    use std::os::unix::fs::PermissionsExt;
    let dir = TempDir::new("unreadable");
    dir.write("good.json", text(&good_scene("good")));
    let locked = dir.write("locked.json", text(&good_scene("locked")));
    std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o000)).unwrap();
    let target = if std::fs::read(&locked).is_ok() {
        // Permissions do not stop us: use a dangling symlink.
        std::fs::remove_file(&locked).unwrap();
        let link = dir.path().join("locked.json");
        std::os::unix::fs::symlink(dir.path().join("does_not_exist.json"), &link).unwrap();
        link
    } else {
        locked
    };
    let (code, rows) = score(&[dir.path()]);
    assert_eq!(rows.len(), 2, "{rows:#?}");
    assert_eq!(row(&rows, "good")["valid"], true);
    let r = row(&rows, "locked");
    assert_eq!((r["valid"].clone(), r["candidate"].clone()), (json!(false), json!("*")), "{r}");
    let err = r["error"].as_str().unwrap();
    // (A symbolic link inside a folder is not followed, so the root fallback is reported as such.)
    assert!(
        err.contains(&target.display().to_string())
            && ((err.contains("(file)") && err.contains("cannot read")) || err.contains("symbolic link not followed")),
        "{err}"
    );
    assert_eq!(code, 1);
}

#[test]
fn path_that_does_not_exist() {
    // A mistyped path is not bad input but a bad command line: a run error naming it, before any scoring
    // (tests/first_hour.rs covers the other commands).
    let dir = TempDir::new("missing_path");
    let good = dir.write("good.json", text(&good_scene("good")));
    let missing = dir.path().join("no_such_scene.json");
    let out = run(&["--format".as_ref(), "json".as_ref(), good.as_os_str(), missing.as_os_str()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains(&format!("{}: no such file or folder", missing.display())), "{err}");
    assert!(out.stdout.is_empty(), "no rows: {}", String::from_utf8_lossy(&out.stdout));
}

#[test]
fn out_is_written_atomically_in_both_formats() {
    let dir = TempDir::new("out");
    let inputs = dir.path().join("in");
    std::fs::create_dir(&inputs).unwrap();
    std::fs::write(inputs.join("good.json"), text(&good_scene("good"))).unwrap();
    std::fs::write(inputs.join("broken.json"), "{").unwrap();
    let outdir = dir.path().join("results");
    std::fs::create_dir(&outdir).unwrap();

    // CSV: a header, one row per input, the `average` row, a final newline.
    let csv = outdir.join("scores.csv");
    let o = run(&[inputs.as_os_str(), "--out".as_ref(), csv.as_os_str()]);
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(o.stdout.is_empty(), "with --out nothing goes to stdout");
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(text.ends_with('\n'));
    assert_eq!(lines.len(), 4, "{text}");
    assert!(lines[0].starts_with("token,candidate,valid,no_at_fault_collisions,"));
    assert!(lines[1].starts_with("broken,*,false,"), "{text}");
    assert!(lines[2].starts_with("good,cruise,true,"), "{text}");
    assert!(lines[3].starts_with("average,,1/2,"), "{text}");

    // Overwriting an existing file in place, JSON this time.
    let json_out = outdir.join("scores.json");
    std::fs::write(&json_out, "stale").unwrap();
    let o = run(&[inputs.as_os_str(), "--format".as_ref(), "json".as_ref(), "--out".as_ref(), json_out.as_os_str()]);
    assert_eq!(o.status.code(), Some(1));
    let doc: Value = serde_json::from_slice(&std::fs::read(&json_out).unwrap()).expect("--format json parses");
    let rows = doc["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!(doc["summary"]["rows"], 2);
    assert_eq!(doc["summary"]["valid"], 1);
    assert_eq!(doc["summary"]["invalid"], 1);
    for r in rows {
        for k in s2sim::report::CSV_COLUMNS {
            assert!(r.get(k).is_some(), "row lacks {k}: {r}");
        }
    }

    // Nothing but the two results is left in the output folder (no temp files).
    let mut names: Vec<String> =
        std::fs::read_dir(&outdir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    names.sort();
    assert_eq!(names, ["scores.csv", "scores.json"]);

    // An output folder that does not exist is a run failure (exit 2) and leaves nothing behind.
    let nowhere = dir.path().join("no_such_dir").join("scores.csv");
    let o = run(&[inputs.as_os_str(), "--out".as_ref(), nowhere.as_os_str()]);
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!nowhere.parent().unwrap().exists());
}

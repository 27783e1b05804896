//! NAVSIM drop-in: navsim's own metric caches and submission pickle (`../shared/golden/navsim-v1.1-metric-cache`,
//! written by the original navsim v1.1 code) scored by `s2sim score --navsim-cache DIR --submission FILE.pkl`,
//! checked against navsim's own `pdm_score` results; bad caches and pickles give invalid rows; a pickle naming a
//! foreign class is refused by name and nothing runs.
//!
//! Tolerances: NC, DAC, DDC, TTC, C exactly; EP, PDMS and raw progress within 1e-6 (the issue's contract).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

use crate::common::{self, s2sim, TempDir};

const TOL: f64 = 1e-6;

/// navsim's expected files write never as `Infinity` (Python's json); read it as null (= never, `common::f`).
fn read_expected(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).expect("readable expected file");
    serde_json::from_str(&text.replace("-Infinity", "null").replace("Infinity", "null").replace("NaN", "null"))
        .expect("valid JSON")
}

fn corpus() -> Option<PathBuf> {
    common::shared_dir("golden/navsim-v1.1-metric-cache")
}

/// The unstable tokens: token → every metric set the original was seen to give.
fn unstable(dir: &Path) -> std::collections::HashMap<String, Vec<Value>> {
    let v = common::read_json(&dir.join("UNSTABLE.txt"));
    v["cases"]
        .as_object()
        .map(|m| {
            m.iter()
                .map(|(k, c)| {
                    (k.clone(), c["outcomes"].as_array().unwrap().iter().map(|o| o["metrics"].clone()).collect())
                })
                .collect()
        })
        .unwrap_or_default()
}

fn matches(row: &std::collections::HashMap<String, String>, m: &Value) -> Result<(), String> {
    let num = |k: &str| row[k].parse::<f64>().map_err(|e| format!("{k}: {e}"));
    for (col, key) in [
        ("no_at_fault_collisions", "nc"),
        ("drivable_area_compliance", "dac"),
        ("driving_direction_compliance", "ddc"),
        ("time_to_collision_within_bound", "ttc"),
        ("comfort", "c"),
    ] {
        let (got, want) = (num(col)?, common::f(&m[key]));
        if got != want {
            return Err(format!("{key}: {got} != {want}"));
        }
    }
    for (col, key) in [("ego_progress", "ep"), ("score", "pdms")] {
        let (got, want) = (num(col)?, common::f(&m[key]));
        if (got - want).abs() > TOL {
            return Err(format!("{key}: {got} vs {want} (|Δ| {:e})", (got - want).abs()));
        }
    }
    Ok(())
}

fn read_csv(text: &str) -> Vec<std::collections::HashMap<String, String>> {
    let mut r = csv::Reader::from_reader(text.as_bytes());
    let headers = r.headers().unwrap().clone();
    r.records()
        .map(|rec| headers.iter().zip(rec.unwrap().iter()).map(|(h, v)| (h.to_string(), v.to_string())).collect())
        .collect()
}

#[test]
fn golden_metric_caches_score_as_navsim_does() {
    let Some(dir) = corpus() else { return };
    let cache = dir.join("metric_cache");
    let out = s2sim(&[
        "score",
        "--navsim-cache",
        cache.to_str().unwrap(),
        "--submission",
        dir.join("submission.pkl").to_str().unwrap(),
        "--format",
        "navsim-csv",
        "--threads",
        "2",
    ]);
    let text = String::from_utf8(out.stdout).unwrap();
    let rows = read_csv(&text);
    let unstable = unstable(&dir);
    let expected: Vec<PathBuf> = {
        let mut v: Vec<PathBuf> = std::fs::read_dir(dir.join("expected")).unwrap().map(|e| e.unwrap().path()).collect();
        v.sort();
        v
    };
    assert_eq!(
        rows.len(),
        expected.len() + 1,
        "one row per token and the average row\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut failures = Vec::new();
    for row in &rows[..rows.len() - 1] {
        let token = &row["token"];
        assert_eq!(row["valid"], "True", "{token}: {}", String::from_utf8_lossy(&out.stderr));
        let exp = read_expected(&dir.join("expected").join(format!("{token}.json")));
        let result = match unstable.get(token) {
            Some(outcomes) => {
                if outcomes.iter().any(|m| matches(row, m).is_ok()) {
                    Ok(())
                } else {
                    Err("matches none of the original's outcomes".to_string())
                }
            }
            None => matches(row, &exp["metrics"]),
        };
        if let Err(e) = result {
            failures.push(format!("{token}: {e}"));
        }
    }
    assert!(failures.is_empty(), "{} of {} tokens differ:\n{}", failures.len(), rows.len() - 1, failures.join("\n"));
    let avg = rows.last().unwrap();
    assert_eq!(avg["token"], "average");
    assert_eq!(avg["valid"], "True");
    assert_eq!(out.status.code(), Some(0));
}

#[test]
fn golden_raw_progress_and_event_times_match_navsim() {
    let Some(dir) = corpus() else { return };
    let listing = scenarios::navsim::list_cache(&dir.join("metric_cache")).unwrap();
    let sub = s2sim::submission::Submission::load(&dir.join("submission.pkl")).unwrap();
    let unstable = unstable(&dir);
    let mut failures = Vec::new();
    for e in &listing.entries {
        if unstable.contains_key(&e.token) {
            continue;
        }
        let cache = scenarios::navsim::read_metric_cache(e.file.as_ref().unwrap()).unwrap();
        let ev = s2sim::navsim_cache::evaluate_cache(&cache, &sub.trajectory_for(&e.token).unwrap());
        let exp = read_expected(&dir.join("expected").join(format!("{}.json", e.token)));
        let checks = [
            (
                "candidate raw progress",
                ev.candidate_metrics.raw_progress_m,
                common::f(&exp["candidate"]["raw_progress_m"]),
            ),
            (
                "reference raw progress",
                ev.reference_metrics.raw_progress_m,
                common::f(&exp["reference"]["raw_progress_m"]),
            ),
            ("reference nc", ev.reference_metrics.nc, common::f(&exp["reference"]["nc"])),
            ("reference dac", ev.reference_metrics.dac, common::f(&exp["reference"]["dac"])),
        ];
        for (what, got, want) in checks {
            if (got - want).abs() > TOL {
                failures.push(format!("{}: {what} {got} vs {want}", e.token));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

fn xz(data: &[u8]) -> Vec<u8> {
    let mut enc = liblzma::write::XzEncoder::new(Vec::new(), 0);
    enc.write_all(data).unwrap();
    enc.finish().unwrap()
}

fn one_token_cache(root: &Path, token: &str, contents: &[u8]) {
    let d = root.join("log").join("unknown").join(token);
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("metric_cache.pkl"), contents).unwrap();
}

#[test]
fn a_pickle_that_would_run_a_command_is_refused_by_name_and_nothing_runs() {
    let tmp = TempDir::new("evil");
    let marker = tmp.0.join("pwned");
    // pickle protocol 2: os.system("touch <marker>"), then STOP
    let cmd = format!("touch {}", marker.display());
    let mut p = vec![0x80, 2];
    p.extend(b"cos\nsystem\n");
    p.push(b'X');
    p.extend((cmd.len() as u32).to_le_bytes());
    p.extend(cmd.as_bytes());
    p.extend([0x85, b'R', b'.']);
    let cache = tmp.0.join("cache");
    one_token_cache(&cache, "evil", &xz(&p));
    // a submission with the same foreign REDUCE inside is refused too
    let sub = tmp.0.join("sub.pkl");
    std::fs::write(&sub, &p).unwrap();
    let out = s2sim(&["score", "--navsim-cache", cache.to_str().unwrap(), "--submission", sub.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "a bad submission is a run error");
    assert!(String::from_utf8_lossy(&out.stderr).contains("os.system"), "{}", String::from_utf8_lossy(&out.stderr));
    let good = tmp.0.join("good.pkl");
    std::fs::write(&good, scenarios::navsim::write_submission("t", &[("evil".into(), vec![[1.0, 0.0, 0.0]; 8])], 0.5))
        .unwrap();
    let out = s2sim(&["score", "--navsim-cache", cache.to_str().unwrap(), "--submission", good.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(text.contains("evil,t,false") && text.contains("os.system"), "{text}");
    assert!(!marker.exists(), "the pickle's command ran");
}

/// Copies one golden token's cache into `root` under a new token name.
fn golden_token(dir: &Path) -> (String, Vec<u8>) {
    let listing = scenarios::navsim::list_cache(&dir.join("metric_cache")).unwrap();
    let e = &listing.entries[0];
    (e.token.clone(), std::fs::read(e.file.as_ref().unwrap()).unwrap())
}

#[test]
fn bad_caches_and_submissions_are_invalid_rows_and_the_batch_goes_on() {
    let Some(dir) = corpus() else { return };
    let tmp = TempDir::new("bad");
    let cache = tmp.0.join("cache");
    let (token, bytes) = golden_token(&dir);
    let raw = liblzma::decode_all(&bytes[..]).unwrap();
    // good copy
    one_token_cache(&cache, "good", &bytes);
    // truncated lzma, corrupt lzma
    one_token_cache(&cache, "truncated_lzma", &bytes[..bytes.len() / 2]);
    let mut corrupt = bytes.clone();
    let mid = corrupt.len() / 2;
    corrupt[mid] ^= 0xff;
    one_token_cache(&cache, "corrupt_lzma", &corrupt);
    // a truncated pickle, well compressed
    one_token_cache(&cache, "truncated_pickle", &xz(&raw[..raw.len() / 3]));
    // an unknown class: rename navsim's MetricCache class in the stream
    let renamed: Vec<u8> = {
        let s = raw.windows(11).position(|w| w == b"MetricCache").unwrap();
        let mut v = raw.clone();
        v[s..s + 11].copy_from_slice(b"MetricCachX");
        v
    };
    one_token_cache(&cache, "unknown_class", &xz(&renamed));
    // not a pickle at all
    one_token_cache(&cache, "not_a_pickle", &xz(b"hello"));
    // missing from the submission
    one_token_cache(&cache, "not_submitted", &bytes);
    // the metadata also names a file that exists nowhere
    std::fs::create_dir_all(cache.join("metadata")).unwrap();
    let names = [
        "good",
        "truncated_lzma",
        "corrupt_lzma",
        "truncated_pickle",
        "unknown_class",
        "not_a_pickle",
        "not_submitted",
        "nowhere",
        "bad_shape",
        "int_dtype",
    ];
    let mut meta = String::from("file_name\n");
    for n in names {
        meta.push_str(&format!("/old/machine/cache/log/unknown/{n}/metric_cache.pkl\n"));
    }
    std::fs::write(cache.join("metadata/metric_cache_metadata_node_0.csv"), meta).unwrap();
    one_token_cache(&cache, "bad_shape", &bytes);
    one_token_cache(&cache, "int_dtype", &bytes);
    let poses = vec![[1.0, 0.0, 0.0]; 8];
    let mut trajs: Vec<(String, Vec<[f64; 3]>)> =
        names.iter().filter(|n| **n != "not_submitted").map(|n| (n.to_string(), poses.clone())).collect();
    trajs.push(("extra_token".into(), poses.clone()));
    let mut sub = scenarios::navsim::write_submission("team", &trajs, 0.5);
    // bad_shape: its array says 7 rows (num_poses stays 8); int_dtype: its array's dtype becomes i4
    let tok_at = |sub: &[u8], t: &str| {
        sub.windows(t.len() + 2)
            .position(|w| w[0] == 0x8c && w[1] as usize == t.len() && &w[2..] == t.as_bytes())
            .unwrap()
    };
    let at = tok_at(&sub, "bad_shape");
    let shape_at = at + sub[at..].windows(10).position(|w| w == [b'J', 1, 0, 0, 0, b'J', 8, 0, 0, 0]).unwrap();
    sub[shape_at + 6] = 7;
    let at = tok_at(&sub, "int_dtype");
    let dt_at = at + sub[at..].windows(4).position(|w| w == [0x8c, 2, b'f', b'4']).unwrap();
    sub[dt_at + 2] = b'i';
    let sub_path = tmp.0.join("submission.pkl");
    std::fs::write(&sub_path, &sub).unwrap();
    let out = s2sim(&[
        "score",
        "--navsim-cache",
        cache.to_str().unwrap(),
        "--submission",
        sub_path.to_str().unwrap(),
        "--format",
        "json",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let doc: Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = doc["rows"].as_array().unwrap();
    let tokens: Vec<&str> = rows.iter().map(|r| r["token"].as_str().unwrap()).collect();
    assert_eq!(tokens, names, "one row per metadata entry, in its order");
    let err = |t: &str| rows.iter().find(|r| r["token"] == t).unwrap()["error"].as_str().unwrap_or("").to_string();
    assert_eq!(rows[0]["valid"], true, "{}", err("good"));
    for (t, needle) in [
        ("truncated_lzma", "lzma"),
        ("corrupt_lzma", "lzma"),
        ("truncated_pickle", "truncated pickle"),
        ("unknown_class", "MetricCachX"),
        ("not_a_pickle", "pickle"),
        ("not_submitted", "no trajectory for scene `not_submitted`"),
        ("nowhere", "exists neither"),
        ("bad_shape", "bad_shape"),
        ("int_dtype", "int32"),
    ] {
        let e = err(t);
        assert!(e.contains(needle), "{t}: {e:?} lacks {needle:?}");
        let r = rows.iter().find(|r| r["token"] == t).unwrap();
        assert_eq!(r["valid"], false, "{t}");
    }
    for t in ["truncated_lzma", "corrupt_lzma", "truncated_pickle", "unknown_class"] {
        assert!(err(t).contains("metric_cache.pkl"), "{t}: the error names the file: {}", err(t));
    }
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("extra_token"), "a submission token without a cache entry is a warning: {stderr}");
    let _ = token;
}

#[test]
fn plan_writes_a_navsim_submission_pickle_that_scores_like_the_planner() {
    let tmp = TempDir::new("plan");
    let scenes = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios/scenes");
    let pkl = tmp.0.join("cv.pkl");
    let out = s2sim(&[
        "plan",
        scenes.to_str().unwrap(),
        "--planner",
        "constant-velocity",
        "--navsim-submission",
        pkl.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let sub = scenarios::navsim::read_submission(&pkl).unwrap();
    assert_eq!(sub.team_name, "constant-velocity");
    assert!(sub.predictions.iter().all(|(_, t)| t.as_ref().is_ok_and(|t| t.float32 && t.poses.len() == 8)));
    // constant-velocity is float32 already (NAVSIM's agent), so the pickle scores exactly like the planner
    let a = s2sim(&["score", scenes.to_str().unwrap(), "--planner", "constant-velocity"]);
    let b = s2sim(&["score", scenes.to_str().unwrap(), "--submission", pkl.to_str().unwrap()]);
    assert_eq!(String::from_utf8_lossy(&a.stdout), String::from_utf8_lossy(&b.stdout));
    // Python's own pickle (with navsim's class paths stubbed, numpy real) reads the file as navsim would.
    let python = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    if !python.exists() {
        assert!(
            std::env::var("S2SIM_REQUIRE_PYTHON").as_deref() != Ok("1"),
            "S2SIM_REQUIRE_PYTHON=1 but .venv is missing"
        );
        eprintln!("\n!!!!! SKIPPED: .venv missing; the Python read-back of the submission pickle did not run !!!!!\n");
        return;
    }
    let script = r#"
import sys, types, pickle, dataclasses
import numpy as np
def stub(path, name):
    parts = path.split('.')
    for i in range(1, len(parts) + 1):
        sys.modules.setdefault('.'.join(parts[:i]), types.ModuleType('.'.join(parts[:i])))
    cls = dataclasses.make_dataclass(name, [])
    setattr(sys.modules[path], name, cls)
stub('navsim.common.dataclasses', 'Trajectory')
stub('nuplan.planning.simulation.trajectory.trajectory_sampling', 'TrajectorySampling')
d = pickle.load(open(sys.argv[1], 'rb'))
preds = {k: v for p in d['predictions'] for k, v in p.items()}
t = next(iter(preds.values()))
assert t.poses.dtype == np.float32 and t.poses.shape == (8, 3), (t.poses.dtype, t.poses.shape)
assert t.trajectory_sampling.num_poses == 8 and t.trajectory_sampling.interval_length == 0.5
print(d['team_name'], len(preds))
"#;
    let py = Command::new(python).arg("-c").arg(script).arg(&pkl).output().unwrap();
    assert!(py.status.success(), "{}", String::from_utf8_lossy(&py.stderr));
    assert!(
        String::from_utf8_lossy(&py.stdout).starts_with("constant-velocity 13"),
        "{}",
        String::from_utf8_lossy(&py.stdout)
    );
}

#[test]
fn converted_caches_are_native_scenes_that_score_close_to_navsim() {
    let Some(dir) = corpus() else { return };
    let tmp = TempDir::new("convert");
    let out_dir = tmp.0.join("scenes");
    let sub = dir.join("submission.pkl");
    let out = s2sim(&[
        "convert",
        "navsim-cache",
        dir.join("metric_cache").to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
        "--submission",
        sub.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let scored = s2sim(&["score", out_dir.to_str().unwrap(), "--format", "json", "--threads", "2"]);
    assert_eq!(
        scored.status.code(),
        Some(0),
        "every converted scene scores: {}",
        String::from_utf8_lossy(&scored.stderr)
    );
    let doc: Value = serde_json::from_slice(&scored.stdout).unwrap();
    let rows = doc["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 165);
    // The discrete metrics are navsim's on every scene; PDMS is navsim's (within 1e-6) on 139 of 165 (measured:
    // the others differ through the `poses` reference's first state and the centerline rebuilt from the lanes).
    let mut exact = 0;
    for r in rows {
        let token = r["token"].as_str().unwrap();
        let exp = read_expected(&dir.join("expected").join(format!("{token}.json")))["metrics"].clone();
        for (col, key) in [
            ("no_at_fault_collisions", "nc"),
            ("drivable_area_compliance", "dac"),
            ("driving_direction_compliance", "ddc"),
            ("time_to_collision", "ttc"),
            ("comfort", "c"),
        ] {
            assert_eq!(r[col].as_f64(), exp[key].as_f64(), "{token}: {col}");
        }
        if (r["score"].as_f64().unwrap() - common::f(&exp["pdms"])).abs() <= TOL {
            exact += 1;
        }
    }
    assert!(exact >= 139, "{exact} of 165 converted scenes give navsim's PDMS");
}

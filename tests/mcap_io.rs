//! MCAP scenario logs end to end: JSON → MCAP → JSON is lossless, `s2sim score` reads MCAP like the JSON it came
//! from, and a corrupt MCAP file becomes one invalid row naming the file.

use std::path::{Path, PathBuf};
use std::process::Command;

fn scenes_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios").join("scenes")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("s2sim-it-mcap-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s2sim(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_s2sim")).args(args).output().expect("runs s2sim");
    assert!(out.status.success(), "s2sim {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    out
}

fn json_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    v.sort();
    v
}

fn rows_text(rows: &[s2sim::evaluate::Row]) -> Vec<String> {
    rows.iter()
        .map(|r| match &r.result {
            Ok(s) => format!("{} {} {:?}", r.token, r.candidate, (s.nc, s.dac, s.ddc, s.ep, s.ttc, s.comfort, s.pdms)),
            Err(e) => format!("{} {} ERR {e}", r.token, r.candidate),
        })
        .collect()
}

#[test]
fn json_to_mcap_to_json_is_lossless_and_scores_identically() {
    let src = scenes_dir();
    let originals = json_files(&src);
    assert!(!originals.is_empty(), "no shipped scenes in {}", src.display());
    let d = tmp("rt");
    let mcap = d.join("scenes.mcap");
    s2sim(&["convert", "json", src.to_str().unwrap(), "--mcap", mcap.to_str().unwrap()]);
    let out = d.join("out");
    s2sim(&["convert", "mcap", mcap.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    let back = json_files(&out);
    assert_eq!(back.len(), originals.len());
    for orig in &originals {
        let bytes = std::fs::read(orig).unwrap();
        let token = sim::format::parse_scenario(&bytes).unwrap().token;
        let copy = out.join(format!("{token}.json"));
        assert_eq!(std::fs::read(&copy).unwrap(), bytes, "{} changed in the round trip", orig.display());
    }
    // The library reads the MCAP file as all of its scenes, in order, and scores them exactly like the JSON.
    let from_json = s2sim::run::score_paths(std::slice::from_ref(&src), 1).unwrap();
    let from_mcap = s2sim::run::score_paths(std::slice::from_ref(&mcap), 2).unwrap();
    assert_eq!(rows_text(&from_mcap), rows_text(&from_json));
    let scenes = s2sim::inputs::load_all(&mcap).unwrap();
    assert_eq!(scenes.len(), originals.len());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_corrupt_mcap_file_is_one_invalid_row_naming_the_file() {
    let d = tmp("bad");
    let bad = d.join("broken_log.mcap");
    std::fs::write(&bad, b"\x89MCAP0\r\n garbage").unwrap();
    let rows = s2sim::run::score_paths(std::slice::from_ref(&bad), 1).unwrap();
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0].token, "broken_log");
    assert_eq!(rows[0].candidate, "*");
    let e = rows[0].result.as_ref().unwrap_err();
    assert!(matches!(e.stage(), s2sim::EvalError::Input(_)), "{e:?}");
    let e = e.to_string();
    assert!(e.contains("broken_log.mcap"), "{e}");
    // An MCAP file holding an invalid scene: the error names the file and the message.
    let good = json_files(&scenes_dir()).remove(0);
    let mut text = String::from_utf8(std::fs::read(&good).unwrap()).unwrap();
    text = text.replacen("\"schema\": \"s2sim-scenario/1\"", "\"schema\": \"nope/1\"", 1);
    let msgs = vec![
        scenarios::mcap_io::SceneMessage { time_ns: 0, json: std::fs::read(&good).unwrap() },
        scenarios::mcap_io::SceneMessage { time_ns: 1, json: text.into_bytes() },
    ];
    let p = d.join("half_bad.mcap");
    scenarios::mcap_io::write_scenes(&p, &msgs, "test").unwrap();
    let rows = s2sim::run::score_paths(&[p], 1).unwrap();
    assert_eq!(rows.len(), 1);
    let e = rows[0].result.as_ref().unwrap_err().to_string();
    assert!(e.contains("half_bad.mcap") && e.contains("message 1") && e.contains("schema"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}

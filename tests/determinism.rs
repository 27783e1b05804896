//! The output of `s2sim score` does not depend on the number of worker threads: byte-identical CSV and JSON with
//! `--threads 1` and `--threads 2`, on the golden corpus and on the shipped scenes.

use crate::common;

use std::path::Path;
use std::process::Command;

/// `s2sim score --format FORMAT --threads N DIR`: exit code and stdout.
fn score(dir: &Path, format: &str, threads: usize) -> (Option<i32>, Vec<u8>) {
    let out = Command::new(env!("CARGO_BIN_EXE_s2sim"))
        .args(["score", "--format", format, "--threads", &threads.to_string()])
        .arg(dir)
        .output()
        .expect("s2sim runs");
    assert!(
        matches!(out.status.code(), Some(0) | Some(1)),
        "run failure on {}: {}",
        dir.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.code(), out.stdout)
}

fn first_difference(a: &[u8], b: &[u8]) -> String {
    let (a, b) = (String::from_utf8_lossy(a), String::from_utf8_lossy(b));
    match a.lines().zip(b.lines()).enumerate().find(|(_, (x, y))| x != y) {
        Some((i, (x, y))) => format!("line {}:\n  1 thread:  {x}\n  2 threads: {y}", i + 1),
        None => format!("{} lines vs {} lines", a.lines().count(), b.lines().count()),
    }
}

fn check(dir: &Path, min_rows: usize) {
    for format in ["csv", "json"] {
        let (code1, out1) = score(dir, format, 1);
        let (code2, out2) = score(dir, format, 2);
        assert_eq!(code1, code2, "{} ({format}): exit status differs", dir.display());
        assert!(
            out1 == out2,
            "{} ({format}): output differs between 1 and 2 threads at {}",
            dir.display(),
            first_difference(&out1, &out2)
        );
        let text = String::from_utf8(out1).expect("UTF-8 output");
        match format {
            "csv" => assert!(text.lines().count() >= min_rows + 2, "{}: {} lines", dir.display(), text.lines().count()),
            _ => {
                let doc: serde_json::Value = serde_json::from_str(&text).expect("JSON output parses");
                assert!(doc["rows"].as_array().unwrap().len() >= min_rows);
            }
        }
    }
}

#[test]
fn golden_corpus_output_does_not_depend_on_threads() {
    let Some(dir) = common::shared_dir("golden/navsim-v1.1") else { return };
    check(&dir, 165);
}

#[test]
fn shipped_scenes_output_does_not_depend_on_threads() {
    let dir = scenarios::synthetic::shipped_scenes_dir();
    assert!(dir.is_dir(), "{} is missing", dir.display());
    check(&dir, 13 * 3);
}

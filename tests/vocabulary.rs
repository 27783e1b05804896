//! `s2sim score --vocabulary`: the same proposals on every scene equal scoring them as each scene's candidates,
//! `.npz` output is byte-identical for any thread count and holds (scenes, N) arrays, bad vocabularies are errors.

use std::io::Read;
use std::path::PathBuf;

use serde_json::{json, Value};

use crate::common::{s2sim, TempDir};

fn proposals() -> Vec<Vec<[f64; 3]>> {
    (0..6)
        .map(|k| {
            (1..=8)
                .map(|i| {
                    let t = i as f64 * 0.5;
                    [
                        t * (2.0 + 3.0 * k as f64),
                        0.15 * (k as f64 - 2.5) * t * t / 4.0,
                        0.02 * (k as f64 - 2.5) * t / 4.0,
                    ]
                })
                .collect()
        })
        .collect()
}

fn shipped() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios/scenes")
}

#[test]
fn vocabulary_rows_equal_scoring_the_proposals_as_candidates() {
    let tmp = TempDir::new("equal");
    let vocab = tmp.0.join("v.json");
    std::fs::write(&vocab, serde_json::to_vec(&proposals()).unwrap()).unwrap();
    // Two shipped scenes, and the same scenes with the proposals as their candidates.
    let scenes = tmp.0.join("scenes");
    let as_candidates = tmp.0.join("as_candidates");
    std::fs::create_dir_all(&scenes).unwrap();
    std::fs::create_dir_all(&as_candidates).unwrap();
    for name in ["highway_cut_in.json", "urban_cone_row.json"] {
        let text = std::fs::read_to_string(shipped().join(name)).unwrap();
        std::fs::write(scenes.join(name), &text).unwrap();
        let mut v: Value = serde_json::from_str(&text).unwrap();
        v["candidates"] = Value::Array(
            proposals()
                .iter()
                .enumerate()
                .map(|(i, p)| json!({"name": format!("p{i}"), "interval_length": 0.5, "poses": p}))
                .collect(),
        );
        std::fs::write(as_candidates.join(name), serde_json::to_vec(&v).unwrap()).unwrap();
    }
    let out = tmp.0.join("v.csv");
    let r = s2sim(&[
        "score",
        scenes.to_str().unwrap(),
        "--vocabulary",
        vocab.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", String::from_utf8_lossy(&r.stderr));
    let c = s2sim(&["score", as_candidates.to_str().unwrap(), "--format", "json"]);
    let doc: Value = serde_json::from_slice(&c.stdout).unwrap();
    let cand_rows = doc["rows"].as_array().unwrap();
    let mut reader = csv::Reader::from_path(&out).unwrap();
    let vocab_rows: Vec<csv::StringRecord> = reader.records().map(|r| r.unwrap()).collect();
    assert_eq!(vocab_rows.len(), 2 * 6);
    for (v, c) in vocab_rows.iter().zip(cand_rows) {
        assert_eq!(v.get(0), c["token"].as_str());
        assert_eq!(format!("p{}", v.get(1).unwrap()), c["candidate"].as_str().unwrap());
        for (i, key) in s2sim::report::CSV_COLUMNS[3..10].iter().enumerate() {
            let got: f64 = v.get(3 + i).unwrap().parse().unwrap();
            assert_eq!(got, c[*key].as_f64().unwrap(), "{:?} {key}", v);
        }
    }
}

#[test]
fn npz_output_is_the_same_for_any_thread_count_and_holds_scene_by_proposal_arrays() {
    let tmp = TempDir::new("npz");
    // A float32 .npy vocabulary written by hand (format 1.0).
    let props = proposals();
    let data: Vec<u8> = props.iter().flatten().flatten().flat_map(|x| (*x as f32).to_le_bytes()).collect();
    let vocab = tmp.0.join("v.npy");
    std::fs::write(&vocab, npy("<f4", &format!("({}, 8, 3)", props.len()), &data)).unwrap();
    let mut outs = Vec::new();
    for threads in ["1", "2"] {
        let out = tmp.0.join(format!("t{threads}.npz"));
        let r = s2sim(&[
            "score",
            shipped().to_str().unwrap(),
            "--vocabulary",
            vocab.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--threads",
            threads,
        ]);
        assert_eq!(r.status.code(), Some(0), "{}", String::from_utf8_lossy(&r.stderr));
        outs.push(std::fs::read(&out).unwrap());
    }
    assert_eq!(outs[0], outs[1], "byte-identical for 1 and 2 threads");
    // The zip time stamp is fixed (DOS time 0, date 1980-01-01), not the clock: the bytes cannot depend on when.
    assert_eq!(&outs[0][10..14], &[0, 0, 0x21, 0], "first entry's modification time and date");
    let mut z = zip::ZipArchive::new(std::io::Cursor::new(&outs[0])).unwrap();
    let names: Vec<String> = (0..z.len()).map(|i| z.by_index(i).unwrap().name().to_string()).collect();
    for n in [
        "tokens.npy",
        "valid.npy",
        "errors.npy",
        "nc.npy",
        "dac.npy",
        "ddc.npy",
        "ep.npy",
        "ttc.npy",
        "comfort.npy",
        "pdms.npy",
        "raw_progress_m.npy",
    ] {
        assert!(names.contains(&n.to_string()), "{n} in {names:?}");
    }
    let mut pdms = Vec::new();
    z.by_name("pdms.npy").unwrap().read_to_end(&mut pdms).unwrap();
    let text = String::from_utf8_lossy(&pdms[..128]).to_string();
    assert!(text.contains("'shape': (13, 6)") && text.contains("<f8"), "{text}");
    assert_eq!(pdms.len() % 8, 0);
    // No spool files are left beside the output.
    let left: Vec<String> = std::fs::read_dir(&tmp.0)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

fn npy(descr: &str, shape: &str, data: &[u8]) -> Vec<u8> {
    let mut h = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    h.push_str(&" ".repeat((64 - (10 + h.len() + 1) % 64) % 64));
    h.push('\n');
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    b.extend((h.len() as u16).to_le_bytes());
    b.extend(h.as_bytes());
    b.extend(data);
    b
}

#[test]
fn bad_vocabularies_are_run_errors_naming_the_file() {
    let tmp = TempDir::new("bad");
    let out = tmp.0.join("o.npz");
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("shape.json", serde_json::to_vec(&vec![vec![[1.0, 0.0, 0.0]; 7]]).unwrap(), "proposal 0"),
        ("empty.json", b"[]".to_vec(), "empty"),
        ("text.json", b"hello".to_vec(), "not a vocabulary"),
        ("bad.npy", npy("<i8", "(1, 8, 3)", &[0u8; 192]), "dtype"),
        ("wrong_shape.npy", npy("<f8", "(2, 4, 3)", &[0u8; 192]), "expected (N, 8, 3)"),
        ("truncated.npy", npy("<f8", "(2, 8, 3)", &[0u8; 100]), "data bytes"),
    ];
    for (name, bytes, needle) in cases {
        let f = tmp.0.join(name);
        std::fs::write(&f, bytes).unwrap();
        let r = s2sim(&[
            "score",
            shipped().to_str().unwrap(),
            "--vocabulary",
            f.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(needle) && err.contains(name), "{name}: {err}");
    }
    assert!(!out.exists());
}

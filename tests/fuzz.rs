//! A seeded mutation corpus, generated here from the shipped scenes (scenarios/scenes): byte-level mutations
//! (flips, cuts, duplications, junk, truncation, number surgery) and structure-level ones (keys dropped or added,
//! values of the wrong type, extreme and non-finite numbers, arrays emptied, repeated, reordered or nested deep),
//! a few thousand files in all, scored through the library one file at a time, and read as MCAP after the same
//! byte-level mutations of an MCAP log. For every file: no panic, at least one row, every invalid row names the
//! file, no valid row holds a non-finite number. Seeded (the same corpus every run); `S2SIM_FUZZ_FILES` changes the
//! size (default 3000), `S2SIM_FUZZ_SEED` the seed. Then proptest properties over the scene and MCAP readers, the
//! polygon test (grid = quadratic scan), token file names and error clipping.

use std::path::{Path, PathBuf};

use serde_json::Value;
use sim::rng::SplitMix64;

use s2sim::inputs::Input;
use s2sim::run::score_inputs;

fn shipped() -> Vec<(String, Vec<u8>)> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios/scenes");
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .map(|p| (p.file_stem().unwrap().to_string_lossy().into_owned(), std::fs::read(&p).unwrap()))
        .collect();
    out.sort();
    assert!(out.len() >= 10, "the shipped scenes are there");
    out
}

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

const JUNK: [&str; 16] = [
    "NaN",
    "Infinity",
    "-1e309",
    "1e300",
    "-1e300",
    "1e-320",
    "-0",
    "null",
    "\"\"",
    "[]",
    "{}",
    "\"\\u0000\"",
    "\"\u{FFFF}\"",
    "true",
    "9999999999999999999999",
    "\"../../x\"",
];

/// Byte-level: the text mangled where a parser is most likely to slip.
fn mutate_bytes(rng: &mut SplitMix64, src: &[u8]) -> Vec<u8> {
    let mut b = src.to_vec();
    let n = b.len().max(1);
    match rng.below(8) {
        0 => {
            for _ in 0..1 + rng.below(8) {
                let i = rng.below(n);
                if i < b.len() {
                    b[i] ^= 1 << rng.below(8);
                }
            }
        }
        1 => {
            let i = rng.below(n);
            let len = rng.below(200).min(b.len() - i.min(b.len()));
            b.drain(i..i + len);
        }
        2 => {
            let i = rng.below(n);
            let len = rng.below(500).min(b.len() - i.min(b.len()));
            let piece = b[i..i + len].to_vec();
            let at = rng.below(n).min(b.len());
            b.splice(at..at, piece);
        }
        3 => {
            let at = rng.below(n).min(b.len());
            let junk: Vec<u8> = (0..1 + rng.below(40)).map(|_| (rng.next_u64() & 0xff) as u8).collect();
            b.splice(at..at, junk);
        }
        4 => b.truncate(rng.below(n)),
        5 => {
            // A number replaced by something extreme or not a number.
            let digits: Vec<usize> = b.iter().enumerate().filter(|(_, c)| c.is_ascii_digit()).map(|(i, _)| i).collect();
            if !digits.is_empty() {
                let mut i = digits[rng.below(digits.len())];
                while i > 0 && (b[i - 1].is_ascii_digit() || b[i - 1] == b'.' || b[i - 1] == b'-') {
                    i -= 1;
                }
                let mut j = i;
                while j < b.len() && (b[j].is_ascii_digit() || b"+-.eE".contains(&b[j])) {
                    j += 1;
                }
                let junk = JUNK[rng.below(JUNK.len())].as_bytes().to_vec();
                b.splice(i..j, junk);
            }
        }
        6 => {
            // Quotes and brackets swapped around.
            for _ in 0..1 + rng.below(4) {
                let i = rng.below(n);
                if i < b.len() {
                    b[i] = b"\"[]{},:"[rng.below(7)];
                }
            }
        }
        _ => {
            // A key renamed by one letter (an unknown key where a known one was).
            let quotes: Vec<usize> = b.iter().enumerate().filter(|(_, c)| **c == b'"').map(|(i, _)| i).collect();
            if quotes.len() > 2 {
                let i = quotes[rng.below(quotes.len() - 1)] + 1;
                if i < b.len() && b[i].is_ascii_lowercase() {
                    b[i] = b[i].to_ascii_uppercase();
                }
            }
        }
    }
    b
}

/// All paths (object keys and array indices) to values in `v`, up to `limit` of them, in document order.
fn paths(v: &Value, prefix: &mut Vec<PathStep>, out: &mut Vec<Vec<PathStep>>, limit: usize) {
    if out.len() >= limit {
        return;
    }
    out.push(prefix.clone());
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                prefix.push(PathStep::Key(k.clone()));
                paths(x, prefix, out, limit);
                prefix.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                prefix.push(PathStep::Index(i));
                paths(x, prefix, out, limit);
                prefix.pop();
            }
        }
        _ => {}
    }
}

#[derive(Clone, Debug)]
enum PathStep {
    Key(String),
    Index(usize),
}

fn at<'a>(v: &'a mut Value, path: &[PathStep]) -> Option<&'a mut Value> {
    let mut cur = v;
    for s in path {
        cur = match s {
            PathStep::Key(k) => cur.get_mut(k.as_str())?,
            PathStep::Index(i) => cur.get_mut(*i)?,
        };
    }
    Some(cur)
}

/// Structure-level: one node of the parsed scene changed (a few times over).
fn mutate_structure(rng: &mut SplitMix64, src: &Value) -> Vec<u8> {
    let mut v = src.clone();
    let mut all = Vec::new();
    paths(&v, &mut Vec::new(), &mut all, 200_000);
    for _ in 0..1 + rng.below(3) {
        let path = &all[rng.below(all.len())];
        let Some(node) = at(&mut v, path) else { continue };
        match rng.below(12) {
            0 => *node = Value::Null,
            1 => *node = Value::from("text"),
            2 => *node = Value::Array(vec![]),
            3 => *node = serde_json::json!({"unexpected": 1}),
            4 => {
                if let Some(x) = node.as_f64() {
                    let extreme = [1e300, -1e300, 1e9, -1e9, 1e-300, 0.0, -0.0, 1e7, x * 1e6, -x, x + 1e-12];
                    *node = Value::from(extreme[rng.below(extreme.len())]);
                } else {
                    *node = Value::from(1e300);
                }
            }
            5 => {
                if let Value::Object(m) = node {
                    if !m.is_empty() {
                        let k = m.keys().nth(rng.below(m.len())).cloned().unwrap_or_default();
                        m.remove(&k);
                    }
                }
            }
            6 => {
                if let Value::Object(m) = node {
                    m.insert("vX".into(), Value::from(3.0));
                }
            }
            7 => {
                if let Value::Array(a) = node {
                    if !a.is_empty() {
                        let i = rng.below(a.len());
                        let x = a[i].clone();
                        for _ in 0..1 + rng.below(3) {
                            a.insert(i, x.clone());
                        }
                    }
                }
            }
            8 => {
                if let Value::Array(a) = node {
                    if !a.is_empty() {
                        a.remove(rng.below(a.len()));
                    }
                }
            }
            9 => {
                if let Value::Array(a) = node {
                    rng.shuffle(a);
                }
            }
            10 => {
                // Deep nesting.
                let mut x = Value::from(1.0);
                for _ in 0..rng.below(300) {
                    x = Value::Array(vec![x]);
                }
                *node = x;
            }
            _ => {
                if let Value::String(s) = node {
                    let junk = ["", "../../escape", "/abs", "a/b", "\u{0}", "x"];
                    *s = if rng.below(4) == 0 { "é".repeat(5000) } else { junk[rng.below(junk.len())].to_string() };
                }
            }
        }
    }
    serde_json::to_vec(&v).unwrap()
}

fn check_rows(path: &Path, rows: &[s2sim::evaluate::Row]) {
    assert!(!rows.is_empty(), "{}: no row", path.display());
    let shown = path.display().to_string();
    for r in rows {
        match &r.result {
            Err(e) => {
                assert!(e.to_string().contains(&shown), "{}: invalid row does not name the file: {e}", path.display())
            }
            Ok(s) => {
                for v in [s.nc, s.dac, s.ddc, s.ep, s.ttc, s.comfort, s.pdms] {
                    assert!(v.is_finite(), "{}: valid row with a non-finite number: {s:?}", path.display());
                }
            }
        }
    }
}

#[test]
fn seeded_mutations_of_the_shipped_scenes_never_panic_or_lose_a_row() {
    let files = env_usize("S2SIM_FUZZ_FILES", 3000);
    let seed = env_usize("S2SIM_FUZZ_SEED", 17) as u64;
    let dir = std::env::temp_dir().join(format!("s2sim-fuzz-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let scenes = shipped();
    let parsed: Vec<Value> = scenes.iter().map(|(_, b)| serde_json::from_slice(b).unwrap()).collect();
    let mut rng = SplitMix64::new(seed);
    let mut inputs = Vec::with_capacity(files);
    for k in 0..files {
        let s = rng.below(scenes.len());
        let bytes =
            if k % 2 == 0 { mutate_bytes(&mut rng, &scenes[s].1) } else { mutate_structure(&mut rng, &parsed[s]) };
        let p = dir.join(format!("m{k:05}_{}.json", scenes[s].0));
        std::fs::write(&p, bytes).unwrap();
        inputs.push(p);
    }
    let pool = rayon::ThreadPoolBuilder::new().num_threads(0).build().unwrap();
    let (valid, invalid) = pool.install(|| {
        use rayon::prelude::*;
        inputs
            .par_iter()
            .map(|p| {
                let rows = score_inputs(&[Input::File(p.clone())], None, &|| {});
                check_rows(p, &rows);
                let v = rows.iter().filter(|r| r.valid()).count();
                (v, rows.len() - v)
            })
            .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
    });
    // Both outcomes are exercised: the corpus is neither all garbage nor all harmless.
    assert!(valid > files / 10 && invalid > files / 4, "{valid} valid and {invalid} invalid rows from {files} files");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn seeded_mutations_of_an_mcap_log_never_panic() {
    let dir = std::env::temp_dir().join(format!("s2sim-fuzz-mcap-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let scenes = shipped();
    let messages: Vec<scenarios::mcap_io::SceneMessage> = scenes
        .iter()
        .take(3)
        .enumerate()
        .map(|(i, (_, b))| scenarios::mcap_io::SceneMessage { time_ns: i as u64, json: b.clone() })
        .collect();
    let good = dir.join("good.mcap");
    scenarios::mcap_io::write_scenes(&good, &messages, "fuzz").unwrap();
    let bytes = std::fs::read(&good).unwrap();
    let mut rng = SplitMix64::new(env_usize("S2SIM_FUZZ_SEED", 17) as u64 ^ 0x6d63_6170);
    for k in 0..400 {
        let mut b = bytes.clone();
        match k % 3 {
            0 => {
                for _ in 0..1 + rng.below(4) {
                    let i = rng.below(b.len());
                    b[i] ^= 1 << rng.below(8);
                }
            }
            1 => {
                // A length-sized field overwritten with a large value.
                let i = rng.below(b.len().saturating_sub(8).max(1));
                let big = [u32::MAX as u64, 1 << 40, u64::MAX, 4 << 30];
                b[i..i + 8].copy_from_slice(&big[rng.below(big.len())].to_le_bytes());
            }
            _ => b.truncate(rng.below(b.len())),
        }
        let p = dir.join(format!("m{k:04}.mcap"));
        std::fs::write(&p, &b).unwrap();
        let rows = score_inputs(&[Input::File(p.clone())], None, &|| {});
        check_rows(&p, &rows);
    }
    std::fs::remove_dir_all(&dir).ok();
}

mod properties {
    use proptest::prelude::*;
    use sim::geometry::{Point, Polygon};

    fn scene_bytes() -> Vec<u8> {
        std::fs::read(
            std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios/scenes/urban_stopped_car.json"),
        )
        .unwrap()
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

        /// Any bytes: the scene reader returns a scene or an error naming a field, never panics.
        #[test]
        fn scene_reader_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..2000)) {
            if let Err(e) = sim::format::parse_scenario(&bytes) {
                prop_assert!(!e.field.is_empty());
            }
        }

        /// A real scene with a byte range overwritten: parsed or refused, and any parsed number finite.
        #[test]
        fn scene_reader_on_spliced_scenes(at in 0usize..50_000, junk in proptest::collection::vec(any::<u8>(), 1..64)) {
            let mut b = scene_bytes();
            let at = at % b.len();
            let end = (at + junk.len()).min(b.len());
            b.splice(at..end, junk);
            if let Ok(s) = sim::format::parse_scenario(&b) {
                prop_assert!(s.ego.vx_mps.is_finite() && s.ego.rear_axle.x.abs() <= sim::format::MAX_ABS_VALUE);
            }
        }

        /// Any bytes after the MCAP magic: an error or scenes, never a panic or a huge allocation.
        #[test]
        fn mcap_reader_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..4000)) {
            let mut b = b"\x89MCAP0\r\n".to_vec();
            b.extend(bytes);
            let _ = scenarios::mcap_io::read_scenes_from(&b);
        }

        /// Rings on a small lattice (repeated vertices, collinear overlaps, touching and crossing edges): the fast
        /// test answers exactly what the quadratic scan does.
        #[test]
        fn polygon_test_matches_the_quadratic_scan(pts in proptest::collection::vec((0i32..7, 0i32..7), 4..120)) {
            let ring: Vec<Point> = pts.iter().map(|&(x, y)| Point::new(x as f64, y as f64)).collect();
            let p = Polygon::new_unchecked(ring);
            prop_assert_eq!(p.first_self_intersection(), p.first_self_intersection_quadratic());
        }

        /// Any token: its file name stays directly inside the output folder and is not hidden.
        #[test]
        fn token_file_names_stay_inside(token in "\\PC{0,300}") {
            let dir = std::path::Path::new("/out/dir");
            if let Ok(p) = sim::output::path_in(dir, &token, ".json") {
                prop_assert_eq!(p.parent(), Some(dir));
                let name = p.file_name().unwrap().to_string_lossy().into_owned();
                prop_assert!(!name.starts_with('.') && !name.contains('/') && name.len() <= 200);
            } else {
                prop_assert!(token.is_empty());
            }
        }

        /// Error messages quoting any value stay short.
        #[test]
        fn quoted_values_are_clipped(value in "\\PC{0,3000}") {
            let msg = format!("unknown variant `{value}`, expected one of `vehicle`, `pedestrian`");
            prop_assert!(sim::limits::clip_quoted(&msg).chars().count() <= 1300);
        }
    }
}

/// Seeded byte mutations of navsim pickles (a submission written by s2sim, and a golden metric cache when
/// `../shared` is there) never panic: every one is read or refused with an error.
#[test]
fn seeded_mutations_of_navsim_pickles_never_panic() {
    let poses: Vec<(String, Vec<[f64; 3]>)> =
        (0..4).map(|i| (format!("t{i}"), vec![[i as f64, 0.5, 0.01]; 8])).collect();
    let mut sources = vec![("submission".to_string(), scenarios::navsim::write_submission("team", &poses, 0.5))];
    if let Some(dir) = crate::common::shared_dir("golden/navsim-v1.1-metric-cache") {
        let listing = scenarios::navsim::list_cache(&dir.join("metric_cache")).unwrap();
        let file = listing.entries[0].file.clone().unwrap();
        let raw = std::fs::read(&file).unwrap();
        let data = scenarios::navsim::metric_cache::decompress_xz("golden", &raw, 1 << 28).unwrap();
        sources.push(("metric_cache".to_string(), data));
    }
    let mut rng = SplitMix64::new(env_usize("S2SIM_FUZZ_SEED", 17) as u64 ^ 0x7069_636b);
    let n = env_usize("S2SIM_FUZZ_PICKLES", 600);
    let mut refused = 0;
    for (name, src) in &sources {
        for _ in 0..n {
            let m = mutate_bytes(&mut rng, src);
            let ok = if name == "submission" {
                scenarios::navsim::parse_submission(&m).is_ok()
            } else {
                scenarios::navsim::metric_cache::parse_metric_cache("mutated", &m).is_ok()
            };
            refused += usize::from(!ok);
        }
    }
    assert!(refused > 0, "the mutations were all harmless: the test would not notice a reader that accepts anything");
}

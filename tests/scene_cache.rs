//! The prepared-scene cache (`--cache DIR`, `DIR/scenes/`): a cached run gives the same bytes as a fresh one, the
//! entries are what later runs read, a changed file is read afresh, damaged entries are misses and rewritten, and
//! files that fail are never stored.

use std::path::{Path, PathBuf};

use s2sim::scene_cache::{file_key, FileKind};
use serde_json::Value;

use crate::common::{s2sim, TempDir};

fn shipped(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios/scenes").join(format!("{name}.json"))
}

fn p(path: &Path) -> &str {
    path.to_str().expect("temp paths are UTF-8")
}

/// A folder of scenes: five shipped ones, an MCAP log of two scenes, and a file that fails validation.
fn scene_folder(tmp: &TempDir) -> PathBuf {
    let dir = tmp.path().join("scenes");
    std::fs::create_dir_all(&dir).unwrap();
    for name in
        ["highway_cut_in", "intersection_left_turn", "suburb_carpark", "highway_slower_lead", "suburb_tight_corner"]
    {
        std::fs::copy(shipped(name), dir.join(format!("{name}.json"))).unwrap();
    }
    let msgs: Vec<scenarios::mcap_io::SceneMessage> = ["highway_braking_lead", "intersection_straight"]
        .iter()
        .enumerate()
        .map(|(i, n)| scenarios::mcap_io::SceneMessage { time_ns: i as u64, json: std::fs::read(shipped(n)).unwrap() })
        .collect();
    scenarios::mcap_io::write_scenes(&dir.join("log.mcap"), &msgs, "test").unwrap();
    let mut bad: Value = serde_json::from_slice(&std::fs::read(shipped("highway_gentle_curve")).unwrap()).unwrap();
    bad["ego"]["vx"] = Value::from("fast");
    std::fs::write(dir.join("zz_bad.json"), serde_json::to_vec(&bad).unwrap()).unwrap();
    dir
}

fn score(args: &[&str]) -> Vec<u8> {
    let o = s2sim(args);
    assert_eq!(o.status.code(), Some(1), "one invalid file: {}", String::from_utf8_lossy(&o.stderr));
    o.stdout
}

fn entries(cache: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(cache.join("scenes")).unwrap().flatten().map(|e| e.path()).collect();
    v.sort();
    v
}

fn entry_of(cache: &Path, kind: FileKind, file: &Path) -> PathBuf {
    cache.join("scenes").join(format!("{}.msgpack", file_key(kind, &std::fs::read(file).unwrap())))
}

#[test]
fn a_cached_run_gives_the_bytes_of_a_fresh_one_and_reads_the_entries() {
    let tmp = TempDir::new("scene-cache");
    let dir = scene_folder(&tmp);
    let cache = tmp.path().join("cache");
    let fresh = score(&["score", p(&dir), "--format", "json", "--threads", "2"]);

    let o = s2sim(&["prepare", p(&dir), "--cache", p(&cache)]);
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    // One entry per file read successfully (the five scenes and the log), none for the bad file, no temp files.
    let stored = entries(&cache);
    assert_eq!(stored.len(), 6, "{stored:?}");
    assert!(stored.iter().all(|e| e.extension().is_some_and(|x| x == "msgpack")), "{stored:?}");
    assert!(!entry_of(&cache, FileKind::Json, &dir.join("zz_bad.json")).exists());
    assert!(entry_of(&cache, FileKind::Mcap, &dir.join("log.mcap")).exists());
    // Each decodes to the scenes of its file.
    let scenes = s2sim::reference_cache::ReferenceCache::open(&cache).unwrap();
    let log = scenes
        .scenes()
        .expect("scenes/ opened")
        .get(&file_key(FileKind::Mcap, &std::fs::read(dir.join("log.mcap")).unwrap()))
        .unwrap();
    let tokens: Vec<&str> = log.iter().map(|l| l.scenario.token.as_str()).collect();
    assert_eq!(tokens, ["highway_braking_lead", "intersection_straight"]);
    for l in &log {
        assert_eq!(l.reference_key, Some(s2sim::reference_cache::scene_key(&l.scenario)));
    }

    for threads in ["1", "2"] {
        let cached = score(&["score", p(&dir), "--format", "json", "--threads", threads, "--cache", p(&cache)]);
        assert_eq!(String::from_utf8_lossy(&cached), String::from_utf8_lossy(&fresh), "--threads {threads}");
    }
    assert_eq!(entries(&cache), stored, "a cached run adds nothing");
    // A planner's rows too (scenes decoded from the entries, the planner run on them).
    let planned = score(&["score", p(&dir), "--planner", "constant-velocity", "--format", "json"]);
    let cached = score(&["score", p(&dir), "--planner", "constant-velocity", "--format", "json", "--cache", p(&cache)]);
    assert_eq!(String::from_utf8_lossy(&cached), String::from_utf8_lossy(&planned));

    // The entries are what a cached run reads: put one file's entry in another's place and the run scores the
    // scene of the entry (this is how the test sees the cache at work; the key makes it impossible otherwise).
    let a = entry_of(&cache, FileKind::Json, &dir.join("highway_cut_in.json"));
    let b = entry_of(&cache, FileKind::Json, &dir.join("suburb_carpark.json"));
    std::fs::copy(&b, &a).unwrap();
    let rows = |out: &[u8], token: &str| String::from_utf8_lossy(out).matches(&format!("\n{token},")).count();
    let fresh_csv = score(&["score", p(&dir)]);
    let swapped = score(&["score", p(&dir), "--cache", p(&cache)]);
    assert!(rows(&fresh_csv, "highway_cut_in") > 0 && rows(&fresh_csv, "suburb_carpark") > 0);
    assert_eq!(rows(&swapped, "highway_cut_in"), 0, "{}", String::from_utf8_lossy(&swapped));
    assert_eq!(rows(&swapped, "suburb_carpark"), 2 * rows(&fresh_csv, "suburb_carpark"));
}

/// A `scenes` file where the folder would be: references are cached, scene files are not, rows are the same.
#[test]
fn a_blocked_scene_folder_leaves_the_reference_cache_working() {
    let tmp = TempDir::new("scene-cache-blocked");
    let dir = scene_folder(&tmp);
    let cache = tmp.path().join("cache");
    std::fs::create_dir_all(&cache).unwrap();
    std::fs::write(cache.join("scenes"), b"not a folder").unwrap();
    let fresh = score(&["score", p(&dir), "--format", "json"]);
    let o = s2sim(&["score", p(&dir), "--format", "json", "--cache", p(&cache)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&fresh));
    assert!(err.contains("no prepared-scene cache"), "{err}");
    let refs =
        std::fs::read_dir(&cache).unwrap().flatten().filter(|e| e.path().extension().is_some_and(|x| x == "json"));
    assert!(refs.count() >= 5, "references cached");
}

#[test]
fn a_changed_file_is_read_afresh_and_damaged_entries_are_misses() {
    let tmp = TempDir::new("scene-cache-change");
    let dir = scene_folder(&tmp);
    let cache = tmp.path().join("cache");
    assert_eq!(s2sim(&["prepare", p(&dir), "--cache", p(&cache)]).status.code(), Some(1));
    let before = entries(&cache).len();

    // Change one number of a scene: the file's bytes change, so does its key; the cached run equals a fresh one.
    let f = dir.join("highway_slower_lead.json");
    let mut v: Value = serde_json::from_slice(&std::fs::read(&f).unwrap()).unwrap();
    v["ego"]["vx"] = Value::from(v["ego"]["vx"].as_f64().unwrap() + 3.0);
    std::fs::write(&f, serde_json::to_vec(&v).unwrap()).unwrap();
    let fresh = score(&["score", p(&dir), "--format", "json"]);
    let cached = score(&["score", p(&dir), "--format", "json", "--cache", p(&cache)]);
    assert_eq!(String::from_utf8_lossy(&cached), String::from_utf8_lossy(&fresh));
    assert_eq!(entries(&cache).len(), before + 1, "the changed file got an entry of its own");

    // Damaged entries: truncated, one flipped bit, junk, another file's kind. Each is a miss: the scores are
    // those of a fresh run, and the entry is written again (it decodes after the run).
    let e = entry_of(&cache, FileKind::Json, &dir.join("suburb_tight_corner.json"));
    let good = std::fs::read(&e).unwrap();
    let mut flipped = good.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x04;
    let damaged: [(&str, Vec<u8>); 4] = [
        ("truncated", good[..good.len() - 9].to_vec()),
        ("flipped", flipped),
        ("junk", b"s2simSC1 not an entry".to_vec()),
        ("empty", Vec::new()),
    ];
    for (what, bytes) in damaged {
        std::fs::write(&e, &bytes).unwrap();
        let cached = score(&["score", p(&dir), "--format", "json", "--cache", p(&cache)]);
        assert_eq!(String::from_utf8_lossy(&cached), String::from_utf8_lossy(&fresh), "{what}");
        // Written again: it decodes to the file's scene (the reference numbers `prepare` had given it are not
        // there: a scoring run stores entries without them).
        let again = std::fs::read(&e).unwrap();
        let back = s2sim::scene_cache::decode(&again).unwrap_or_else(|err| panic!("{what}: {err}"));
        assert_eq!(back[0].scenario.token, "suburb_tight_corner", "{what}");
        assert!(again.len() + 100 > good.len() && again.len() < good.len(), "{what}: {} {}", again.len(), good.len());
    }
}

/// The prepared parts a cache entry stores rebuild, after their trip through the entry's binary form, the very
/// scene `prepare` gives (every field, bit for bit through `Debug`), on every golden case and the shipped scenes.
#[test]
fn stored_prepared_parts_rebuild_the_prepared_scene_of_every_golden_case() {
    let mut files: Vec<PathBuf> = std::fs::read_dir(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios/scenes"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    if let Some((dir, names)) = crate::common::golden_cases() {
        files.extend(names.iter().map(|n| dir.join(format!("{n}.json"))));
    }
    files.sort();
    let mut checked = 0;
    for f in &files {
        let Ok(s) = sim::format::load_scenario(f) else { continue };
        let Ok((prepared, parts)) = sim::prepare::prepare_with_parts(&s) else { continue };
        let scene = s2sim::scene_cache::CachedScene::new(
            sim::format::parse_raw(&std::fs::read(f).unwrap()).unwrap(),
            s2sim::reference_cache::scene_key(&s),
            Some(parts),
            None,
        );
        let back = s2sim::scene_cache::decode(&s2sim::scene_cache::encode(&[scene]).unwrap()).unwrap();
        let rebuilt = back[0].prepared.as_ref().expect("parts stored").rebuild(&back[0].scenario).unwrap();
        let direct = format!("{:?}", sim::prepare::prepare(&s).unwrap());
        assert_eq!(format!("{prepared:?}"), direct, "{}", f.display());
        assert_eq!(format!("{rebuilt:?}"), direct, "{}", f.display());
        checked += 1;
    }
    assert!(checked >= 5, "{checked} scenes checked");
}

/// On Unix a run finds the entry of a file unchanged for the settle margin by the file's stamp, without reading
/// the file (`DIR/scene-stamps/`); a file younger than that gets no second name, and a changed file — even one with
/// its size and modification time put back — misses its old one and is read afresh.
#[cfg(unix)]
#[test]
fn a_settled_file_is_found_by_its_stamp_and_a_changed_one_is_read_afresh() {
    let tmp = TempDir::new("scene-cache-stamps");
    let dir = scene_folder(&tmp);
    let cache = tmp.path().join("cache");
    let stamps = || std::fs::read_dir(cache.join("scene-stamps")).unwrap().count();
    let fresh = score(&["score", p(&dir), "--format", "json"]);
    // Just written: no second names (unless this machine took longer than the margin to get here).
    let started = std::time::Instant::now();
    assert_eq!(s2sim(&["prepare", p(&dir), "--cache", p(&cache)]).status.code(), Some(1));
    if started.elapsed() < s2sim::scene_cache::SETTLE_MARGIN {
        assert_eq!(stamps(), 0);
    }
    std::thread::sleep(s2sim::scene_cache::SETTLE_MARGIN + std::time::Duration::from_millis(300));
    assert_eq!(s2sim(&["prepare", p(&dir), "--cache", p(&cache)]).status.code(), Some(1));
    assert_eq!(stamps(), 6, "the five scenes and the log, not the bad file");

    // With every entry gone from `scenes/`, the run still takes each file's scenes from its second name: the same
    // bytes as a fresh run, and no entry written again (no file was read, so none was found new).
    for e in entries(&cache) {
        std::fs::remove_file(e).unwrap();
    }
    let cached = score(&["score", p(&dir), "--format", "json", "--cache", p(&cache)]);
    assert_eq!(String::from_utf8_lossy(&cached), String::from_utf8_lossy(&fresh));
    assert_eq!(entries(&cache), Vec::<PathBuf>::new());

    // New bytes of the same size, the old modification time put back: read afresh, the new token scored.
    let f = dir.join("highway_cut_in.json");
    let text = std::fs::read_to_string(&f).unwrap();
    let changed = text.replacen("\"token\": \"highway_cut_in\"", "\"token\": \"highway_cut_on\"", 1);
    assert!(changed != text && changed.len() == text.len());
    let modified = std::fs::metadata(&f).unwrap().modified().unwrap();
    std::fs::write(&f, &changed).unwrap();
    std::fs::File::options().write(true).open(&f).unwrap().set_modified(modified).unwrap();
    let fresh = score(&["score", p(&dir), "--format", "json"]);
    let cached = score(&["score", p(&dir), "--format", "json", "--cache", p(&cache)]);
    assert_eq!(String::from_utf8_lossy(&cached), String::from_utf8_lossy(&fresh));
    assert!(String::from_utf8_lossy(&cached).contains("highway_cut_on"));
    assert_eq!(entries(&cache).len(), 1, "the changed file, read and stored");
}

/// `prepare --cache` stores each scene's reference numbers in its file's entry, so that a cached run after it
/// reads no reference file: with every reference file deleted the rows are the same and none is written again.
/// Entries stored by `score --cache` hold none (a run reads or computes the references), and a `prepare` after
/// it stores them.
#[test]
fn prepare_keeps_the_references_in_the_scene_entries() {
    let tmp = TempDir::new("scene-cache-references");
    let dir = scene_folder(&tmp);
    let cache = tmp.path().join("cache");
    let references = || -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(&cache)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        v.sort();
        v
    };
    let remove = |files: Vec<PathBuf>| files.into_iter().for_each(|f| std::fs::remove_file(f).unwrap());
    let fresh = score(&["score", p(&dir), "--format", "json"]);
    let run = || score(&["score", p(&dir), "--format", "json", "--cache", p(&cache)]);

    assert_eq!(String::from_utf8_lossy(&run()), String::from_utf8_lossy(&fresh));
    let stored = references();
    assert_eq!(stored.len(), 7, "five scenes and the log's two: {stored:?}");
    remove(references());
    assert_eq!(String::from_utf8_lossy(&run()), String::from_utf8_lossy(&fresh));
    assert_eq!(references(), stored, "entries stored by score hold no reference: computed and stored again");

    assert_eq!(s2sim(&["prepare", p(&dir), "--cache", p(&cache)]).status.code(), Some(1));
    remove(references());
    for _ in 0..2 {
        assert_eq!(String::from_utf8_lossy(&run()), String::from_utf8_lossy(&fresh));
        assert_eq!(references(), Vec::<PathBuf>::new(), "the references came from the scene entries");
    }
    // `prepare` itself finds them there too (and says so: every scene has its reference).
    let o = s2sim(&["prepare", p(&dir), "--cache", p(&cache)]);
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("8 scenes, 7 references"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(references(), Vec::<PathBuf>::new());
}

//! Finding and loading scenario files.

use crate::error::EvalError;
use std::path::{Path, PathBuf};

use sim::format::load_scenario;
use sim::prepare::PreparedScene;
use sim::prepared_parts::PreparedParts;
use sim::Scenario;

use crate::reference_cache::{CachedReference, ReferenceCache, ReferenceValues};
use crate::scene_cache::{file_key, CachedScene, FileKind, FileStamp, SceneCache};

/// One input: a scenario file, or a path that yields nothing usable (with the reason).
#[derive(Clone, Debug)]
pub enum Input {
    File(PathBuf),
    Problem { path: PathBuf, error: String },
}

/// Whether a file name is a scenario file: `*.json` except the golden corpus's `*.expected.json`, or an MCAP
/// scenario log `*.mcap` (case-insensitive; names that are not UTF-8 are read lossily).
pub fn is_scenario_file(path: &Path) -> bool {
    let name = path.file_name().map(|n| n.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    (name.ends_with(".json") && !name.ends_with(".expected.json")) || is_mcap_file(path)
}

/// Whether a file is an MCAP scenario log (by extension).
pub fn is_mcap_file(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
}

/// How folders are searched.
#[derive(Clone, Copy, Debug, Default)]
pub struct WalkOptions {
    /// Follow symbolic links inside folders (each folder is entered once, so link loops end). Paths named on the
    /// command line are always followed.
    pub follow_symlinks: bool,
}

struct Walker {
    opts: WalkOptions,
    /// Folders entered, by (device, inode), when following links.
    #[cfg(unix)]
    seen: std::collections::HashSet<(u64, u64)>,
    out: Vec<Input>,
    files: usize,
}

impl Walker {
    /// Whether the folder is entered for the first time (always true when links are not followed: then the tree
    /// has no cycles).
    fn first_visit(&mut self, meta: &std::fs::Metadata) -> bool {
        #[cfg(unix)]
        if self.opts.follow_symlinks {
            use std::os::unix::fs::MetadataExt;
            return self.seen.insert((meta.dev(), meta.ino()));
        }
        let _ = meta;
        true
    }

    fn problem(&mut self, path: PathBuf, error: String) {
        self.out.push(Input::Problem { path, error });
    }

    /// Sorted entries of `dir`: unreadable folders and entries become problems, and the rest are still searched.
    fn walk(&mut self, dir: &Path) {
        let rd = match std::fs::read_dir(dir) {
            Ok(rd) => rd,
            Err(e) => return self.problem(dir.to_path_buf(), format!("cannot read folder: {e}")),
        };
        let mut entries = Vec::new();
        for e in rd {
            match e {
                Ok(e) => entries.push(e),
                Err(e) => self.problem(dir.to_path_buf(), format!("cannot read a folder entry: {e}")),
            }
        }
        entries.sort_by_key(|e| e.file_name());
        for e in entries {
            let p = e.path();
            let ty = match e.file_type() {
                Ok(t) => t,
                Err(err) => {
                    if is_scenario_file(&p) {
                        self.problem(p, format!("cannot read: {err}"));
                    }
                    continue;
                }
            };
            if ty.is_symlink() {
                if !self.opts.follow_symlinks {
                    // Not followed (a link `self -> .` would repeat the tree forever); named so it is not lost.
                    let target_is_dir = std::fs::metadata(&p).is_ok_and(|m| m.is_dir());
                    if target_is_dir || is_scenario_file(&p) {
                        self.problem(p, "symbolic link not followed (use --follow-symlinks)".into());
                    }
                    continue;
                }
                match std::fs::metadata(&p) {
                    Ok(m) if m.is_dir() => {
                        if self.first_visit(&m) {
                            self.walk(&p);
                        }
                    }
                    Ok(m) => self.file(p, m.file_type()),
                    Err(err) if is_scenario_file(&p) => self.problem(p, format!("broken symbolic link: {err}")),
                    Err(_) => {}
                }
            } else if ty.is_dir() {
                match std::fs::metadata(&p) {
                    Ok(m) if !self.first_visit(&m) => {}
                    _ => self.walk(&p),
                }
            } else {
                // The entry's type (from the folder listing itself where the file system gives it) says whether it
                // is a regular file: no metadata call per entry.
                self.file(p, ty);
            }
        }
    }

    /// A non-folder entry: a scenario file if regular; a FIFO, socket or device named like one is a problem.
    fn file(&mut self, p: PathBuf, ty: std::fs::FileType) {
        if !is_scenario_file(&p) {
            return;
        }
        if ty.is_file() {
            self.files += 1;
            self.out.push(Input::File(p));
        } else {
            let kind = sim::limits::file_type_kind(ty);
            self.problem(p, format!("not a regular file ({kind}), not read"));
        }
    }
}

static FOLLOW_SYMLINKS: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Whether [`collect`] follows symbolic links inside folders (the CLI's `--follow-symlinks`; off by default).
pub fn set_follow_symlinks(on: bool) {
    FOLLOW_SYMLINKS.store(on, std::sync::atomic::Ordering::Relaxed);
}

/// Expands files and folders (recursively, sorted by name) into inputs, following symbolic links inside folders
/// only after [`set_follow_symlinks`]`(true)`. Missing paths, unreadable or empty folders and sub-folders, and entries that are not regular files
/// become problems so the batch can report them and go on.
pub fn collect(paths: &[PathBuf]) -> Vec<Input> {
    collect_with(paths, WalkOptions { follow_symlinks: FOLLOW_SYMLINKS.load(std::sync::atomic::Ordering::Relaxed) })
}

/// [`collect`] with options.
pub fn collect_with(paths: &[PathBuf], opts: WalkOptions) -> Vec<Input> {
    let mut w = Walker {
        opts,
        #[cfg(unix)]
        seen: Default::default(),
        out: Vec::new(),
        files: 0,
    };
    for p in paths {
        match std::fs::metadata(p) {
            Ok(m) if m.is_dir() => {
                let before = (w.out.len(), w.files);
                if w.first_visit(&m) {
                    w.walk(p);
                }
                // Nothing found and nothing wrong: say so (problems found speak for themselves).
                if w.out.len() == before.0 && w.files == before.1 {
                    w.problem(p.clone(), "folder holds no scenario files (*.json, *.mcap)".into());
                }
            }
            Ok(m) if m.is_file() => w.out.push(Input::File(p.clone())),
            Ok(m) => {
                let kind = sim::limits::file_kind(&m);
                w.problem(p.clone(), format!("not a regular file ({kind}), not read"));
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => w.problem(p.clone(), "no such file or folder".into()),
            Err(e) => w.problem(p.clone(), format!("cannot read: {e}")),
        }
    }
    w.out
}

/// Loads a scenario (and its camera images), with the file named in the error.
pub fn load(path: &Path) -> Result<Scenario, EvalError> {
    load_with(path, Images::Decode)
}

/// What loading does with the images a scene's `cameras` name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Images {
    /// Read and decode each into the scene's cameras (what planners that see images need).
    Decode,
    /// Read each file's header only (format and size checked, [`crate::camera_image::probe_size`]) and leave the
    /// cameras without pixels: for passes that need the scene but not its images (scoring a scene's own
    /// candidates or a vocabulary, reference caching, a split, ego-state training, a streamed training's first
    /// scan), so that a missing or unreadable image is still found there.
    CheckHeaders,
}

/// [`load`] with a choice of what happens to camera images.
pub fn load_with(path: &Path, images: Images) -> Result<Scenario, EvalError> {
    let mut s = load_scenario(path).map_err(|e| EvalError::input(format!("{}: {e}", path.display())))?;
    camera_images(&mut s, path, images)?;
    Ok(s)
}

/// Reads the images a scene's `cameras` name (PNG or JPEG, see [`crate::camera_image`]), relative to the folder of
/// `scene_file` (the scene's JSON or MCAP file): decoded into the cameras, or (`CheckHeaders`) their headers
/// checked only. Errors name the file and field.
fn camera_images(scenario: &mut Scenario, scene_file: &Path, images: Images) -> Result<(), EvalError> {
    let Some(cams) = scenario.cameras.as_mut() else { return Ok(()) };
    let base = scene_file.parent().unwrap_or(Path::new("."));
    for (i, cam) in cams.cameras.iter_mut().enumerate() {
        let path = base.join(&cam.image);
        let err = |m: String| {
            EvalError::input(format!("{}: cameras[{i}].image: {}: {m}", scene_file.display(), path.display()))
        };
        let bytes = sim::limits::read_file(&path).map_err(|e| err(e.to_string()))?;
        match images {
            Images::Decode => {
                let image = crate::camera_image::decode_rgb(&bytes).map_err(err)?;
                cam.width = image.width;
                cam.height = image.height;
                cam.rgb = image.rgb;
            }
            Images::CheckHeaders => {
                crate::camera_image::probe_size(&bytes).map_err(err)?;
            }
        }
    }
    Ok(())
}

/// Decodes the images a scene's `cameras` name into it ([`Images::Decode`]); errors name the file and field.
pub fn attach_camera_images(scenario: &mut Scenario, scene_file: &Path) -> Result<(), EvalError> {
    camera_images(scenario, scene_file, Images::Decode)
}

/// Loads every scene of a file, in file order: one for a `*.json` file, all messages on `/s2sim/scene` for an
/// MCAP log (`docs/mcap.md`). Any unreadable file or invalid scene fails the whole file, with the file (and the
/// message index) named in the error.
pub fn load_all(path: &Path) -> Result<Vec<Scenario>, EvalError> {
    load_all_with(path, Images::Decode)
}

/// [`load_all`] with a choice of what happens to camera images.
pub fn load_all_with(path: &Path, images: Images) -> Result<Vec<Scenario>, EvalError> {
    if !is_mcap_file(path) {
        return load_with(path, images).map(|s| vec![s]);
    }
    let messages = scenarios::mcap_io::read_scenes(path).map_err(|e| EvalError::input(e.to_string()))?;
    messages
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let mut s = sim::format::parse_scenario(&m.json)
                .map_err(|e| EvalError::input(format!("{}: message {i} on /s2sim/scene: {e}", path.display())))?;
            camera_images(&mut s, path, images)?;
            Ok(s)
        })
        .collect()
}

/// A scene as loaded, with its EP-reference cache key ([`crate::reference_cache::scene_key`]) when loading went
/// through a cache (the prepared-scene cache stores it, so a cached run hashes no scene).
#[derive(Clone, Debug)]
pub struct LoadedScene {
    pub scenario: Scenario,
    pub reference_key: Option<String>,
    /// What preparing the scene finds, when the prepared-scene cache knows it ([`sim::prepared_parts`]).
    pub prepared: Option<PreparedParts>,
    /// Its reference's numbers, when the prepared-scene cache holds them (entries stored by `prepare`).
    pub reference: Option<ReferenceValues>,
}

impl LoadedScene {
    /// A scene the caches know nothing of.
    pub fn new(scenario: Scenario) -> LoadedScene {
        LoadedScene { scenario, reference_key: None, prepared: None, reference: None }
    }

    /// What the caches know of it beyond the scene itself.
    pub fn known(&self) -> Known<'_> {
        Known {
            reference_key: self.reference_key.as_deref(),
            prepared: self.prepared.as_ref(),
            reference: self.reference.as_ref(),
        }
    }
}

/// What the caches know of a scene beyond the scene itself, so that evaluating it does not hash or search again.
#[derive(Clone, Copy, Debug, Default)]
pub struct Known<'a> {
    /// Its reference key: must be [`crate::reference_cache::scene_key`] of the scene.
    pub reference_key: Option<&'a str>,
    /// Its prepared parts: must have been taken from this scene's preparation (they are checked against its map
    /// when rebuilt; parts that do not fit it are ignored and the scene is prepared afresh).
    pub prepared: Option<&'a PreparedParts>,
    /// Its reference's numbers: must be those the scene's reference gives (they are used as they are).
    pub reference: Option<&'a ReferenceValues>,
}

/// The prepared scene of `scenario`: rebuilt from `known`'s parts when given and fitting, else prepared.
pub fn prepared_scene(scenario: &Scenario, known: Known) -> Result<PreparedScene, EvalError> {
    if let Some(p) = known.prepared.and_then(|parts| parts.rebuild(scenario).ok()) {
        return Ok(p);
    }
    sim::prepare::prepare(scenario).map_err(|e| EvalError::scene(e.to_string()))
}

/// [`load_all_with`] through the prepared-scene cache of `cache` ([`crate::scene_cache`]): a file whose bytes
/// the cache knows is not parsed, and one whose settled stamp names an entry is not even read; any other file is
/// read as without a cache and, when every scene of it is valid, stored. Scenes, errors and their messages are
/// the same either way (a file that fails is always read by [`load_all_with`], which names what is wrong);
/// without a cache this is [`load_all_with`].
pub fn load_all_cached(
    path: &Path,
    images: Images,
    cache: Option<&ReferenceCache>,
) -> Result<Vec<LoadedScene>, EvalError> {
    let uncached = || load_all_with(path, images).map(|v| v.into_iter().map(LoadedScene::new).collect());
    let Some(scenes) = cache.and_then(|c| c.scenes()) else { return uncached() };
    let kind = FileKind::of(path);
    let with_images = |mut hit: Vec<LoadedScene>| {
        for l in &mut hit {
            camera_images(&mut l.scenario, path, images)?;
        }
        Ok(hit)
    };
    // A settled stamp may name the entry without the file being read (`scene_cache`, "Second name").
    let stamp = settled_stamp(path, scenes);
    if let Some(s) = &stamp {
        if let Ok(hit) = scenes.get_stamped(kind, s) {
            return with_images(hit);
        }
    }
    let Some(fresh) = Fresh::read(path, kind, stamp) else { return uncached() };
    if let Ok(hit) = scenes.get(&fresh.key) {
        if let Some(s) = &fresh.stamp {
            scenes.link_stamp(kind, s, &fresh.key);
        }
        return with_images(hit);
    }
    match store(path, images, scenes, &fresh, &|_| None) {
        Some(out) => Ok(out),
        None => uncached(),
    }
}

/// Stores the entry of the scene file `path` again with each scene's reference numbers in it, as `prepare` does
/// once it knows them (`references`: by reference key, as [`CachedReference::key`] names them), so that a later
/// cached run reads no reference file. The file is read afresh, and a scene gets the numbers of its own reference
/// key only, so a file changed since its references were computed is stored with none for its changed scenes.
/// Failures are ignored (the entry, or the file's scenes, stay as they were).
pub fn store_references(path: &Path, cache: &ReferenceCache, references: &[CachedReference]) {
    let Some(scenes) = cache.scenes() else { return };
    let kind = FileKind::of(path);
    let Some(fresh) = Fresh::read(path, kind, settled_stamp(path, scenes)) else { return };
    // By key (a log may hold thousands of scenes): the first reference of each key, as a search in order finds it.
    let mut table: std::collections::HashMap<&str, ReferenceValues> = std::collections::HashMap::new();
    for r in references {
        table.entry(r.key.as_str()).or_insert_with(|| r.values());
    }
    let by_key = |k: &str| table.get(k).copied();
    let _ = store(path, Images::CheckHeaders, scenes, &fresh, &by_key);
}

/// The file's stamp, if settled now ([`FileStamp::settled`] with the cache's margin).
fn settled_stamp(path: &Path, scenes: &SceneCache) -> Option<FileStamp> {
    let now = std::time::SystemTime::now();
    FileStamp::of_path(path).filter(|s| s.settled(now, scenes.settle_margin()))
}

/// A scene file read afresh: its bytes, their key and, if the file was settled and unchanged through the read,
/// its stamp.
struct Fresh {
    kind: FileKind,
    bytes: Vec<u8>,
    key: String,
    stamp: Option<FileStamp>,
}

impl Fresh {
    /// Reads `path` and keys its bytes; `stamp` (taken settled before the read) is kept only if the file's stamp is
    /// still the same after it, so that it names these bytes. `None` when the file cannot be read.
    fn read(path: &Path, kind: FileKind, stamp: Option<FileStamp>) -> Option<Fresh> {
        let bytes = sim::limits::read_file(path).ok()?;
        let key = file_key(kind, &bytes);
        let stamp = stamp.filter(|s| FileStamp::of_path(path).as_ref() == Some(s));
        Some(Fresh { kind, bytes, key, stamp })
    }
}

/// Parses a file read afresh and, when every scene of it is valid, stores its entry (each scene with its
/// reference key, prepared parts and `reference(key)`) and gives it its stamp's name; `None` when a scene fails
/// (the caller reads the file as without a cache, which names what is wrong).
fn store(
    path: &Path,
    images: Images,
    cache: &SceneCache,
    fresh: &Fresh,
    reference: &dyn Fn(&str) -> Option<ReferenceValues>,
) -> Option<Vec<LoadedScene>> {
    let raws: Vec<sim::format::RawScenario> = match fresh.kind {
        FileKind::Json => vec![sim::format::parse_raw(&fresh.bytes).ok()?],
        FileKind::Mcap => scenarios::mcap_io::read_scenes_from(&fresh.bytes)
            .ok()?
            .iter()
            .map(|m| sim::format::parse_raw(&m.json).ok())
            .collect::<Option<_>>()?,
    };
    let mut stored = Vec::with_capacity(raws.len());
    let mut out = Vec::with_capacity(raws.len());
    for raw in raws {
        let keep = raw.clone();
        let mut scenario = raw.into_scenario().ok()?;
        camera_images(&mut scenario, path, images).ok()?;
        let reference_key = crate::reference_cache::scene_key(&scenario);
        let prepared = sim::prepare::prepare_with_parts(&scenario).ok().map(|(_, parts)| parts);
        let values = reference(&reference_key);
        stored.push(CachedScene::new(keep, reference_key.clone(), prepared.clone(), values));
        out.push(LoadedScene { scenario, reference_key: Some(reference_key), prepared, reference: values });
    }
    // A cache that cannot be written only costs time later; the scenes are unaffected. Said once per run: a
    // read-only or full cache folder would otherwise repeat it for every file.
    match cache.put(&fresh.key, &stored) {
        Ok(()) => {
            if let Some(s) = &fresh.stamp {
                cache.link_stamp(fresh.kind, s, &fresh.key);
            }
        }
        Err(e) => {
            static SAID: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
            if !SAID.swap(true, std::sync::atomic::Ordering::Relaxed) {
                eprintln!(
                    "warning: scene cache not written for {}: {e} (later scene-cache write failures of this run are not reported)",
                    path.display()
                );
            }
        }
    }
    Some(out)
}

/// The token used for rows of a file that could not be read: its stem.
pub fn fallback_token(path: &Path) -> String {
    path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| path.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference_cache::ReferenceCache;
    use crate::scene_cache::{file_key, stamp_key, FileKind, FileStamp};
    use std::time::Duration;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("s2sim-inputs-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// What a scene's rows depend on, for comparing a scene decoded from an entry with one parsed (the whole
    /// `Debug` differs where preparation has filled a lane's lazily built path).
    fn gist(l: &LoadedScene) -> String {
        let s = &l.scenario;
        format!("{} {:?} {:?} {:?} {:?} {:?}", s.token, s.ego, s.candidates, s.agents, l.reference_key, l.prepared)
    }

    fn shipped(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/scenes").join(format!("{name}.json"))
    }

    #[cfg(unix)]
    #[test]
    fn a_settled_stamp_names_the_entry_and_any_change_of_the_file_misses_it() {
        use std::os::unix::fs::MetadataExt;
        let d = tmp("stamps");
        let file = d.join("scene.json");
        std::fs::copy(shipped("highway_cut_in"), &file).unwrap();
        // Margin zero: the file just written counts as settled (a test cannot set a change time back).
        let cache = ReferenceCache::open(&d.join("cache")).unwrap().with_settle_margin(Duration::ZERO);
        let first = load_all_cached(&file, Images::CheckHeaders, Some(&cache)).unwrap();
        let content = d
            .join("cache/scenes")
            .join(format!("{}.msgpack", file_key(FileKind::Json, &std::fs::read(&file).unwrap())));
        let stamp = FileStamp::of_path(&file).unwrap();
        let named = d.join("cache/scene-stamps").join(format!("{}.msgpack", stamp_key(FileKind::Json, &stamp)));
        assert_eq!(std::fs::metadata(&named).unwrap().ino(), std::fs::metadata(&content).unwrap().ino());

        // The second load takes the entry by its stamp: the content entry is gone and is not written again, so
        // the file was not read and hashed.
        std::fs::remove_file(&content).unwrap();
        let second = load_all_cached(&file, Images::CheckHeaders, Some(&cache)).unwrap();
        assert_eq!(gist(&second[0]), gist(&first[0]));
        assert!(!content.exists());

        // New bytes of the same size with the old modification time put back: the change time moved on, so the
        // stamp is another and the file is read afresh (the new token, not the stored one).
        let text = std::fs::read_to_string(&file).unwrap();
        let changed = text.replacen("\"token\": \"highway_cut_in\"", "\"token\": \"highway_cut_on\"", 1);
        assert!(changed != text && changed.len() == text.len());
        let modified = std::fs::metadata(&file).unwrap().modified().unwrap();
        std::fs::write(&file, &changed).unwrap();
        std::fs::File::options().write(true).open(&file).unwrap().set_modified(modified).unwrap();
        assert_eq!(std::fs::metadata(&file).unwrap().modified().unwrap(), modified);
        let third = load_all_cached(&file, Images::CheckHeaders, Some(&cache)).unwrap();
        assert_eq!(first[0].scenario.token, "highway_cut_in");
        assert_eq!(third[0].scenario.token, "highway_cut_on");
        let fresh = LoadedScene::new(load(&file).unwrap());
        assert_eq!(format!("{:?}", third[0].scenario.candidates), format!("{:?}", fresh.scenario.candidates));

        // A damaged second name is a miss: the scenes come from the file, and the name is made again.
        let stamp = FileStamp::of_path(&file).unwrap();
        let named = d.join("cache/scene-stamps").join(format!("{}.msgpack", stamp_key(FileKind::Json, &stamp)));
        std::fs::remove_file(&named).unwrap();
        std::fs::write(&named, b"s2simSC1 junk").unwrap();
        let fourth = load_all_cached(&file, Images::CheckHeaders, Some(&cache)).unwrap();
        assert_eq!(gist(&fourth[0]), gist(&third[0]));
        let content = d.join("cache/scenes").join(format!("{}.msgpack", file_key(FileKind::Json, changed.as_bytes())));
        assert_eq!(std::fs::metadata(&named).unwrap().ino(), std::fs::metadata(&content).unwrap().ino());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_file_changed_too_recently_gets_no_second_name() {
        let d = tmp("fresh");
        let file = d.join("scene.json");
        std::fs::copy(shipped("highway_cut_in"), &file).unwrap();
        let cache = ReferenceCache::open(&d.join("cache")).unwrap().with_settle_margin(Duration::from_secs(3600));
        load_all_cached(&file, Images::CheckHeaders, Some(&cache)).unwrap();
        let entries = |sub: &str| std::fs::read_dir(d.join("cache").join(sub)).unwrap().count();
        assert_eq!((entries("scenes"), entries("scene-stamps")), (1, 0));
        let _ = std::fs::remove_dir_all(&d);
    }
}

//! The prepared-scene cache: a scene file's scenes stored in binary, so that repeated runs skip JSON parsing and
//! the costly polygon checks.
//!
//! With `--cache DIR` (`s2sim prepare`, `s2sim score`), every scene file read successfully is also stored as
//! `DIR/scenes/<key>.msgpack`; the next run that reads a file with the same bytes takes its scenes from there.
//!
//! * **Key**: BLAKE3 of the cache schema, the s2sim version, the file's kind (JSON scene or MCAP log) and the
//!   file's bytes. Any change to the file — a digit, a space — or a new s2sim gives a new key, so an entry is never
//!   used for a file it was not made from; nothing else (the file's name, time stamp or folder) takes part.
//! * **Second name** (Unix): so that a hit need not read and hash the file at all, an entry is also hard-linked as
//!   `DIR/scene-stamps/<stamp key>.msgpack`, the stamp key being BLAKE3 of the schema, version, kind and the
//!   file's [`FileStamp`] (device, inode, size, modification and change times to the nanosecond), as git's index
//!   trusts a file's stat data. The link is made only for a file whose two times were at least
//!   [`SETTLE_MARGIN`] old before it was read and whose stamp is the same after the read, so any later change of
//!   its bytes — which moves its change time on, and a change time cannot be set back — gives a new stamp key and a
//!   miss there; the file is then read and hashed as above. A stamp hit is decoded and checked like any entry.
//!   The limits are git's: a change that leaves the times as they were (writes through a shared memory map the
//!   kernel has not stamped yet, a network file system serving cached metadata) looks like no change; delete
//!   `DIR/scene-stamps/` to have every file read and hashed again.
//! * **Entry**: `MAGIC`, the CRC-32 of the payload and its length (little-endian `u32`, `u64`), then the payload:
//!   MessagePack (with field names) of the scenes as parsed ([`RawScenario`], fields the reader ignores dropped;
//!   point lists and agent frames in their binary forms, [`sim::binary_points`] and [`sim::binary_frames`]), each
//!   with its EP-reference key ([`crate::reference_cache::scene_key`]), so a cached run hashes no scene, and with
//!   what its preparation's searches found ([`sim::prepared_parts`]: route, route lanes, drivable-map objects,
//!   starting lane, centerline), so a cached run prepares a scene without searching its map, and — in the entries
//!   `prepare` stores — with its EP reference's numbers ([`ReferenceValues`]), so a cached run reads no reference
//!   file either.
//! * **Reading** an entry checks everything again except the scan for crossing polygon edges
//!   ([`RingChecks::KnownSimple`]): only scenes that passed it are stored. Numbers, ids, frames, trajectories and
//!   the map graph are validated as for a file read afresh, and the prepared parts against the scene's map
//!   ([`PreparedParts::check`]), so a damaged or edited entry can give an error or a miss, never a panic. An entry that is truncated, fails its CRC, does not decode or does not validate is a
//!   miss: the file is read afresh and the entry rewritten.
//! * **Writing** is atomic (temp file, then rename), so a reader sees a whole entry or none; it is not synced to
//!   disk, so storing thousands of entries does not wait on the disk each time (an entry cut short by a crash is a
//!   miss).
//!
//! Camera images are not in the entry: they are files of their own and are checked (or decoded) on every load,
//! cached or not.

use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};
use sim::format::{RawScenario, RingChecks};
use sim::prepared_parts::PreparedParts;

use crate::inputs::LoadedScene;
use crate::reference_cache::ReferenceValues;

/// Schema id of the entries (part of every key): raised whenever the entry layout or the checks it leaves out change.
pub const SCENE_CACHE_SCHEMA: &str = "s2sim-scene-cache/6";

/// First bytes of every entry.
pub const MAGIC: &[u8; 8] = b"s2simSC1";

/// Deepest nesting an entry's decoder follows.
const MAX_DEPTH: usize = 64;

/// Bytes before the payload: magic, CRC-32, payload length.
const HEADER_BYTES: usize = 8 + 4 + 8;

/// What kind of file an entry was made from (scenes are read differently from each).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FileKind {
    /// A scene JSON file (one scene).
    Json,
    /// An MCAP log (its scenes in message order).
    Mcap,
}

impl FileKind {
    /// The kind of the file at `path`, by its extension ([`crate::inputs::is_mcap_file`]).
    pub fn of(path: &Path) -> FileKind {
        if crate::inputs::is_mcap_file(path) {
            FileKind::Mcap
        } else {
            FileKind::Json
        }
    }

    fn as_str(self) -> &'static str {
        match self {
            FileKind::Json => "json",
            FileKind::Mcap => "mcap",
        }
    }
}

/// One scene of an entry.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CachedScene {
    /// The scene as parsed (fields the reader ignores dropped).
    pub raw: RawScenario,
    /// Its EP-reference cache key.
    pub reference_key: String,
    /// What its preparation found ([`sim::prepare::prepare_with_parts`]); `None` when it cannot be prepared (the
    /// run prepares it again and reports why).
    pub prepared: Option<PreparedParts>,
    /// Its reference's numbers, when the entry was stored by `prepare` (which computes them); `None` otherwise
    /// (a run then takes the reference from the reference cache or computes it).
    pub reference: Option<ReferenceValues>,
}

impl CachedScene {
    /// The entry scene for `raw`, the fields the reader ignores dropped ([`RawScenario::drop_ignored`]).
    pub fn new(
        mut raw: RawScenario,
        reference_key: String,
        prepared: Option<PreparedParts>,
        reference: Option<ReferenceValues>,
    ) -> CachedScene {
        raw.drop_ignored();
        CachedScene { raw, reference_key, prepared, reference }
    }
}

/// The payload: written from borrowed scenes, read into owned ones.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Payload<'a> {
    schema: Cow<'a, str>,
    s2sim_version: Cow<'a, str>,
    scenes: Cow<'a, [CachedScene]>,
}

/// How old a file's modification and change times must be, when it is read, for its entry to get a second name
/// from its stamp ([`FileStamp::settled`]): longer than any file system's time-stamp step (FAT's is 2 s), so that a
/// change made after the read cannot leave the stamp as it was.
pub const SETTLE_MARGIN: Duration = Duration::from_secs(3);

/// The `scenes/` folder of a cache folder, and the `scene-stamps/` folder of its entries' second names.
#[derive(Clone, Debug)]
pub struct SceneCache {
    dir: PathBuf,
    /// `None` where the folder could not be made: entries are then found by content only.
    stamps: Option<PathBuf>,
    settle_margin: Duration,
}

/// A file's identity and times, as its stat data gives them: device, inode, size, and the modification and
/// change times (seconds, nanoseconds). Two reads of a file with the same stamp, the stamp settled
/// ([`FileStamp::settled`]), read the same bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FileStamp {
    dev: u64,
    ino: u64,
    size: u64,
    modified: (i64, i64),
    changed: (i64, i64),
}

impl FileStamp {
    /// The stamp of a regular file's metadata (`None` for anything else, and off Unix, where the change time and
    /// inode are not at hand).
    pub fn of(meta: &std::fs::Metadata) -> Option<FileStamp> {
        #[cfg(unix)]
        {
            use std::os::unix::fs::MetadataExt;
            meta.is_file().then(|| FileStamp {
                dev: meta.dev(),
                ino: meta.ino(),
                size: meta.size(),
                modified: (meta.mtime(), meta.mtime_nsec()),
                changed: (meta.ctime(), meta.ctime_nsec()),
            })
        }
        #[cfg(not(unix))]
        {
            let _ = meta;
            None
        }
    }

    /// The stamp of the file at `path` (symbolic links followed), if it is a regular file.
    pub fn of_path(path: &Path) -> Option<FileStamp> {
        std::fs::metadata(path).ok().as_ref().and_then(FileStamp::of)
    }

    /// Whether both times are after 1970 and at least `margin` before `now`: a file that had not changed for
    /// `margin` when it was read. A time in the future (a clock set back, a skewed file server) is never settled.
    pub fn settled(&self, now: SystemTime, margin: Duration) -> bool {
        let Some(limit) = now.duration_since(UNIX_EPOCH).ok().and_then(|n| n.checked_sub(margin)) else {
            return false;
        };
        [self.modified, self.changed].iter().all(|&(s, ns)| match (u64::try_from(s), u32::try_from(ns)) {
            (Ok(s), Ok(ns)) if s > 0 && ns < 1_000_000_000 => Duration::new(s, ns) <= limit,
            _ => false,
        })
    }
}

/// The stamp key of a file: BLAKE3 of the schema, version, kind and stamp (64 hex digits), never equal to a
/// [`file_key`] (a marker part comes first).
pub fn stamp_key(kind: FileKind, stamp: &FileStamp) -> String {
    let mut h = blake3::Hasher::new();
    for part in ["stamp", SCENE_CACHE_SCHEMA, env!("CARGO_PKG_VERSION"), kind.as_str()] {
        h.update(&(part.len() as u64).to_le_bytes());
        h.update(part.as_bytes());
    }
    for n in [stamp.dev, stamp.ino, stamp.size] {
        h.update(&n.to_le_bytes());
    }
    for (s, ns) in [stamp.modified, stamp.changed] {
        h.update(&s.to_le_bytes());
        h.update(&ns.to_le_bytes());
    }
    h.finalize().to_hex().to_string()
}

/// The key of a file's entry: BLAKE3 (a cryptographic hash at twice SHA-256's speed here: 31 against 64 µs for
/// a 97 kB scene) of the schema, version, kind and bytes, each length-prefixed; 64 hex digits.
pub fn file_key(kind: FileKind, bytes: &[u8]) -> String {
    let mut h = blake3::Hasher::new();
    for part in [SCENE_CACHE_SCHEMA, env!("CARGO_PKG_VERSION"), kind.as_str()] {
        h.update(&(part.len() as u64).to_le_bytes());
        h.update(part.as_bytes());
    }
    h.update(&(bytes.len() as u64).to_le_bytes());
    h.update(bytes);
    h.finalize().to_hex().to_string()
}

/// The entry's bytes for `scenes`.
pub fn encode(scenes: &[CachedScene]) -> Result<Vec<u8>, rmp_serde::encode::Error> {
    let payload = rmp_serde::to_vec_named(&Payload {
        schema: SCENE_CACHE_SCHEMA.into(),
        s2sim_version: env!("CARGO_PKG_VERSION").into(),
        scenes: scenes.into(),
    })?;
    let mut out = Vec::with_capacity(HEADER_BYTES + payload.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&payload);
    Ok(out)
}

/// Why an entry was not used (a miss either way; the reason is for tests and diagnostics).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EntryError {
    #[error("not an s2sim scene-cache entry")]
    Magic,
    #[error("entry length does not match its header")]
    Length,
    #[error("entry fails its CRC-32")]
    Crc,
    #[error("entry payload does not decode: {0}")]
    Decode(String),
    #[error("entry written by another s2sim or schema")]
    Version,
    #[error("entry holds no scene")]
    Empty,
    #[error("entry scene {index}: {message}")]
    Invalid { index: usize, message: String },
}

/// Decodes and validates an entry's bytes: its scenes, each with its reference key.
pub fn decode(bytes: &[u8]) -> Result<Vec<LoadedScene>, EntryError> {
    if bytes.len() < HEADER_BYTES || &bytes[..8] != MAGIC {
        return Err(EntryError::Magic);
    }
    // Both slices have exactly the array's length (the length check above), so the conversions cannot fail.
    let crc = u32::from_le_bytes(bytes[8..12].try_into().map_err(|_| EntryError::Length)?);
    let len = u64::from_le_bytes(bytes[12..20].try_into().map_err(|_| EntryError::Length)?);
    let payload = &bytes[HEADER_BYTES..];
    if payload.len() as u64 != len {
        return Err(EntryError::Length);
    }
    if crc32fast::hash(payload) != crc {
        return Err(EntryError::Crc);
    }
    // Nesting is bounded (the entry's own structure is about ten levels deep; JSON reading stops at 128), so that
    // a forged entry cannot recurse the decoder off the stack.
    let mut de = rmp_serde::Deserializer::from_read_ref(payload);
    de.set_max_depth(MAX_DEPTH);
    let p = Payload::deserialize(&mut de).map_err(|e| EntryError::Decode(sim::limits::clip(&e.to_string())))?;
    if p.schema != SCENE_CACHE_SCHEMA || p.s2sim_version != env!("CARGO_PKG_VERSION") {
        return Err(EntryError::Version);
    }
    if p.scenes.is_empty() {
        return Err(EntryError::Empty);
    }
    p.scenes
        .into_owned()
        .into_iter()
        .enumerate()
        .map(|(index, c)| {
            let invalid = |message: String| EntryError::Invalid { index, message };
            let scenario = c.raw.into_scenario_with(RingChecks::KnownSimple).map_err(|e| invalid(e.to_string()))?;
            if let Some(parts) = &c.prepared {
                parts.check(&scenario.map).map_err(|e| invalid(e.to_string()))?;
            }
            if c.reference.is_some_and(|r| !r.plausible()) {
                return Err(invalid("stored reference is not a possible one".into()));
            }
            Ok(LoadedScene {
                scenario,
                reference_key: Some(c.reference_key),
                prepared: c.prepared,
                reference: c.reference,
            })
        })
        .collect()
}

/// The scenes of the entry file at `path` (one s2sim wrote, [`sim::limits::read_own_file`]), or why there are none.
fn read_entry(path: &Path) -> Result<Vec<LoadedScene>, EntryError> {
    let bytes = sim::limits::read_own_file(path).map_err(|_| EntryError::Magic)?;
    decode(&bytes)
}

impl SceneCache {
    /// The scene cache inside the cache folder `cache_dir` (its `scenes/` folder, created if missing).
    /// Its `scene-stamps/` folder is created too; where it cannot be, entries get no second names.
    pub fn open(cache_dir: &Path) -> std::io::Result<SceneCache> {
        let dir = cache_dir.join("scenes");
        std::fs::create_dir_all(&dir)?;
        let stamps = cache_dir.join("scene-stamps");
        let stamps = std::fs::create_dir_all(&stamps).is_ok().then_some(stamps);
        Ok(SceneCache { dir, stamps, settle_margin: SETTLE_MARGIN })
    }

    /// The same cache with another settle margin ([`SETTLE_MARGIN`] by default): for tests, which cannot set a
    /// file's change time back.
    pub fn with_settle_margin(mut self, margin: Duration) -> SceneCache {
        self.settle_margin = margin;
        self
    }

    /// The settle margin a file's stamp must pass for its entry to get a second name.
    pub fn settle_margin(&self) -> Duration {
        self.settle_margin
    }

    fn path(&self, key: &str) -> PathBuf {
        self.dir.join(format!("{key}.msgpack"))
    }

    fn stamp_path(&self, kind: FileKind, stamp: &FileStamp) -> Option<PathBuf> {
        Some(self.stamps.as_ref()?.join(format!("{}.msgpack", stamp_key(kind, stamp))))
    }

    /// The scenes of the entry whose second name is the file's stamp, or why there is none usable.
    pub fn get_stamped(&self, kind: FileKind, stamp: &FileStamp) -> Result<Vec<LoadedScene>, EntryError> {
        read_entry(&self.stamp_path(kind, stamp).ok_or(EntryError::Magic)?)
    }

    /// Gives the entry `key` the file's stamp as its second name (replacing any link of that name). The caller
    /// vouches that the stamp is settled and was the file's before and after the read its key was made from;
    /// failures are ignored (the entry is then found by content only).
    pub fn link_stamp(&self, kind: FileKind, stamp: &FileStamp, key: &str) {
        if let Some(path) = self.stamp_path(kind, stamp) {
            let _ = sim::output::link_atomic(&self.path(key), &path);
        }
    }

    /// The scenes of the entry `key`, or why there is none usable (missing, unreadable, damaged, stale).
    pub fn get(&self, key: &str) -> Result<Vec<LoadedScene>, EntryError> {
        read_entry(&self.path(key))
    }

    /// Stores an entry atomically (not synced to disk: an entry cut short by a crash fails its checks and is a
    /// miss, [`sim::output::write_atomic_unsynced`]).
    pub fn put(&self, key: &str, scenes: &[CachedScene]) -> std::io::Result<()> {
        let bytes = encode(scenes).map_err(std::io::Error::other)?;
        sim::output::write_atomic_unsynced(&self.path(key), &bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SCENE: &str = r#"{"schema": "navsim-v1.1-oracle/1", "name": "t", "category": "c", "seed": {"a": [1, 2]},
      "source": {"ego_history_xyh_2hz": [[-1, 0, 0], [0, 0, 0]], "anything": {"nested": true}},
      "ego": {"x": 0, "y": 0, "heading": 0, "vx": 1, "vy": 0, "ax": 0, "ay": 0},
      "map": {"drivable_areas": [{"id": "road", "type": "roadblock", "polygon": [[-50,-5],[100,-5],[100,5],[-50,5]]}],
              "route_centerline": [[-50,0],[100,0]], "speed_limit_mps": 10},
      "agents": {"dt": 0.5, "frames": [[{"id": "a", "type": "vehicle", "x": 10, "y": 0, "heading": 0.1,
        "length": 4, "width": 2, "height": 1.5, "vx": 1}],[],[],[],[],[],[],[],[],[],[]]},
      "trajectory": {"interval_length": 0.5, "float32": true,
        "poses": [[0.5,0,0],[1,0,0],[1.5,0,0],[2,0,0.1],[2.5,0,0],[3,0,0],[3.5,0,0],[4,0,0.3]]},
      "reference": {"mode": "progress", "raw_progress_m": 4.0}}"#;

    fn cached() -> Vec<CachedScene> {
        let raw = sim::format::parse_raw(SCENE.as_bytes()).unwrap();
        let parts = sim::prepare::prepare_with_parts(&raw.clone().into_scenario().unwrap()).unwrap().1;
        vec![CachedScene::new(raw, "k".into(), Some(parts), None)]
    }

    #[test]
    fn an_entry_gives_back_the_scene_read_from_the_file() {
        let direct = sim::format::parse_scenario(SCENE.as_bytes()).unwrap();
        let back = decode(&encode(&cached()).unwrap()).unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].reference_key.as_deref(), Some("k"));
        let s = &back[0].scenario;
        assert_eq!(format!("{s:?}"), format!("{direct:?}"));
        // Its prepared parts rebuild the prepared scene.
        let rebuilt = back[0].prepared.as_ref().unwrap().rebuild(s).unwrap();
        assert_eq!(format!("{rebuilt:?}"), format!("{:?}", sim::prepare::prepare(&direct).unwrap()));
    }

    #[test]
    fn a_stored_reference_comes_back_and_an_impossible_one_is_refused() {
        let v = ReferenceValues { weighted_progress_m: 12.5 * 0.5, raw_progress_m: 12.5, nc: 0.5, dac: 1.0 };
        let mut scenes = cached();
        scenes[0].reference = Some(v);
        let back = decode(&encode(&scenes).unwrap()).unwrap();
        assert_eq!(back[0].reference, Some(v));
        assert_eq!(decode(&encode(&cached()).unwrap()).unwrap()[0].reference, None);
        // Numbers no reference can have (the weighted progress not raw · NC · DAC, NC outside {0, ½, 1},
        // progress out of range or not finite): the entry is refused, so the reference is computed again.
        for bad in [
            ReferenceValues { weighted_progress_m: 12.5, ..v },
            ReferenceValues { nc: 0.7, weighted_progress_m: 12.5 * 0.7, ..v },
            ReferenceValues { raw_progress_m: -1.0, weighted_progress_m: -0.5, ..v },
            ReferenceValues { raw_progress_m: f64::NAN, weighted_progress_m: f64::NAN, ..v },
        ] {
            scenes[0].reference = Some(bad);
            let e = decode(&encode(&scenes).unwrap()).unwrap_err();
            assert!(matches!(e, EntryError::Invalid { index: 0, .. }), "{bad:?}: {e:?}");
        }
    }

    #[test]
    fn damaged_entries_are_refused_never_trusted() {
        let good = encode(&cached()).unwrap();
        assert_eq!(decode(&good[..good.len() - 1]).unwrap_err(), EntryError::Length);
        assert_eq!(decode(&good[..5]).unwrap_err(), EntryError::Magic);
        assert_eq!(decode(b"").unwrap_err(), EntryError::Magic);
        // Every single flipped bit of the payload is caught by the CRC.
        for i in (HEADER_BYTES..good.len()).step_by(7) {
            let mut bad = good.clone();
            bad[i] ^= 0x10;
            assert_eq!(decode(&bad).unwrap_err(), EntryError::Crc, "byte {i}");
        }
        // A payload edited with its CRC mended is validated as a file would be: a non-finite number is refused.
        let mut raw = cached();
        raw[0].raw.ego.vx = f64::NAN;
        let edited = encode(&raw).unwrap();
        match decode(&edited).unwrap_err() {
            EntryError::Invalid { index: 0, message } => assert!(message.contains("ego.vx"), "{message}"),
            e => panic!("{e}"),
        }
        // Prepared parts that do not fit the scene's map (its CRC mended) are refused too.
        let mut raw = cached();
        raw[0].prepared.as_mut().unwrap().route.push(99);
        match decode(&encode(&raw).unwrap()).unwrap_err() {
            EntryError::Invalid { index: 0, message } => assert!(message.contains("route index 99"), "{message}"),
            e => panic!("{e}"),
        }
        // Arbitrary bytes with a valid header decode to an error, not a panic.
        let mut rng = sim::rng::SplitMix64::new(7);
        for n in [0usize, 1, 3, 17, 200, 5000] {
            let junk: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
            let mut e = MAGIC.to_vec();
            e.extend_from_slice(&crc32fast::hash(&junk).to_le_bytes());
            e.extend_from_slice(&(junk.len() as u64).to_le_bytes());
            e.extend_from_slice(&junk);
            assert!(decode(&e).is_err());
        }
    }

    /// A forged entry nesting deeper than any scene (its CRC mended) is refused by the decoder, not followed down
    /// the stack.
    #[test]
    fn deep_nesting_is_refused() {
        let mut raw = cached();
        let mut v = serde_json::Value::Null;
        for _ in 0..5000 {
            v = serde_json::Value::Array(vec![v]);
        }
        raw[0].raw.seed = Some(v);
        // Encoding (and dropping the value) goes as deep as the value: done on a thread with room for it.
        let bytes = std::thread::Builder::new()
            .stack_size(256 << 20)
            .spawn(move || encode(&raw).unwrap())
            .unwrap()
            .join()
            .unwrap();
        match decode(&bytes).unwrap_err() {
            EntryError::Decode(m) => assert!(m.contains("depth"), "{m}"),
            e => panic!("{e}"),
        }
    }

    #[test]
    fn keys_change_with_every_byte_and_with_the_kind() {
        let a = file_key(FileKind::Json, SCENE.as_bytes());
        assert_eq!(a.len(), 64);
        assert_eq!(a, file_key(FileKind::Json, SCENE.as_bytes()));
        assert_ne!(a, file_key(FileKind::Mcap, SCENE.as_bytes()));
        let mut b = SCENE.as_bytes().to_vec();
        b.push(b' ');
        assert_ne!(a, file_key(FileKind::Json, &b));
    }

    fn stamp() -> FileStamp {
        FileStamp { dev: 1, ino: 2, size: 3, modified: (1_700_000_000, 5), changed: (1_700_000_100, 6) }
    }

    #[test]
    fn stamp_keys_change_with_every_field_and_the_kind_and_are_never_content_keys() {
        let s = stamp();
        let a = stamp_key(FileKind::Json, &s);
        assert_eq!(a, stamp_key(FileKind::Json, &s));
        assert_ne!(a, stamp_key(FileKind::Mcap, &s));
        let others = [
            FileStamp { dev: 9, ..s },
            FileStamp { ino: 9, ..s },
            FileStamp { size: 9, ..s },
            FileStamp { modified: (1_700_000_001, 5), ..s },
            FileStamp { modified: (1_700_000_000, 4), ..s },
            FileStamp { changed: (1_700_000_101, 6), ..s },
            FileStamp { changed: (1_700_000_100, 7), ..s },
        ];
        for o in others {
            assert_ne!(a, stamp_key(FileKind::Json, &o), "{o:?}");
        }
        assert_ne!(a, file_key(FileKind::Json, b""));
    }

    #[test]
    fn a_stamp_is_settled_only_when_both_times_are_old_enough() {
        let at = |s: u64| UNIX_EPOCH + Duration::from_secs(s);
        let s = stamp();
        let margin = Duration::from_secs(3);
        assert!(s.settled(at(1_700_000_104), margin));
        // The change time (the later one) is 3 s old only from ...103.000000006 on.
        assert!(!s.settled(at(1_700_000_103), margin));
        assert!(s.settled(at(1_700_000_103) + Duration::from_nanos(6), margin));
        // A modification time after the change time (set forward with `touch`) counts too.
        let forward = FileStamp { modified: (1_700_000_200, 0), ..s };
        assert!(!forward.settled(at(1_700_000_104), margin));
        // Times at or before 1970, or with nanoseconds out of range, are never settled; nor is a clock before the
        // margin.
        for odd in [(0, 0), (-5, 0), (1_700_000_000, -1), (1_700_000_000, 1_000_000_000)] {
            assert!(!FileStamp { modified: odd, ..s }.settled(at(1_800_000_000), margin), "{odd:?}");
            assert!(!FileStamp { changed: odd, ..s }.settled(at(1_800_000_000), margin), "{odd:?}");
        }
        assert!(!s.settled(at(1), margin));
    }

    #[test]
    fn only_regular_files_have_stamps() {
        let dir = std::env::temp_dir();
        assert_eq!(FileStamp::of_path(&dir), None);
        assert_eq!(FileStamp::of_path(&dir.join("s2sim-no-such-file-for-a-stamp")), None);
        #[cfg(unix)]
        {
            let f = dir.join(format!("s2sim-stamp-{}", std::process::id()));
            std::fs::write(&f, b"abc").unwrap();
            let s = FileStamp::of_path(&f).expect("a regular file");
            assert_eq!(s.size, 3);
            assert_eq!(FileStamp::of_path(&f), Some(s), "the same file, unchanged, the same stamp");
            let _ = std::fs::remove_file(&f);
        }
    }
}

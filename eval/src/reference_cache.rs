//! The EP reference, computed once per scene and reused across candidates and runs.
//!
//! Within a run the reference (PDM-Closed, or a given `poses` reference) is simulated and scored once per scene
//! and shared by all its candidates. With `--cache DIR` it is also stored on disk, one file per scene:
//! `DIR/<key>.json` holding the reference's weighted progress (raw progress · NC · DAC) and the PDM-Closed
//! trajectory. The key is the SHA-256 of the s2sim version and of everything in the scene except its candidates
//! (ego, vehicle, map, traffic lights, agents, reference mode), so a cache entry is invalidated — simply not found —
//! whenever any of those or the s2sim version changes; adding or changing candidates keeps it valid.
//! Entries are written atomically; a corrupt entry is ignored and rewritten. The same folder holds the
//! prepared-scene cache ([`crate::scene_cache`], `DIR/scenes/`), which also stores each scene's key.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use sim::scenario::{Reference, Scenario, Trajectory};

use crate::scene_cache::SceneCache;

/// Schema id of a cache entry.
pub const CACHE_SCHEMA: &str = "s2sim-reference-cache/1";

/// What the scorer needs of a reference, plus the PDM-Closed trajectory for inspection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CachedReference {
    pub schema: String,
    pub s2sim_version: String,
    pub key: String,
    pub token: String,
    /// Raw progress · NC · DAC of the reference rollout, metres.
    pub weighted_progress_m: f64,
    pub raw_progress_m: f64,
    pub nc: f64,
    pub dac: f64,
    /// PDM-Closed's 51 poses at 0.1 s (world frame, rear axle), empty for other reference modes.
    pub pdm_closed_trajectory_10hz: Vec<[f64; 3]>,
}

/// Most progress a 4 s reference can make (metres): 4 s at 250 m/s, far past any road vehicle.
pub const MAX_REFERENCE_PROGRESS_M: f64 = 1000.0;

/// The numbers of a reference that scoring uses ([`CachedReference`] without its trajectory and names): what the
/// prepared-scene cache keeps of each scene's reference after `prepare` ([`crate::scene_cache`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceValues {
    /// Raw progress · NC · DAC, metres: what EP is normalised with.
    pub weighted_progress_m: f64,
    pub raw_progress_m: f64,
    pub nc: f64,
    pub dac: f64,
}

impl ReferenceValues {
    /// Whether these can be a reference's: NC ∈ {0, 0.5, 1}, DAC ∈ {0, 1}, raw progress finite in [0, 1000 m]
    /// (the EP reference is never negative: NAVSIM clips it at 0), and the weighted progress exactly
    /// raw · NC · DAC as the scorer computes it.
    pub fn plausible(&self) -> bool {
        let raw_ok = self.raw_progress_m.is_finite() && (0.0..=MAX_REFERENCE_PROGRESS_M).contains(&self.raw_progress_m);
        let nc_ok = [0.0, 0.5, 1.0].contains(&self.nc);
        let dac_ok = [0.0, 1.0].contains(&self.dac);
        let weighted_ok = self.weighted_progress_m.to_bits() == (self.raw_progress_m * (self.nc * self.dac)).to_bits();
        raw_ok && nc_ok && dac_ok && weighted_ok
    }
}

impl CachedReference {
    /// Whether a well-formed entry is also a possible one, so that a tampered or bit-rotted entry is recomputed
    /// rather than trusted: its numbers plausible ([`ReferenceValues::plausible`]) and the PDM-Closed trajectory
    /// finite (51 poses, or none for other reference modes).
    pub fn plausible(&self) -> bool {
        let traj = &self.pdm_closed_trajectory_10hz;
        let traj_ok = traj.len() <= MAX_CACHED_POSES && traj.iter().flatten().all(|v| v.is_finite());
        self.values().plausible() && traj_ok
    }

    /// Its numbers that scoring uses.
    pub fn values(&self) -> ReferenceValues {
        ReferenceValues {
            weighted_progress_m: self.weighted_progress_m,
            raw_progress_m: self.raw_progress_m,
            nc: self.nc,
            dac: self.dac,
        }
    }

    /// The entry of the scene `token` with reference key `key` and these numbers, its trajectory not kept (as a
    /// cache hit gives it, [`ReferenceCache::get`]).
    pub fn from_values(key: String, token: String, v: ReferenceValues) -> CachedReference {
        CachedReference {
            schema: CACHE_SCHEMA.into(),
            s2sim_version: env!("CARGO_PKG_VERSION").into(),
            key,
            token,
            weighted_progress_m: v.weighted_progress_m,
            raw_progress_m: v.raw_progress_m,
            nc: v.nc,
            dac: v.dac,
            pdm_closed_trajectory_10hz: Vec::new(),
        }
    }
}

/// Most poses a stored PDM-Closed trajectory may list.
pub const MAX_CACHED_POSES: usize = 1000;

/// What a cache hit reads of an entry ([`ReferenceCache::get`]): [`CachedReference`]'s fields, the trajectory
/// counted, not parsed.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Hit<'a> {
    #[serde(borrow)]
    schema: Cow<'a, str>,
    #[serde(borrow)]
    s2sim_version: Cow<'a, str>,
    #[serde(borrow)]
    key: Cow<'a, str>,
    token: String,
    weighted_progress_m: f64,
    raw_progress_m: f64,
    nc: f64,
    dac: f64,
    pdm_closed_trajectory_10hz: SkippedList,
}

/// A JSON list whose items are skipped (JSON's syntax still checked), and their count.
struct SkippedList(usize);

impl<'de> Deserialize<'de> for SkippedList {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = SkippedList;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a list")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<SkippedList, A::Error> {
                let mut n = 0;
                while seq.next_element::<serde::de::IgnoredAny>()?.is_some() {
                    n += 1;
                }
                Ok(SkippedList(n))
            }
        }
        d.deserialize_seq(V)
    }
}

struct KeyHasher(Sha256);

impl KeyHasher {
    fn f(&mut self, v: f64) {
        self.0.update(v.to_bits().to_le_bytes());
    }
    fn s(&mut self, v: &str) {
        self.0.update((v.len() as u64).to_le_bytes());
        self.0.update(v.as_bytes());
    }
    fn u(&mut self, v: u64) {
        self.0.update(v.to_le_bytes());
    }
    fn traj(&mut self, t: &Trajectory) {
        self.f(t.interval_length_s);
        self.u(t.poses.len() as u64);
        for p in &t.poses {
            self.f(p.x);
            self.f(p.y);
            self.f(p.heading);
        }
    }
}

/// The cache key of a scene: SHA-256 over the s2sim version and the scene without its candidates.
pub fn scene_key(s: &Scenario) -> String {
    let mut h = KeyHasher(Sha256::new());
    h.s(CACHE_SCHEMA);
    h.s(env!("CARGO_PKG_VERSION"));
    h.s(&s.token);
    let e = &s.ego;
    for v in [e.rear_axle.x, e.rear_axle.y, e.rear_axle.heading, e.vx_mps, e.vy_mps, e.ax_mps2, e.ay_mps2] {
        h.f(v);
    }
    h.u(e.time_us as u64);
    let v = &s.vehicle;
    for x in [v.width, v.front_length, v.rear_length, v.wheel_base, v.cog_position_from_rear_axle, v.height] {
        h.f(x);
    }
    h.s(&format!("{:?}", s.vehicle_scope));
    for rb in &s.map.roadblocks {
        h.s(&rb.id);
        h.u(rb.connector as u64);
        for p in rb.polygon.ring() {
            h.f(p.x);
            h.f(p.y);
        }
        for l in &rb.lanes {
            h.s(&l.id);
            for p in l.polygon.ring() {
                h.f(p.x);
                h.f(p.y);
            }
            for p in l.baseline_points() {
                h.f(p.x);
                h.f(p.y);
            }
            h.f(l.speed_limit_mps.unwrap_or(-1.0));
            for o in &l.outgoing {
                h.s(&s.map.lane(*o).id);
            }
        }
    }
    for a in s.map.intersections.iter().chain(&s.map.carparks) {
        h.s(&a.id);
        for p in a.polygon.ring() {
            h.f(p.x);
            h.f(p.y);
        }
    }
    for id in &s.map.route_roadblock_ids {
        h.s(id);
    }
    for t in &s.traffic_lights {
        h.s(&t.lane_connector_id);
        h.u(t.red as u64);
    }
    h.f(s.agents.dt_s);
    for frame in &s.agents.frames {
        h.u(frame.len() as u64);
        for b in frame {
            h.s(&b.id);
            h.s(b.kind.as_str());
            for x in [b.x, b.y, b.heading, b.length, b.width, b.height, b.vx, b.vy] {
                h.f(x);
            }
        }
    }
    match &s.reference {
        Reference::PdmClosed => h.s("pdm_closed"),
        Reference::Progress { raw_progress_m } => {
            h.s("progress");
            h.f(*raw_progress_m);
        }
        Reference::Poses(t) => {
            h.s("poses");
            h.traj(t);
        }
    }
    h.0.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// A folder of cache entries, with the prepared-scene cache in its `scenes/` folder.
#[derive(Clone, Debug)]
pub struct ReferenceCache {
    dir: PathBuf,
    scenes: Option<SceneCache>,
}

impl ReferenceCache {
    /// Opens (creating) the cache folder and its `scenes/` folder. When `scenes/` cannot be made (a file of that
    /// name, no permission), the references are cached still and the scene files are not (said on stderr).
    pub fn open(dir: &Path) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let scenes = match SceneCache::open(dir) {
            Ok(s) => Some(s),
            Err(e) => {
                eprintln!("warning: {}: no prepared-scene cache ({e}); references are still cached", dir.display());
                None
            }
        };
        Ok(ReferenceCache { dir: dir.to_path_buf(), scenes })
    }

    /// The same cache, its prepared-scene cache with another settle margin
    /// ([`SceneCache::with_settle_margin`]; for tests).
    pub fn with_settle_margin(mut self, margin: std::time::Duration) -> Self {
        self.scenes = self.scenes.map(|s| s.with_settle_margin(margin));
        self
    }

    /// The prepared-scene cache of this folder (scene files in binary, [`crate::scene_cache`]), if it could be
    /// opened.
    pub fn scenes(&self) -> Option<&SceneCache> {
        self.scenes.as_ref()
    }

    fn path(&self, key: &str) -> PathBuf {
        self.dir.join(format!("{key}.json"))
    }

    /// The entry for `key`, if present and well-formed for this s2sim version. The PDM-Closed trajectory is
    /// written for inspection and not read back: a hit checks that it is a list of at most
    /// [`MAX_CACHED_POSES`] items and skips its numbers (most of the entry's bytes, and nothing the scorer uses),
    /// so the entry returned holds none.
    pub fn get(&self, key: &str) -> Option<CachedReference> {
        let bytes = sim::limits::read_own_file(&self.path(key)).ok()?;
        let hit: Hit = serde_json::from_slice(&bytes).ok()?;
        let entry = CachedReference {
            schema: hit.schema.into_owned(),
            s2sim_version: hit.s2sim_version.into_owned(),
            key: hit.key.into_owned(),
            token: hit.token,
            weighted_progress_m: hit.weighted_progress_m,
            raw_progress_m: hit.raw_progress_m,
            nc: hit.nc,
            dac: hit.dac,
            pdm_closed_trajectory_10hz: Vec::new(),
        };
        (entry.schema == CACHE_SCHEMA
            && entry.key == key
            && entry.s2sim_version == env!("CARGO_PKG_VERSION")
            && hit.pdm_closed_trajectory_10hz.0 <= MAX_CACHED_POSES
            && entry.plausible())
        .then_some(entry)
    }

    /// Stores an entry atomically.
    pub fn put(&self, entry: &CachedReference) -> std::io::Result<()> {
        if entry.key.is_empty() {
            return Err(std::io::Error::other("a reference without its scene key cannot be cached"));
        }
        // Compact (one line): a hit reads the whole entry, and the indentation of its 41 poses was a third of the bytes.
        let text = serde_json::to_vec(entry).map_err(std::io::Error::other)?;
        crate::report::write_atomic(&self.path(&entry.key), &text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(key: &str) -> CachedReference {
        CachedReference {
            schema: CACHE_SCHEMA.into(),
            s2sim_version: env!("CARGO_PKG_VERSION").into(),
            key: key.into(),
            token: "t\u{e9}\"".into(),
            weighted_progress_m: 12.5 * 0.5,
            raw_progress_m: 12.5,
            nc: 0.5,
            dac: 1.0,
            pdm_closed_trajectory_10hz: (0..51).map(|i| [664_000.0 + i as f64 * 0.37, 3.9e6, 0.1]).collect(),
        }
    }

    /// A hit gives back every field but the trajectory; an entry is refused when its trajectory is not a list
    /// or lists too many items, whatever the items are.
    #[test]
    fn a_hit_reads_the_scores_and_counts_the_trajectory() {
        let dir = std::env::temp_dir().join(format!("s2sim-refcache-{}", std::process::id()));
        let cache = ReferenceCache::open(&dir).unwrap();
        let e = entry("k1");
        cache.put(&e).unwrap();
        let got = cache.get("k1").unwrap();
        assert_eq!(got, CachedReference { pdm_closed_trajectory_10hz: Vec::new(), ..e.clone() });
        assert!(cache.get("k2").is_none());
        let path = dir.join("k1.json");
        let mut v: serde_json::Value = serde_json::to_value(&e).unwrap();
        for (traj, hit) in [
            (serde_json::json!([]), true),
            (serde_json::json!([[1, 2, 3], "x", {"a": [1]}]), true),
            (serde_json::json!(vec![0; MAX_CACHED_POSES]), true),
            (serde_json::json!(vec![0; MAX_CACHED_POSES + 1]), false),
            (serde_json::json!("[]"), false),
            (serde_json::json!(null), false),
        ] {
            v["pdm_closed_trajectory_10hz"] = traj.clone();
            std::fs::write(&path, serde_json::to_vec(&v).unwrap()).unwrap();
            assert_eq!(cache.get("k1").is_some(), hit, "{traj}");
        }
        std::fs::write(&path, b"{\"schema\": ").unwrap();
        assert!(cache.get("k1").is_none());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

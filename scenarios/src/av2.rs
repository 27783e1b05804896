//! Argoverse 2 sensor logs → NAVSIM-shaped scenes (`s2sim convert av2`).
//!
//! A log folder holds `annotations.feather` (or `annotations_with_ego.feather`: 3-D cuboids per 10 Hz frame in the
//! ego frame of that timestamp), `city_SE3_egovehicle.feather` (the rear-axle pose in the city frame, ~200 Hz) and
//! `map/log_map_archive_*.json` (the vector map). Both feather files are Arrow IPC v2 (LZ4_FRAME-compressed), read
//! with `arrow-ipc`; the CSV copies some test fixtures carry are never read.
//!
//! Scenes follow the golden corpus's recipe (`../shared/golden/README.md`, "Real data: Argoverse 2"): a window
//! starts at a frame with 1.5 s of history and 5 s of future, then every `stride_s`:
//!
//! * **ego**: the rear-axle pose at the frame; velocity and acceleration from a least-squares quadratic fit over
//!   ±0.3 s of ego positions, rotated into the ego frame; 2 Hz history at −1.5 … 0 s;
//! * **expert**: the recorded rear-axle poses at 0.5 … 4.0 s in the ego frame (candidate `expert`);
//! * **agents**: every track that comes within `agent_radius_m` of the ego during the 5 s window, at 2 Hz (11
//!   frames) or 10 Hz (51 frames); velocities are central differences of the track's 10 Hz positions;
//! * **map**: non-bike lane segments within ±`map_radius_m` (plus any route lane) as one-lane roadblocks
//!   (`is_intersection` → lane connector in a roadblock connector), intersections from the connectors
//!   ([`crate::realmap`]), drivable areas as car parks, speed limits null;
//! * **route**: the lanes the recorded ego drives through to the end of the log, extended ≥ 100 m ahead; the
//!   driving command from it.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

use arrow_array::{Array, ArrayRef, RecordBatch};
use arrow_schema::DataType;
use serde_json::Value;
use sim::format::{
    RawAgents, RawArea, RawEgo, RawFrame, RawMap, RawReference, RawScenario, RawSource, RawTimedFrame, NATIVE_SCHEMA,
};
use sim::scenario::{AgentBox, AgentKind};

use crate::realmap::{
    centerline, central_velocities, expert_candidates, finish_scene, intersection_areas, quadratic_fit, raw_roadblocks,
    relative_pose, simple_ring, time_tag, ConvertError, ConvertedLog, ConvertedScene, LaneGraph, MapLane, P,
};

/// Conversion settings.
#[derive(Clone, Debug)]
pub struct Av2Options {
    /// Seconds between window starts.
    pub stride_s: f64,
    /// Tracks within this distance of the ego at some frame of the window are kept.
    pub agent_radius_m: f64,
    /// Half size of the square of map objects kept around the ego.
    pub map_radius_m: f64,
    /// Agents at 10 Hz (51 frames) instead of 2 Hz (11 frames).
    pub agents_10hz: bool,
    /// Characters of the log name in scene tokens (`av2_<first N>_t…`); at least 8. `s2sim convert` raises it
    /// when two logs of one run share their first 8 characters, so their tokens stay distinct.
    pub token_chars: usize,
}

impl Default for Av2Options {
    fn default() -> Self {
        Av2Options { stride_s: 1.0, agent_radius_m: 60.0, map_radius_m: 120.0, agents_10hz: false, token_chars: 8 }
    }
}

/// Frames of history before the window start (1.5 s at 10 Hz) and of future after it (5 s).
const HISTORY_FRAMES: usize = 15;
const FUTURE_FRAMES: usize = 50;

/// AV2 category → NAVSIM object type (golden README mapping). `None` for the ego's own row.
pub fn category_kind(category: &str) -> Option<AgentKind> {
    Some(match category {
        "EGO_VEHICLE" => return None,
        "REGULAR_VEHICLE" | "LARGE_VEHICLE" | "BUS" | "BOX_TRUCK" | "TRUCK" | "TRUCK_CAB" | "VEHICULAR_TRAILER"
        | "SCHOOL_BUS" | "ARTICULATED_BUS" | "RAILED_VEHICLE" => AgentKind::Vehicle,
        "BICYCLE" | "BICYCLIST" | "MOTORCYCLE" | "MOTORCYCLIST" | "WHEELED_DEVICE" | "WHEELED_RIDER" => {
            AgentKind::Bicycle
        }
        "PEDESTRIAN" | "STROLLER" | "WHEELCHAIR" => AgentKind::Pedestrian,
        "CONSTRUCTION_CONE" | "CONSTRUCTION_BARREL" => AgentKind::TrafficCone,
        "BOLLARD" => AgentKind::Barrier,
        "SIGN" | "STOP_SIGN" | "MOBILE_PEDESTRIAN_CROSSING_SIGN" | "MOBILE_PEDESTRIAN_SIGN" => AgentKind::CzoneSign,
        _ => AgentKind::GenericObject,
    })
}

// ---------------------------------------------------------------------------------------------------------------
// Feather
// ---------------------------------------------------------------------------------------------------------------

/// Reads all record batches of a Feather v2 (Arrow IPC file) file.
pub fn read_feather(path: &Path) -> Result<Vec<RecordBatch>, ConvertError> {
    // Size-checked and regular files only (sim::limits), then parsed from memory.
    let bytes = sim::limits::read_file(path).map_err(|e| ConvertError::new(path, e.to_string()))?;
    let reader = arrow_ipc::reader::FileReader::try_new(std::io::Cursor::new(bytes), None)
        .map_err(|e| ConvertError::new(path, format!("not a readable Feather v2 / Arrow IPC file: {e}")))?;
    reader
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| ConvertError::new(path, format!("corrupt Feather record batch: {e}")))
}

fn column<'a>(batch: &'a RecordBatch, name: &str, path: &Path) -> Result<&'a ArrayRef, ConvertError> {
    batch.column_by_name(name).ok_or_else(|| ConvertError::new(path, format!("missing column `{name}`")))
}

fn f64_column(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<f64>, ConvertError> {
    use arrow_array::cast::AsArray;
    use arrow_array::types::*;
    let c = column(batch, name, path)?;
    let bad = || ConvertError::new(path, format!("column `{name}` has type {}, expected a number", c.data_type()));
    let nulls = || ConvertError::new(path, format!("column `{name}` has null values"));
    if c.null_count() > 0 {
        return Err(nulls());
    }
    Ok(match c.data_type() {
        DataType::Float64 => c.as_primitive::<Float64Type>().values().to_vec(),
        DataType::Float32 => c.as_primitive::<Float32Type>().values().iter().map(|&v| v as f64).collect(),
        DataType::Int64 => c.as_primitive::<Int64Type>().values().iter().map(|&v| v as f64).collect(),
        DataType::Int32 => c.as_primitive::<Int32Type>().values().iter().map(|&v| v as f64).collect(),
        DataType::UInt32 => c.as_primitive::<UInt32Type>().values().iter().map(|&v| v as f64).collect(),
        _ => return Err(bad()),
    })
}

fn i64_column(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<i64>, ConvertError> {
    use arrow_array::cast::AsArray;
    use arrow_array::types::*;
    let c = column(batch, name, path)?;
    if c.null_count() > 0 {
        return Err(ConvertError::new(path, format!("column `{name}` has null values")));
    }
    Ok(match c.data_type() {
        DataType::Int64 => c.as_primitive::<Int64Type>().values().to_vec(),
        DataType::UInt64 => c.as_primitive::<UInt64Type>().values().iter().map(|&v| v as i64).collect(),
        DataType::Timestamp(arrow_schema::TimeUnit::Nanosecond, _) => {
            c.as_primitive::<TimestampNanosecondType>().values().to_vec()
        }
        t => return Err(ConvertError::new(path, format!("column `{name}` has type {t}, expected int64 nanoseconds"))),
    })
}

fn str_column(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<String>, ConvertError> {
    use arrow_array::cast::AsArray;
    use arrow_array::types::*;
    let c = column(batch, name, path)?;
    if c.null_count() > 0 {
        return Err(ConvertError::new(path, format!("column `{name}` has null values")));
    }
    Ok(match c.data_type() {
        DataType::Utf8 => c.as_string::<i32>().iter().map(|s| s.unwrap_or("").to_string()).collect(),
        DataType::LargeUtf8 => c.as_string::<i64>().iter().map(|s| s.unwrap_or("").to_string()).collect(),
        DataType::Utf8View => c.as_string_view().iter().map(|s| s.unwrap_or("").to_string()).collect(),
        DataType::Dictionary(k, v) if **k == DataType::Int32 && **v == DataType::Utf8 => {
            let d = c.as_dictionary::<Int32Type>();
            let values = d.values().as_string::<i32>();
            d.keys().iter().map(|k| k.map(|k| values.value(k as usize).to_string()).unwrap_or_default()).collect()
        }
        t => return Err(ConvertError::new(path, format!("column `{name}` has type {t}, expected strings"))),
    })
}

/// A city-frame pose from a quaternion and translation.
#[derive(Clone, Copy, Debug)]
struct Se3 {
    q: [f64; 4], // w, x, y, z
    t: [f64; 3],
}

impl Se3 {
    fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        let [w, x, y, z] = self.q;
        let r = [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ];
        [0, 1, 2].map(|i| r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2])
    }
    fn yaw(&self) -> f64 {
        yaw_of(self.q)
    }
}

fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    let [aw, ax, ay, az] = a;
    let [bw, bx, by, bz] = b;
    [
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ]
}

/// Yaw of a quaternion (rotation about z of the ZYX decomposition, as pyquaternion's `yaw_pitch_roll[0]`).
fn yaw_of(q: [f64; 4]) -> f64 {
    let [w, x, y, z] = q;
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// The ego poses, sorted by time.
struct EgoPoses {
    t_ns: Vec<i64>,
    pose: Vec<Se3>,
}

impl EgoPoses {
    fn read(path: &Path) -> Result<EgoPoses, ConvertError> {
        let mut rows: Vec<(i64, Se3)> = Vec::new();
        for b in read_feather(path)? {
            let ts = i64_column(&b, "timestamp_ns", path)?;
            let cols: Vec<Vec<f64>> = ["qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m"]
                .iter()
                .map(|n| f64_column(&b, n, path))
                .collect::<Result<_, _>>()?;
            for i in 0..ts.len() {
                rows.push((
                    ts[i],
                    Se3 {
                        q: [cols[0][i], cols[1][i], cols[2][i], cols[3][i]],
                        t: [cols[4][i], cols[5][i], cols[6][i]],
                    },
                ));
            }
        }
        if rows.is_empty() {
            return Err(ConvertError::new(path, "holds no ego poses (empty log)"));
        }
        rows.sort_by_key(|r| r.0);
        if let Some(i) = rows.iter().position(|r| !r.1.q.iter().chain(&r.1.t).all(|v| v.is_finite())) {
            return Err(ConvertError::new(path, format!("row {i}: non-finite pose")));
        }
        Ok(EgoPoses { t_ns: rows.iter().map(|r| r.0).collect(), pose: rows.iter().map(|r| r.1).collect() })
    }

    /// The pose at `t` (exact sample, or linear interpolation of the translation with the nearer rotation).
    fn at(&self, t: i64) -> Option<Se3> {
        match self.t_ns.binary_search(&t) {
            Ok(i) => Some(self.pose[i]),
            Err(0) => None,
            Err(i) if i >= self.t_ns.len() => None,
            Err(i) => {
                let (a, b) = (&self.pose[i - 1], &self.pose[i]);
                let f = (t - self.t_ns[i - 1]) as f64 / (self.t_ns[i] - self.t_ns[i - 1]) as f64;
                let tr = [0, 1, 2].map(|k| a.t[k] + f * (b.t[k] - a.t[k]));
                Some(Se3 { q: if f < 0.5 { a.q } else { b.q }, t: tr })
            }
        }
    }

    fn xyh(&self, t: i64) -> Option<[f64; 3]> {
        self.at(t).map(|p| [p.t[0], p.t[1], p.yaw()])
    }

    /// Body-frame velocity and acceleration from a quadratic fit over ±0.3 s of positions.
    fn kinematics(&self, t: i64, heading: f64) -> (f64, f64, f64, f64) {
        let half = 300_000_000i64;
        let lo = self.t_ns.partition_point(|&x| x < t - half);
        let hi = self.t_ns.partition_point(|&x| x <= t + half);
        let ts: Vec<f64> = self.t_ns[lo..hi].iter().map(|&x| (x - t) as f64 * 1e-9).collect();
        let xs: Vec<f64> = self.pose[lo..hi].iter().map(|p| p.t[0]).collect();
        let ys: Vec<f64> = self.pose[lo..hi].iter().map(|p| p.t[1]).collect();
        let (_, vx, ax) = quadratic_fit(&ts, &xs);
        let (_, vy, ay) = quadratic_fit(&ts, &ys);
        let (s, c) = heading.sin_cos();
        (c * vx + s * vy, -s * vx + c * vy, c * ax + s * ay, -s * ax + c * ay)
    }
}

/// One annotated box, already in the city frame.
#[derive(Clone, Debug)]
struct CityBox {
    track: String,
    kind: AgentKind,
    x: f64,
    y: f64,
    yaw: f64,
    length: f64,
    width: f64,
    height: f64,
}

// ---------------------------------------------------------------------------------------------------------------
// Map
// ---------------------------------------------------------------------------------------------------------------

struct Av2Map {
    lanes: Vec<(i64, MapLane, [f64; 4])>, // id, lane, aabb (xmin, ymin, xmax, ymax)
    drivable: Vec<(i64, Vec<P>, [f64; 4])>,
}

fn aabb(pts: &[P]) -> [f64; 4] {
    let mut b = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
    for p in pts {
        b = [b[0].min(p[0]), b[1].min(p[1]), b[2].max(p[0]), b[3].max(p[1])];
    }
    b
}

fn near(b: &[f64; 4], x: f64, y: f64, r: f64) -> bool {
    b[0] <= x + r && b[2] >= x - r && b[1] <= y + r && b[3] >= y - r
}

fn points_of(v: &Value, field: &str, path: &Path) -> Result<Vec<P>, ConvertError> {
    let arr = v.as_array().ok_or_else(|| ConvertError::new(path, format!("{field}: expected a list of points")))?;
    arr.iter()
        .enumerate()
        .map(|(i, p)| {
            let x = p.get("x").and_then(Value::as_f64);
            let y = p.get("y").and_then(Value::as_f64);
            match (x, y) {
                (Some(x), Some(y)) if x.is_finite() && y.is_finite() => Ok([x, y]),
                _ => Err(ConvertError::new(path, format!("{field}[{i}]: expected {{\"x\", \"y\"}} numbers"))),
            }
        })
        .collect()
}

fn read_map(dir: &Path, warnings: &mut Vec<String>) -> Result<(PathBuf, Av2Map), ConvertError> {
    let map_dir = dir.join("map");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&map_dir)
        .map_err(|e| ConvertError::new(&map_dir, format!("cannot read the map folder: {e}")))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("log_map_archive_") && n.ends_with(".json"))
        })
        .collect();
    files.sort();
    let path =
        files.first().cloned().ok_or_else(|| ConvertError::new(&map_dir, "no map file `log_map_archive_*.json`"))?;
    let bytes = sim::limits::read_file(&path).map_err(|e| ConvertError::new(&path, e.to_string()))?;
    let v: Value =
        serde_json::from_slice(&bytes).map_err(|e| ConvertError::new(&path, format!("malformed JSON: {e}")))?;
    let segs = v
        .get("lane_segments")
        .and_then(Value::as_object)
        .ok_or_else(|| ConvertError::new(&path, "missing object `lane_segments`"))?;
    let mut lanes = Vec::new();
    let mut ids: Vec<(i64, &Value)> = Vec::new();
    for (k, s) in segs {
        let id = s.get("id").and_then(Value::as_i64).or_else(|| k.parse().ok());
        let id = id.ok_or_else(|| ConvertError::new(&path, format!("lane_segments.{k}: no integer id")))?;
        ids.push((id, s));
    }
    ids.sort_by_key(|x| x.0);
    for (id, s) in ids {
        let f = format!("lane_segments.{id}");
        if s.get("lane_type").and_then(Value::as_str) == Some("BIKE") {
            continue;
        }
        let left =
            points_of(s.get("left_lane_boundary").unwrap_or(&Value::Null), &format!("{f}.left_lane_boundary"), &path)?;
        let right = points_of(
            s.get("right_lane_boundary").unwrap_or(&Value::Null),
            &format!("{f}.right_lane_boundary"),
            &path,
        )?;
        if left.len() < 2 || right.len() < 2 {
            warnings.push(format!("{}: {f}: boundary with < 2 points, skipped", path.display()));
            continue;
        }
        let ring: Vec<P> = left.iter().chain(right.iter().rev()).copied().collect();
        let Some((polygon, hull)) = simple_ring(&ring) else {
            warnings.push(format!("{}: {f}: degenerate polygon, skipped", path.display()));
            continue;
        };
        if hull {
            warnings.push(format!("{}: {f}: lane ring not simple, replaced by its convex hull", path.display()));
        }
        let line = centerline(&left, &right, 2.0);
        if crate::realmap::polyline_length(&line) <= 0.0 {
            warnings.push(format!("{}: {f}: zero-length centerline, skipped", path.display()));
            continue;
        }
        let successors = s
            .get("successors")
            .and_then(Value::as_array)
            .map(|a| a.iter().filter_map(Value::as_i64).map(|x| format!("l{x}")).collect())
            .unwrap_or_default();
        let connector = s.get("is_intersection").and_then(Value::as_bool).unwrap_or(false);
        let bb = aabb(&polygon);
        lanes.push((
            id,
            MapLane {
                id: format!("l{id}"),
                roadblock: format!("rb{id}"),
                connector,
                polygon,
                centerline: line,
                successors,
                speed_limit_mps: None,
            },
            bb,
        ));
    }
    let mut drivable = Vec::new();
    if let Some(das) = v.get("drivable_areas").and_then(Value::as_object) {
        let mut das: Vec<(i64, &Value)> = das
            .iter()
            .map(|(k, d)| (d.get("id").and_then(Value::as_i64).or_else(|| k.parse().ok()).unwrap_or(0), d))
            .collect();
        das.sort_by_key(|x| x.0);
        for (id, d) in das {
            let f = format!("drivable_areas.{id}.area_boundary");
            let ring = points_of(d.get("area_boundary").unwrap_or(&Value::Null), &f, &path)?;
            match simple_ring(&ring) {
                Some((r, hull)) => {
                    if hull {
                        warnings.push(format!("{}: {f}: not simple, replaced by its convex hull", path.display()));
                    }
                    let bb = aabb(&r);
                    drivable.push((id, r, bb));
                }
                None => warnings.push(format!("{}: {f}: degenerate polygon, skipped", path.display())),
            }
        }
    }
    if lanes.is_empty() {
        return Err(ConvertError::new(&path, "no (non-bike) lane segments"));
    }
    Ok((path, Av2Map { lanes, drivable }))
}

// ---------------------------------------------------------------------------------------------------------------
// The log
// ---------------------------------------------------------------------------------------------------------------

fn find_annotations(dir: &Path) -> Result<PathBuf, ConvertError> {
    for name in ["annotations.feather", "annotations_with_ego.feather"] {
        let p = dir.join(name);
        if p.is_file() {
            return Ok(p);
        }
    }
    Err(ConvertError::new(
        &dir.join("annotations.feather"),
        "missing (neither annotations.feather nor annotations_with_ego.feather)",
    ))
}

/// Converts one AV2 log folder into scenes (in time order).
pub fn convert_log(dir: &Path, opts: &Av2Options) -> Result<ConvertedLog, ConvertError> {
    if !dir.is_dir() {
        return Err(ConvertError::new(dir, "no such log folder"));
    }
    if !(opts.stride_s > 0.0 && opts.stride_s.is_finite()) {
        return Err(ConvertError::new(dir, format!("stride must be > 0 s, got {}", opts.stride_s)));
    }
    let log_id = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "log".into());
    let mut warnings = Vec::new();
    let ann_path = find_annotations(dir)?;
    let ego_path = dir.join("city_SE3_egovehicle.feather");
    if !ego_path.is_file() {
        return Err(ConvertError::new(&ego_path, "missing"));
    }
    let ego = EgoPoses::read(&ego_path)?;

    // Annotations → city-frame boxes per frame.
    let mut frames: BTreeMap<i64, Vec<CityBox>> = BTreeMap::new();
    let mut rows = 0usize;
    for b in read_feather(&ann_path)? {
        let ts = i64_column(&b, "timestamp_ns", &ann_path)?;
        let track = str_column(&b, "track_uuid", &ann_path)?;
        let cat = str_column(&b, "category", &ann_path)?;
        let num: Vec<Vec<f64>> = ["length_m", "width_m", "height_m", "qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m"]
            .iter()
            .map(|n| f64_column(&b, n, &ann_path))
            .collect::<Result<_, _>>()?;
        for i in 0..ts.len() {
            rows += 1;
            let Some(kind) = category_kind(&cat[i]) else { continue };
            let Some(pose) = ego.at(ts[i]) else {
                return Err(ConvertError::new(
                    &ego_path,
                    format!("no ego pose at annotation timestamp {} (outside the recorded poses)", ts[i]),
                ));
            };
            let q = [num[3][i], num[4][i], num[5][i], num[6][i]];
            let c = pose.rotate([num[7][i], num[8][i], num[9][i]]);
            let vals = [num[0][i], num[1][i], num[2][i], c[0], c[1]];
            if !vals.iter().chain(&q).all(|v| v.is_finite()) {
                return Err(ConvertError::new(&ann_path, format!("row {}: non-finite cuboid", rows - 1)));
            }
            if !(num[0][i] > 0.0 && num[1][i] > 0.0) {
                warnings.push(format!("{}: row {}: box with zero size skipped", ann_path.display(), rows - 1));
                continue;
            }
            frames.entry(ts[i]).or_default().push(CityBox {
                track: track[i].clone(),
                kind,
                x: c[0] + pose.t[0],
                y: c[1] + pose.t[1],
                yaw: yaw_of(quat_mul(pose.q, q)),
                length: num[0][i],
                width: num[1][i],
                height: num[2][i],
            });
        }
        // A frame with only the ego row is still a frame.
        for &t in &ts {
            frames.entry(t).or_default();
        }
    }
    if rows == 0 {
        return Err(ConvertError::new(&ann_path, "holds no annotations (empty log)"));
    }
    let times: Vec<i64> = frames.keys().copied().collect();
    let need = HISTORY_FRAMES + FUTURE_FRAMES + 1;
    if times.len() < need {
        return Err(ConvertError::new(
            &ann_path,
            format!(
                "log too short: {} frames ({:.1} s); one scene needs {need} frames at 10 Hz (1.5 s history + current + 5 s future)",
                times.len(),
                (times[times.len() - 1] - times[0]) as f64 * 1e-9
            ),
        ));
    }
    for w in times.windows(2) {
        let dt = (w[1] - w[0]) as f64 * 1e-9;
        if !(0.05..=0.15).contains(&dt) {
            warnings.push(format!("{}: frame spacing {dt:.3} s at {} (expected 0.1 s)", ann_path.display(), w[0]));
            break;
        }
    }
    for &t in [times[0], times[times.len() - 1]].iter() {
        if ego.at(t).is_none() {
            return Err(ConvertError::new(&ego_path, format!("does not cover annotation timestamp {t}")));
        }
    }
    let frame_list: Vec<&Vec<CityBox>> = frames.values().collect();

    // Per-track 10 Hz samples and their central-difference velocities.
    let mut track_samples: HashMap<&str, Vec<(usize, f64, f64, f64)>> = HashMap::new();
    for (fi, boxes) in frame_list.iter().enumerate() {
        let t = (times[fi] - times[0]) as f64 * 1e-9;
        for b in boxes.iter() {
            track_samples.entry(b.track.as_str()).or_default().push((fi, t, b.x, b.y));
        }
    }
    let mut velocity: HashMap<(&str, usize), (f64, f64)> = HashMap::new();
    for (track, s) in &track_samples {
        let v = central_velocities(&s.iter().map(|x| (x.1, x.2, x.3)).collect::<Vec<_>>());
        for (k, x) in s.iter().enumerate() {
            velocity.insert((track, x.0), v[k]);
        }
    }

    let (map_path, map) = read_map(dir, &mut warnings)?;
    let graph = LaneGraph::new(map.lanes.iter().map(|l| l.1.clone()).collect());

    let stride = ((opts.stride_s * 10.0).round() as usize).max(1);
    let mut scenes = Vec::new();
    let mut start = HISTORY_FRAMES;
    while start + FUTURE_FRAMES < times.len() {
        match scene(
            dir,
            &log_id,
            start,
            &times,
            &frame_list,
            &velocity,
            &ego,
            &map,
            &graph,
            &map_path,
            opts,
            &mut warnings,
        ) {
            Ok(s) => scenes.push(s),
            Err(e) => warnings.push(format!("skipped window at frame {start}: {e}")),
        }
        start += stride;
    }
    if scenes.is_empty() {
        return Err(ConvertError::new(dir, format!("no scene could be built: {}", warnings.join("; "))));
    }
    Ok(ConvertedLog { log_id, scenes, dropped: Vec::new(), warnings })
}

#[allow(clippy::too_many_arguments)]
fn scene(
    dir: &Path,
    log_id: &str,
    start: usize,
    times: &[i64],
    frames: &[&Vec<CityBox>],
    velocity: &HashMap<(&str, usize), (f64, f64)>,
    ego: &EgoPoses,
    map: &Av2Map,
    graph: &LaneGraph,
    map_path: &Path,
    opts: &Av2Options,
    warnings: &mut Vec<String>,
) -> Result<ConvertedScene, ConvertError> {
    let t0 = times[start];
    let pose =
        |fi: usize| ego.xyh(times[fi]).ok_or_else(|| ConvertError::new(dir, format!("no ego pose at frame {fi}")));
    let p0 = pose(start)?;
    let (vx, vy, ax, ay) = ego.kinematics(t0, p0[2]);
    let history: Vec<[f64; 3]> = [15, 10, 5, 0].iter().map(|&k| pose(start - k)).collect::<Result<_, _>>()?;
    let expert: Vec<[f64; 3]> =
        (1..=8).map(|k| pose(start + 5 * k).map(|p| relative_pose(&p0, &p))).collect::<Result<_, _>>()?;

    // Route over the recorded path from the window start to the end of the log.
    let path: Vec<[f64; 3]> = (start..times.len()).filter_map(|fi| ego.xyh(times[fi])).collect();
    let route = graph.route(&path);
    if route.is_empty() {
        return Err(ConvertError::new(
            map_path,
            format!("frame {start}: the ego is on no lane aligned with its heading"),
        ));
    }
    let command = graph.driving_command(&route, &p0);
    let route_ids: HashSet<&str> = route.iter().map(|&i| graph.lanes[i].id.as_str()).collect();

    // Local map.
    let r = opts.map_radius_m;
    let kept: Vec<&MapLane> = map
        .lanes
        .iter()
        .filter(|(_, l, bb)| near(bb, p0[0], p0[1], r) || route_ids.contains(l.id.as_str()))
        .map(|(_, l, _)| l)
        .collect();
    let keep: HashSet<String> = kept.iter().map(|l| l.id.clone()).collect();
    let kept_lanes: Vec<MapLane> = kept.iter().map(|l| (*l).clone()).collect();
    let roadblocks = raw_roadblocks(&kept_lanes, &BTreeMap::new(), &keep);
    let connector_rings: Vec<Vec<P>> = kept_lanes.iter().filter(|l| l.connector).map(|l| l.polygon.clone()).collect();
    let intersections = intersection_areas(&connector_rings);
    let carparks: Vec<RawArea> = map
        .drivable
        .iter()
        .filter(|(_, _, bb)| near(bb, p0[0], p0[1], r))
        .map(|(id, ring, _)| RawArea { id: format!("da{id}"), polygon: ring.clone() })
        .collect();
    let route_roadblock_ids = graph.route_roadblocks(&route);

    // Agents.
    let last = start + FUTURE_FRAMES;
    let mut tracks: HashSet<&str> = HashSet::new();
    for fi in start..=last {
        let Some(e) = ego.xyh(times[fi]) else { continue };
        for b in frames[fi].iter() {
            if (b.x - e[0]).hypot(b.y - e[1]) <= opts.agent_radius_m {
                tracks.insert(b.track.as_str());
            }
        }
    }
    let step = if opts.agents_10hz { 1 } else { 5 };
    let mut out_frames = Vec::new();
    for (k, fi) in (start..=last).step_by(step).enumerate() {
        let mut boxes: Vec<AgentBox> = frames[fi]
            .iter()
            .filter(|b| tracks.contains(b.track.as_str()))
            .map(|b| {
                let (vx, vy) = if b.kind.is_agent() {
                    velocity.get(&(b.track.as_str(), fi)).copied().unwrap_or((0.0, 0.0))
                } else {
                    (0.0, 0.0)
                };
                AgentBox {
                    id: b.track.as_str().into(),
                    kind: b.kind,
                    x: b.x,
                    y: b.y,
                    heading: b.yaw,
                    length: b.length,
                    width: b.width,
                    height: b.height,
                    vx,
                    vy,
                }
            })
            .collect();
        boxes.sort_by(|a, b| a.id.cmp(&b.id));
        boxes.dedup_by(|a, b| a.id == b.id);
        out_frames.push(RawFrame::Timed(RawTimedFrame { time_s: k as f64 * step as f64 * 0.1, boxes }));
    }

    let t_rel = (t0 - times[0]) as f64 * 1e-9;
    let short: String = log_id.chars().take(opts.token_chars.max(8)).collect();
    let token = format!("av2_{short}_{}", time_tag(t_rel));
    let mut other = serde_json::Map::new();
    other.insert("dataset".into(), "Argoverse 2 Sensor (CC BY-NC-SA 4.0, Argo AI)".into());
    other.insert("log".into(), log_id.into());
    other.insert("start_frame".into(), start.into());
    other.insert("start_time_s".into(), t_rel.into());
    other.insert("timestamp_ns".into(), t0.into());
    let raw = RawScenario {
        schema: NATIVE_SCHEMA.into(),
        name: None,
        token: Some(token.clone()),
        log_id: Some(log_id.into()),
        category: Some("real_av2".into()),
        description: Some(format!(
            "Argoverse 2 log {log_id}, window start t={t_rel:.1} s (frame {start}), ego {:.2} m/s; {} tracks within {} m at {} Hz; map: {} lane segments, {} intersection polygon(s), {} drivable-area polygons as carparks; route of {} lanes; candidate: recorded expert future.",
            vx.hypot(vy), tracks.len(), opts.agent_radius_m, if opts.agents_10hz { 10 } else { 2 },
            kept_lanes.len(), intersections.len(), carparks.len(), route.len()
        )),
        seed: None,
        source: Some(RawSource { ego_history_xyh_2hz: None, other }),
        ego: RawEgo { x: p0[0], y: p0[1], heading: p0[2], vx, vy, ax, ay, time_us: None },
        vehicle: None,
        vehicle_scope: None,
        ego_history_xyh_2hz: Some(history),
        map: RawMap {
            roadblocks: Some(roadblocks),
            intersections: Some(intersections),
            carparks: Some(carparks),
            route_roadblock_ids: Some(route_roadblock_ids),
            ..Default::default()
        },
        traffic_lights: Vec::new(),
        agents: RawAgents { dt: None, frames: out_frames },
        driving_command: Some(command),
        trajectory: None,
        candidates: expert_candidates(expert),
        reference: RawReference::PdmClosed {},
        cameras: None,
    };
    let _ = warnings;
    let json = finish_scene(&raw, dir)?;
    Ok(ConvertedScene { token, time_ns: t0.max(0) as u64, json })
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow_array::{Float64Array, Int64Array, StringArray};
    use arrow_schema::{Field, Schema};
    use std::sync::Arc;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("s2sim-av2-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(d.join("map")).unwrap();
        d
    }

    fn write_feather(path: &Path, cols: Vec<(&str, ArrayRef)>) {
        let schema = Arc::new(Schema::new(
            cols.iter().map(|(n, a)| Field::new(*n, a.data_type().clone(), false)).collect::<Vec<_>>(),
        ));
        let batch = RecordBatch::try_new(schema.clone(), cols.into_iter().map(|c| c.1).collect()).unwrap();
        let mut w = arrow_ipc::writer::FileWriter::try_new(std::fs::File::create(path).unwrap(), &schema).unwrap();
        if batch.num_rows() > 0 {
            w.write(&batch).unwrap();
        }
        w.finish().unwrap();
    }

    fn f(v: Vec<f64>) -> ArrayRef {
        Arc::new(Float64Array::from(v))
    }

    /// A straight two-lane road along +x; the ego drives at 5 m/s for `frames` frames; one car ahead.
    fn synthetic_log(dir: &Path, frames: usize) {
        let ts: Vec<i64> = (0..frames as i64 * 20).map(|k| 1_000_000_000 + k * 5_000_000).collect(); // 200 Hz
        let n = ts.len();
        let x: Vec<f64> = ts.iter().map(|t| (t - ts[0]) as f64 * 1e-9 * 5.0).collect();
        write_feather(
            &dir.join("city_SE3_egovehicle.feather"),
            vec![
                ("timestamp_ns", Arc::new(Int64Array::from(ts.clone())) as ArrayRef),
                ("qw", f(vec![1.0; n])),
                ("qx", f(vec![0.0; n])),
                ("qy", f(vec![0.0; n])),
                ("qz", f(vec![0.0; n])),
                ("tx_m", f(x)),
                ("ty_m", f(vec![0.0; n])),
                ("tz_m", f(vec![0.0; n])),
            ],
        );
        let ft: Vec<i64> = (0..frames as i64).map(|k| 1_000_000_000 + k * 100_000_000).collect();
        let m = ft.len();
        // A car 20 m ahead of the ego in the ego frame, same speed; in the ego frame it stays at x = 20.
        write_feather(
            &dir.join("annotations.feather"),
            vec![
                ("timestamp_ns", Arc::new(Int64Array::from(ft.clone())) as ArrayRef),
                ("track_uuid", Arc::new(StringArray::from(vec!["car-1"; m])) as ArrayRef),
                ("category", Arc::new(StringArray::from(vec!["REGULAR_VEHICLE"; m])) as ArrayRef),
                ("length_m", f(vec![4.5; m])),
                ("width_m", f(vec![1.8; m])),
                ("height_m", f(vec![1.5; m])),
                ("qw", f(vec![1.0; m])),
                ("qx", f(vec![0.0; m])),
                ("qy", f(vec![0.0; m])),
                ("qz", f(vec![0.0; m])),
                ("tx_m", f(vec![20.0; m])),
                ("ty_m", f(vec![0.0; m])),
                ("tz_m", f(vec![0.0; m])),
                ("num_interior_pts", Arc::new(Int64Array::from(vec![10i64; m])) as ArrayRef),
            ],
        );
        let seg = |id: i64, x0: f64, succ: &[i64]| {
            serde_json::json!({"id": id, "is_intersection": false, "lane_type": "VEHICLE",
                "left_lane_boundary": [{"x": x0, "y": 1.8, "z": 0}, {"x": x0 + 60.0, "y": 1.8, "z": 0}],
                "right_lane_boundary": [{"x": x0, "y": -1.8, "z": 0}, {"x": x0 + 60.0, "y": -1.8, "z": 0}],
                "successors": succ, "predecessors": []})
        };
        let map = serde_json::json!({
            "lane_segments": {"1": seg(1, -20.0, &[2]), "2": seg(2, 40.0, &[3]), "3": seg(3, 100.0, &[])},
            "drivable_areas": {"7": {"id": 7, "area_boundary": [{"x": -30, "y": -5, "z": 0}, {"x": 200, "y": -5, "z": 0},
                {"x": 200, "y": 5, "z": 0}, {"x": -30, "y": 5, "z": 0}]}},
            "pedestrian_crossings": {}
        });
        std::fs::write(dir.join("map/log_map_archive_test____PIT_city_1.json"), serde_json::to_vec(&map).unwrap())
            .unwrap();
    }

    #[test]
    fn synthetic_log_converts_into_navsim_shaped_scenes() {
        let d = tmp("ok");
        synthetic_log(&d, 80);
        let log = convert_log(&d, &Av2Options::default()).unwrap();
        // Frames 15 … 29 can start a window (need 50 frames of future); stride 1 s → 15, 25.
        assert_eq!(log.scenes.len(), 2, "{:?}", log.warnings);
        let s = sim::format::parse_scenario(&log.scenes[0].json).unwrap();
        assert_eq!(s.token, log.scenes[0].token);
        assert!(s.token.ends_with("_t01p5"), "{}", s.token);
        assert!((s.ego.vx_mps - 5.0).abs() < 1e-6 && s.ego.vy_mps.abs() < 1e-9 && s.ego.ax_mps2.abs() < 1e-6);
        assert!((s.ego.rear_axle.x - 7.5).abs() < 1e-9);
        assert_eq!(s.ego_history.len(), 4);
        assert_eq!(s.agents.frames.len(), 11);
        let car = &s.agents.frames[0][0];
        assert!((car.x - 27.5).abs() < 1e-9 && (car.vx - 5.0).abs() < 1e-6, "{car:?}");
        let expert = &s.candidates[0];
        assert_eq!(expert.name, "expert");
        assert!((expert.trajectory.poses[7].x - 20.0).abs() < 1e-9);
        assert_eq!(s.driving_command, Some(sim::scenario::DrivingCommand::Straight));
        assert_eq!(s.map.route_roadblock_ids, vec!["rb1", "rb2", "rb3"]);
        assert_eq!(s.map.carparks.len(), 1);
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn failures_name_the_file_and_the_problem() {
        let msg = |d: &Path| convert_log(d, &Av2Options::default()).unwrap_err().to_string();
        // Missing folder.
        let e = msg(Path::new("/nonexistent/av2/log"));
        assert!(e.contains("/nonexistent/av2/log") && e.contains("no such log folder"), "{e}");
        // Missing annotations.
        let d = tmp("missing");
        let e = msg(&d);
        assert!(e.contains("annotations.feather") && e.contains("missing"), "{e}");
        // Corrupt feather.
        synthetic_log(&d, 80);
        std::fs::write(d.join("annotations.feather"), b"ARROW1 but not really a feather file").unwrap();
        let e = msg(&d);
        assert!(e.contains("annotations.feather") && e.contains("not a readable Feather"), "{e}");
        // Truncated feather (a valid file cut in half).
        synthetic_log(&d, 80);
        let bytes = std::fs::read(d.join("city_SE3_egovehicle.feather")).unwrap();
        std::fs::write(d.join("city_SE3_egovehicle.feather"), &bytes[..bytes.len() / 2]).unwrap();
        let e = msg(&d);
        assert!(e.contains("city_SE3_egovehicle.feather"), "{e}");
        // Empty log: an annotations file with a schema and no rows.
        synthetic_log(&d, 80);
        write_feather(
            &d.join("annotations.feather"),
            vec![("timestamp_ns", Arc::new(Int64Array::from(Vec::<i64>::new())) as ArrayRef)],
        );
        let e = msg(&d);
        assert!(e.contains("annotations.feather") && e.contains("empty log"), "{e}");
        // Missing column.
        write_feather(
            &d.join("annotations.feather"),
            vec![("timestamp_ns", Arc::new(Int64Array::from(vec![1_000_000_000i64])) as ArrayRef)],
        );
        let e = msg(&d);
        assert!(e.contains("missing column `track_uuid`"), "{e}");
        // Shorter than one scene (66 frames needed).
        synthetic_log(&d, 60);
        let e = msg(&d);
        assert!(e.contains("annotations.feather") && e.contains("log too short: 60 frames"), "{e}");
        // Missing map.
        synthetic_log(&d, 80);
        std::fs::remove_file(d.join("map/log_map_archive_test____PIT_city_1.json")).unwrap();
        let e = msg(&d);
        assert!(e.contains("map") && e.contains("no map file"), "{e}");
        // Corrupt map.
        std::fs::write(d.join("map/log_map_archive_x.json"), b"{\"lane_segments\": [").unwrap();
        let e = msg(&d);
        assert!(e.contains("log_map_archive_x.json") && e.contains("malformed JSON"), "{e}");
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn categories_follow_the_golden_mapping() {
        assert_eq!(category_kind("BOX_TRUCK"), Some(AgentKind::Vehicle));
        assert_eq!(category_kind("WHEELED_RIDER"), Some(AgentKind::Bicycle));
        assert_eq!(category_kind("STROLLER"), Some(AgentKind::Pedestrian));
        assert_eq!(category_kind("CONSTRUCTION_BARREL"), Some(AgentKind::TrafficCone));
        assert_eq!(category_kind("BOLLARD"), Some(AgentKind::Barrier));
        assert_eq!(category_kind("STOP_SIGN"), Some(AgentKind::CzoneSign));
        assert_eq!(category_kind("DOG"), Some(AgentKind::GenericObject));
        assert_eq!(category_kind("EGO_VEHICLE"), None);
    }
}

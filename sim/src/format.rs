//! Scenario files: the native `s2sim-scenario/1` JSON format and the golden corpus's `navsim-v1.1-oracle/1`.
//!
//! Both share the `ego`, `vehicle`, `map`, `traffic_lights` and `reference` objects (documented in the README and in
//! `../shared/golden/README.md`). They differ in:
//!
//! | | `navsim-v1.1-oracle/1` | `s2sim-scenario/1` |
//! |---|---|---|
//! | token | `name` | `token` |
//! | agents | `{"dt": 0.1 \| 0.5, "frames": [[box, ...], ...]}` | `{"frames": [{"time_s": t, "boxes": [box, ...]}, ...]}` |
//! | candidates | one `trajectory`, named `candidate` | `candidates: [{"name", "interval_length", "poses", "float32"?}]` |
//! | extras | `source.ego_history_xyh_2hz` | `log_id`, `ego_history_xyh_2hz`, `driving_command` |
//!
//! Every value is checked: numbers finite, polygons simple with ≥ 3 vertices, ids unique, frame times on the
//! 0.1 s or 0.5 s grid from 0 to 5 s, strictly increasing, trajectories spanning exactly 4 s. Errors name the
//! field by its JSON path.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::geometry::{Point, Polygon};
use crate::map::{Area, LaneInput, Map, RoadblockInput};
use crate::scenario::{
    AgentBox, AgentFrames, Camera, CameraInputs, Candidate, DrivingCommand, Reference, Scenario, TrafficLight,
    Trajectory, VehicleScope,
};
use crate::state::{EgoState, Pose2};
use crate::vehicle::VehicleParameters;

/// Schema id of the native format.
pub const NATIVE_SCHEMA: &str = "s2sim-scenario/1";
/// Schema id of the golden corpus inputs.
pub const ORACLE_SCHEMA: &str = "navsim-v1.1-oracle/1";
/// Name given to the oracle files' single trajectory.
pub const ORACLE_CANDIDATE_NAME: &str = "candidate";
/// Horizon every trajectory must span, seconds.
pub const TRAJECTORY_HORIZON_S: f64 = 4.0;

/// A scenario file that could not be read: the offending field (JSON path) and what is wrong with it.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct FormatError {
    /// JSON path of the field, e.g. `agents.frames[3][0].vx`; `(file)` for I/O and syntax errors.
    pub field: String,
    pub message: String,
}

impl FormatError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        FormatError { field: field.into(), message: message.into() }
    }
}

type Result<T> = std::result::Result<T, FormatError>;

// ---------------------------------------------------------------------------------------------------------------
// Raw (serde) model
// ---------------------------------------------------------------------------------------------------------------

/// The ego object: rear-axle pose (world) and body-frame velocity / acceleration.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawEgo {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    pub vx: f64,
    pub vy: f64,
    pub ax: f64,
    pub ay: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_us: Option<i64>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLane {
    pub id: String,
    #[serde(with = "crate::binary_points")]
    pub polygon: Vec<[f64; 2]>,
    #[serde(with = "crate::binary_points")]
    pub centerline: Vec<[f64; 2]>,
    #[serde(default)]
    pub speed_limit_mps: Option<f64>,
    #[serde(default)]
    pub outgoing: Vec<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRoadblock {
    pub id: String,
    #[serde(default)]
    pub connector: bool,
    #[serde(with = "crate::binary_points")]
    pub polygon: Vec<[f64; 2]>,
    pub lanes: Vec<RawLane>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawArea {
    pub id: String,
    #[serde(with = "crate::binary_points")]
    pub polygon: Vec<[f64; 2]>,
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RawAreaType {
    Roadblock,
    Intersection,
    Carpark,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTypedArea {
    pub id: String,
    #[serde(rename = "type")]
    pub kind: RawAreaType,
    #[serde(with = "crate::binary_points")]
    pub polygon: Vec<[f64; 2]>,
}

/// The map: full form (`roadblocks`, `intersections`, `carparks`, `route_roadblock_ids`) or simple form
/// (`drivable_areas`, `route_centerline`, `speed_limit_mps`). One struct with optional fields (rather than an
/// untagged enum) so that parsing does not buffer the whole map.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMap {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub roadblocks: Option<Vec<RawRoadblock>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intersections: Option<Vec<RawArea>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub carparks: Option<Vec<RawArea>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub route_roadblock_ids: Option<Vec<String>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drivable_areas: Option<Vec<RawTypedArea>>,
    #[serde(default, skip_serializing_if = "Option::is_none", with = "crate::binary_points::option")]
    pub route_centerline: Option<Vec<[f64; 2]>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_limit_mps: Option<f64>,
}

/// A frame of the native format.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTimedFrame {
    pub time_s: f64,
    pub boxes: Vec<AgentBox>,
}

/// A frame: a list of boxes (oracle) or `{"time_s", "boxes"}` (native). Deserialised by looking at the JSON
/// type, without buffering.
#[derive(Clone, Debug, Serialize)]
#[serde(untagged)]
pub enum RawFrame {
    Timed(RawTimedFrame),
    Plain(Vec<AgentBox>),
}

impl<'de> Deserialize<'de> for RawFrame {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = RawFrame;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a list of boxes or an object {\"time_s\", \"boxes\"}")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, seq: A) -> std::result::Result<RawFrame, A::Error> {
                Vec::<AgentBox>::deserialize(serde::de::value::SeqAccessDeserializer::new(seq)).map(RawFrame::Plain)
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, map: A) -> std::result::Result<RawFrame, A::Error> {
                RawTimedFrame::deserialize(serde::de::value::MapAccessDeserializer::new(map)).map(RawFrame::Timed)
            }
        }
        d.deserialize_any(V)
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawAgents {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
    #[serde(with = "crate::binary_frames")]
    pub frames: Vec<RawFrame>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTrajectory {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    pub interval_length: f64,
    pub poses: Vec<[f64; 3]>,
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub float32: bool,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum RawReference {
    /// A struct variant (not a unit one) so that `deny_unknown_fields` applies: serde ignores extra keys of
    /// internally tagged unit variants.
    PdmClosed {},
    Progress {
        raw_progress_m: f64,
    },
    Poses {
        interval_length: f64,
        poses: Vec<[f64; 3]>,
    },
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct RawSource {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ego_history_xyh_2hz: Option<Vec<[f64; 3]>>,
    #[serde(flatten)]
    pub other: serde_json::Map<String, serde_json::Value>,
}

/// One camera of the native schema: a PNG image (path relative to the scene file) and NAVSIM's calibration.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawCamera {
    pub name: String,
    pub image: String,
    pub intrinsics: [[f64; 3]; 3],
    pub sensor2lidar_rotation: [[f64; 3]; 3],
    pub sensor2lidar_translation: [f64; 3],
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub distortion: Vec<f64>,
}

/// A scenario file of either schema, as parsed.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawScenario {
    pub schema: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub token: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub log_id: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub category: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<serde_json::Value>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<RawSource>,
    pub ego: RawEgo,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vehicle: Option<VehicleParameters>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vehicle_scope: Option<VehicleScope>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ego_history_xyh_2hz: Option<Vec<[f64; 3]>>,
    pub map: RawMap,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub traffic_lights: Vec<TrafficLight>,
    pub agents: RawAgents,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub driving_command: Option<DrivingCommand>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trajectory: Option<RawTrajectory>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub candidates: Option<Vec<RawTrajectory>>,
    pub reference: RawReference,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cameras: Option<Vec<RawCamera>>,
}

/// Validates the cameras (names unique and non-empty, an image path each, finite calibrations with a pinhole K).
fn cameras(raw: Vec<RawCamera>) -> Result<CameraInputs> {
    let mut seen = std::collections::BTreeSet::new();
    let mut out = Vec::with_capacity(raw.len());
    for (i, c) in raw.into_iter().enumerate() {
        let f = |name: &str| format!("cameras[{i}].{name}");
        if c.name.is_empty() || !seen.insert(c.name.clone()) {
            return Err(FormatError::new(f("name"), format!("must be non-empty and unique, got `{}`", c.name)));
        }
        if c.image.is_empty() {
            return Err(FormatError::new(f("image"), "must name a PNG file (relative to the scene file)"));
        }
        let k = &c.intrinsics;
        let positive_focal = k[0][0] > 0.0 && k[1][1] > 0.0;
        if !k.iter().flatten().all(|v| v.is_finite()) || !positive_focal || k[1][0] != 0.0 || k[2] != [0.0, 0.0, 1.0] {
            return Err(FormatError::new(
                f("intrinsics"),
                "must be a finite pinhole K [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0",
            ));
        }
        if !c.sensor2lidar_rotation.iter().flatten().all(|v| v.is_finite()) {
            return Err(FormatError::new(f("sensor2lidar_rotation"), "must be finite"));
        }
        if !c.sensor2lidar_translation.iter().all(|v| v.is_finite()) {
            return Err(FormatError::new(f("sensor2lidar_translation"), "must be finite"));
        }
        out.push(Camera {
            name: c.name,
            image: c.image,
            width: 0,
            height: 0,
            rgb: Vec::new(),
            intrinsics: c.intrinsics,
            sensor2lidar_rotation: c.sensor2lidar_rotation,
            sensor2lidar_translation: c.sensor2lidar_translation,
            distortion: c.distortion,
        });
    }
    Ok(CameraInputs { cameras: out })
}

// ---------------------------------------------------------------------------------------------------------------
// Loading
// ---------------------------------------------------------------------------------------------------------------

/// Reads and validates a scenario file (either schema).
pub fn load_scenario(path: &Path) -> Result<Scenario> {
    let bytes = crate::limits::read_file(path).map_err(|e| FormatError::new("(file)", e.to_string()))?;
    parse_scenario(&bytes)
}

/// Parses and validates scenario JSON (either schema).
pub fn parse_scenario(bytes: &[u8]) -> Result<Scenario> {
    let raw = parse_raw(bytes)?;
    raw.into_scenario()
}

/// Parses JSON into the raw model, with JSON-path field names in errors.
pub fn parse_raw(bytes: &[u8]) -> Result<RawScenario> {
    // Fast path: a good file parses without path tracking (about a third of the load time); only a file that fails
    // is parsed again with `serde_path_to_error`, so its message names the field exactly as before.
    if let Ok(raw) = serde_json::from_slice::<RawScenario>(bytes) {
        return Ok(raw);
    }
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    let raw: RawScenario = serde_path_to_error::deserialize(&mut *de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        let mut field = if path.is_empty() || path == "." { "(file)".to_string() } else { path };
        let message =
            if inner.is_syntax() || inner.is_eof() { format!("malformed JSON: {inner}") } else { inner.to_string() };
        // serde reports a missing key at its parent; name the key itself.
        if let Some(key) = message.strip_prefix("missing field `").and_then(|m| m.split('`').next()) {
            field = if field == "(file)" { key.to_string() } else { format!("{field}.{key}") };
        }
        FormatError::new(field, crate::limits::clip_quoted(&message))
    })?;
    de.end().map_err(|e| FormatError::new("(file)", format!("malformed JSON: {e}")))?;
    Ok(raw)
}

/// Largest magnitude a scene number may have: UTM coordinates stay below 1e7 m, and past about 1e150 the
/// scorer's squared distances overflow to inf and NaN. 1e9 leaves every intermediate far from overflow.
pub const MAX_ABS_VALUE: f64 = 1e9;

fn finite(field: impl FnOnce() -> String, v: f64) -> Result<f64> {
    if !v.is_finite() {
        Err(FormatError::new(field(), format!("must be finite, got {v}")))
    } else if v.abs() > MAX_ABS_VALUE {
        Err(FormatError::new(field(), format!("must be within ±{MAX_ABS_VALUE:e}, got {v:e}")))
    } else {
        Ok(v)
    }
}

/// `field` names the points' field; it is formatted only when a point is bad.
/// The points of `pts`, checked; the list's own allocation becomes the result's (`[f64; 2]` and [`Point`] have one
/// layout, so the standard library collects in place), so a map's point lists are not copied again.
fn points(field: impl Fn() -> String, pts: Vec<[f64; 2]>) -> Result<Vec<Point>> {
    // `!(|v| <= MAX)` is "too large or NaN": [`finite`] names the first bad coordinate.
    if let Some(i) = pts.iter().position(|p| !(p[0].abs() <= MAX_ABS_VALUE && p[1].abs() <= MAX_ABS_VALUE)) {
        let p = pts[i];
        finite(|| format!("{}[{i}][0]", field()), p[0])?;
        finite(|| format!("{}[{i}][1]", field()), p[1])?;
    }
    Ok(pts.into_iter().map(|p| Point::new(p[0], p[1])).collect())
}

/// How much of a polygon's validity [`RawScenario::into_scenario_with`] checks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RingChecks {
    /// Every check ([`Polygon::new`]): a file read for the first time.
    Full,
    /// Every check but the scan for crossing edges ([`Polygon::new_known_simple`]), for a scene that passed
    /// [`RingChecks::Full`] with this same s2sim before (the prepared-scene cache stores only such scenes).
    KnownSimple,
}

/// `field` names the polygon; it is formatted only when the polygon is bad.
fn polygon(field: impl Fn() -> String, pts: Vec<[f64; 2]>, checks: RingChecks) -> Result<Polygon> {
    if pts.is_empty() {
        return Err(FormatError::new(field(), "polygon is empty"));
    }
    if pts.len() > crate::limits::MAX_POLYGON_VERTICES {
        return Err(FormatError::new(
            field(),
            format!(
                "polygon has {} vertices, more than the limit of {}",
                pts.len(),
                crate::limits::MAX_POLYGON_VERTICES
            ),
        ));
    }
    let ring = points(&field, pts)?;
    match checks {
        RingChecks::Full => Polygon::new(ring),
        RingChecks::KnownSimple => Polygon::new_known_simple(ring),
    }
    .map_err(|e| FormatError::new(field(), e.to_string()))
}

fn speed_limit(field: impl FnOnce() -> String, v: Option<f64>) -> Result<Option<f64>> {
    match v {
        None => Ok(None),
        Some(s) if s.is_finite() && s >= 0.0 => Ok(Some(s)),
        Some(s) => Err(FormatError::new(field(), format!("speed limit must be finite and ≥ 0, got {s}"))),
    }
}

fn trajectory(field: &str, interval_length: f64, poses: &[[f64; 3]], float32: bool) -> Result<Trajectory> {
    let interval = finite(|| format!("{field}.interval_length"), interval_length)?;
    if !(interval > 0.0) {
        return Err(FormatError::new(format!("{field}.interval_length"), format!("must be > 0, got {interval}")));
    }
    let horizon = interval * poses.len() as f64;
    if poses.is_empty() || (horizon - TRAJECTORY_HORIZON_S).abs() > 1e-9 {
        return Err(FormatError::new(
            format!("{field}.poses"),
            format!(
                "{} poses at {interval} s span {horizon} s; a trajectory must span {TRAJECTORY_HORIZON_S} s (8 poses at 0.5 s)",
                poses.len()
            ),
        ));
    }
    let mut out = Vec::with_capacity(poses.len());
    for (i, p) in poses.iter().enumerate() {
        for (k, v) in p.iter().enumerate() {
            finite(|| format!("{field}.poses[{i}][{k}]"), *v)?;
        }
        let q = if float32 { p.map(|v| v as f32 as f64) } else { *p };
        out.push(Pose2::new(q[0], q[1], q[2]));
    }
    Ok(Trajectory { interval_length_s: interval, poses: out })
}

/// `field` names the box; it is formatted only when the box is bad.
fn check_box(field: impl Fn() -> String, b: &AgentBox) -> Result<()> {
    let vals = [
        ("x", b.x),
        ("y", b.y),
        ("heading", b.heading),
        ("length", b.length),
        ("width", b.width),
        ("height", b.height),
        ("vx", b.vx),
        ("vy", b.vy),
    ];
    for (name, v) in vals {
        finite(|| format!("{}.{name}", field()), v)?;
    }
    for (name, v) in [("length", b.length), ("width", b.width)] {
        if !(v > 0.0) {
            return Err(FormatError::new(format!("{}.{name}", field()), format!("must be > 0, got {v}")));
        }
    }
    if b.id.is_empty() {
        return Err(FormatError::new(format!("{}.id", field()), "track id is empty"));
    }
    short_str(|| format!("{}.id", field()), &b.id)?;
    Ok(())
}

/// Ids, tokens and names are at most [`crate::limits::MAX_STRING_BYTES`] long.
fn short_str(field: impl FnOnce() -> String, s: &str) -> Result<()> {
    let max = crate::limits::MAX_STRING_BYTES;
    if s.len() > max {
        return Err(FormatError::new(field(), format!("is {} bytes long, more than the limit of {max}", s.len())));
    }
    Ok(())
}

impl RawAgents {
    fn validate(self, native: bool) -> Result<AgentFrames> {
        let n = self.frames.len();
        let mut frames = Vec::with_capacity(n);
        let mut times = Vec::with_capacity(n);
        for (i, f) in self.frames.into_iter().enumerate() {
            match f {
                RawFrame::Timed(t) => {
                    finite(|| format!("agents.frames[{i}].time_s"), t.time_s)?;
                    times.push(Some(t.time_s));
                    frames.push(t.boxes);
                }
                RawFrame::Plain(b) => {
                    if native {
                        return Err(FormatError::new(
                            format!("agents.frames[{i}]"),
                            "native frames are objects {\"time_s\", \"boxes\"}",
                        ));
                    }
                    times.push(None);
                    frames.push(b);
                }
            }
        }
        let dt = match (self.dt, native) {
            (Some(dt), _) => finite(|| "agents.dt".into(), dt)?,
            (None, true) => {
                let t1 = times.get(1).copied().flatten();
                t1.ok_or_else(|| FormatError::new("agents.frames", "need 11 frames at 0.5 s or 51 at 0.1 s"))?
            }
            (None, false) => return Err(FormatError::new("agents.dt", "missing field `dt`")),
        };
        let expected = if (dt - 0.1).abs() < 1e-9 {
            51
        } else if (dt - 0.5).abs() < 1e-9 {
            11
        } else {
            return Err(FormatError::new("agents.dt", format!("must be 0.1 or 0.5 s, got {dt}")));
        };
        let dt = if expected == 51 { 0.1 } else { 0.5 };
        // Times: strictly increasing first (the clearer message for unsorted or duplicated frames), then on the grid.
        let mut prev: Option<f64> = None;
        for (i, t) in times.iter().enumerate() {
            if let Some(t) = t {
                if let Some(p) = prev {
                    if *t == p {
                        return Err(FormatError::new(
                            format!("agents.frames[{i}].time_s"),
                            format!("duplicated time {t} s"),
                        ));
                    }
                    if *t < p {
                        return Err(FormatError::new(
                            format!("agents.frames[{i}].time_s"),
                            format!("times not increasing: {t} s after {p} s"),
                        ));
                    }
                }
                prev = Some(*t);
            }
        }
        for (i, t) in times.iter().enumerate() {
            if let Some(t) = t {
                let want = i as f64 * dt;
                if (t - want).abs() > 1e-6 {
                    return Err(FormatError::new(
                        format!("agents.frames[{i}].time_s"),
                        format!("expected {want:.1} s (frames every {dt} s from 0)"),
                    ));
                }
            }
        }
        if frames.len() != expected {
            return Err(FormatError::new(
                "agents.frames",
                format!("{} frames at {dt} s; need exactly {expected} (t = 0 … 5 s)", frames.len()),
            ));
        }
        // The last frame whose ids were found unique: a frame listing the same ids in the same order (the usual
        // case) is unique too, without the sort.
        let mut unique_ids: Option<&[AgentBox]> = None;
        for (i, frame) in frames.iter().enumerate() {
            if frame.len() > crate::limits::MAX_AGENTS_PER_FRAME {
                return Err(FormatError::new(
                    format!("agents.frames[{i}]"),
                    format!(
                        "{} boxes in one frame, more than the limit of {}",
                        frame.len(),
                        crate::limits::MAX_AGENTS_PER_FRAME
                    ),
                ));
            }
            let field = |j: usize| {
                if native {
                    format!("agents.frames[{i}].boxes[{j}]")
                } else {
                    format!("agents.frames[{i}][{j}]")
                }
            };
            // Ids unique in the frame: sorted, a repeat sits next to its twin; only then is the first repeat in
            // frame order looked for. Errors come in frame order as one pass would give them: box j's values, then
            // whether box j repeats an earlier id.
            let same_ids = unique_ids.is_some_and(|u| {
                u.len() == frame.len() && u.iter().zip(frame).all(|(a, b)| crate::same_id::same_id(&a.id, &b.id))
            });
            let first_repeat = if same_ids {
                None
            } else {
                let mut ids: Vec<&str> = frame.iter().map(|b| &*b.id).collect();
                ids.sort_unstable();
                if ids.windows(2).any(|w| w[0] == w[1]) {
                    let mut seen = foldhash::HashSet::default();
                    frame.iter().position(|b| !seen.insert(&*b.id))
                } else {
                    None
                }
            };
            if first_repeat.is_none() {
                unique_ids = Some(frame);
            }
            for (j, b) in frame.iter().enumerate() {
                check_box(|| field(j), b)?;
                if first_repeat == Some(j) {
                    return Err(FormatError::new(
                        format!("{}.id", field(j)),
                        format!("track `{}` appears twice in one frame", b.id),
                    ));
                }
            }
        }
        Ok(AgentFrames { dt_s: dt, frames })
    }
}

enum MapForm {
    Full(RawFullMap),
    Simple(RawSimpleMap),
}

/// The full form's fields.
pub struct RawFullMap {
    pub roadblocks: Vec<RawRoadblock>,
    pub intersections: Vec<RawArea>,
    pub carparks: Vec<RawArea>,
    pub route_roadblock_ids: Vec<String>,
}

/// The simple form's fields.
pub struct RawSimpleMap {
    pub drivable_areas: Vec<RawTypedArea>,
    pub route_centerline: Vec<[f64; 2]>,
    pub speed_limit_mps: Option<f64>,
}

fn map_form(raw: RawMap) -> Result<MapForm> {
    let full = raw.roadblocks.is_some() || raw.route_roadblock_ids.is_some();
    let simple = raw.drivable_areas.is_some() || raw.route_centerline.is_some();
    match (full, simple) {
        (true, true) => {
            Err(FormatError::new("map", "mixes the full form (roadblocks) and the simple form (drivable_areas)"))
        }
        (true, false) => {
            if raw.speed_limit_mps.is_some() {
                return Err(FormatError::new("map.speed_limit_mps", "only the simple form has a map-wide speed limit"));
            }
            Ok(MapForm::Full(RawFullMap {
                roadblocks: raw
                    .roadblocks
                    .ok_or_else(|| FormatError::new("map.roadblocks", "missing field `roadblocks`"))?,
                intersections: raw.intersections.unwrap_or_default(),
                carparks: raw.carparks.unwrap_or_default(),
                route_roadblock_ids: raw.route_roadblock_ids.ok_or_else(|| {
                    FormatError::new("map.route_roadblock_ids", "missing field `route_roadblock_ids`")
                })?,
            }))
        }
        (false, true) => {
            if raw.intersections.is_some() || raw.carparks.is_some() {
                return Err(FormatError::new(
                    "map",
                    "the simple form lists intersections and car parks in `drivable_areas`",
                ));
            }
            Ok(MapForm::Simple(RawSimpleMap {
                drivable_areas: raw
                    .drivable_areas
                    .ok_or_else(|| FormatError::new("map.drivable_areas", "missing field `drivable_areas`"))?,
                route_centerline: raw
                    .route_centerline
                    .ok_or_else(|| FormatError::new("map.route_centerline", "missing field `route_centerline`"))?,
                speed_limit_mps: raw.speed_limit_mps,
            }))
        }
        (false, false) => {
            Err(FormatError::new("map", "missing field `roadblocks` (full form) or `drivable_areas` (simple form)"))
        }
    }
}

fn build_map(raw: RawMap, checks: RingChecks) -> Result<Map> {
    let map_err = |e: crate::map::MapError| {
        let s = e.to_string();
        match s.split_once(": ") {
            Some((f, m)) => FormatError::new(f, m),
            None => FormatError::new("map", s),
        }
    };
    match map_form(raw)? {
        MapForm::Full(m) => {
            let mut roadblocks = Vec::with_capacity(m.roadblocks.len());
            for (ri, rb) in m.roadblocks.into_iter().enumerate() {
                // Field names are formatted only for an error.
                let f = || format!("map.roadblocks[{ri}]");
                let mut lanes = Vec::with_capacity(rb.lanes.len());
                short_str(|| format!("{}.id", f()), &rb.id)?;
                for (li, l) in rb.lanes.into_iter().enumerate() {
                    let lf = || format!("{}.lanes[{li}]", f());
                    short_str(|| format!("{}.id", lf()), &l.id)?;
                    lanes.push(LaneInput {
                        polygon: polygon(|| format!("{}.polygon", lf()), l.polygon, checks)?,
                        centerline: points(|| format!("{}.centerline", lf()), l.centerline)?,
                        speed_limit_mps: speed_limit(|| format!("{}.speed_limit_mps", lf()), l.speed_limit_mps)?,
                        outgoing: l.outgoing,
                        id: l.id,
                    });
                }
                roadblocks.push(RoadblockInput {
                    polygon: polygon(|| format!("{}.polygon", f()), rb.polygon, checks)?,
                    id: rb.id,
                    connector: rb.connector,
                    lanes,
                });
            }
            let areas = |name: &str, v: Vec<RawArea>| -> Result<Vec<Area>> {
                v.into_iter()
                    .enumerate()
                    .map(|(i, a)| {
                        let field = || format!("map.{name}[{i}].polygon");
                        Ok(Area { polygon: polygon(field, a.polygon, checks)?, id: a.id })
                    })
                    .collect()
            };
            let intersections = areas("intersections", m.intersections)?;
            let carparks = areas("carparks", m.carparks)?;
            let map = Map::build(roadblocks, intersections, carparks, m.route_roadblock_ids).map_err(map_err)?;
            if let Some(i) = map.first_unknown_route_id() {
                let id = &map.route_roadblock_ids[i];
                return Err(FormatError::new(
                    format!("map.route_roadblock_ids[{i}]"),
                    format!("unknown roadblock `{id}`"),
                ));
            }
            Ok(map)
        }
        MapForm::Simple(m) => {
            let mut road: Option<Polygon> = None;
            let mut intersections = Vec::new();
            let mut carparks = Vec::new();
            for (i, a) in m.drivable_areas.into_iter().enumerate() {
                let p = polygon(|| format!("map.drivable_areas[{i}].polygon"), a.polygon, checks)?;
                match a.kind {
                    RawAreaType::Roadblock => {
                        if road.is_some() {
                            return Err(FormatError::new(
                                format!("map.drivable_areas[{i}].type"),
                                "the simple map form holds exactly one `roadblock` area",
                            ));
                        }
                        road = Some(p);
                    }
                    RawAreaType::Intersection => intersections.push(Area { id: a.id, polygon: p }),
                    RawAreaType::Carpark => carparks.push(Area { id: a.id, polygon: p }),
                }
            }
            let road = road.ok_or_else(|| FormatError::new("map.drivable_areas", "no area of type `roadblock`"))?;
            let lane = LaneInput {
                id: "route_lane".into(),
                polygon: road.clone(),
                centerline: points(|| "map.route_centerline".into(), m.route_centerline)?,
                speed_limit_mps: speed_limit(|| "map.speed_limit_mps".into(), m.speed_limit_mps)?,
                outgoing: Vec::new(),
            };
            let rb = RoadblockInput { id: "route_rb".into(), connector: false, polygon: road, lanes: vec![lane] };
            Map::build(vec![rb], intersections, carparks, vec!["route_rb".into()]).map_err(map_err)
        }
    }
}

fn history(field: &str, h: &[[f64; 3]]) -> Result<Vec<Pose2>> {
    h.iter()
        .enumerate()
        .map(|(i, p)| {
            for (k, v) in p.iter().enumerate() {
                finite(|| format!("{field}[{i}][{k}]"), *v)?;
            }
            Ok(Pose2::new(p[0], p[1], p[2]))
        })
        .collect()
}

impl RawScenario {
    /// Drops what [`RawScenario::into_scenario`] never reads (`category`, `description`, `seed`, `source` but its
    /// ego history), so that a stored copy (the prepared-scene cache) holds only what makes the scene.
    pub fn drop_ignored(&mut self) {
        self.category = None;
        self.description = None;
        self.seed = None;
        if let Some(src) = &mut self.source {
            src.other.clear();
        }
    }

    /// Validates the raw file into a [`Scenario`].
    pub fn into_scenario(self) -> Result<Scenario> {
        self.into_scenario_with(RingChecks::Full)
    }

    /// [`RawScenario::into_scenario`] with a choice of polygon checks (every other value is checked either way).
    pub fn into_scenario_with(self, checks: RingChecks) -> Result<Scenario> {
        let native = match self.schema.as_str() {
            NATIVE_SCHEMA => true,
            ORACLE_SCHEMA => false,
            other => {
                return Err(FormatError::new(
                    "schema",
                    format!("unknown schema `{other}` (expected `{NATIVE_SCHEMA}` or `{ORACLE_SCHEMA}`)"),
                ))
            }
        };
        let token = if native {
            self.token.ok_or_else(|| FormatError::new("token", "missing field `token`"))?
        } else {
            self.name.ok_or_else(|| FormatError::new("name", "missing field `name`"))?
        };
        if token.is_empty() {
            return Err(FormatError::new(if native { "token" } else { "name" }, "is empty"));
        }
        short_str(|| (if native { "token" } else { "name" }).into(), &token)?;
        let e = &self.ego;
        for (name, v) in
            [("x", e.x), ("y", e.y), ("heading", e.heading), ("vx", e.vx), ("vy", e.vy), ("ax", e.ax), ("ay", e.ay)]
        {
            finite(|| format!("ego.{name}"), v)?;
        }
        let ego = EgoState {
            rear_axle: Pose2::new(e.x, e.y, e.heading),
            vx_mps: e.vx,
            vy_mps: e.vy,
            ax_mps2: e.ax,
            ay_mps2: e.ay,
            time_us: e.time_us.unwrap_or(0),
        };
        let vehicle = self.vehicle.unwrap_or_default();
        vehicle.validate().map_err(|m| FormatError::new("vehicle", m.to_string()))?;
        let map = build_map(self.map, checks)?;
        let agents = self.agents.validate(native)?;

        let mut candidates = Vec::new();
        if native {
            if self.trajectory.is_some() {
                return Err(FormatError::new("trajectory", "the native format names its trajectories in `candidates`"));
            }
            let mut names = foldhash::HashSet::default();
            for (i, c) in self.candidates.unwrap_or_default().into_iter().enumerate() {
                let f = format!("candidates[{i}]");
                let name =
                    c.name.clone().ok_or_else(|| FormatError::new(format!("{f}.name"), "missing field `name`"))?;
                short_str(|| format!("{f}.name"), &name)?;
                if name.is_empty() || !names.insert(name.clone()) {
                    return Err(FormatError::new(
                        format!("{f}.name"),
                        format!("candidate name `{name}` is empty or repeated"),
                    ));
                }
                candidates
                    .push(Candidate { name, trajectory: trajectory(&f, c.interval_length, &c.poses, c.float32)? });
            }
        } else {
            if self.candidates.is_some() {
                return Err(FormatError::new("candidates", "oracle files carry one `trajectory`"));
            }
            let t = self.trajectory.ok_or_else(|| FormatError::new("trajectory", "missing field `trajectory`"))?;
            candidates.push(Candidate {
                name: ORACLE_CANDIDATE_NAME.into(),
                trajectory: trajectory("trajectory", t.interval_length, &t.poses, t.float32)?,
            });
        }
        let reference = match self.reference {
            RawReference::PdmClosed {} => Reference::PdmClosed,
            RawReference::Progress { raw_progress_m } => {
                let x = finite(|| "reference.raw_progress_m".into(), raw_progress_m)?;
                if x < 0.0 {
                    return Err(FormatError::new("reference.raw_progress_m", format!("must be ≥ 0, got {x}")));
                }
                Reference::Progress { raw_progress_m: x }
            }
            RawReference::Poses { interval_length, poses } => {
                Reference::Poses(trajectory("reference", interval_length, &poses, false)?)
            }
        };
        let ego_history =
            match (&self.ego_history_xyh_2hz, self.source.as_ref().and_then(|s| s.ego_history_xyh_2hz.as_ref())) {
                (Some(h), _) => history("ego_history_xyh_2hz", h)?,
                (None, Some(h)) => history("source.ego_history_xyh_2hz", h)?,
                (None, None) => Vec::new(),
            };
        let cameras = match self.cameras {
            None => None,
            Some(raw) => Some(cameras(raw)?),
        };
        Ok(Scenario {
            cameras,
            token,
            log_id: self.log_id,
            ego,
            vehicle,
            vehicle_scope: self.vehicle_scope.unwrap_or_default(),
            ego_history,
            map,
            traffic_lights: self.traffic_lights,
            agents,
            driving_command: self.driving_command,
            candidates,
            reference,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"{"schema": "navsim-v1.1-oracle/1", "name": "t",
      "ego": {"x": 0, "y": 0, "heading": 0, "vx": 1, "vy": 0, "ax": 0, "ay": 0},
      "map": {"drivable_areas": [{"id": "road", "type": "roadblock", "polygon": [[-50,-5],[100,-5],[100,5],[-50,5]]}],
              "route_centerline": [[-50,0],[100,0]], "speed_limit_mps": 10},
      "agents": {"dt": 0.5, "frames": [[],[],[],[],[],[],[],[],[],[],[]]},
      "trajectory": {"interval_length": 0.5, "poses": [[0.5,0,0],[1,0,0],[1.5,0,0],[2,0,0],[2.5,0,0],[3,0,0],[3.5,0,0],[4,0,0]]},
      "reference": {"mode": "progress", "raw_progress_m": 4.0}}"#;

    #[test]
    fn minimal_oracle_file_parses() {
        let s = parse_scenario(MINIMAL.as_bytes()).expect("valid");
        assert_eq!(s.token, "t");
        assert_eq!(s.candidates[0].name, "candidate");
        assert_eq!(s.agents.frames.len(), 11);
    }

    #[test]
    fn errors_name_the_field() {
        let bad = MINIMAL.replace("\"vx\": 1", "\"vx\": \"fast\"");
        let e = parse_scenario(bad.as_bytes()).unwrap_err();
        assert_eq!(e.field, "ego.vx");
        let bad = MINIMAL.replace("[4,0,0]]", "]").replace("[3.5,0,0],", "[3.5,0,0]");
        let e = parse_scenario(bad.as_bytes()).unwrap_err();
        assert_eq!(e.field, "trajectory.poses", "{e}");
        let bad = MINIMAL.replace("\"vx\": 1, ", "");
        assert_eq!(parse_scenario(bad.as_bytes()).unwrap_err().field, "ego.vx");
        let bad = format!("{MINIMAL} }}");
        assert_eq!(parse_scenario(bad.as_bytes()).unwrap_err().field, "(file)");
        let bad = MINIMAL.replace("\"dt\": 0.5", "\"dt\": 0.25");
        assert_eq!(parse_scenario(bad.as_bytes()).unwrap_err().field, "agents.dt");
    }

    /// Every object of a scene rejects keys it does not know (a `vX` instead of `vx` would otherwise score with a
    /// zero velocity), naming the key's object.
    #[test]
    fn unknown_keys_are_rejected_everywhere() {
        let one_box = r#"{"id": "a", "type": "vehicle", "x": 10, "y": 0, "heading": 0, "length": 4, "width": 2, "height": 1.5, "vx": 1, "vy": 0}"#;
        let with_box = |b: &str| MINIMAL.replace("\"frames\": [[],", &format!("\"frames\": [[{b}],"));
        assert!(parse_scenario(with_box(one_box).as_bytes()).is_ok());
        let cases = [
            (with_box(&one_box.replace("\"vx\"", "\"vX\"").replace("\"vy\"", "\"vY\"")), "agents.frames[0][0]"),
            (with_box(&one_box.replace("\"vy\": 0", "\"vy\": 0, \"colour\": \"red\"")), "agents.frames[0][0]"),
            (MINIMAL.replace("\"raw_progress_m\": 4.0", "\"raw_progress_m\": 4.0, \"extra\": 1"), "reference"),
            (MINIMAL.replace("{\"mode\": \"progress\", \"raw_progress_m\": 4.0}", "{\"mode\": \"pdm_closed\", \"raw_progress_m\": 4.0}"), "reference"),
            (MINIMAL.replace("\"reference\":", "\"traffic_lights\": [{\"lane_connector_id\": \"c\", \"red\": true, \"x\": 1}], \"reference\":"), "traffic_lights[0]"),
            (
                MINIMAL.replace(
                    "\"reference\":",
                    "\"vehicle\": {\"width\": 2, \"front_length\": 4, \"rear_length\": 1, \"wheel_base\": 3, \"cog_position_from_rear_axle\": 1.5, \"height\": 1.7, \"mass\": 2000}, \"reference\":",
                ),
                "vehicle",
            ),
        ];
        for (text, field) in cases {
            let e = parse_scenario(text.as_bytes()).expect_err(&text);
            assert!(e.field.starts_with(field) && e.message.contains("unknown field"), "{field}: {e}");
        }
        let pdm = MINIMAL.replace("{\"mode\": \"progress\", \"raw_progress_m\": 4.0}", "{\"mode\": \"pdm_closed\"}");
        assert!(matches!(parse_scenario(pdm.as_bytes()).unwrap().reference, Reference::PdmClosed));
    }

    /// Finite but absurd numbers (1e300 m) are rejected before they can overflow the scorer's arithmetic.
    #[test]
    fn absurd_magnitudes_are_rejected() {
        let bad = MINIMAL.replace("[[-50,0],[100,0]]", "[[-50,0],[1e300,0]]");
        let e = parse_scenario(bad.as_bytes()).unwrap_err();
        assert_eq!(e.field, "map.route_centerline[1][0]", "{e}");
        let ok = MINIMAL.replace("[[-50,0],[100,0]]", "[[-50,0],[9.9e8,0]]");
        assert!(parse_scenario(ok.as_bytes()).is_ok());
    }

    #[test]
    fn cameras_parse_and_errors_name_the_field() {
        let cam = |name: &str, k00: f64| {
            format!(
                r#"{{"name": "{name}", "image": "{name}.png", "intrinsics": [[{k00}, 0, 960], [0, 1545, 560], [0, 0, 1]],
                   "sensor2lidar_rotation": [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], "sensor2lidar_translation": [1.6, 0, 1.5]}}"#
            )
        };
        let with = |cams: &str| MINIMAL.replace(r#""reference":"#, &format!(r#""cameras": [{cams}], "reference":"#));
        let s =
            parse_scenario(with(&format!("{}, {}", cam("cam_f0", 1545.0), cam("cam_l0", 1545.0))).as_bytes()).unwrap();
        let c = s.cameras.unwrap();
        assert_eq!(c.cameras.len(), 2);
        assert_eq!((c.cameras[1].name.as_str(), c.cameras[1].image.as_str()), ("cam_l0", "cam_l0.png"));
        assert!(!c.is_loaded(), "images are read by the CLI's loader");
        assert!(parse_scenario(MINIMAL.as_bytes()).unwrap().cameras.is_none());
        let e = parse_scenario(with(&format!("{}, {}", cam("cam_f0", 1545.0), cam("cam_f0", 1545.0))).as_bytes())
            .unwrap_err();
        assert_eq!(e.field, "cameras[1].name");
        let e = parse_scenario(with(&cam("cam_f0", -3.0)).as_bytes()).unwrap_err();
        assert_eq!(e.field, "cameras[0].intrinsics");
        let e = parse_scenario(with(&cam("cam_f0", 1545.0).replace("\"image\": \"cam_f0.png\", ", "")).as_bytes())
            .unwrap_err();
        assert!(e.field.starts_with("cameras[0]"), "{e}");
    }

    /// `KnownSimple` leaves out the crossing scan only: a bow-tie road passes it (the cache stores only rings that
    /// passed `Full`), while every other check of a polygon and of the rest of the scene still applies.
    #[test]
    fn known_simple_rings_skip_the_crossing_scan_only() {
        let bowtie = MINIMAL.replace("[[-50,-5],[100,-5],[100,5],[-50,5]]", "[[-50,-5],[100,9],[100,-5],[-50,5]]");
        let raw = || parse_raw(bowtie.as_bytes()).unwrap();
        let e = raw().into_scenario_with(RingChecks::Full).unwrap_err();
        assert_eq!(e.field, "map.drivable_areas[0].polygon");
        assert!(e.message.contains("cross"), "{e}");
        assert!(raw().into_scenario_with(RingChecks::KnownSimple).is_ok());
        let flat = MINIMAL.replace("[[-50,-5],[100,-5],[100,5],[-50,5]]", "[[-50,0],[100,0],[0,0]]");
        let e = parse_raw(flat.as_bytes()).unwrap().into_scenario_with(RingChecks::KnownSimple).unwrap_err();
        assert!(e.message.contains("zero area"), "{e}");
        let bad_vx = MINIMAL.replace("\"vx\": 1", "\"vx\": 1e300");
        let e = parse_raw(bad_vx.as_bytes()).unwrap().into_scenario_with(RingChecks::KnownSimple).unwrap_err();
        assert_eq!(e.field, "ego.vx");
        let good = parse_raw(MINIMAL.as_bytes()).unwrap();
        let a = good.clone().into_scenario_with(RingChecks::KnownSimple).unwrap();
        let b = good.into_scenario().unwrap();
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
    }

    #[test]
    fn dropping_ignored_fields_changes_no_scene() {
        let rich = MINIMAL.replacen(
            "\"name\": \"t\",",
            "\"name\": \"t\", \"category\": \"c\", \"description\": \"d\", \"seed\": [1],
             \"source\": {\"ego_history_xyh_2hz\": [[-1, 0, 0], [0, 0, 0]], \"log\": \"x\"},",
            1,
        );
        let mut raw = parse_raw(rich.as_bytes()).unwrap();
        let full = raw.clone().into_scenario().unwrap();
        raw.drop_ignored();
        assert!(raw.category.is_none() && raw.description.is_none() && raw.seed.is_none());
        assert!(raw.source.as_ref().unwrap().other.is_empty());
        let dropped = raw.into_scenario().unwrap();
        assert_eq!(dropped.ego_history.len(), 2);
        assert_eq!(format!("{dropped:?}"), format!("{full:?}"));
    }

    /// A repeated track id in a frame names its second box; errors come in frame order (a bad value before the
    /// repeat is named first, one after it is not).
    #[test]
    fn a_repeated_track_id_names_the_repeat_in_frame_order() {
        let b = |id: &str, vx: &str| {
            format!(
                r#"{{"id": "{id}", "type": "vehicle", "x": 10, "y": 0, "heading": 0, "length": 4, "width": 2, "height": 1.5, "vx": {vx}}}"#
            )
        };
        let with = |frame: Vec<String>| MINIMAL.replacen("[[],", &format!("[[{}],", frame.join(",")), 1);
        let e = parse_scenario(with(vec![b("a", "1"), b("b", "1"), b("a", "1"), b("b", "1")]).as_bytes()).unwrap_err();
        assert_eq!(
            (e.field.as_str(), e.message.as_str()),
            ("agents.frames[0][2].id", "track `a` appears twice in one frame")
        );
        let e = parse_scenario(with(vec![b("a", "1"), b("c", "1e300"), b("a", "1")]).as_bytes()).unwrap_err();
        assert_eq!(e.field, "agents.frames[0][1].vx");
        let e = parse_scenario(with(vec![b("a", "1"), b("a", "1"), b("c", "1e300")]).as_bytes()).unwrap_err();
        assert_eq!(e.field, "agents.frames[0][1].id");
        let ok = with((0..40).map(|k| b(&format!("t{k}"), "1")).collect());
        assert_eq!(parse_scenario(ok.as_bytes()).unwrap().agents.frames[0].len(), 40);
        // A later frame is checked on its own, whether or not it lists an earlier frame's ids.
        let two = |f0: &[&str], f1: &[&str]| {
            let frame = |ids: &[&str]| ids.iter().map(|id| b(id, "1")).collect::<Vec<_>>().join(",");
            MINIMAL.replacen("[[],[],", &format!("[[{}],[{}],", frame(f0), frame(f1)), 1)
        };
        for f1 in [&["a", "b"][..], &["b", "a"], &["a"], &["a", "b", "c"]] {
            assert!(parse_scenario(two(&["a", "b"], f1).as_bytes()).is_ok(), "{f1:?}");
        }
        for (f1, j) in [(&["a", "a"][..], 1), (&["b", "b"], 1), (&["a", "b", "a"], 2)] {
            let e = parse_scenario(two(&["a", "b"], f1).as_bytes()).unwrap_err();
            assert_eq!(e.field, format!("agents.frames[1][{j}].id"), "{f1:?}");
        }
    }
}

//! NAVSIM's OpenScene logs → native training scenes with cameras (`s2sim convert openscene`).
//!
//! # Scheme
//!
//! A log (`navsim_logs/<split>/<log>.pkl`) is a pickled list of frame dicts at 2 Hz, read with the reader that
//! never runs anything ([`crate::navsim::pickle`]). Scenes are cut as navsim's `SceneLoader` cuts them
//! (`navsim/common/dataloader.py`): windows of 4 history + 10 future frames every `frame_interval` frames, a window
//! dropped when its current frame (index 3) has no `roadblock_ids`; the token is the current frame's. Per scene:
//! * the ego: global pose from `ego2global_translation` and the yaw of the quaternion `ego2global_rotation`
//!   (w, x, y, z: pyquaternion's `yaw_pitch_roll[0]`), velocity and acceleration from `ego_dynamic_state`
//!   (body frame); the history is frames 0–3, the `expert` candidate frames 4–11 relative to frame 3 (8 poses at
//!   0.5 s), the driving command frame 3's one-hot (left, straight, right, unknown);
//! * agents: `anns` of frames 3–13 (11 frames at 2 Hz): each box `(x, y, z, l, w, h, heading)` in its frame's ego
//!   frame is turned into the world with that frame's ego pose, its velocity (`gt_velocity_3d[:2]`) rotated by the
//!   ego heading, names mapped to nuPlan's types (vehicle, pedestrian, bicycle move; traffic_cone, barrier,
//!   czone_sign, generic_object are static) — navsim's `navsim_scenario_utils` arithmetic;
//! * cameras: `cam_l0`, `cam_f0`, `cam_r0` of frame 3 (`cams[CAM_*]`: `data_path` under `sensor_blobs/`,
//!   `cam_intrinsic`, `sensor2lidar_rotation`, `sensor2lidar_translation`, `distortion`); the image paths are
//!   written absolute, and a missing image is an error for that scene.
//!
//! What a log does not hold is made up, and says so in the scene's description: OpenScene logs carry no map (navsim
//! reads nuPlan's map files by `map_location`), so the map is a 10 m wide corridor along the ego's recorded path
//! (frames 0–13, continued 30 m ahead) with that path as the route. The scenes are for training (`s2sim train`
//! reads the expert, the ego state and the cameras); their drivable-area and progress numbers are not navsim's.
//!
//! Numbers may be Python floats or ints, lists or numpy arrays (float64/32, int64/32); names a list of str or a
//! numpy unicode array.

use std::path::{Path, PathBuf};

use sim::format::{
    RawAgents, RawAreaType, RawCamera, RawEgo, RawFrame, RawMap, RawReference, RawScenario, RawTimedFrame,
    RawTypedArea, NATIVE_SCHEMA,
};
use sim::scenario::{AgentBox, AgentKind, DrivingCommand};

use crate::navsim::pickle::{self, Value};
use crate::navsim::tree::{dict_get, int, items, ndarray, number, string, unicode_array};
use crate::realmap::{
    expert_candidates, finish_scene, relative_pose, ConvertError, ConvertedLog, ConvertedScene, DroppedWindow,
};

/// History frames of a navsim scene (the current one included).
pub const HISTORY_FRAMES: usize = 4;
/// Future frames of a navsim scene.
pub const FUTURE_FRAMES: usize = 10;
/// The cameras a converted scene carries (S²Planner's three front views).
pub const CAMERAS: [&str; 3] = ["cam_l0", "cam_f0", "cam_r0"];
/// Half the width of the stand-in corridor map, m.
pub const CORRIDOR_HALF_WIDTH_M: f64 = 5.0;

/// Settings of [`convert_log`].
#[derive(Clone, Debug)]
pub struct OpenSceneOptions {
    /// The `sensor_blobs/<split>` folder that frames' `data_path`s are relative to.
    pub sensor_blobs: PathBuf,
    /// Frames between scene starts (navtrain and navtest: 1; `all_scenes`: 14).
    pub frame_interval: usize,
}

/// One frame as this converter uses it.
struct Frame {
    token: String,
    timestamp_us: i64,
    has_route: bool,
    /// World rear-axle pose (x, y, heading).
    pose: [f64; 3],
    dynamic: [f64; 4],
    command: Option<DrivingCommand>,
    boxes: Vec<Ann>,
    log_name: String,
    map_location: String,
    cams: Value,
}

struct Ann {
    track: String,
    kind: AgentKind,
    /// (x, y, z, length, width, height, heading) in the frame's ego frame.
    b: [f64; 7],
    v: [f64; 2],
}

fn field(frame: &Value, path: &str, key: &str) -> Result<Value, String> {
    dict_get(frame, key).ok_or_else(|| format!("{path}.{key}: missing"))
}

/// A flat list of numbers: a numpy array or a (nested) list/tuple of numbers.
fn floats(v: &Value, path: &str) -> Result<Vec<f64>, String> {
    if let Value::Object(_) = v {
        let a = ndarray(v, path)?;
        if let Some(bad) = a.data.iter().find(|x| !x.is_finite()) {
            return Err(format!("{path}: must be finite, found {bad}"));
        }
        return Ok(a.data);
    }
    let mut out = Vec::new();
    for (i, x) in items(v, path)?.iter().enumerate() {
        match x {
            Value::List(_) | Value::Tuple(_) => out.extend(floats(x, &format!("{path}[{i}]"))?),
            _ => out.push(number(x, &format!("{path}[{i}]"))?),
        }
    }
    Ok(out)
}

fn fixed<const N: usize>(v: &Value, path: &str) -> Result<[f64; N], String> {
    let f = floats(v, path)?;
    f.as_slice().try_into().map_err(|_| format!("{path}: expected {N} numbers, found {}", f.len()))
}

/// A list of str, or a numpy unicode array ([`unicode_array`]).
fn strings(v: &Value, path: &str) -> Result<Vec<String>, String> {
    if matches!(v, Value::Object(_)) {
        return unicode_array(v, path);
    }
    items(v, path)?.iter().enumerate().map(|(i, s)| Ok(string(s, &format!("{path}[{i}]"))?.to_string())).collect()
}

/// pyquaternion's `yaw_pitch_roll[0]` of (w, x, y, z).
fn yaw(q: [f64; 4]) -> f64 {
    let [w, x, y, z] = q;
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

fn kind_of(name: &str) -> Option<AgentKind> {
    Some(match name {
        "vehicle" => AgentKind::Vehicle,
        "pedestrian" => AgentKind::Pedestrian,
        "bicycle" => AgentKind::Bicycle,
        "traffic_cone" => AgentKind::TrafficCone,
        "barrier" => AgentKind::Barrier,
        "czone_sign" => AgentKind::CzoneSign,
        "generic_object" => AgentKind::GenericObject,
        _ => return None,
    })
}

fn read_frame(v: &Value, path: &str) -> Result<Frame, String> {
    if !matches!(v, Value::Dict(_)) {
        return Err(format!("{path}: expected a frame dict, found {}", v.kind()));
    }
    let text = |key: &str| -> Result<String, String> {
        Ok(string(&field(v, path, key)?, &format!("{path}.{key}"))?.to_string())
    };
    let t = fixed::<3>(&field(v, path, "ego2global_translation")?, &format!("{path}.ego2global_translation"))?;
    let q = fixed::<4>(&field(v, path, "ego2global_rotation")?, &format!("{path}.ego2global_rotation"))?;
    let dynamic = fixed::<4>(&field(v, path, "ego_dynamic_state")?, &format!("{path}.ego_dynamic_state"))?;
    let roadblocks = field(v, path, "roadblock_ids")?;
    let has_route = !items(&roadblocks, &format!("{path}.roadblock_ids"))?.is_empty();
    let command = match dict_get(v, "driving_command") {
        None | Some(Value::None) => None,
        Some(c) => {
            let c = floats(&c, &format!("{path}.driving_command"))?;
            let hot: Vec<usize> = (0..c.len()).filter(|&i| c[i] > 0.5).collect();
            match (c.len(), hot.as_slice()) {
                (4, [0]) => Some(DrivingCommand::Left),
                (4, [1]) => Some(DrivingCommand::Straight),
                (4, [2]) => Some(DrivingCommand::Right),
                (4, [3]) => Some(DrivingCommand::Unknown),
                _ => return Err(format!("{path}.driving_command: expected a one-hot of 4, found {c:?}")),
            }
        }
    };
    let anns = field(v, path, "anns")?;
    let ap = format!("{path}.anns");
    let boxes = floats(&field(&anns, &ap, "gt_boxes")?, &format!("{ap}.gt_boxes"))?;
    let names = strings(&field(&anns, &ap, "gt_names")?, &format!("{ap}.gt_names"))?;
    let vel = floats(&field(&anns, &ap, "gt_velocity_3d")?, &format!("{ap}.gt_velocity_3d"))?;
    let tracks = strings(&field(&anns, &ap, "track_tokens")?, &format!("{ap}.track_tokens"))?;
    let n = names.len();
    if boxes.len() != 7 * n || vel.len() != 3 * n || tracks.len() != n {
        return Err(format!(
            "{ap}: {n} names, {} track tokens, {} box numbers (7 each), {} velocity numbers (3 each)",
            tracks.len(),
            boxes.len(),
            vel.len()
        ));
    }
    let mut anns_out = Vec::with_capacity(n);
    for i in 0..n {
        // Names outside nuPlan's types are not objects navsim builds either.
        let Some(kind) = kind_of(&names[i]) else { continue };
        let mut b = [0.0; 7];
        b.copy_from_slice(&boxes[7 * i..7 * i + 7]);
        anns_out.push(Ann { track: tracks[i].clone(), kind, b, v: [vel[3 * i], vel[3 * i + 1]] });
    }
    Ok(Frame {
        token: text("token")?,
        timestamp_us: int(&field(v, path, "timestamp")?, &format!("{path}.timestamp"))?,
        has_route,
        pose: [t[0], t[1], yaw(q)],
        dynamic,
        command,
        boxes: anns_out,
        log_name: text("log_name")?,
        map_location: text("map_location").unwrap_or_default(),
        cams: field(v, path, "cams")?,
    })
}

fn camera(frame: &Frame, name: &str, blobs: &Path, path: &str) -> Result<RawCamera, String> {
    let key = name.to_uppercase();
    let cam = dict_get(&frame.cams, &key).ok_or_else(|| format!("{path}.cams.{key}: missing"))?;
    let cp = format!("{path}.cams.{key}");
    let data_path = string(&field(&cam, &cp, "data_path")?, &format!("{cp}.data_path"))?;
    let image = blobs.join(&*data_path);
    if !image.is_file() {
        return Err(format!("{cp}.data_path: {} is not a file", image.display()));
    }
    let image = std::fs::canonicalize(&image).map_err(|e| format!("{cp}.data_path: {}: {e}", image.display()))?;
    let m3 = |key: &str| -> Result<[[f64; 3]; 3], String> {
        let f = fixed::<9>(&field(&cam, &cp, key)?, &format!("{cp}.{key}"))?;
        Ok([[f[0], f[1], f[2]], [f[3], f[4], f[5]], [f[6], f[7], f[8]]])
    };
    let distortion = match dict_get(&cam, "distortion") {
        None | Some(Value::None) => Vec::new(),
        Some(d) => floats(&d, &format!("{cp}.distortion"))?,
    };
    Ok(RawCamera {
        name: name.to_string(),
        image: image.to_string_lossy().into_owned(),
        intrinsics: m3("cam_intrinsic")?,
        sensor2lidar_rotation: m3("sensor2lidar_rotation")?,
        sensor2lidar_translation: fixed::<3>(
            &field(&cam, &cp, "sensor2lidar_translation")?,
            &format!("{cp}.sensor2lidar_translation"),
        )?,
        distortion,
    })
}

/// The stand-in map: a corridor of [`CORRIDOR_HALF_WIDTH_M`] on each side of the ego's path (points at least
/// 0.5 m apart, continued 30 m ahead along the last heading), with that path as the route centreline.
fn corridor(poses: &[[f64; 3]]) -> RawMap {
    let mut line: Vec<[f64; 3]> = Vec::new();
    for p in poses {
        if line.last().is_none_or(|l| (p[0] - l[0]).hypot(p[1] - l[1]) >= 0.5) {
            line.push(*p);
        }
    }
    let first = line[0];
    let last = *line.last().unwrap_or(&first);
    let (s, c) = last[2].sin_cos();
    line.push([last[0] + 30.0 * c, last[1] + 30.0 * s, last[2]]);
    let (s0, c0) = first[2].sin_cos();
    line.insert(0, [first[0] - 5.0 * c0, first[1] - 5.0 * s0, first[2]]);
    let w = CORRIDOR_HALF_WIDTH_M;
    let heading = |i: usize| {
        let (a, b) = (line[i.saturating_sub(1)], line[(i + 1).min(line.len() - 1)]);
        (b[1] - a[1]).atan2(b[0] - a[0])
    };
    let mut left = Vec::with_capacity(line.len());
    let mut right = Vec::with_capacity(line.len());
    for (i, p) in line.iter().enumerate() {
        let (s, c) = heading(i).sin_cos();
        left.push([p[0] - w * s, p[1] + w * c]);
        right.push([p[0] + w * s, p[1] - w * c]);
    }
    right.reverse();
    left.extend(right);
    RawMap {
        drivable_areas: Some(vec![RawTypedArea { id: "corridor".into(), kind: RawAreaType::Roadblock, polygon: left }]),
        route_centerline: Some(line.iter().map(|p| [p[0], p[1]]).collect()),
        ..Default::default()
    }
}

fn scene(frames: &[Frame], start: usize, opts: &OpenSceneOptions, src: &Path) -> Result<ConvertedScene, String> {
    let w = &frames[start..start + HISTORY_FRAMES + FUTURE_FRAMES];
    let cur = &w[HISTORY_FRAMES - 1];
    let path = format!("frames[{}]", start + HISTORY_FRAMES - 1);
    let p0 = cur.pose;
    let expert: Vec<[f64; 3]> =
        w[HISTORY_FRAMES..HISTORY_FRAMES + 8].iter().map(|f| relative_pose(&p0, &f.pose)).collect();
    let mut agent_frames = Vec::with_capacity(FUTURE_FRAMES + 1);
    for (k, f) in w[HISTORY_FRAMES - 1..].iter().enumerate() {
        let (s, c) = f.pose[2].sin_cos();
        let mut boxes: Vec<AgentBox> = f
            .boxes
            .iter()
            .map(|a| {
                let [x, y, _, length, width, height, h] = a.b;
                let (vx, vy) =
                    if a.kind.is_agent() { (c * a.v[0] - s * a.v[1], s * a.v[0] + c * a.v[1]) } else { (0.0, 0.0) };
                AgentBox {
                    id: a.track.as_str().into(),
                    kind: a.kind,
                    x: f.pose[0] + c * x - s * y,
                    y: f.pose[1] + s * x + c * y,
                    heading: sim::angle::wrap_remainder(h + f.pose[2]),
                    length,
                    width,
                    height,
                    vx,
                    vy,
                }
            })
            .collect();
        boxes.sort_by(|a, b| a.id.cmp(&b.id));
        boxes.dedup_by(|a, b| a.id == b.id);
        agent_frames.push(RawFrame::Timed(RawTimedFrame { time_s: k as f64 * 0.5, boxes }));
    }
    let cameras: Vec<RawCamera> =
        CAMERAS.iter().map(|n| camera(cur, n, &opts.sensor_blobs, &path)).collect::<Result<_, _>>()?;
    let [vx, vy, ax, ay] = cur.dynamic;
    let mut other = serde_json::Map::new();
    other.insert("dataset".into(), "OpenScene / NAVSIM (nuPlan)".into());
    other.insert("log".into(), cur.log_name.clone().into());
    other.insert("map_location".into(), cur.map_location.clone().into());
    other.insert("current_frame".into(), (start + HISTORY_FRAMES - 1).into());
    let raw = RawScenario {
        schema: NATIVE_SCHEMA.into(),
        name: None,
        token: Some(cur.token.clone()),
        log_id: Some(cur.log_name.clone()),
        category: Some("openscene".into()),
        description: Some(format!(
            "OpenScene log {}, frame {} ({}); ego {:.2} m/s; {} objects; cameras {}; map: a stand-in corridor along \
             the recorded ego path (the log holds no map), so drivable-area and progress scores are not navsim's.",
            cur.log_name,
            start + HISTORY_FRAMES - 1,
            cur.map_location,
            vx.hypot(vy),
            cur.boxes.len(),
            CAMERAS.join(", ")
        )),
        seed: None,
        source: Some(sim::format::RawSource { ego_history_xyh_2hz: None, other }),
        ego: RawEgo { x: p0[0], y: p0[1], heading: p0[2], vx, vy, ax, ay, time_us: Some(cur.timestamp_us) },
        vehicle: None,
        vehicle_scope: None,
        ego_history_xyh_2hz: Some(w[..HISTORY_FRAMES].iter().map(|f| f.pose).collect()),
        map: corridor(&w.iter().map(|f| f.pose).collect::<Vec<_>>()),
        traffic_lights: Vec::new(),
        agents: RawAgents { dt: None, frames: agent_frames },
        driving_command: cur.command,
        trajectory: None,
        candidates: expert_candidates(expert),
        reference: RawReference::PdmClosed {},
        cameras: Some(cameras),
    };
    let json = finish_scene(&raw, src).map_err(|e| format!("{path}: {}", e.message))?;
    Ok(ConvertedScene {
        token: cur.token.clone(),
        time_ns: (cur.timestamp_us.max(0) as u64).saturating_mul(1000),
        json,
    })
}

/// Converts one OpenScene log pickle. A frame that cannot be read fails the log (naming the frame and field); a
/// window without a route is dropped and listed; a scene whose cameras cannot be found is dropped with the reason.
pub fn convert_log(path: &Path, opts: &OpenSceneOptions) -> Result<ConvertedLog, ConvertError> {
    let fail = |m: String| ConvertError::new(path, m);
    if opts.frame_interval == 0 {
        return Err(fail("--frame-interval must be ≥ 1".into()));
    }
    let bytes = sim::limits::read_file(path).map_err(|e| fail(e.to_string()))?;
    let root = pickle::load(&bytes).map_err(|e| fail(e.to_string()))?;
    let list = items(&root, "(log)").map_err(|e| fail(format!("{e}: an OpenScene log is a list of frame dicts")))?;
    let frames: Vec<Frame> = list
        .iter()
        .enumerate()
        .map(|(i, f)| read_frame(f, &format!("frames[{i}]")))
        .collect::<Result<_, _>>()
        .map_err(fail)?;
    let need = HISTORY_FRAMES + FUTURE_FRAMES;
    if frames.len() < need {
        return Err(fail(format!("{} frames; a scene needs {need} (4 history + 10 future)", frames.len())));
    }
    let log_id = frames[0].log_name.clone();
    let mut scenes = Vec::new();
    let mut dropped = Vec::new();
    for start in (0..=frames.len() - need).step_by(opts.frame_interval) {
        let cur = &frames[start + HISTORY_FRAMES - 1];
        if !cur.has_route {
            dropped.push(DroppedWindow {
                token: cur.token.clone(),
                reason: "no roadblock_ids at the current frame".into(),
            });
            continue;
        }
        match scene(&frames, start, opts, path) {
            Ok(s) => scenes.push(s),
            Err(reason) => dropped.push(DroppedWindow { token: cur.token.clone(), reason }),
        }
    }
    Ok(ConvertedLog { log_id, scenes, dropped, warnings: Vec::new() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_of_a_quaternion_about_z() {
        let h: f64 = 0.7;
        let q = [(h / 2.0).cos(), 0.0, 0.0, (h / 2.0).sin()];
        assert!((yaw(q) - h).abs() < 1e-12);
    }

    #[test]
    fn the_corridor_holds_the_path_and_continues_ahead() {
        let poses: Vec<[f64; 3]> = (0..14).map(|i| [i as f64 * 2.0, 0.0, 0.0]).collect();
        let m = corridor(&poses);
        let line = m.route_centerline.unwrap();
        assert_eq!(line.first(), Some(&[-5.0, 0.0]));
        assert_eq!(line.last(), Some(&[56.0, 0.0]));
        let ring = &m.drivable_areas.unwrap()[0].polygon;
        assert_eq!(ring.len(), 2 * line.len());
        assert!(ring.iter().all(|p| (p[1].abs() - CORRIDOR_HALF_WIDTH_M).abs() < 1e-9));
        // A standing ego still gets a route.
        let still = corridor(&[[1.0, 2.0, 0.0]; 14]);
        assert_eq!(still.route_centerline.unwrap().len(), 3);
    }
}

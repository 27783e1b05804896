//! navsim's `MetricCache` (one `metric_cache.pkl` per scene token): lzma-compressed pickle → s2sim types.
//!
//! # Scheme
//!
//! The file is decompressed with a size cap, read by the opcode interpreter ([`super::pickle`], which runs
//! nothing), and the tree is mapped field by field onto what the scorer uses, exactly as navsim's `pdm_score` uses
//! the cache: the ego state (rear-axle pose, body-frame velocity and acceleration, time, and its vehicle parameters
//! for the bicycle model), PDM-Closed's 51-state `InterpolatedTrajectory`, the scoring observation (10 Hz
//! `PDMOccupancyMap`s of polygons with track tokens, `unique_objects` for each track's first appearance,
//! `collided_track_ids`), the `PDMPath` centerline, the route lane ids and the `PDMDrivableMap`. Nothing is
//! recomputed from a map: a cache holds no lanes graph and no traffic lights.

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use sim::drivable_map::{DrivableEntry, DrivableMap, MapLayer};
use sim::geometry::{Aabb, Point, Polygon, Polyline, Quad};
use sim::interpolation::TimedState;
use sim::observation::{Observation, ObservedBox, Track};
use sim::scenario::AgentKind;
use sim::state::{EgoState, Pose2};
use sim::VehicleParameters;

use super::pickle::{self, Value};
use super::tree::{args, attr, dict_items, err, expect_class, geometry, int, items, number, number_field, string};
use super::wkb::Geometry;

/// Largest decompressed pickle read, bytes (a real navsim cache is 50–500 kB; hostile lzma cannot grow past this).
pub const MAX_PICKLE_BYTES: u64 = 256 << 20;
/// Largest compressed file read, bytes.
pub const MAX_FILE_BYTES: u64 = 256 << 20;

/// Everything `pdm_score` reads from one metric cache.
#[derive(Clone, Debug)]
pub struct MetricCache {
    /// `file_path` as stored (the writing machine's path), for messages.
    pub file_path: String,
    /// The initial ego state.
    pub ego: EgoState,
    /// The ego state's vehicle parameters (navsim: they drive the bicycle model only).
    pub ego_vehicle: VehicleParameters,
    /// PDM-Closed's trajectory: 51 time-stamped states (rear axle, world).
    pub trajectory: Vec<TimedState>,
    /// The scoring observation (51 frames at 10 Hz).
    pub observation: Observation,
    /// The centerline progress is measured along (`PDMPath` states).
    pub centerline: Vec<Pose2>,
    pub route_lane_ids: Vec<String>,
    pub drivable_map: DrivableMap,
}

impl MetricCache {
    /// For each drivable-map entry: whether it is a lane or lane connector whose token is a route lane id.
    pub fn on_route(&self) -> Vec<bool> {
        self.drivable_map.entries.iter().map(|e| e.layer.is_lane() && self.route_lane_ids.contains(&e.token)).collect()
    }

    /// The centerline as a polyline.
    pub fn centerline_polyline(&self) -> Polyline {
        Polyline::new(self.centerline.iter().map(|p| Point::new(p.x, p.y)).collect())
    }
}

/// Why a metric cache file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    #[error("{path}: cannot read: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: not a valid lzma (xz) stream: {detail}")]
    Lzma { path: String, detail: String },
    #[error("{path}: {detail}")]
    TooLarge { path: String, detail: String },
    #[error("{path}: {source}")]
    Pickle { path: String, source: pickle::PickleError },
    #[error("{path}: {detail}")]
    Content { path: String, detail: String },
}

/// Reads a file of at most `limit` bytes (checked before and while reading, so special files cannot run away).
pub fn read_bounded(path: &Path, limit: u64) -> Result<Vec<u8>, CacheError> {
    let p = path.display().to_string();
    let io = |source| CacheError::Io { path: p.clone(), source };
    let f = std::fs::File::open(path).map_err(io)?;
    let meta = f.metadata().map_err(io)?;
    if !meta.is_file() {
        return Err(CacheError::Io { path: p.clone(), source: std::io::Error::other("not a regular file") });
    }
    if meta.len() > limit {
        return Err(CacheError::TooLarge {
            path: p,
            detail: format!("file is {} bytes, more than the {limit} read", meta.len()),
        });
    }
    let mut out = Vec::with_capacity(meta.len() as usize);
    f.take(limit + 1).read_to_end(&mut out).map_err(io)?;
    if out.len() as u64 > limit {
        return Err(CacheError::TooLarge { path: p, detail: format!("file grew past the {limit} bytes read") });
    }
    Ok(out)
}

/// Decompresses an xz stream with a cap on the output.
pub fn decompress_xz(path: &str, data: &[u8], limit: u64) -> Result<Vec<u8>, CacheError> {
    let mut out = Vec::new();
    let dec = liblzma::read::XzDecoder::new(data);
    dec.take(limit + 1)
        .read_to_end(&mut out)
        .map_err(|e| CacheError::Lzma { path: path.to_string(), detail: e.to_string() })?;
    if out.len() as u64 > limit {
        return Err(CacheError::TooLarge {
            path: path.to_string(),
            detail: format!("decompresses to more than {limit} bytes"),
        });
    }
    Ok(out)
}

/// Reads one `metric_cache.pkl`.
pub fn read_metric_cache(path: &Path) -> Result<MetricCache, CacheError> {
    let p = path.display().to_string();
    let raw = read_bounded(path, MAX_FILE_BYTES)?;
    let data = decompress_xz(&p, &raw, MAX_PICKLE_BYTES)?;
    parse_metric_cache(&p, &data)
}

/// Parses the decompressed pickle of a metric cache; `name` is used in messages.
pub fn parse_metric_cache(name: &str, pickle_bytes: &[u8]) -> Result<MetricCache, CacheError> {
    let tree = pickle::load(pickle_bytes).map_err(|source| CacheError::Pickle { path: name.to_string(), source })?;
    from_tree(&tree).map_err(|detail| CacheError::Content { path: name.to_string(), detail })
}

/// nuPlan `SemanticMapLayer` values of the layers a `PDMDrivableMap` holds.
fn map_layer(v: i64, path: &str) -> Result<MapLayer, String> {
    Ok(match v {
        0 => MapLayer::Lane,
        1 => MapLayer::Intersection,
        11 => MapLayer::LaneConnector,
        15 => MapLayer::CarparkArea,
        17 => MapLayer::Roadblock,
        other => return err(path, format!("SemanticMapLayer {other} is not a layer of PDMDrivableMap")),
    })
}

/// nuPlan `TrackedObjectType` values; EGO counts as an agent like a vehicle (both are in `AGENT_TYPES`).
fn agent_kind(v: i64, path: &str) -> Result<AgentKind, String> {
    Ok(match v {
        0 | 7 => AgentKind::Vehicle,
        1 => AgentKind::Pedestrian,
        2 => AgentKind::Bicycle,
        3 => AgentKind::TrafficCone,
        4 => AgentKind::Barrier,
        5 => AgentKind::CzoneSign,
        6 => AgentKind::GenericObject,
        other => return err(path, format!("TrackedObjectType {other} is unknown")),
    })
}

fn state_se2(v: &Value, path: &str) -> Result<Pose2, String> {
    expect_class(v, path, "StateSE2")?;
    Ok(Pose2 {
        x: number_field(v, path, "x")?,
        y: number_field(v, path, "y")?,
        heading: number_field(v, path, "heading")?,
    })
}

fn vector2(v: &Value, path: &str) -> Result<[f64; 2], String> {
    expect_class(v, path, "StateVector2D")?;
    Ok([number_field(v, path, "_x")?, number_field(v, path, "_y")?])
}

fn time_us(v: &Value, path: &str) -> Result<i64, String> {
    expect_class(v, path, "TimePoint")?;
    int(&attr(v, path, "time_us")?, &format!("{path}.time_us"))
}

fn vehicle_parameters(v: &Value, path: &str) -> Result<VehicleParameters, String> {
    expect_class(v, path, "VehicleParameters")?;
    // VehicleParameters(width, front_length, rear_length, cog_position_from_rear_axle, wheel_base, name, type, height)
    let a = args(v, path, 5)?;
    let n = |i: usize, what: &str| number(&a[i], &format!("{path}.{what}"));
    let vp = VehicleParameters {
        width: n(0, "width")?,
        front_length: n(1, "front_length")?,
        rear_length: n(2, "rear_length")?,
        cog_position_from_rear_axle: n(3, "cog_position_from_rear_axle")?,
        wheel_base: n(4, "wheel_base")?,
        height: match a.get(7) {
            Some(Value::None) | None => VehicleParameters::PACIFICA.height,
            Some(_) => n(7, "height")?,
        },
    };
    if !(vp.width > 0.0 && vp.front_length + vp.rear_length > 0.0 && vp.wheel_base > 0.0) {
        return err(path, "width, length and wheel_base must be positive");
    }
    Ok(vp)
}

/// An `EgoState`: rear axle, dynamic state, time; `zero_steering` requires the steering and yaw terms the
/// simulator starts from to be 0 (navsim builds the initial state so; s2sim's simulator assumes it).
fn ego_state(v: &Value, path: &str, zero_steering: bool) -> Result<(EgoState, VehicleParameters, f64), String> {
    // Paths of errors are built only when there is one (this runs 52 times per cache).
    let at = |what: &'static str| move |e: String| format!("{path}.{what}{e}");
    expect_class(v, path, "EgoState")?;
    let fp = attr(v, path, "_car_footprint")?;
    expect_class(&fp, "", "CarFootprint").map_err(at("_car_footprint"))?;
    let rear_axle = state_se2(&attr(&fp, "", "rear_axle").map_err(at("_car_footprint"))?, "")
        .map_err(at("_car_footprint.rear_axle"))?;
    let vehicle = vehicle_parameters(&attr(&fp, "", "_vehicle_parameters").map_err(at("_car_footprint"))?, "")
        .map_err(at("_car_footprint._vehicle_parameters"))?;
    let dcs = attr(v, path, "_dynamic_car_state")?;
    expect_class(&dcs, "", "DynamicCarState").map_err(at("_dynamic_car_state"))?;
    let vel = vector2(&attr(&dcs, "", "_rear_axle_velocity_2d").map_err(at("_dynamic_car_state"))?, "")
        .map_err(at("_dynamic_car_state._rear_axle_velocity_2d"))?;
    let acc = vector2(&attr(&dcs, "", "_rear_axle_acceleration_2d").map_err(at("_dynamic_car_state"))?, "")
        .map_err(at("_dynamic_car_state._rear_axle_acceleration_2d"))?;
    let steering = number_field(v, path, "_tire_steering_angle")?;
    if zero_steering {
        for key in ["_angular_velocity", "_angular_acceleration", "_tire_steering_rate"] {
            let x = number_field(&dcs, "", key).map_err(at("_dynamic_car_state"))?;
            if x != 0.0 {
                return err(
                    &format!("{path}._dynamic_car_state.{key}"),
                    format!("is {x}; s2sim starts the simulation from 0, as navsim's scenes do"),
                );
            }
        }
        if steering != 0.0 {
            return err(
                &format!("{path}._tire_steering_angle"),
                format!("is {steering}; s2sim starts the simulation from 0"),
            );
        }
    }
    let t = time_us(&attr(v, path, "_time_point")?, "").map_err(at("_time_point"))?;
    let ego = EgoState { rear_axle, vx_mps: vel[0], vy_mps: vel[1], ax_mps2: acc[0], ay_mps2: acc[1], time_us: t };
    Ok((ego, vehicle, steering))
}

fn ring_points(ring: &[[f64; 2]], path: &str) -> Result<Vec<Point>, String> {
    let mut pts: Vec<Point> = ring.iter().map(|p| Point::new(p[0], p[1])).collect();
    if pts.iter().any(|p| !p.x.is_finite() || !p.y.is_finite()) {
        return err(path, "polygon coordinates must be finite");
    }
    if pts.len() >= 2 && pts.first() == pts.last() {
        pts.pop();
    }
    Ok(pts)
}

fn polygon(g: Geometry, path: &str) -> Result<Polygon, String> {
    let Geometry::Polygon(rings) = g else { return err(path, "expected a polygon") };
    if rings.len() != 1 {
        return err(path, format!("polygon with {} rings (holes are not read)", rings.len()));
    }
    Polygon::new(ring_points(&rings[0], path)?).map_err(|e| format!("{path}: {e}"))
}

/// An object box polygon: 4 corners (FL, RL, RR, FR as nuPlan writes them) and the closing point.
fn quad(g: Geometry, path: &str) -> Result<Quad, String> {
    let Geometry::Polygon(rings) = g else { return err(path, "expected a polygon") };
    if rings.len() != 1 {
        return err(path, format!("object polygon with {} rings", rings.len()));
    }
    let pts = ring_points(&rings[0], path)?;
    if pts.len() != 4 {
        return err(path, format!("object polygon with {} corners, expected an oriented box (4)", pts.len()));
    }
    Ok(Quad { corners: [pts[0], pts[1], pts[2], pts[3]] })
}

/// `PDMOccupancyMap(tokens, geometries, node_capacity)` / `PDMDrivableMap(tokens, types, geometries, capacity)`.
fn occupancy_args(v: &Value, path: &str, class: &str, n: usize) -> Result<Vec<Vec<Value>>, String> {
    expect_class(v, path, class)?;
    let a = args(v, path, n)?;
    let lists: Vec<Vec<Value>> =
        (0..n - 1).map(|i| items(&a[i], &format!("{path}.args[{i}]"))).collect::<Result<_, _>>()?;
    if lists.iter().any(|l| l.len() != lists[0].len()) {
        return err(path, "tokens and geometries differ in length");
    }
    Ok(lists)
}

fn track_of(token: &str, obj: &Value, path: &str) -> Result<Track, String> {
    let Value::Object(o) = obj else {
        return err(path, format!("expected an Agent or StaticObject, found {}", obj.kind()));
    };
    let class = o.borrow().name().to_string();
    let kind = agent_kind(
        int(&args(&attr(obj, path, "_tracked_object_type")?, path, 1)?[0], path)?,
        &format!("{path}._tracked_object_type"),
    )?;
    let box_path = format!("{path}._box");
    let b = attr(obj, path, "_box")?;
    expect_class(&b, &box_path, "OrientedBox")?;
    let center = state_se2(&attr(&b, &box_path, "_center")?, &format!("{box_path}._center"))?;
    let velocity = match class.as_str() {
        "Agent" => vector2(&attr(obj, path, "_velocity")?, &format!("{path}._velocity"))?,
        "StaticObject" => [0.0, 0.0],
        other => return err(path, format!("expected an Agent or StaticObject, found {other}")),
    };
    Ok(Track { token: token.into(), kind, first_velocity: velocity, first_heading: center.heading })
}

fn observation(v: &Value, path: &str) -> Result<Observation, String> {
    expect_class(v, path, "PDMObservation")?;
    let maps = items(&attr(v, path, "_occupancy_maps")?, &format!("{path}._occupancy_maps"))?;
    if maps.len() < sim::NUM_OBSERVATION_FRAMES {
        return err(
            &format!("{path}._occupancy_maps"),
            format!("{} maps, the scorer needs {}", maps.len(), sim::NUM_OBSERVATION_FRAMES),
        );
    }
    let mut tracks: Vec<Track> = Vec::new();
    let mut index: HashMap<String, usize> = HashMap::new();
    let uo_path = format!("{path}._unique_objects");
    for (k, obj) in dict_items(&attr(v, path, "_unique_objects")?, &uo_path)? {
        let token = string(&k, &uo_path)?.to_string();
        let t = track_of(&token, &obj, &format!("{uo_path}[{token:?}]"))?;
        index.insert(token, tracks.len());
        tracks.push(t);
    }
    let red_light = match attr(v, path, "_red_light_token") {
        Ok(Value::Str(s)) => s.to_string(),
        _ => "red_light".to_string(),
    };
    let mut frames = Vec::with_capacity(maps.len());
    for (t, m) in maps.iter().enumerate() {
        let mp = format!("{path}._occupancy_maps[{t}]");
        let lists = occupancy_args(m, &mp, "PDMOccupancyMap", 3)?;
        let mut frame = Vec::with_capacity(lists[0].len());
        for (i, (tok, geom)) in lists[0].iter().zip(&lists[1]).enumerate() {
            let token = string(tok, "").map_err(|e| format!("{mp}.tokens[{i}]{e}"))?.to_string();
            let q = geometry(geom, "").and_then(|g| quad(g, "")).map_err(|e| format!("{mp}.geometries[{i}]{e}"))?;
            let track = match index.get(&token) {
                Some(&k) => k,
                // Red-light polygons have no unique object; the scorer skips them by token.
                None if token.contains(&red_light) || token.contains("red_light") => {
                    index.insert(token.clone(), tracks.len());
                    tracks.push(Track {
                        token: token.as_str().into(),
                        kind: AgentKind::GenericObject,
                        first_velocity: [0.0; 2],
                        first_heading: 0.0,
                    });
                    tracks.len() - 1
                }
                None => return err(&mp, format!("track {token:?} is not in _unique_objects")),
            };
            let centroid = q.centroid();
            let d = q.corners[0] - q.corners[1];
            let heading = d.y.atan2(d.x);
            frame.push(ObservedBox {
                track,
                center: centroid,
                heading,
                velocity: tracks[track].first_velocity,
                aabb: Aabb::from_points(q.corners.iter()),
                centroid,
                quad: q,
            });
        }
        frames.push(frame);
    }
    let collided = items(&attr(v, path, "_collided_track_ids")?, &format!("{path}._collided_track_ids"))?;
    if !collided.is_empty() {
        // navsim's scorer starts each proposal's ignore sets from these; metric caching always writes [].
        return err(
            &format!("{path}._collided_track_ids"),
            "is not empty; s2sim reads caches whose observation starts with none, as navsim writes them",
        );
    }
    Ok(Observation::new(tracks, frames))
}

fn drivable_map(v: &Value, path: &str) -> Result<DrivableMap, String> {
    let lists = occupancy_args(v, path, "PDMDrivableMap", 4)?;
    let mut entries = Vec::with_capacity(lists[0].len());
    for i in 0..lists[0].len() {
        let token = string(&lists[0][i], &format!("{path}.tokens[{i}]"))?.to_string();
        let tp = format!("{path}.types[{i}]");
        let layer = map_layer(int(&args(&lists[1][i], &tp, 1)?[0], &tp)?, &tp)?;
        let gp = format!("{path}.geometries[{i}] ({token})");
        let polygon = polygon(geometry(&lists[2][i], &gp)?, &gp)?;
        entries.push(DrivableEntry { token, layer, polygon, lane: None });
    }
    Ok(DrivableMap::new(entries))
}

fn from_tree(root: &Value) -> Result<MetricCache, String> {
    expect_class(root, "MetricCache", "MetricCache")?;
    let file_path = match attr(root, "MetricCache", "file_path") {
        Ok(p @ Value::Object(_)) => args(&p, "file_path", 0)?
            .iter()
            .filter_map(|s| if let Value::Str(s) = s { Some(s.to_string()) } else { None })
            .collect::<Vec<_>>()
            .join("/")
            .replace("//", "/"),
        _ => String::new(),
    };
    let (ego, ego_vehicle, _) = ego_state(&attr(root, "MetricCache", "ego_state")?, "ego_state", true)?;
    let traj = attr(root, "MetricCache", "trajectory")?;
    expect_class(&traj, "trajectory", "InterpolatedTrajectory")?;
    let states = items(&args(&traj, "trajectory", 1)?[0], "trajectory.args[0]")?;
    if states.len() < 2 {
        return err("trajectory", format!("{} states, an interpolated trajectory needs at least 2", states.len()));
    }
    let mut trajectory = Vec::with_capacity(states.len());
    for (k, s) in states.iter().enumerate() {
        let p = || format!("trajectory[{k}]");
        let (e, _, steering) = ego_state(s, "", false).map_err(|e| format!("{}{e}", p()))?;
        if let Some(prev) = trajectory.last().map(|t: &TimedState| t.time_us) {
            if e.time_us <= prev {
                return err(&p(), format!("time {} µs is not after the previous state's {prev} µs", e.time_us));
            }
        }
        trajectory.push(TimedState {
            time_us: e.time_us,
            linear: [e.rear_axle.x, e.rear_axle.y, e.vx_mps, e.vy_mps, e.ax_mps2, e.ay_mps2, steering],
            heading: e.rear_axle.heading,
        });
    }
    let observation = observation(&attr(root, "MetricCache", "observation")?, "observation")?;
    let cl = attr(root, "MetricCache", "centerline")?;
    expect_class(&cl, "centerline", "PDMPath")?;
    let centerline: Vec<Pose2> = items(&args(&cl, "centerline", 1)?[0], "centerline.args[0]")?
        .iter()
        .enumerate()
        .map(|(i, s)| state_se2(s, "").map_err(|e| format!("centerline[{i}]{e}")))
        .collect::<Result<_, _>>()?;
    if centerline.len() < 2 {
        return err("centerline", "needs at least 2 states");
    }
    let route_lane_ids = items(&attr(root, "MetricCache", "route_lane_ids")?, "route_lane_ids")?
        .iter()
        .enumerate()
        .map(|(i, s)| string(s, &format!("route_lane_ids[{i}]")).map(|s| s.to_string()))
        .collect::<Result<_, _>>()?;
    let drivable_map = drivable_map(&attr(root, "MetricCache", "drivable_area_map")?, "drivable_area_map")?;
    Ok(MetricCache { file_path, ego, ego_vehicle, trajectory, observation, centerline, route_lane_ids, drivable_map })
}

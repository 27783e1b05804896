//! PDM-Closed's own forecast observation (`PDMObservation.update` + `PDMObjectManager`, spec §4.5).
//!
//! * Objects: the current-frame boxes (agent frame 0) whose centre lies within 100 m of the ego **centre**; the
//!   nearest 50 vehicles, 25 pedestrians, 10 bicycles and 50 static objects (by centre distance).
//! * Agents move at constant speed |v| along their box heading, or heading + π when the velocity points backwards
//!   (|wrap(h − atan2(v))| ≥ π/2). Static objects stay.
//! * Red lights: every RED light on a lane connector of the route lane dict adds that connector's polygon under the
//!   token `red_light_<id>`.
//! * 26 maps at samples 0, 2, …, 50 (`observation_sample_res = 2`); time index t reads map ⌊t/2⌋. Corners of
//!   sample k are the t = 0 corners + (k·0.1)·(dx, dy).
//! * Map order: static objects, then vehicles, pedestrians, bicycles (each nearest first), then red lights.
//! * `collided_track_ids`: tokens whose map-0 geometry intersects the ego footprint (a red light only when the
//!   footprint lies within it). They are invisible to the IDM leader search and ignored by the scorer.

use sim::angle::normalize_angle;
use sim::geometry::{segments_cross_properly, Point, Polygon, Quad};
use sim::map::LaneRef;
use sim::observation::{Observation, ObservedBox, Track};
use sim::scenario::{AgentBox, AgentKind, Scenario};
use sim::NUM_OBSERVATION_FRAMES;

/// `map_radius` of metric caching, m.
pub const MAP_RADIUS_M: f64 = 100.0;
/// Nearest-K limits.
pub const MAX_VEHICLES: usize = 50;
pub const MAX_PEDESTRIANS: usize = 25;
pub const MAX_BICYCLES: usize = 10;
pub const MAX_STATIC: usize = 50;
/// Number of forecast maps (samples 0, 2, …, 50).
pub const NUM_MAPS: usize = 26;
/// Sample resolution of the forecast.
pub const SAMPLE_RES: usize = 2;
/// Token prefix of red lights.
pub const RED_LIGHT_TOKEN: &str = "red_light";

/// One object of the forecast.
#[derive(Clone, Debug)]
pub struct ForecastObject {
    /// The object's token (shared with its box).
    pub token: std::sync::Arc<str>,
    /// `None` for a red light.
    pub kind: Option<AgentKind>,
    /// Box heading (agents and static objects).
    pub heading: f64,
    /// Velocity of the current-frame object (world), m/s (0 for static objects).
    pub velocity: [f64; 2],
    /// Constant-velocity displacement rate along the (possibly flipped) heading, m/s.
    pub dxy: [f64; 2],
    /// Box centre at t = 0.
    pub center: Point,
    /// Box corners at t = 0 (FL, RL, RR, FR); for red lights unused.
    pub corners: [Point; 4],
    /// The lane-connector polygon of a red light.
    pub red_light_polygon: Option<Polygon>,
}

impl ForecastObject {
    pub fn is_red_light(&self) -> bool {
        self.red_light_polygon.is_some()
    }

    /// Whether it is a nuPlan `Agent` (vehicle, pedestrian, bicycle).
    pub fn is_agent(&self) -> bool {
        self.kind.is_some_and(|k| k.is_agent())
    }

    /// Corners at forecast sample `sample` (10 Hz index).
    pub fn quad_at_sample(&self, sample: usize) -> Quad {
        let dt = sample as f64 * 0.1;
        Quad { corners: self.corners.map(|c| Point::new(c.x + dt * self.dxy[0], c.y + dt * self.dxy[1])) }
    }
}

/// The geometry of one object in one map.
#[derive(Clone, Debug)]
pub struct MapGeometry {
    pub polygon: Polygon,
    /// Present for boxes.
    pub quad: Option<Quad>,
    pub centroid: Point,
}

/// The forecast observation of one scene.
#[derive(Clone, Debug)]
pub struct Forecast {
    /// In map order.
    pub objects: Vec<ForecastObject>,
    /// Per object: in `collided_track_ids`.
    pub collided: Vec<bool>,
    /// `maps[m][i]`: object i at sample 2m.
    pub maps: Vec<Vec<MapGeometry>>,
    /// `orders[m]`: the STRtree visit order of map m's objects (shapely's query result order).
    pub orders: Vec<Vec<usize>>,
}

impl Forecast {
    /// The map read at 10 Hz time index `t` (⌊t/2⌋).
    pub fn map_at(&self, t: usize) -> &[MapGeometry] {
        &self.maps[t / SAMPLE_RES]
    }

    /// The STRtree visit order of the map read at time index `t`.
    pub fn order_at(&self, t: usize) -> &[usize] {
        &self.orders[t / SAMPLE_RES]
    }

    /// The scorer's view: 51 frames of the non-collided, non-red-light objects (red lights are skipped by NC and
    /// TTC without effect, collided tracks start in both ignore sets, so leaving them out is equivalent).
    pub fn scoring_observation(&self) -> Observation {
        let mut tracks = Vec::new();
        let mut index = vec![usize::MAX; self.objects.len()];
        for (i, o) in self.objects.iter().enumerate() {
            if self.collided[i] || o.is_red_light() {
                continue;
            }
            index[i] = tracks.len();
            tracks.push(Track {
                token: o.token.clone(),
                kind: o.kind.expect("boxes have a kind"),
                first_velocity: o.velocity,
                first_heading: o.heading,
            });
        }
        let frames = (0..NUM_OBSERVATION_FRAMES)
            .map(|t| {
                let m = self.map_at(t);
                let sample = (t / SAMPLE_RES) * SAMPLE_RES;
                let dt = sample as f64 * 0.1;
                self.objects
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| index[*i] != usize::MAX)
                    .map(|(i, o)| {
                        let quad = m[i].quad.expect("box");
                        ObservedBox {
                            track: index[i],
                            center: Point::new(o.center.x + dt * o.dxy[0], o.center.y + dt * o.dxy[1]),
                            heading: o.heading,
                            velocity: o.velocity,
                            aabb: quad.aabb(),
                            centroid: m[i].centroid,
                            quad,
                        }
                    })
                    .collect()
            })
            .collect();
        Observation::new(tracks, frames)
    }
}

fn squared_center_distance(b: &AgentBox, ego_center: &Point) -> f64 {
    // ((c − p)**2.0).sum(axis=-1) ** 0.5
    let dx = b.x - ego_center.x;
    let dy = b.y - ego_center.y;
    (dx * dx + dy * dy).sqrt()
}

/// Builds the forecast of a scene. `route_lanes` is the route lane dict (corrected route).
pub fn build_forecast(scenario: &Scenario, route_lanes: &[LaneRef]) -> Forecast {
    let ego = &scenario.ego;
    let vehicle = &scenario.vehicle;
    let c = sim::centerline::ego_center(ego, vehicle);
    let ego_center = Point::new(c.x, c.y);
    let frame0: &[AgentBox] = scenario.agents.frames.first().map(|f| f.as_slice()).unwrap_or(&[]);

    // _get_object_manager: radius filter (ego centre to object centre, hypot), no EGO types in our model.
    let mut by_class: [Vec<&AgentBox>; 4] = [Vec::new(), Vec::new(), Vec::new(), Vec::new()];
    for b in frame0 {
        let d = (b.x - ego_center.x).hypot(b.y - ego_center.y);
        if d > MAP_RADIUS_M {
            continue;
        }
        let class = match b.kind {
            AgentKind::Vehicle => 1,
            AgentKind::Pedestrian => 2,
            AgentKind::Bicycle => 3,
            _ => 0,
        };
        by_class[class].push(b);
    }
    let limits = [MAX_STATIC, MAX_VEHICLES, MAX_PEDESTRIANS, MAX_BICYCLES];
    let mut objects = Vec::new();
    for (class, list) in by_class.iter().enumerate() {
        let dists: Vec<f64> = list.iter().map(|b| squared_center_distance(b, &ego_center)).collect();
        let mut order: Vec<usize> = (0..list.len()).collect();
        order.sort_by(|&a, &b| dists[a].total_cmp(&dists[b]));
        for &k in order.iter().take(limits[class]) {
            objects.push(object_of(list[k]));
        }
    }
    // Red lights on route lane connectors.
    let map = &scenario.map;
    for tl in &scenario.traffic_lights {
        if !tl.red {
            continue;
        }
        let Some(lr) = map.lane_ref(&tl.lane_connector_id) else { continue };
        if !route_lanes.contains(&lr) {
            continue;
        }
        let lane = map.lane(lr);
        objects.push(ForecastObject {
            token: format!("{RED_LIGHT_TOKEN}_{}", tl.lane_connector_id).into(),
            kind: None,
            heading: 0.0,
            velocity: [0.0, 0.0],
            dxy: [0.0, 0.0],
            center: lane.polygon.centroid(),
            corners: [Point::origin(); 4],
            red_light_polygon: Some(lane.polygon.clone()),
        });
    }

    let maps: Vec<Vec<MapGeometry>> = (0..NUM_MAPS)
        .map(|m| {
            objects
                .iter()
                .map(|o| match &o.red_light_polygon {
                    Some(p) => MapGeometry { polygon: p.clone(), quad: None, centroid: p.centroid() },
                    None => {
                        let q = o.quad_at_sample(m * SAMPLE_RES);
                        // Centroid of the shifted box: the mean of its corners. GEOS's triangle-fan centroid (what
                        // sim's `Quad::centroid` reproduces) rounds differently in the last bits, which flips the
                        // ahead test of tracks exactly on the ego's heading line (rear_end_by_other_002,
                        // dense_traffic_003); the corner mean matches the reference there and everywhere else.
                        let c = &q.corners;
                        let centroid = Point::new(
                            (c[0].x + c[1].x + c[2].x + c[3].x) / 4.0,
                            (c[0].y + c[1].y + c[2].y + c[3].y) / 4.0,
                        );
                        MapGeometry { polygon: Polygon::from_quad(&q), centroid, quad: Some(q) }
                    }
                })
                .collect()
        })
        .collect();

    // collided_track_ids from map 0 and the ego footprint (the ego state's own vehicle).
    let footprint = sim::centerline::ego_footprint(ego, vehicle);
    let mut collided: Vec<bool> = maps[0].iter().map(|g| g.polygon.intersects(&footprint)).collect();
    for (i, o) in objects.iter().enumerate() {
        if collided[i] && o.is_red_light() {
            collided[i] = polygon_within(&footprint, &maps[0][i].polygon);
        }
    }
    // A token collided once is ignored everywhere it appears (tokens are unique per object here, except repeated
    // red lights, which share their polygon).
    let collided_tokens: Vec<std::sync::Arc<str>> =
        objects.iter().zip(&collided).filter(|(_, &c)| c).map(|(o, _)| o.token.clone()).collect();
    let collided = objects.iter().map(|o| collided_tokens.contains(&o.token)).collect();
    let orders = maps
        .iter()
        .map(|m| {
            let envs: Vec<_> = m.iter().map(|g| *g.polygon.aabb()).collect();
            crate::pdm_closed::strtree::traversal_order(&envs, crate::pdm_closed::strtree::NODE_CAPACITY)
        })
        .collect();
    Forecast { objects, collided, maps, orders }
}

fn object_of(b: &AgentBox) -> ForecastObject {
    let center = Point::new(b.x, b.y);
    let quad = Quad::from_center(&center, b.heading, b.length, b.width);
    let (velocity, dxy) = if b.kind.is_agent() {
        let v = [b.vx, b.vy];
        let velocity_angle = v[1].atan2(v[0]);
        let forward = normalize_angle(b.heading - velocity_angle).abs() < std::f64::consts::PI / 2.0;
        let track_heading = if forward { b.heading } else { normalize_angle(b.heading + std::f64::consts::PI) };
        let speed = v[0].hypot(v[1]);
        (v, [track_heading.cos() * speed, track_heading.sin() * speed])
    } else {
        ([0.0, 0.0], [0.0, 0.0])
    };
    ForecastObject {
        token: b.id.clone(),
        kind: Some(b.kind),
        heading: b.heading,
        velocity,
        dxy,
        center,
        corners: quad.corners,
        red_light_polygon: None,
    }
}

/// shapely `a.within(b)` for a convex box `a` and a simple polygon `b`: every point of `a` lies in `b` (boundary
/// allowed) and their interiors meet.
pub fn polygon_within(a: &Polygon, b: &Polygon) -> bool {
    if !a.ring().iter().all(|p| b.covers_point(p)) {
        return false;
    }
    if b.ring().iter().any(|p| a.contains_point(p)) {
        return false;
    }
    for (p, q) in a.edges() {
        for (r, s) in b.edges() {
            if segments_cross_properly(p, q, r, s) {
                return false;
            }
        }
    }
    // Interiors meet: the centroid of the (convex) box is inside b.
    b.contains_point(&a.centroid())
}

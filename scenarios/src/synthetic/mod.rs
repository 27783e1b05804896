//! The deterministic generator of the shipped synthetic scenes (`scenes/*.json`, schema `s2sim-scenario/1`).
//!
//! Every scene is laid out by hand in a local frame (ego road along +x) from lines, arcs and lane offsets, with
//! agents following speed profiles and lateral manoeuvres, and candidates computed from the same motion models.
//! The seed only draws each site's rigid placement in the world (rotation and translation); everything in the ego
//! frame (candidates, the staged interactions) is the same for every seed.

pub mod geom;
pub mod json;
pub mod motion;
mod scenes;

use std::f64::consts::PI;

use sim::format::{
    RawAgents, RawEgo, RawFrame, RawMap, RawReference, RawRoadblock, RawScenario, RawTimedFrame, RawTrajectory,
    NATIVE_SCHEMA,
};
use sim::scenario::{AgentBox, AgentKind, DrivingCommand};

use geom::{rot, wrap, Path, Pose};
use motion::{state_on, Lateral, Longitudinal, SpeedProfile};

/// Seed of the shipped scenes.
pub const DEFAULT_SEED: u64 = 20_240_601;

/// What the scenes' `reference` holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ReferenceMode {
    /// `{"mode": "pdm_closed"}`: EP is normalised by PDM-Closed's progress (what NAVSIM does; the shipped files).
    #[default]
    PdmClosed,
    /// `{"mode": "poses", ...}` with the scene's `lane_follow` candidate as the reference trajectory.
    Poses,
}

/// Generator options.
#[derive(Clone, Copy, Debug)]
pub struct Options {
    pub seed: u64,
    pub reference: ReferenceMode,
}

impl Default for Options {
    fn default() -> Self {
        Options { seed: DEFAULT_SEED, reference: ReferenceMode::PdmClosed }
    }
}

/// One generated scene: its file name and contents.
#[derive(Clone, Debug)]
pub struct GeneratedScene {
    pub file_name: String,
    pub scenario: RawScenario,
}

impl GeneratedScene {
    /// The scene as a JSON value.
    pub fn to_value(&self) -> serde_json::Value {
        serde_json::to_value(&self.scenario).expect("raw scenarios serialise")
    }

    /// The scene file's text.
    pub fn to_json(&self) -> String {
        json::to_scene_json(&self.to_value())
    }
}

/// Generates every scene, in file-name order.
pub fn generate(opts: &Options) -> Vec<GeneratedScene> {
    let mut out: Vec<GeneratedScene> = scenes::all()
        .iter()
        .map(|spec| GeneratedScene { file_name: format!("{}.json", spec.token), scenario: finalize(spec, opts) })
        .collect();
    out.sort_by(|a, b| a.file_name.cmp(&b.file_name));
    out
}

/// Writes every scene into `dir` (created if needed); returns the paths written.
pub fn write_scenes(dir: &std::path::Path, opts: &Options) -> std::io::Result<Vec<std::path::PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let mut paths = Vec::new();
    for scene in generate(opts) {
        let path = dir.join(&scene.file_name);
        std::fs::write(&path, scene.to_json())?;
        paths.push(path);
    }
    Ok(paths)
}

/// The folder of the shipped scenes (`scenarios/scenes`).
pub fn shipped_scenes_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes")
}

// ---------------------------------------------------------------------------------------------------------------
// Scene specification (local frame)
// ---------------------------------------------------------------------------------------------------------------

/// How an agent moves.
pub(crate) enum AgentMotion {
    /// Along `path` from arc length `s0` with a speed profile and a lateral offset.
    OnPath { path: Path, s0: f64, long: SpeedProfile, lat: Lateral },
    /// Not moving (static objects, parked cars).
    Fixed(Pose),
    /// Walking in a straight line at constant speed from `start` (pedestrians).
    Walk { start: [f64; 2], heading: f64, speed: f64 },
}

pub(crate) struct AgentSpec {
    pub id: String,
    pub kind: AgentKind,
    pub length: f64,
    pub width: f64,
    pub height: f64,
    pub motion: AgentMotion,
}

impl AgentSpec {
    pub fn new(id: &str, kind: AgentKind, dims: [f64; 3], motion: AgentMotion) -> AgentSpec {
        AgentSpec { id: id.into(), kind, length: dims[0], width: dims[1], height: dims[2], motion }
    }

    /// Box centre pose and world velocity at `t`.
    fn at(&self, t: f64) -> (Pose, [f64; 2]) {
        match &self.motion {
            AgentMotion::OnPath { path, s0, long, lat } => {
                let (s, v) = long.sv(t);
                let (d, dd) = lat.at(t);
                state_on(path, s0 + s, v, d, dd)
            }
            AgentMotion::Fixed(p) => (*p, [0.0, 0.0]),
            AgentMotion::Walk { start, heading, speed } => {
                let (sn, c) = heading.sin_cos();
                (Pose::new(start[0] + speed * t * c, start[1] + speed * t * sn, *heading), [speed * c, speed * sn])
            }
        }
    }
}

/// The ego at t = 0: rear axle at arc length `s` of `path` (its lane), speed `v`, acceleration `a`.
pub(crate) struct EgoSpec {
    pub path: Path,
    pub s: f64,
    pub v: f64,
    pub a: f64,
}

impl EgoSpec {
    pub fn pose(&self) -> Pose {
        self.path.pose(self.s)
    }

    /// Candidate poses (ego frame, t = 0.5 … 4.0 s) following the ego's path with a longitudinal motion and a
    /// lateral offset.
    pub fn follow(&self, long: &dyn Longitudinal, lat: &Lateral) -> Vec<[f64; 3]> {
        let origin = self.pose();
        (1..=8)
            .map(|k| {
                let t = 0.5 * k as f64;
                let (s, v) = long.sv(t);
                let (d, dd) = lat.at(t);
                let (p, _) = state_on(&self.path, self.s + s, v, d, dd);
                let r = origin.relative(&p);
                [r.x, r.y, r.h]
            })
            .collect()
    }

    /// NAVSIM's constant-velocity agent: straight ahead in the ego frame at the current speed.
    pub fn constant_velocity(&self) -> Vec<[f64; 3]> {
        (1..=8).map(|k| [self.v * 0.5 * k as f64, 0.0, 0.0]).collect()
    }

    /// Following the lane at a constant deceleration.
    pub fn brake(&self, decel: f64) -> Vec<[f64; 3]> {
        self.follow(&SpeedProfile::constant(self.v).then(0.0, -decel), &Lateral::fixed(0.0))
    }
}

pub(crate) struct SceneSpec {
    pub token: String,
    pub log_id: String,
    pub category: String,
    pub description: String,
    /// Placement key: scenes of one site share their world placement (the two intersection scenes).
    pub site: String,
    pub map: RawMap,
    pub ego: EgoSpec,
    /// 0.5 (11 frames) or 0.1 (51 frames).
    pub agents_dt: f64,
    pub agents: Vec<AgentSpec>,
    pub command: DrivingCommand,
    /// Named candidates in the ego frame; one of them is `lane_follow`.
    pub candidates: Vec<(String, Vec<[f64; 3]>)>,
}

// ---------------------------------------------------------------------------------------------------------------
// Map building blocks
// ---------------------------------------------------------------------------------------------------------------

/// A road along `path`: `fwd` lanes in the path's direction (lane 0 leftmost, centred at `d0`, the next ones to its
/// right) and `opp` lanes the other way on their left, each direction in its own roadblocks, split at `splits`.
pub(crate) struct Road {
    pub path: Path,
    pub w: f64,
    pub fwd: usize,
    pub d0: f64,
    pub opp: usize,
    pub splits: Vec<f64>,
    pub limit: Option<f64>,
    pub prefix: String,
}

impl Road {
    /// Left offset (from the road's path) of forward lane `i`.
    pub fn fwd_d(&self, i: usize) -> f64 {
        self.d0 - i as f64 * self.w
    }

    /// Left offset (from the road's path) of opposite lane `j` (0 = next to the divider).
    pub fn opp_d(&self, j: usize) -> f64 {
        self.d0 + self.w / 2.0 + (j as f64 + 0.5) * self.w
    }

    pub fn fwd_lane_path(&self, i: usize) -> Path {
        self.path.offset(self.fwd_d(i))
    }

    /// The path of opposite lane `j`, in its driving direction; arc length `length − s` of the road's path.
    pub fn opp_lane_path(&self, j: usize) -> Path {
        self.path.reversed().offset(-self.opp_d(j))
    }

    pub fn length(&self) -> f64 {
        self.path.length()
    }

    /// The roadblocks (forward ones first, in driving order, then the opposite ones) and the route (every
    /// forward roadblock).
    pub fn build(&self) -> (Vec<RawRoadblock>, Vec<String>) {
        let k = self.splits.len() - 1;
        let w = self.w;
        let p = &self.prefix;
        let mut blocks = Vec::new();
        let mut route = Vec::new();
        for b in 0..k {
            let (s0, s1) = (self.splits[b], self.splits[b + 1]);
            let lanes = (0..self.fwd)
                .map(|i| {
                    let next = if b + 1 < k { vec![format!("{p}f{}_{i}", b + 1)] } else { Vec::new() };
                    geom::lane(&format!("{p}f{b}_{i}"), &self.path, s0, s1, self.fwd_d(i), w, self.limit, next)
                })
                .collect();
            let id = format!("{p}f{b}");
            let lo = self.fwd_d(self.fwd - 1) - w / 2.0;
            let hi = self.d0 + w / 2.0;
            blocks.push(geom::roadblock(&id, false, &self.path, s0, s1, lo, hi, lanes));
            route.push(id);
        }
        if self.opp > 0 {
            let rev = self.path.reversed();
            let len = self.length();
            for m in 0..k {
                let (s0, s1) = (len - self.splits[k - m], len - self.splits[k - 1 - m]);
                let lanes = (0..self.opp)
                    .map(|j| {
                        let next = if m + 1 < k { vec![format!("{p}o{}_{j}", m + 1)] } else { Vec::new() };
                        geom::lane(&format!("{p}o{m}_{j}"), &rev, s0, s1, -self.opp_d(j), w, self.limit, next)
                    })
                    .collect();
                let lo = -self.opp_d(self.opp - 1) - w / 2.0;
                let hi = -self.opp_d(0) + w / 2.0;
                blocks.push(geom::roadblock(&format!("{p}o{m}"), false, &rev, s0, s1, lo, hi, lanes));
            }
        }
        (blocks, route)
    }

    /// The full-form map of this road alone.
    pub fn map(&self) -> RawMap {
        let (roadblocks, route) = self.build();
        RawMap {
            roadblocks: Some(roadblocks),
            intersections: Some(Vec::new()),
            carparks: Some(Vec::new()),
            route_roadblock_ids: Some(route),
            ..RawMap::default()
        }
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Placement in the world, rounding, assembly
// ---------------------------------------------------------------------------------------------------------------

/// The seeded generator (shared with the rest of the project).
pub use sim::rng::SplitMix64;

/// FNV-1a, to derive a per-site stream from the seed.
fn fnv1a(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01B3))
}

/// Rigid placement of a site: rotate by `theta`, then translate.
#[derive(Clone, Copy, Debug)]
struct Placement {
    theta: f64,
    tx: f64,
    ty: f64,
}

impl Placement {
    fn draw(seed: u64, log_id: &str, site: &str) -> Placement {
        let mut rng = SplitMix64::new(seed ^ fnv1a(site));
        // Logs of one city share an origin; the highway log sits at UTM-scale coordinates, as nuPlan maps do.
        let (bx, by) = match log_id {
            l if l.contains("highway") => (664_000.0, 3_997_000.0),
            l if l.contains("suburb") => (-1_500.0, 2_200.0),
            l if l.contains("urban") => (800.0, -600.0),
            _ => (0.0, 0.0),
        };
        Placement { theta: rng.range(-PI, PI), tx: bx + rng.range(-400.0, 400.0), ty: by + rng.range(-400.0, 400.0) }
    }

    fn point(&self, p: [f64; 2]) -> [f64; 2] {
        let q = rot(self.theta, p);
        [pos(q[0] + self.tx), pos(q[1] + self.ty)]
    }

    fn heading(&self, h: f64) -> f64 {
        ang(wrap(h + self.theta))
    }

    fn vector(&self, v: [f64; 2]) -> [f64; 2] {
        let q = rot(self.theta, v);
        [num(q[0]), num(q[1])]
    }
}

/// Positions to 0.1 mm.
fn pos(x: f64) -> f64 {
    (x * 1e4).round() / 1e4 + 0.0
}

/// Angles to 0.1 µrad.
fn ang(x: f64) -> f64 {
    (x * 1e7).round() / 1e7 + 0.0
}

/// Speeds, accelerations, dimensions to 1e-4.
fn num(x: f64) -> f64 {
    (x * 1e4).round() / 1e4 + 0.0
}

fn round_poses(poses: &[[f64; 3]]) -> Vec<[f64; 3]> {
    poses.iter().map(|p| [pos(p[0]), pos(p[1]), ang(p[2])]).collect()
}

fn place_map(map: &RawMap, pl: &Placement) -> RawMap {
    let pts = |v: &[[f64; 2]]| v.iter().map(|p| pl.point(*p)).collect::<Vec<_>>();
    let mut m = map.clone();
    for rb in m.roadblocks.iter_mut().flatten() {
        rb.polygon = pts(&rb.polygon);
        for l in &mut rb.lanes {
            l.polygon = pts(&l.polygon);
            l.centerline = pts(&l.centerline);
        }
    }
    for a in m.intersections.iter_mut().flatten().chain(m.carparks.iter_mut().flatten()) {
        a.polygon = pts(&a.polygon);
    }
    m
}

/// Assembles the native scene file of a spec.
fn finalize(spec: &SceneSpec, opts: &Options) -> RawScenario {
    let pl = Placement::draw(opts.seed, &spec.log_id, &spec.site);
    let ego = &spec.ego;
    let p0 = ego.pose();
    let k = ego.path.curvature(ego.s);
    let e = pl.point([p0.x, p0.y]);
    let raw_ego = RawEgo {
        x: e[0],
        y: e[1],
        heading: pl.heading(p0.h),
        vx: num(ego.v),
        vy: 0.0,
        ax: num(ego.a),
        ay: num(ego.v * ego.v * k),
        time_us: None,
    };
    // History at 2 Hz, t = −1.5 … 0 s, with the current acceleration (constant speed if it would reverse).
    let history = [-1.5, -1.0, -0.5, 0.0]
        .iter()
        .map(|&t: &f64| {
            let ds = if ego.v + ego.a * -1.5 >= 0.0 { ego.v * t + 0.5 * ego.a * t * t } else { ego.v * t };
            let p = ego.path.pose(ego.s + ds);
            let q = pl.point([p.x, p.y]);
            [q[0], q[1], pl.heading(p.h)]
        })
        .collect();
    let n = if spec.agents_dt == 0.1 { 51 } else { 11 };
    let frames = (0..n)
        .map(|i| {
            let t = if n == 51 { i as f64 / 10.0 } else { i as f64 / 2.0 };
            let boxes = spec
                .agents
                .iter()
                .map(|a| {
                    let (p, v) = a.at(t);
                    let c = pl.point([p.x, p.y]);
                    let v = if a.kind.is_agent() { pl.vector(v) } else { [0.0, 0.0] };
                    AgentBox {
                        id: a.id.as_str().into(),
                        kind: a.kind,
                        x: c[0],
                        y: c[1],
                        heading: pl.heading(p.h),
                        length: a.length,
                        width: a.width,
                        height: a.height,
                        vx: v[0],
                        vy: v[1],
                    }
                })
                .collect();
            RawFrame::Timed(RawTimedFrame { time_s: t, boxes })
        })
        .collect();
    let candidates: Vec<RawTrajectory> = spec
        .candidates
        .iter()
        .map(|(name, poses)| RawTrajectory {
            name: Some(name.clone()),
            interval_length: 0.5,
            poses: round_poses(poses),
            float32: false,
        })
        .collect();
    let reference = match opts.reference {
        ReferenceMode::PdmClosed => RawReference::PdmClosed {},
        ReferenceMode::Poses => {
            let lf = spec
                .candidates
                .iter()
                .find(|(n, _)| n == "lane_follow")
                .unwrap_or_else(|| panic!("scene {} has no lane_follow candidate", spec.token));
            RawReference::Poses { interval_length: 0.5, poses: round_poses(&lf.1) }
        }
    };
    RawScenario {
        schema: NATIVE_SCHEMA.into(),
        name: None,
        token: Some(spec.token.clone()),
        log_id: Some(spec.log_id.clone()),
        category: Some(spec.category.clone()),
        description: Some(spec.description.clone()),
        seed: Some(serde_json::Value::from(opts.seed)),
        source: None,
        ego: raw_ego,
        vehicle: None,
        vehicle_scope: None,
        ego_history_xyh_2hz: Some(history),
        map: place_map(&spec.map, &pl),
        traffic_lights: Vec::new(),
        agents: RawAgents { dt: None, frames },
        driving_command: Some(spec.command),
        trajectory: None,
        candidates: Some(candidates),
        reference,
        cameras: None,
    }
}

#[cfg(test)]
mod tests;

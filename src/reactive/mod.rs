//! Reactive-traffic stress runs: a planner closed loop in highway-env, with s2sim's own tracker and bicycle model
//! driving the ego and s2sim's scorer judging the executed rollout.
//!
//! # How the two simulators are kept in step
//!
//! Both run at 0.1 s. s2sim owns the ego: every `replan_every` steps (2 Hz by default) the environment's state is
//! converted into a [`Scenario`] (ego rear-axle state + 2 Hz history, the other vehicles as boxes with
//! velocities, the lanes near the ego as a local map, the ego's route as the mission) and the planner returns
//! its 8 poses; they become the 41 reference states, and for each 0.1 s step the LQR tracker gives a command
//! that the bicycle model integrates over [`SIM_STEP_S`] ([`sim::lqr`], [`sim::bicycle::propagate`], the
//! same code as `score`). The new ego state is pushed into highway-env (box centre, heading, speed; y and
//! heading mirrored) and the environment advances one 0.1 s frame: `simulation_frequency = policy_frequency =
//! 10`, the ego's `act` is a no-op and its `step` applies the pushed state, so inside `road.step` the ego
//! moves exactly as s2sim computed while every IDM/MOBIL vehicle takes its own step, having chosen its action
//! (`road.act`) from the ego's previous state — the same ordering highway-env uses for its own ego. The next
//! snapshot is read back; the ego it reports is checked against s2sim's state (tests/reactive.rs).
//!
//! # Scoring
//!
//! The executed rollout is cut into 4 s windows (41 states) starting every 4 s (the last one ends at the last
//! step, overlapping the previous one when the episode is not a multiple of 4 s); each window is scored by
//! [`scorer::score_rollout`] against the map at its start and a scoring observation made of the recorded
//! other-vehicle boxes at 10 Hz from the window start (51 frames, fewer at the episode's end). This is NAVSIM's
//! unit of scoring, so the numbers read like PDMS sub-scores. Episode NC, DAC, TTC and comfort are the minimum
//! over windows, progress is the sum, PDMS is the mean of the window PDMS. EP has no PDM-Closed reference in a
//! closed loop: a window's EP is its raw progress over the distance at the lane's speed limit in 4 s, capped
//! at 1.

use std::collections::BTreeMap;
use std::ffi::CString;
use std::path::{Path, PathBuf};
use std::time::Instant;

use pyo3::prelude::*;
use pyo3::types::PyModule;

use planner::{plan_scenario, Planner};
use sim::bicycle::{propagate, SIM_STEP_S};
use sim::interpolation::reference_states;
use sim::lqr::{LqrParams, LqrTracker};
use sim::map::{LaneInput, Map, RoadblockInput};
use sim::prepare::prepare;
use sim::scenario::{AgentBox, AgentFrames, AgentKind, Reference, Scenario, VehicleScope};
use sim::state::{idx, StateRow};
use sim::{EgoState, Point, Polygon, Pose2, VehicleParameters, DT_S};

use crate::stress::StressArgs;

#[cfg(feature = "viewer")]
pub mod rrd;

const HELPER: &str = include_str!("helper.py");

/// `--rerun`'s recording: [`rrd::EpisodeWriter`] with the viewer, a refusal without it.
struct EpisodeLog {
    #[cfg(feature = "viewer")]
    inner: rrd::EpisodeWriter,
}

impl EpisodeLog {
    /// Creates the file; without the `viewer` feature the error says how to rebuild, before any episode runs.
    fn create(path: &Path) -> anyhow::Result<EpisodeLog> {
        #[cfg(feature = "viewer")]
        {
            Ok(EpisodeLog { inner: rrd::EpisodeWriter::create(path)? })
        }
        #[cfg(not(feature = "viewer"))]
        {
            let _ = path;
            anyhow::bail!(
                "`stress --rerun` needs Rerun support: this s2sim was built without the `viewer` feature; rebuild \
                 with `cargo build --release --features \"reactive viewer\"`"
            )
        }
    }

    #[allow(unused_variables)]
    fn log(&mut self, c: &EpisodeConfig, index: usize, e: &Episode, planner: &str) -> anyhow::Result<()> {
        #[cfg(feature = "viewer")]
        {
            self.inner.log_episode(c, index, e, planner)
        }
        #[cfg(not(feature = "viewer"))]
        {
            Ok(())
        }
    }

    /// Writes the layout and flushes; returns the number of episodes logged.
    fn finish(self) -> anyhow::Result<usize> {
        #[cfg(feature = "viewer")]
        {
            self.inner.finish()
        }
        #[cfg(not(feature = "viewer"))]
        {
            Ok(0)
        }
    }
}

/// The ego as s2sim sees highway-env's 5 m × 2 m car: rear axle 1 m from the rear bumper, 3 m wheel base.
pub const EGO: VehicleParameters = VehicleParameters {
    width: 2.0,
    front_length: 4.0,
    rear_length: 1.0,
    wheel_base: 3.0,
    cog_position_from_rear_axle: 1.5,
    height: 1.5,
};
/// Radius of the local map around the ego, m.
const MAP_RADIUS_M: f64 = 150.0;
/// Lane sampling step, m.
const LANE_STEP_M: f64 = 4.0;
/// Largest gap between a lane's end and the start of a lane it leads to (a lane width + 1 m, as `helper.py`
/// allows; highway-env's lanes are 4 m wide), m.
const LINK_MAX_GAP_M: f64 = 5.0;
/// Steps per scoring window (4 s).
pub const WINDOW_STEPS: usize = 40;

/// One episode's settings.
#[derive(Clone, Debug)]
pub struct EpisodeConfig {
    pub env: String,
    pub density: f64,
    pub aggressiveness: f64,
    pub seed: u64,
    pub steps: usize,
    pub replan_every: usize,
    /// Test hook: raise a Python exception at this step.
    pub fail_at_step: Option<usize>,
    /// Test hook: park a stopped car this far ahead of the ego's centre, in its lane.
    pub stage_obstacle_ahead_m: Option<f64>,
}

/// A vehicle of one snapshot, in s2sim's frame (y left), box centre.
#[derive(Clone, Debug, PartialEq)]
pub struct Actor {
    pub id: i64,
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    pub speed: f64,
    pub length: f64,
    pub width: f64,
    pub crashed: bool,
}

/// One snapshot of the environment, in s2sim's frame.
#[derive(Clone, Debug)]
pub struct Snapshot {
    pub time_s: f64,
    /// The ego as highway-env holds it (box centre).
    pub ego: Actor,
    pub others: Vec<Actor>,
}

/// Scores of one 4 s window.
#[derive(Clone, Debug)]
pub struct WindowScore {
    pub start_step: usize,
    pub nc: f64,
    pub dac: f64,
    pub ttc: f64,
    pub comfort: f64,
    pub ep: f64,
    pub pdms: f64,
    pub raw_progress_m: f64,
    pub at_fault_collisions: usize,
    pub collisions: usize,
    /// First off-road step inside the window.
    pub first_off_road_step: Option<usize>,
    /// Every step of the window (0 … 40, relative to its start) whose footprint is off the drivable area.
    pub off_road_steps: Vec<usize>,
    /// Every contact the scorer considered, in order.
    pub collision_events: Vec<WindowCollision>,
    /// First step (relative to the window start) where TTC is violated.
    pub ttc_violation_step: Option<usize>,
    /// The route centerline the window's progress is measured along (NAVSIM's, from the window's map).
    pub centerline: Vec<Point>,
}

/// One contact of a window's rollout with another vehicle, as the scorer saw it.
#[derive(Clone, Debug, PartialEq)]
pub struct WindowCollision {
    /// Step relative to the window start.
    pub step: usize,
    /// The other vehicle's track (`hw<id>`).
    pub track: String,
    /// The scorer's collision type (`ActiveFront`, `Lateral`, …).
    pub kind: String,
    pub at_fault: bool,
}

/// One replanning step: the planner's trajectory as the tracker followed it (world = s2sim frame, rear axle).
#[derive(Clone, Debug, PartialEq)]
pub struct PlanRecord {
    pub step: usize,
    /// The planner's 8 poses at 0.5 … 4.0 s, composed with the ego pose of that step.
    pub poses: Vec<Pose2>,
    /// The 41 reference states interpolated from them (what the LQR tracker follows), `[x, y, heading]`.
    pub reference: Vec<[f64; 3]>,
}

/// One episode run and scored.
#[derive(Clone, Debug)]
pub struct Episode {
    /// s2sim's executed rollout: state 0 and one state per 0.1 s step (rear axle, s2sim frame).
    pub states: Vec<StateRow>,
    /// The ego as highway-env reports it after each step (state 0 included), converted to rear axle
    /// `[x, y, heading, speed]` in s2sim's frame.
    pub env_ego: Vec<[f64; 4]>,
    /// Snapshots, one per state.
    pub snapshots: Vec<Snapshot>,
    pub windows: Vec<WindowScore>,
    /// The local map each window was scored against, by window start step.
    pub window_maps: Vec<(usize, Map)>,
    /// The planner's trajectory at every replanning step that produced one.
    pub plans: Vec<PlanRecord>,
    /// The replanning steps where the planner failed (the previous plan was kept).
    pub plan_failure_steps: Vec<usize>,
    pub plan_failures: usize,
    /// Seconds spent in s2sim (planning, tracking, scene building, scoring) and inside Python calls.
    pub ours_s: f64,
    pub env_s: f64,
    pub env_crashed: bool,
}

/// One row of the sweep.
#[derive(Clone, Debug)]
pub struct EpisodeRow {
    pub config: EpisodeConfig,
    pub planner: String,
    pub result: Result<EpisodeSummary, String>,
}

/// An episode's numbers.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeSummary {
    pub steps: usize,
    pub windows: usize,
    pub nc: f64,
    pub dac: f64,
    pub ttc: f64,
    pub comfort: f64,
    pub ep: f64,
    pub pdms: f64,
    pub progress_m: f64,
    pub at_fault_collisions: usize,
    pub collisions: usize,
    pub env_crashed: bool,
    pub plan_failures: usize,
    pub ours_ms_per_step: f64,
    pub env_ms_per_step: f64,
}

// ---------------------------------------------------------------------------------------------------------------
// Python side

/// The venv: `S2SIM_VENV` when set (and only it), else `VIRTUAL_ENV`, `./.venv`, the checkout's `.venv`.
fn venv_dir() -> Option<PathBuf> {
    if let Some(v) = std::env::var_os("S2SIM_VENV") {
        return Some(PathBuf::from(v));
    }
    let candidates = [
        std::env::var_os("VIRTUAL_ENV").map(PathBuf::from),
        Some(PathBuf::from(".venv")),
        Some(Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv")),
    ];
    candidates.into_iter().flatten().find(|p| p.join("lib").is_dir())
}

/// The venv's `site-packages` folders.
pub fn site_packages() -> Vec<PathBuf> {
    let Some(v) = venv_dir() else { return Vec::new() };
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(v.join("lib")) {
        for e in rd.flatten() {
            let p = e.path().join("site-packages");
            if e.file_name().to_string_lossy().starts_with("python") && p.is_dir() {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// Whether the venv holds highway-env (the tests skip without it).
pub fn highway_env_installed() -> bool {
    site_packages().iter().any(|p| p.join("highway_env").is_dir())
}

fn py_err(py: Python<'_>, e: PyErr) -> String {
    let tb = e.traceback(py).and_then(|t| t.format().ok()).unwrap_or_default();
    let tb = tb.trim_end();
    if tb.is_empty() {
        format!("python: {e}")
    } else {
        format!("python: {e} ({})", tb.lines().last().unwrap_or("").trim())
    }
}

// A `PyOnceLock`, not a `std` one: initialising imports Python code, which releases the GIL now and then; another
// thread waiting on a std lock while holding the GIL would deadlock.
static HELPER_MODULE: pyo3::sync::PyOnceLock<Result<Py<PyModule>, String>> = pyo3::sync::PyOnceLock::new();

fn helper(py: Python<'_>) -> Result<Bound<'_, PyModule>, String> {
    let m = HELPER_MODULE.get_or_init(py, || {
        let run = || -> PyResult<Py<PyModule>> {
            let site = py.import("site")?;
            for p in site_packages() {
                site.call_method1("addsitedir", (p.to_string_lossy().to_string(),))?;
            }
            let code = CString::new(HELPER).expect("helper.py has no NUL");
            Ok(PyModule::from_code(py, &code, c"s2sim_highway_helper.py", c"s2sim_highway_helper")?.unbind())
        };
        run().map_err(|e| {
            let hint = if e.is_instance_of::<pyo3::exceptions::PyImportError>(py) {
                " — install the Python side with `bash scripts/setup.sh` (or point S2SIM_VENV at a venv with highway-env)"
            } else {
                ""
            };
            format!("{}{hint}", py_err(py, e))
        })
    });
    m.as_ref().map(|m| m.bind(py).clone()).map_err(Clone::clone)
}

type EgoTuple = (f64, f64, f64, f64, f64, f64, bool, String, String, i64);
type OtherTuple = (i64, f64, f64, f64, f64, f64, f64, bool);
type SnapTuple = (f64, EgoTuple, Vec<OtherTuple>);
type LaneTuple = (String, String, i64, Vec<(f64, f64)>, Vec<(f64, f64)>, Vec<(f64, f64)>, f64, f64, Vec<String>);

fn snapshot_of(t: SnapTuple) -> Snapshot {
    let (time_s, e, others) = t;
    let ego = Actor { id: -1, x: e.0, y: -e.1, heading: -e.2, speed: e.3, length: e.4, width: e.5, crashed: e.6 };
    let others = others
        .into_iter()
        .map(|o| Actor { id: o.0, x: o.1, y: -o.2, heading: -o.3, speed: o.4, length: o.5, width: o.6, crashed: o.7 })
        .collect();
    Snapshot { time_s, ego, others }
}

/// A live highway-env episode.
struct PyEpisode {
    obj: Py<PyAny>,
}

impl PyEpisode {
    fn new(c: &EpisodeConfig) -> Result<PyEpisode, String> {
        Python::attach(|py| {
            let m = helper(py)?;
            let fail = c.fail_at_step.map(|s| s as i64).unwrap_or(-1);
            let obj = m
                .getattr("Episode")
                .and_then(|cls| cls.call1((c.env.as_str(), c.density, c.aggressiveness, c.seed, fail)))
                .map_err(|e| py_err(py, e))?;
            if let Some(d) = c.stage_obstacle_ahead_m {
                obj.call_method1("stage_obstacle", (d,)).map_err(|e| py_err(py, e))?;
            }
            Ok(PyEpisode { obj: obj.unbind() })
        })
    }

    fn call<T, A>(&self, name: &str, args: A) -> Result<T, String>
    where
        T: for<'py> FromPyObjectOwned<'py>,
        A: for<'py> pyo3::call::PyCallArgs<'py>,
    {
        Python::attach(|py| {
            let r = self.obj.bind(py).call_method1(name, args).map_err(|e| py_err(py, e))?;
            r.extract::<T>().map_err(|e| py_err(py, e.into()))
        })
    }

    fn snapshot(&self) -> Result<Snapshot, String> {
        self.call::<SnapTuple, _>("snapshot", ()).map(snapshot_of)
    }

    fn step(&self, center_x: f64, center_y: f64, heading: f64, speed: f64) -> Result<Snapshot, String> {
        self.call::<SnapTuple, _>("step", (center_x, -center_y, -heading, speed)).map(snapshot_of)
    }

    fn lanes(&self, x: f64, y: f64) -> Result<Vec<LaneTuple>, String> {
        self.call("lanes", (x, -y, MAP_RADIUS_M, LANE_STEP_M))
    }

    fn route(&self) -> Result<Vec<(String, String)>, String> {
        self.call("route", (12,))
    }
}

impl Drop for PyEpisode {
    fn drop(&mut self) {
        Python::attach(|py| {
            let _ = self.obj.bind(py).call_method0("close");
        });
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Scene conversion

fn center_of(state: &StateRow) -> (f64, f64) {
    let d = EGO.rear_axle_to_center();
    let h = state[idx::HEADING];
    (state[idx::X] + d * h.cos(), state[idx::Y] + d * h.sin())
}

fn rear_axle_of(a: &Actor) -> [f64; 4] {
    let d = EGO.rear_axle_to_center();
    [a.x - d * a.heading.cos(), a.y - d * a.heading.sin(), a.heading, a.speed]
}

fn mirror(points: &[(f64, f64)]) -> Vec<Point> {
    points.iter().map(|&(x, y)| Point::new(x, -y)).collect()
}

fn ring(left: &[Point], right: &[Point]) -> Vec<Point> {
    left.iter().copied().chain(right.iter().rev().copied()).collect()
}

fn polygon(points: Vec<Point>) -> Polygon {
    Polygon::new(points.clone()).unwrap_or_else(|_| Polygon::new_unchecked(points))
}

/// The local map from highway-env's lanes: one roadblock per lane edge `from>to`, one lane per lane index, lane
/// `A` → lane `B` when highway-env lets a vehicle go on from A to B (`helper.py` `_next_lanes`: the next lane
/// `RoadNetwork.next_lane` picks on each road leaving A's end node; so the inner lane of a two-lane roundabout
/// leads to its exit) and B is in the local map and starts within [`LINK_MAX_GAP_M`] of where A's sampled
/// centreline ends (a lane cut off by the map radius before its end links to nothing). The route is the ego's route
/// edges.
fn build_map(lanes: &[LaneTuple], route: &[(String, String)]) -> Result<Map, String> {
    let mut edges: BTreeMap<(String, String), Vec<&LaneTuple>> = BTreeMap::new();
    for l in lanes {
        edges.entry((l.0.clone(), l.1.clone())).or_default().push(l);
    }
    let lane_id = |l: &LaneTuple| format!("{}>{}>{}", l.0, l.1, l.2);
    let starts: Vec<(String, Point)> = lanes.iter().map(|l| (lane_id(l), Point::new(l.3[0].0, -l.3[0].1))).collect();
    let mut roadblocks = Vec::new();
    for ((from, to), ls) in &edges {
        let mut ls = ls.clone();
        ls.sort_by_key(|l| l.2);
        let mut inputs = Vec::new();
        for l in &ls {
            let centre = mirror(&l.3);
            let end = *centre.last().expect("≥ 2 samples");
            let id = lane_id(l);
            let outgoing = starts
                .iter()
                .filter(|(oid, p)| *oid != id && l.8.contains(oid) && (p - end).norm() < LINK_MAX_GAP_M)
                .map(|(oid, _)| oid.clone())
                .collect();
            inputs.push(LaneInput {
                id,
                polygon: polygon(ring(&mirror(&l.4), &mirror(&l.5))),
                centerline: centre,
                speed_limit_mps: (l.6 > 0.0).then_some(l.6),
                outgoing,
            });
        }
        let first = ls.first().expect("non-empty edge");
        let last = ls.last().expect("non-empty edge");
        roadblocks.push(RoadblockInput {
            id: format!("{from}>{to}"),
            connector: false,
            polygon: polygon(ring(&mirror(&first.4), &mirror(&last.5))),
            lanes: inputs,
        });
    }
    let route_ids: Vec<String> = route
        .iter()
        .map(|(a, b)| format!("{a}>{b}"))
        .filter(|id| edges.keys().any(|(a, b)| format!("{a}>{b}") == *id))
        .collect();
    Map::build(roadblocks, Vec::new(), Vec::new(), route_ids).map_err(|e| format!("local map: {e}"))
}

fn agent_boxes(s: &Snapshot) -> Vec<AgentBox> {
    s.others
        .iter()
        .map(|a| AgentBox {
            id: format!("hw{}", a.id).into(),
            kind: AgentKind::Vehicle,
            x: a.x,
            y: a.y,
            heading: a.heading,
            length: a.length,
            width: a.width,
            height: 1.5,
            vx: a.speed * a.heading.cos(),
            vy: a.speed * a.heading.sin(),
        })
        .collect()
}

fn ego_state(state: &StateRow, step: usize) -> EgoState {
    EgoState {
        rear_axle: Pose2::new(state[idx::X], state[idx::Y], state[idx::HEADING]),
        vx_mps: state[idx::VELOCITY_X],
        vy_mps: 0.0,
        ax_mps2: state[idx::ACCELERATION_X],
        ay_mps2: 0.0,
        time_us: step as i64 * 100_000,
    }
}

/// The 4 rear-axle poses at 2 Hz ending at `step` (before the start: extrapolated back at the initial speed).
fn history(states: &[StateRow], step: usize) -> Vec<Pose2> {
    (0..4)
        .rev()
        .map(|k| {
            let back = 5 * k;
            if back <= step {
                let s = &states[step - back];
                Pose2::new(s[idx::X], s[idx::Y], s[idx::HEADING])
            } else {
                let s = &states[0];
                let dt = (back - step) as f64 * DT_S;
                let h = s[idx::HEADING];
                Pose2::new(
                    s[idx::X] - s[idx::VELOCITY_X] * dt * h.cos(),
                    s[idx::Y] - s[idx::VELOCITY_X] * dt * h.sin(),
                    h,
                )
            }
        })
        .collect()
}

fn scene(token: String, map: Map, states: &[StateRow], step: usize, frames: Vec<Vec<AgentBox>>) -> Scenario {
    Scenario {
        token,
        log_id: None,
        ego: ego_state(&states[step], step),
        vehicle: EGO,
        vehicle_scope: VehicleScope::All,
        ego_history: history(states, step),
        map,
        traffic_lights: Vec::new(),
        agents: AgentFrames { dt_s: DT_S, frames },
        driving_command: None,
        candidates: Vec::new(),
        reference: Reference::Progress { raw_progress_m: 0.0 },
        cameras: None,
    }
}

// ---------------------------------------------------------------------------------------------------------------
// The loop

struct Timer {
    ours: f64,
    env: f64,
}

impl Timer {
    fn env<T>(&mut self, f: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let r = f();
        self.env += t.elapsed().as_secs_f64();
        r
    }
}

/// Runs one episode closed loop and scores it.
///
/// Episodes of one process run one at a time (a process-wide lock): the GIL serialises them anyway, and
/// interleaving two highway-env episodes on two threads was seen to change their numbers.
pub fn run_episode(c: &EpisodeConfig, planner: &dyn Planner) -> Result<Episode, String> {
    static EPISODE_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _one_at_a_time = EPISODE_LOCK.lock().unwrap_or_else(|p| p.into_inner());
    let start = Instant::now();
    let mut tm = Timer { ours: 0.0, env: 0.0 };
    let ep = tm.env(|| PyEpisode::new(c))?;
    let first = tm.env(|| ep.snapshot())?;
    let ra = rear_axle_of(&first.ego);
    let mut s0 = [0.0; idx::SIZE];
    s0[idx::X] = ra[0];
    s0[idx::Y] = ra[1];
    s0[idx::HEADING] = ra[2];
    s0[idx::VELOCITY_X] = ra[3];
    let mut states = vec![s0];
    let mut env_ego = vec![ra];
    let mut snapshots = vec![first];
    let mut maps: BTreeMap<usize, Map> = BTreeMap::new();
    let mut tracker: Option<(LqrTracker, usize)> = None;
    let mut plans = Vec::new();
    let mut plan_failure_steps = Vec::new();
    let token = |step: usize| format!("{}-d{}-a{}-s{}-t{step}", c.env, c.density, c.aggressiveness, c.seed);
    let local_map = |tm: &mut Timer, states: &[StateRow], step: usize| -> Result<Map, String> {
        let (cx, cy) = center_of(&states[step]);
        let (lanes, route) = tm.env(|| Ok::<_, String>((ep.lanes(cx, cy)?, ep.route()?)))?;
        build_map(&lanes, &route)
    };
    for step in 0..c.steps {
        if step % c.replan_every == 0 || step % WINDOW_STEPS == 0 {
            let map = local_map(&mut tm, &states, step)?;
            if step % WINDOW_STEPS == 0 {
                maps.insert(step, map.clone());
            }
            if step % c.replan_every == 0 {
                let t = Instant::now();
                let scn = scene(token(step), map, &states, step, vec![agent_boxes(&snapshots[step])]);
                match plan_scenario(planner, &scn, None) {
                    Ok(traj) => {
                        let refs = reference_states(&scn.ego, &traj);
                        let poses: Vec<[f64; 3]> =
                            refs.iter().map(|s| [s[idx::X], s[idx::Y], s[idx::HEADING]]).collect();
                        plans.push(PlanRecord {
                            step,
                            poses: traj.poses.iter().map(|p| scn.ego.rear_axle.compose(p)).collect(),
                            reference: poses.clone(),
                        });
                        tracker = Some((LqrTracker::new(poses, LqrParams::navsim(EGO.wheel_base)), 0));
                    }
                    Err(e) => {
                        plan_failure_steps.push(step);
                        if tracker.is_none() {
                            return Err(format!("step {step}: planner {}: {e}", planner.name()));
                        }
                    }
                }
                tm.ours += t.elapsed().as_secs_f64();
            }
        }
        let t = Instant::now();
        let (trk, j) = tracker.as_mut().expect("a plan exists");
        if *j + 1 >= sim::NUM_STATES {
            return Err(format!("step {step}: the planner failed for 4 s; no trajectory left to track"));
        }
        let cmd = trk.command(*j, &states[step]);
        *j += 1;
        let mut next = propagate(&states[step], cmd, EGO.wheel_base, SIM_STEP_S);
        // highway-env's vehicles have no reverse in this loop: a stopped ego stays stopped.
        if next[idx::VELOCITY_X] < 0.0 {
            next[idx::VELOCITY_X] = 0.0;
        }
        tm.ours += t.elapsed().as_secs_f64();
        let (cx, cy) = center_of(&next);
        let snap = tm.env(|| ep.step(cx, cy, next[idx::HEADING], next[idx::VELOCITY_X]))?;
        env_ego.push(rear_axle_of(&snap.ego));
        states.push(next);
        snapshots.push(snap);
    }
    // Windows: every 4 s, plus one ending at the last step.
    let n = states.len() - 1;
    let mut starts: Vec<usize> = (0..).map(|w| w * WINDOW_STEPS).take_while(|s| s + WINDOW_STEPS <= n).collect();
    if n >= WINDOW_STEPS && starts.last().is_some_and(|&s| s + WINDOW_STEPS < n) {
        starts.push(n - WINDOW_STEPS);
    }
    let mut windows = Vec::new();
    let mut window_maps = Vec::new();
    for s in starts {
        let map = match maps.remove(&s) {
            Some(m) => m,
            None => local_map(&mut tm, &states, s)?,
        };
        window_maps.push((s, map.clone()));
        let t = Instant::now();
        let frames: Vec<Vec<AgentBox>> =
            snapshots[s..(s + sim::NUM_OBSERVATION_FRAMES).min(snapshots.len())].iter().map(agent_boxes).collect();
        windows.push(score_window(scene(token(s), map, &states, s, frames), &states[s..=s + WINDOW_STEPS], s)?);
        tm.ours += t.elapsed().as_secs_f64();
    }
    let env_crashed = snapshots.iter().any(|s| s.ego.crashed);
    let _ = start;
    drop(ep);
    Ok(Episode {
        states,
        env_ego,
        snapshots,
        windows,
        window_maps,
        plans,
        plan_failures: plan_failure_steps.len(),
        plan_failure_steps,
        ours_s: tm.ours,
        env_s: tm.env,
        env_crashed,
    })
}

fn score_window(scn: Scenario, states: &[StateRow], start_step: usize) -> Result<WindowScore, String> {
    let prepared = prepare(&scn).map_err(|e| format!("window at step {start_step}: {e}"))?;
    let ctx =
        crate::evaluate::scene_context(&scn, &prepared).map_err(|e| format!("window at step {start_step}: {e}"))?;
    let m = scorer::score_rollout(&ctx, states);
    let limit = prepared.starting_lane.and_then(|l| scn.map.lane(l).speed_limit_mps).unwrap_or(20.0);
    let reference_m = (limit * WINDOW_STEPS as f64 * DT_S).max(5.0);
    let ep = (m.raw_progress_m / reference_m).clamp(0.0, 1.0);
    let pdms = scorer::pdm_score(&m, ep).pdms;
    Ok(WindowScore {
        start_step,
        nc: m.nc,
        dac: m.dac,
        ttc: m.ttc,
        comfort: m.comfort,
        ep,
        pdms,
        raw_progress_m: m.raw_progress_m,
        at_fault_collisions: m.collision.events.iter().filter(|e| e.at_fault).count(),
        collisions: m.collision.events.len(),
        first_off_road_step: m.first_off_road_step(),
        off_road_steps: m.ego_areas.iter().enumerate().filter(|(_, a)| a.non_drivable_area).map(|(k, _)| k).collect(),
        collision_events: m
            .collision
            .events
            .iter()
            .map(|e| WindowCollision {
                step: e.step,
                track: prepared.observation.tracks[e.track].token.to_string(),
                kind: format!("{:?}", e.kind),
                at_fault: e.at_fault,
            })
            .collect(),
        ttc_violation_step: m.ttc_detail.first_violation_step,
        centerline: prepared.centerline.as_ref().map(|c| c.line.points().to_vec()).unwrap_or_default(),
    })
}

/// An episode's row numbers.
pub fn summarize(e: &Episode) -> EpisodeSummary {
    let w = &e.windows;
    let min = |f: &dyn Fn(&WindowScore) -> f64| w.iter().map(f).fold(1.0, f64::min);
    let mean = |f: &dyn Fn(&WindowScore) -> f64| {
        if w.is_empty() {
            f64::NAN
        } else {
            w.iter().map(f).sum::<f64>() / w.len() as f64
        }
    };
    let steps = e.states.len() - 1;
    EpisodeSummary {
        steps,
        windows: w.len(),
        nc: min(&|x| x.nc),
        dac: min(&|x| x.dac),
        ttc: min(&|x| x.ttc),
        comfort: min(&|x| x.comfort),
        ep: mean(&|x| x.ep),
        pdms: mean(&|x| x.pdms),
        // Windows may overlap at the end: progress counts the distinct 4 s blocks plus the tail's share.
        progress_m: w
            .iter()
            .enumerate()
            .map(|(i, x)| {
                let prev_end = if i == 0 { 0 } else { w[i - 1].start_step + WINDOW_STEPS };
                let overlap = prev_end.saturating_sub(x.start_step) as f64 / WINDOW_STEPS as f64;
                x.raw_progress_m * (1.0 - overlap)
            })
            .sum(),
        at_fault_collisions: w.iter().map(|x| x.at_fault_collisions).sum(),
        collisions: w.iter().map(|x| x.collisions).sum(),
        env_crashed: e.env_crashed,
        plan_failures: e.plan_failures,
        ours_ms_per_step: 1e3 * e.ours_s / steps.max(1) as f64,
        env_ms_per_step: 1e3 * e.env_s / steps.max(1) as f64,
    }
}

// ---------------------------------------------------------------------------------------------------------------
// The sweep

/// Runs the whole grid, one row per episode, in a fixed order (env, density, aggressiveness, episode).
///
/// `on_episode` sees every episode that ran (with its index within its cell) before it is summarised.
pub fn run_sweep(
    args: &StressArgs,
    planner: &dyn Planner,
    on_row: &mut dyn FnMut(&EpisodeRow),
    on_episode: &mut dyn FnMut(&EpisodeConfig, usize, &Episode),
) -> anyhow::Result<Vec<EpisodeRow>> {
    let replan_every = (10.0 / args.replan_hz).round();
    if !(args.replan_hz > 0.0) || (replan_every * args.replan_hz - 10.0).abs() > 1e-9 || replan_every < 1.0 {
        anyhow::bail!(
            "--replan-hz {}: 10 / rate must be a whole number of 0.1 s steps (10, 5, 2, 1, 0.5 …)",
            args.replan_hz
        );
    }
    if args.steps < WINDOW_STEPS {
        anyhow::bail!(
            "--steps {}: an episode needs at least one 4 s scoring window ({WINDOW_STEPS} steps)",
            args.steps
        );
    }
    let mut rows = Vec::new();
    for env in &args.envs {
        for &density in &args.density {
            for &aggressiveness in &args.aggressiveness {
                for e in 0..args.episodes {
                    let config = EpisodeConfig {
                        env: env.clone(),
                        density,
                        aggressiveness,
                        seed: args.seed + e as u64,
                        steps: args.steps,
                        replan_every: replan_every as usize,
                        fail_at_step: None,
                        stage_obstacle_ahead_m: None,
                    };
                    let result = run_episode(&config, planner).map(|ep| {
                        on_episode(&config, e, &ep);
                        summarize(&ep)
                    });
                    let row = EpisodeRow { config, planner: planner.name().to_string(), result };
                    on_row(&row);
                    rows.push(row);
                }
            }
        }
    }
    Ok(rows)
}

const CSV_HEADER: &str = "env,planner,density,aggressiveness,seed,steps,windows,nc,dac,ttc,comfort,ep,pdms,progress_m,\
at_fault_collisions,collisions,env_crashed,plan_failures,ours_ms_per_step,env_ms_per_step,error";

/// The per-episode CSV.
pub fn render_csv(rows: &[EpisodeRow]) -> String {
    let mut out = String::from(CSV_HEADER);
    out.push('\n');
    for r in rows {
        let c = &r.config;
        let field = crate::report::csv_field;
        out.push_str(&format!(
            "{},{},{},{},{},",
            field(&c.env),
            field(&r.planner),
            c.density,
            c.aggressiveness,
            c.seed
        ));
        match &r.result {
            Ok(s) => out.push_str(&format!(
                "{},{},{},{},{},{},{:.4},{:.4},{:.2},{},{},{},{},{:.3},{:.3},\n",
                s.steps,
                s.windows,
                s.nc,
                s.dac,
                s.ttc,
                s.comfort,
                s.ep,
                s.pdms,
                s.progress_m,
                s.at_fault_collisions,
                s.collisions,
                s.env_crashed,
                s.plan_failures,
                s.ours_ms_per_step,
                s.env_ms_per_step
            )),
            Err(e) => out.push_str(&format!(",,,,,,,,,,,,,,,{}\n", field(e))),
        }
    }
    out
}

/// The summary table: one line per (env, density, aggressiveness) cell, means over its valid episodes.
pub fn render_summary(rows: &[EpisodeRow]) -> String {
    let mut cells: Vec<((String, String, String), Vec<&EpisodeRow>)> = Vec::new();
    for r in rows {
        let key = (r.config.env.clone(), format!("{}", r.config.density), format!("{}", r.config.aggressiveness));
        match cells.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push(r),
            None => cells.push((key, vec![r])),
        }
    }
    let mut out = String::from(
        "| env | density | aggr. | episodes | errors | NC | DAC | TTC | C | EP | PDMS | at-fault coll. | any coll. | hw crash | ours ms/step | env ms/step |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for ((env, d, a), rs) in &cells {
        let ok: Vec<&EpisodeSummary> = rs.iter().filter_map(|r| r.result.as_ref().ok()).collect();
        let n = ok.len().max(1) as f64;
        let m = |f: &dyn Fn(&EpisodeSummary) -> f64| ok.iter().map(|s| f(s)).sum::<f64>() / n;
        out.push_str(&format!(
            "| {env} | {d} | {a} | {} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |\n",
            rs.len(),
            rs.len() - ok.len(),
            m(&|s| s.nc),
            m(&|s| s.dac),
            m(&|s| s.ttc),
            m(&|s| s.comfort),
            m(&|s| s.ep),
            m(&|s| s.pdms),
            m(&|s| s.at_fault_collisions as f64),
            m(&|s| s.collisions as f64),
            m(&|s| s.env_crashed as u8 as f64),
            m(&|s| s.ours_ms_per_step),
            m(&|s| s.env_ms_per_step),
        ));
    }
    out
}

/// `s2sim stress`.
pub fn run_stress(args: &StressArgs) -> anyhow::Result<bool> {
    let planner = planner::planner_by_name(&args.planner).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut recorder = match &args.rerun {
        Some(path) => Some(EpisodeLog::create(path)?),
        None => None,
    };
    let t = Instant::now();
    let mut log_error: Option<anyhow::Error> = None;
    let rows = run_sweep(
        args,
        planner.as_ref(),
        &mut |r| {
            if let Err(e) = &r.result {
                eprintln!("stress: {} seed {}: {e}", r.config.env, r.config.seed);
            }
        },
        &mut |c, i, e| {
            if let Some(rec) = recorder.as_mut() {
                if let Err(err) = rec.log(c, i, e, planner.name()) {
                    log_error.get_or_insert(err);
                }
            }
        },
    )?;
    let wall = t.elapsed().as_secs_f64();
    if let Some(e) = log_error {
        return Err(e.context("writing the Rerun recording"));
    }
    if let (Some(rec), Some(path)) = (recorder, &args.rerun) {
        let n = rec.finish()?;
        eprintln!("rerun: {n} episodes logged to {} ({})", path.display(), crate::viewer::open_hint(path));
    }
    let csv = render_csv(&rows);
    match &args.out {
        Some(p) => crate::report::write_atomic(p, csv.as_bytes())
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", p.display()))?,
        None => print!("{csv}"),
    }
    println!("\n{}", render_summary(&rows));
    println!("{} episodes in {wall:.1} s", rows.len());
    Ok(rows.iter().all(|r| r.result.is_ok()))
}

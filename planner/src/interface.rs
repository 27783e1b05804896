//! The planner interface: what a planner may see of a scene ([`PlannerInput`]) and what it returns (8 poses at
//! 0.5 s in the ego rear-axle frame at t = 0, as a [`Trajectory`]).
//!
//! # What a planner sees
//!
//! NAVSIM v1.1 gives a test-time agent an `AgentInput`: 4 ego statuses (t = −1.5 … 0 s: pose relative to the
//! current frame, body-frame velocity and acceleration, driving command) and the sensors. It may not read the
//! `Scene`, which holds the future (spec §5, `run_create_submission_pickle.py`). s2sim scenes carry no sensors, so
//! the stand-in for perception is the *current frame* of the scene: agent boxes at t = 0, traffic lights, the map
//! (with the mission, `route_roadblock_ids`, as a nuPlan planner gets it). [`PlannerInput`] holds exactly that and
//! nothing else: the agent frames after t = 0, the candidates and the EP reference are not reachable from it, so a
//! planner cannot leak the future by construction. Camera inputs are the scene's `cameras` (current frame), when it
//! has them.
//!
//! # Privileged planners
//!
//! Some planners are privileged in NAVSIM too, and say so through [`Planner::access`]:
//! * [`Access::Scene`]: the whole [`Scenario`] (NAVSIM's `requires_scene = True`), e.g. log replay of the expert;
//! * [`Access::PreparedScene`]: the scenario and its [`PreparedScene`] (corrected route, centerline, drivable-area
//!   map — and the scoring observation, i.e. ground truth), e.g. PDM-Closed, which NAVSIM builds inside metric
//!   caching from the same preparation. (PDM-Closed itself reads only the current frame; a test checks it.)
//!
//! [`plan_scenario`] builds the input at the level the planner declares and checks its output.

use sim::map::Map;
use sim::prepare::{prepare, PreparedScene};
use sim::scenario::{AgentBox, DrivingCommand, Scenario, TrafficLight, Trajectory};
use sim::{EgoState, Pose2, VehicleParameters};

/// Number of output poses.
pub const NUM_POSES: usize = 8;
/// Interval between output poses, s.
pub const INTERVAL_LENGTH_S: f64 = 0.5;

pub use sim::scenario::{Camera, CameraInputs};

/// What a planner needs beyond the agent input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    /// Only what a NAVSIM agent may use at test time.
    AgentInput,
    /// The whole scene, future included (NAVSIM `requires_scene`).
    Scene,
    /// The scene and its preparation (route, centerline, drivable-area map, scoring observation).
    PreparedScene,
}

/// The privileged part of an input.
#[derive(Clone, Copy)]
pub struct Privileged<'a> {
    pub scenario: &'a Scenario,
    /// Present for [`Access::PreparedScene`].
    pub prepared: Option<&'a PreparedScene>,
}

/// One scene as a planner may see it. Frames: world (map) frame unless a method says "ego frame".
#[derive(Clone, Copy)]
pub struct PlannerInput<'a> {
    token: &'a str,
    log_id: Option<&'a str>,
    ego: EgoState,
    vehicle: VehicleParameters,
    ego_history: &'a [Pose2],
    driving_command: Option<DrivingCommand>,
    map: &'a Map,
    traffic_lights: &'a [TrafficLight],
    agents: &'a [AgentBox],
    cameras: Option<&'a CameraInputs>,
    privileged: Option<Privileged<'a>>,
}

impl<'a> PlannerInput<'a> {
    /// The agent view of a scene: current frame only.
    pub fn agent_view(scenario: &'a Scenario) -> Self {
        PlannerInput {
            token: &scenario.token,
            log_id: scenario.log_id.as_deref(),
            ego: scenario.ego,
            vehicle: scenario.vehicle,
            ego_history: &scenario.ego_history,
            driving_command: scenario.driving_command,
            map: &scenario.map,
            traffic_lights: &scenario.traffic_lights,
            agents: scenario.agents.frames.first().map(|f| f.as_slice()).unwrap_or(&[]),
            cameras: scenario.cameras.as_ref(),
            privileged: None,
        }
    }

    /// The agent view plus the whole scene (and its preparation when given): for privileged planners only.
    pub fn privileged_view(scenario: &'a Scenario, prepared: Option<&'a PreparedScene>) -> Self {
        PlannerInput { privileged: Some(Privileged { scenario, prepared }), ..Self::agent_view(scenario) }
    }

    /// The same input with camera inputs attached.
    pub fn with_cameras(self, cameras: &'a CameraInputs) -> Self {
        PlannerInput { cameras: Some(cameras), ..self }
    }

    /// Scene token.
    pub fn token(&self) -> &'a str {
        self.token
    }

    /// Log id, when the scene names one.
    pub fn log_id(&self) -> Option<&'a str> {
        self.log_id
    }

    /// Current ego state: rear-axle pose (world), body-frame velocity and acceleration, time stamp.
    pub fn ego(&self) -> &EgoState {
        &self.ego
    }

    /// The ego vehicle's dimensions.
    pub fn vehicle(&self) -> &VehicleParameters {
        &self.vehicle
    }

    /// Rear-axle poses at 2 Hz, oldest first, ending at t = 0 (world frame); empty when the scene has none.
    pub fn ego_history(&self) -> &'a [Pose2] {
        self.ego_history
    }

    /// [`Self::ego_history`] in the current ego frame (NAVSIM `EgoStatus.ego_pose`; the last one is ≈ (0, 0, 0)).
    pub fn ego_history_local(&self) -> Vec<Pose2> {
        self.ego_history.iter().map(|p| to_ego_frame(&self.ego.rear_axle, p)).collect()
    }

    /// NAVSIM's driving command, when the scene has one.
    pub fn driving_command(&self) -> Option<DrivingCommand> {
        self.driving_command
    }

    /// The local map (static; includes the route roadblock ids as given).
    pub fn map(&self) -> &'a Map {
        self.map
    }

    /// Traffic lights at t = 0.
    pub fn traffic_lights(&self) -> &'a [TrafficLight] {
        self.traffic_lights
    }

    /// Object boxes at t = 0 (world frame, world-frame velocities).
    pub fn agents(&self) -> &'a [AgentBox] {
        self.agents
    }

    /// Camera inputs of the current frame (`None` when the scene has none).
    pub fn cameras(&self) -> Option<&'a CameraInputs> {
        self.cameras
    }

    /// The privileged part, present only when the planner declared [`Access::Scene`] or
    /// [`Access::PreparedScene`] and the input was built by [`plan_scenario`] (or [`Self::privileged_view`]).
    pub fn privileged(&self) -> Option<Privileged<'a>> {
        self.privileged
    }
}

/// Why a planner produced no trajectory.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("log replay: the scene has no candidate named `expert` (it has: {available}); scenes converted from real logs carry one")]
    NoExpert { available: String },
    #[error("{0}")]
    PdmClosed(#[from] crate::pdm_closed::PdmClosedError),
    #[error("planner `{planner}` needs {what}, which its input does not carry")]
    MissingAccess { planner: String, what: &'static str },
    #[error("scene preparation: {0}")]
    Prepare(String),
    #[error("planner `{planner}` returned an invalid trajectory: {message}")]
    InvalidOutput { planner: String, message: String },
    #[error("planner `{planner}` returned {got} trajectories for a batch of {want}")]
    BatchSize { planner: String, got: usize, want: usize },
    #[error("{0}")]
    Other(String),
}

/// A planner: one scene in, 8 poses at 0.5 s in the ego rear-axle frame at t = 0 out.
pub trait Planner: Send + Sync {
    /// The registry name (`constant-velocity`, …); rows of its output carry it as their candidate name.
    fn name(&self) -> &str;

    /// What the planner reads beyond the agent input (default: nothing).
    fn access(&self) -> Access {
        Access::AgentInput
    }

    /// Plans one scene.
    fn plan(&self, input: &PlannerInput) -> Result<Trajectory, PlanError>;

    /// Plans several scenes, one result per input in input order (default: one [`Self::plan`] call each).
    /// Planners with batched inference override it.
    fn plan_batch(&self, inputs: &[PlannerInput]) -> Vec<Result<Trajectory, PlanError>> {
        inputs.iter().map(|i| self.plan(i)).collect()
    }
}

/// A pose in the world frame expressed in the frame `origin` (NAVSIM `convert_absolute_to_relative_se2_array`:
/// `(p − o) @ R(o)`, heading `normalize_angle(h − h_o)`). Inverse of [`Pose2::compose`] up to rounding.
pub fn to_ego_frame(origin: &Pose2, pose: &Pose2) -> Pose2 {
    sim::frame::pose_in_ego(origin, pose)
}

/// Why a trajectory cannot be scored.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    #[error("interval_length must be finite and > 0, got {0}")]
    Interval(f64),
    #[error("{poses} poses at {interval_s} s span {horizon_s} s; a trajectory must span 4 s (8 poses at 0.5 s)")]
    Horizon { poses: usize, interval_s: f64, horizon_s: f64 },
    #[error("poses[{index}] = [{x}, {y}, {heading}] is not finite")]
    NotFinite { index: usize, x: f64, y: f64, heading: f64 },
}

/// Checks a planner's output: poses spanning exactly 4 s (the contract is 8 at 0.5 s; other samplings spanning
/// 4 s are accepted, as in scenario files and NAVSIM), all finite.
pub fn check_trajectory(t: &Trajectory) -> Result<(), TrajectoryError> {
    if !(t.interval_length_s.is_finite() && t.interval_length_s > 0.0) {
        return Err(TrajectoryError::Interval(t.interval_length_s));
    }
    let horizon = t.interval_length_s * t.poses.len() as f64;
    if t.poses.is_empty() || (horizon - sim::format::TRAJECTORY_HORIZON_S).abs() > 1e-9 {
        return Err(TrajectoryError::Horizon {
            poses: t.poses.len(),
            interval_s: t.interval_length_s,
            horizon_s: horizon,
        });
    }
    for (index, p) in t.poses.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite() && p.heading.is_finite()) {
            return Err(TrajectoryError::NotFinite { index, x: p.x, y: p.y, heading: p.heading });
        }
    }
    Ok(())
}

fn checked(planner: &dyn Planner, r: Result<Trajectory, PlanError>) -> Result<Trajectory, PlanError> {
    let t = r?;
    check_trajectory(&t)
        .map_err(|e| PlanError::InvalidOutput { planner: planner.name().to_string(), message: e.to_string() })?;
    Ok(t)
}

/// Runs `planner` on one scene with the access it declares, and checks the output. `prepared` is used for
/// [`Access::PreparedScene`] planners (prepared here when `None`) and ignored otherwise.
pub fn plan_scenario(
    planner: &dyn Planner,
    scenario: &Scenario,
    prepared: Option<&PreparedScene>,
) -> Result<Trajectory, PlanError> {
    match planner.access() {
        Access::AgentInput => checked(planner, planner.plan(&PlannerInput::agent_view(scenario))),
        Access::Scene => checked(planner, planner.plan(&PlannerInput::privileged_view(scenario, None))),
        Access::PreparedScene => {
            let owned;
            let prepared = match prepared {
                Some(p) => p,
                None => {
                    owned = prepare(scenario).map_err(|e| PlanError::Prepare(e.to_string()))?;
                    &owned
                }
            };
            checked(planner, planner.plan(&PlannerInput::privileged_view(scenario, Some(prepared))))
        }
    }
}

/// Runs `planner` on several scenes through its batch form, with the access it declares; one checked result per
/// scene, in order. `prepared[i]` (when given, same length) is scene i's preparation.
pub fn plan_scenarios(
    planner: &dyn Planner,
    scenarios: &[&Scenario],
    prepared: Option<&[&PreparedScene]>,
) -> Vec<Result<Trajectory, PlanError>> {
    let access = planner.access();
    let mut owned: Vec<Result<PreparedScene, PlanError>> = Vec::new();
    if access == Access::PreparedScene && prepared.is_none() {
        owned = scenarios.iter().map(|s| prepare(s).map_err(|e| PlanError::Prepare(e.to_string()))).collect();
    }
    // Scenes that cannot be prepared are left out of the batch and get their error.
    let mut results: Vec<Option<Result<Trajectory, PlanError>>> = vec![None; scenarios.len()];
    let mut inputs = Vec::with_capacity(scenarios.len());
    let mut slots = Vec::with_capacity(scenarios.len());
    for (i, s) in scenarios.iter().enumerate() {
        let input = match access {
            Access::AgentInput => PlannerInput::agent_view(s),
            Access::Scene => PlannerInput::privileged_view(s, None),
            Access::PreparedScene => match prepared {
                Some(p) => PlannerInput::privileged_view(s, Some(p[i])),
                None => match &owned[i] {
                    Ok(p) => PlannerInput::privileged_view(s, Some(p)),
                    Err(e) => {
                        results[i] = Some(Err(e.clone()));
                        continue;
                    }
                },
            },
        };
        inputs.push(input);
        slots.push(i);
    }
    let out = planner.plan_batch(&inputs);
    if out.len() != inputs.len() {
        let e = PlanError::BatchSize { planner: planner.name().to_string(), got: out.len(), want: inputs.len() };
        for &i in &slots {
            results[i] = Some(Err(e.clone()));
        }
    } else {
        for (r, &i) in out.into_iter().zip(&slots) {
            results[i] = Some(checked(planner, r));
        }
    }
    results.into_iter().map(|r| r.expect("every scene has a result")).collect()
}

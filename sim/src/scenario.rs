//! The validated scene model: what NAVSIM's metric cache holds for one scene, plus named candidates.

use serde::{Deserialize, Serialize};

use crate::map::Map;
use crate::state::{EgoState, Pose2};
use crate::vehicle::VehicleParameters;

/// Object classes of the scoring observation (nuPlan `TrackedObjectType`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AgentKind {
    Vehicle,
    Pedestrian,
    Bicycle,
    TrafficCone,
    Barrier,
    CzoneSign,
    GenericObject,
}

impl AgentKind {
    /// nuPlan `AGENT_TYPES` (vehicle, pedestrian, bicycle): objects with a velocity. The rest are static objects.
    pub fn is_agent(self) -> bool {
        matches!(self, AgentKind::Vehicle | AgentKind::Pedestrian | AgentKind::Bicycle)
    }

    pub fn as_str(self) -> &'static str {
        match self {
            AgentKind::Vehicle => "vehicle",
            AgentKind::Pedestrian => "pedestrian",
            AgentKind::Bicycle => "bicycle",
            AgentKind::TrafficCone => "traffic_cone",
            AgentKind::Barrier => "barrier",
            AgentKind::CzoneSign => "czone_sign",
            AgentKind::GenericObject => "generic_object",
        }
    }
}

/// One object box at one time, world frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentBox {
    /// Track token (shared: a track's boxes in every frame hold the same one, so a clone is a count, not a copy).
    #[serde(with = "crate::shared_str")]
    pub id: std::sync::Arc<str>,
    #[serde(rename = "type")]
    pub kind: AgentKind,
    /// Box centre, m.
    pub x: f64,
    pub y: f64,
    /// Box yaw, rad.
    pub heading: f64,
    pub length: f64,
    pub width: f64,
    pub height: f64,
    /// World-frame velocity, m/s (0 for static objects).
    #[serde(default)]
    pub vx: f64,
    #[serde(default)]
    pub vy: f64,
}

/// The recorded observation: frames at `dt_s` (0.5 s: 11 ground-truth keyframes; 0.1 s: 51 frames) from t = 0.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentFrames {
    pub dt_s: f64,
    pub frames: Vec<Vec<AgentBox>>,
}

/// A trajectory in the ego rear-axle frame at t = 0, sampled at `interval_length_s` from t = interval.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    pub interval_length_s: f64,
    pub poses: Vec<Pose2>,
}

/// A named candidate trajectory to score.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    pub name: String,
    pub trajectory: Trajectory,
}

/// Where EP's normaliser comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum Reference {
    /// Run PDM-Closed on the scene (NAVSIM's metric cache).
    PdmClosed,
    /// The reference's raw progress already multiplied by its NC·DAC.
    Progress { raw_progress_m: f64 },
    /// A given reference trajectory, simulated and scored as proposal 0.
    Poses(Trajectory),
}

/// Which parts of the pipeline see a custom vehicle (golden README, `vehicle_scope`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VehicleScope {
    /// Ego state, bicycle model, tracker and scorer footprint.
    #[default]
    All,
    /// Only the ego state (and so the bicycle model); tracker and scorer stay Pacifica (NAVSIM's wiring).
    EgoStateOnly,
}

/// A traffic light on a lane connector at t = 0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrafficLight {
    pub lane_connector_id: String,
    pub red: bool,
}

/// NAVSIM's driving command (one-hot order left, straight, right, unknown).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DrivingCommand {
    Left,
    Straight,
    Right,
    Unknown,
}

/// One camera of the current frame (NAVSIM's `Camera`): its calibration and, once loaded, its image.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// `cam_f0`, `cam_l0`, … (NAVSIM's names).
    pub name: String,
    /// The image file as the scene names it (a PNG path relative to the scene file); empty for images made in
    /// memory.
    pub image: String,
    /// Pixel size and row-major RGB (`width · height · 3` bytes); 0 × 0 and empty until the image is loaded
    /// (s2sim's scene loader does it).
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
    /// K, in pixels of the image.
    pub intrinsics: [[f64; 3]; 3],
    /// Camera axes in the ego (rear-axle) frame, as columns.
    pub sensor2lidar_rotation: [[f64; 3]; 3],
    /// Camera position in the ego frame, m.
    pub sensor2lidar_translation: [f64; 3],
    /// Distortion coefficients as given (unused by s2sim's planners, as by NAVSIM's).
    pub distortion: Vec<f64>,
}

/// The camera inputs of the current frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CameraInputs {
    pub cameras: Vec<Camera>,
}

impl CameraInputs {
    /// Whether every camera's image has been loaded.
    pub fn is_loaded(&self) -> bool {
        self.cameras
            .iter()
            .all(|c| c.width > 0 && c.height > 0 && c.rgb.len() == c.width as usize * c.height as usize * 3)
    }
}

/// One scene, validated.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// Scene token (the golden files' `name`).
    pub token: String,
    /// Log id, for log-disjoint splits (optional).
    pub log_id: Option<String>,
    pub ego: EgoState,
    pub vehicle: VehicleParameters,
    pub vehicle_scope: VehicleScope,
    /// Rear-axle poses at 2 Hz, oldest first, ending at t = 0 (world frame), when known.
    pub ego_history: Vec<Pose2>,
    pub map: Map,
    pub traffic_lights: Vec<TrafficLight>,
    pub agents: AgentFrames,
    pub driving_command: Option<DrivingCommand>,
    pub candidates: Vec<Candidate>,
    pub reference: Reference,
    /// Camera images of the current frame with their calibrations, when the scene has them.
    pub cameras: Option<CameraInputs>,
}

impl Scenario {
    /// The vehicle the tracker and the scorer footprint use.
    pub fn scoring_vehicle(&self) -> VehicleParameters {
        match self.vehicle_scope {
            VehicleScope::All => self.vehicle,
            VehicleScope::EgoStateOnly => VehicleParameters::PACIFICA,
        }
    }
}

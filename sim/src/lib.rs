//! # sim — the scene model and the non-reactive simulator of s2sim
//!
//! This crate holds what NAVSIM v1.1 keeps in its metric cache for one scene and the machinery that turns a
//! planner's trajectory into the 41 simulated ego states the scorer sees:
//!
//! * [`scenario`] and [`format`]: the validated scene model and its JSON formats (native `s2sim-scenario/1` and the
//!   golden corpus's `navsim-v1.1-oracle/1`);
//! * [`map`], [`route`], [`centerline`], [`drivable_map`]: the local map, NAVSIM's route correction, the
//!   Dijkstra centerline and the 100 m drivable-area map (scene preparation);
//! * [`prepare`] and [`prepared_parts`]: scene preparation, and what it finds as stored indices (the prepared-scene
//!   cache rebuilds a prepared scene from them);
//! * [`observation`]: the 51-frame scoring observation (2 Hz ground truth interpolated to 10 Hz as NAVSIM does);
//! * [`interpolation`]: 8 poses at 0.5 s → 41 reference states at 0.1 s;
//! * [`lqr`], [`bicycle`], [`simulator`]: the batch LQR tracker, the kinematic bicycle model and their loop.
//!
//! Frames: every pose in a [`scenario::Scenario`] is in the world (map) frame except trajectories, which are in the
//! ego rear-axle frame at t = 0 (x forward, y left). [`state::Pose2::compose`] is `world_from_ego`.

pub mod angle;
pub mod area_grid;
pub mod bicycle;
pub mod binary_frames;
pub mod binary_points;
pub mod built_after;
pub mod centerline;
pub mod cholesky;
pub mod cholesky_x4;
pub mod drivable_map;
pub mod format;
pub mod frame;
pub mod geometry;
pub mod hypot;
pub mod interpolation;
pub mod limits;
pub mod lqr;
pub mod map;
pub mod observation;
pub mod output;
pub mod prepare;
pub mod prepared_parts;
pub mod quad_separation;
pub mod rng;
pub mod route;
pub mod same_id;
pub mod scenario;
pub mod shared_str;
pub mod simulator;
pub mod state;
pub mod vehicle;

pub use geometry::{Point, Polygon, Polyline, Quad};
pub use scenario::Scenario;
pub use state::{EgoState, Pose2, StateRow};
pub use vehicle::VehicleParameters;

/// Number of simulated states (t = 0.0 … 4.0 s at 0.1 s).
pub const NUM_STATES: usize = 41;
/// Number of scoring-observation frames (t = 0.0 … 5.0 s at 0.1 s).
pub const NUM_OBSERVATION_FRAMES: usize = 51;
/// Proposal time step, seconds (LQR, TTC offsets, comfort time axis).
pub const DT_S: f64 = 0.1;

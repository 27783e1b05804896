//! # planner — planners of s2sim
//!
//! [`interface`]: the [`Planner`] trait and [`PlannerInput`], the view of a scene a planner may use (current frame
//! only, unless the planner is privileged and says so).
//!
//! [`baselines`]: constant velocity, log replay of the expert, PDM-Closed as a planner, and
//! [`planner_by_name`], the registry.
//!
//! [`pdm_closed`]: NAVSIM v1.1's PDM-Closed as run inside metric caching (the EP reference of the PDM score), built
//! from [`path`] (`PDMPath`), [`idm`] (`BatchIDMPolicy`), [`forecast`] (`PDMObservation`) and [`corridor`] (the
//! leading-agent search corridor).

pub mod baselines;
pub mod corridor;
pub mod forecast;
pub mod idm;
pub mod interface;
pub mod path;
pub mod pdm_closed;
pub mod strtree;

pub use baselines::{planner_by_name, ConstantVelocity, LogReplay, PdmClosedPlanner, UnknownPlanner, PLANNER_NAMES};
pub use interface::{plan_scenario, plan_scenarios, Access, CameraInputs, PlanError, Planner, PlannerInput};
pub use pdm_closed::{pdm_closed, reference_states_41, PdmClosedError, PdmClosedOutput, ProposalSummary};

//! # planner — planners of s2sim
//!
//! [`interface`]: the [`Planner`] trait and [`PlannerInput`], the view of a scene a planner may use (current frame
//! only, unless the planner is privileged and says so).
//!
//! [`baselines`]: constant velocity, log replay of the expert, PDM-Closed as a planner.
//!
//! [`registry`]: every planner by its CLI name ([`planner_by_name`], [`planner_with_options`]).
//!
//! `ego_mlp` (feature `torch`): the learned ego-state-only planner `ego-mlp` (tch), its training and checkpoints.
//!
//! [`split`]: the three-way train / validation / test split of scenes, disjoint by place.
//!
//! [`pdm_closed`]: NAVSIM v1.1's PDM-Closed as run inside metric caching (the EP reference of the PDM score), with
//! its parts `pdm_closed::{path, idm, forecast, corridor, strtree}`.

pub mod baselines;
pub mod cameras;
#[cfg(feature = "torch")]
pub mod checkpoint_owner;
#[cfg(feature = "torch")]
pub mod ego_mlp;
pub mod interface;
pub mod pdm_closed;
pub mod registry;
#[cfg(feature = "torch")]
pub mod s2planner;
pub mod split;
pub mod training_scenes;
#[cfg(feature = "torch")]
pub mod weights;

/// libtorch's random generator is one per process, and `cargo test` runs unit tests on parallel threads: every unit
/// test that draws from it (random parameter initialisation, `randn`, `manual_seed`) holds this lock, so that one
/// test's seeded draws are never interleaved with another's (a same-seed comparison would otherwise differ).
#[cfg(all(test, feature = "torch"))]
pub(crate) fn torch_rng_lock() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    // A test that panicked while holding the lock leaves nothing to repair: the generator is reseeded by the next.
    LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

pub use baselines::{ConstantVelocity, LogReplay, PdmClosedPlanner};
pub use interface::{
    plan_scenario, plan_scenarios, Access, CameraInputs, PlanError, Planner, PlannerInput, TrajectoryError,
};
pub use pdm_closed::{pdm_closed, reference_states_41, PdmClosedError, PdmClosedOutput, ProposalSummary};
pub use registry::{
    needs_feature_message, planner_by_name, planner_names, planner_with_options, PlannerLookupError, PlannerOptions,
    UnknownPlanner, FEATURE_GATED_PLANNERS, PLANNER_NAMES,
};

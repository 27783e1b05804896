//! # planner — planners of s2sim
//!
//! [`pdm_closed`]: NAVSIM v1.1's PDM-Closed as run inside metric caching (the EP reference of the PDM score), built
//! from [`path`] (`PDMPath`), [`idm`] (`BatchIDMPolicy`), [`forecast`] (`PDMObservation`) and [`corridor`] (the
//! leading-agent search corridor).

pub mod corridor;
pub mod forecast;
pub mod idm;
pub mod path;
pub mod pdm_closed;
pub mod strtree;

pub use pdm_closed::{pdm_closed, reference_states_41, PdmClosedError, PdmClosedOutput, ProposalSummary};

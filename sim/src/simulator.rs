//! The non-reactive PDM simulator loop (NAVSIM `PDMSimulator.simulate_proposals`, spec §2.2).
//!
//! State 0 is the initial ego state; for i = 1 … 40 the tracker's command from state i−1 is propagated by the
//! bicycle model over [`SIM_STEP_S`](crate::bicycle::SIM_STEP_S) while the tracker itself discretises at 0.1 s.

use crate::bicycle::{propagate, SIM_STEP_S};
use crate::lqr::{LqrParams, LqrTracker};
use crate::state::{idx, EgoState, StateRow};
use crate::NUM_STATES;

/// Simulates one proposal: `reference` are the 41 interpolated reference states; `tracker_wheel_base_m` is the
/// tracker's vehicle, `ego_wheel_base_m` the bicycle model's (they differ only with `vehicle_scope: ego_state_only`).
pub fn simulate(
    ego: &EgoState,
    reference: &[StateRow],
    tracker_wheel_base_m: f64,
    ego_wheel_base_m: f64,
) -> Vec<StateRow> {
    let poses: Vec<[f64; 3]> = reference.iter().map(|s| [s[idx::X], s[idx::Y], s[idx::HEADING]]).collect();
    let tracker = LqrTracker::new(poses, LqrParams::navsim(tracker_wheel_base_m));
    let n = reference.len().min(NUM_STATES);
    let mut states = Vec::with_capacity(n);
    states.push(ego.to_row());
    for i in 1..n {
        let prev = states[i - 1];
        let cmd = tracker.command(i - 1, &prev);
        states.push(propagate(&prev, cmd, ego_wheel_base_m, SIM_STEP_S));
    }
    states
}

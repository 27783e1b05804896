//! The non-reactive PDM simulator loop (NAVSIM `PDMSimulator.simulate_proposals`, spec §2.2).
//!
//! State 0 is the initial ego state; for i = 1 … 40 the tracker's command from state i−1 is propagated by the
//! bicycle model over [`SIM_STEP_S`](crate::bicycle::SIM_STEP_S) while the tracker itself discretises at 0.1 s.

use crate::bicycle::{propagate_given, HeadingRate, SIM_STEP_S};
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
    simulate_rollout(ego, reference, tracker_wheel_base_m, ego_wheel_base_m).into_states()
}

/// A simulated rollout: its states, and each state's `heading.sin_cos()`, which the bicycle model computes for
/// every step and the scorer's ego boxes need again (same calls, same bits: computed once). Made only by the
/// simulator, so the two always agree.
#[derive(Clone, Debug, PartialEq)]
pub struct Rollout {
    states: Vec<StateRow>,
    /// `states[k][HEADING].sin_cos()` for every k.
    heading_sin_cos: Vec<(f64, f64)>,
}

impl Rollout {
    pub fn states(&self) -> &[StateRow] {
        &self.states
    }

    /// `states()[k][HEADING].sin_cos()` for every k.
    pub fn heading_sin_cos(&self) -> &[(f64, f64)] {
        &self.heading_sin_cos
    }

    pub fn into_states(self) -> Vec<StateRow> {
        self.states
    }
}

/// [`simulate`], with the states' heading sines and cosines.
pub fn simulate_rollout(
    ego: &EgoState,
    reference: &[StateRow],
    tracker_wheel_base_m: f64,
    ego_wheel_base_m: f64,
) -> Rollout {
    let tracker = LqrTracker::new(poses_of(reference), LqrParams::navsim(tracker_wheel_base_m));
    run(ego, &tracker, reference.len(), ego_wheel_base_m)
}

/// [`simulate`] for every reference of `references` (the rollouts in the same order, each bit-identical to its
/// own [`simulate`]): the trackers' fits are solved four at a time ([`LqrTracker::new_x4`]).
pub fn simulate_many(
    ego: &EgoState,
    references: &[&[StateRow]],
    tracker_wheel_base_m: f64,
    ego_wheel_base_m: f64,
) -> Vec<Vec<StateRow>> {
    simulate_many_rollouts(ego, references, tracker_wheel_base_m, ego_wheel_base_m)
        .into_iter()
        .map(Rollout::into_states)
        .collect()
}

/// [`simulate_many`], with each rollout's heading sines and cosines ([`Rollout`]).
pub fn simulate_many_rollouts(
    ego: &EgoState,
    references: &[&[StateRow]],
    tracker_wheel_base_m: f64,
    ego_wheel_base_m: f64,
) -> Vec<Rollout> {
    let params = LqrParams::navsim(tracker_wheel_base_m);
    let mut out = Vec::with_capacity(references.len());
    for group in references.chunks(4) {
        if group.len() == 1 {
            out.push(simulate_rollout(ego, group[0], tracker_wheel_base_m, ego_wheel_base_m));
            continue;
        }
        // A group of two or three fills its spare lanes with its first reference; their rollouts are not run.
        let trackers = LqrTracker::new_x4(std::array::from_fn(|l| poses_of(group[l.min(group.len() - 1)])), params);
        for (reference, tracker) in group.iter().zip(&trackers) {
            out.push(run(ego, tracker, reference.len(), ego_wheel_base_m));
        }
    }
    out
}

/// The `[x, y, heading]` the tracker follows.
fn poses_of(reference: &[StateRow]) -> Vec<[f64; 3]> {
    reference.iter().map(|s| [s[idx::X], s[idx::Y], s[idx::HEADING]]).collect()
}

/// The loop: state 0 is the ego's, each next one the bicycle model's step under the tracker's command.
fn run(ego: &EgoState, tracker: &LqrTracker, reference_len: usize, ego_wheel_base_m: f64) -> Rollout {
    let n = reference_len.min(NUM_STATES);
    let mut states = Vec::with_capacity(n);
    let mut heading_sin_cos = Vec::with_capacity(n);
    states.push(ego.to_row());
    for i in 1..n {
        let prev = states[i - 1];
        let sin_cos = prev[idx::HEADING].sin_cos();
        heading_sin_cos.push(sin_cos);
        let cmd = tracker.command(i - 1, &prev);
        // State 0 is the ego's (its angular velocity is measured); every later one is the model's.
        let rate = if i == 1 { HeadingRate::Fresh } else { HeadingRate::Carried };
        let next = propagate_given(&prev, cmd, ego_wheel_base_m, SIM_STEP_S, sin_cos, rate);
        states.push(next);
    }
    if let Some(last) = states.last() {
        heading_sin_cos.push(last[idx::HEADING].sin_cos());
    }
    Rollout { states, heading_sin_cos }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::Pose2;

    #[test]
    fn many_rollouts_at_once_are_bit_identical_to_one_at_a_time() {
        let ego = EgoState {
            rear_axle: Pose2 { x: 10.0, y: -3.0, heading: 0.4 },
            vx_mps: 7.0,
            vy_mps: 0.1,
            ax_mps2: 0.5,
            ay_mps2: 0.0,
            time_us: 0,
        };
        // Nine references (groups of four, four and one) turning and speeding differently, one of them shorter.
        let references: Vec<Vec<StateRow>> = (0..9)
            .map(|r| {
                let (v, w) = (2.0 + r as f64, 0.05 * (r as f64 - 4.0));
                let len = if r == 5 { 30 } else { NUM_STATES };
                (0..len)
                    .map(|i| {
                        let t = i as f64 * 0.1;
                        let h = 0.4 + w * t;
                        let mut row = [0.0; idx::SIZE];
                        row[idx::X] = 10.0 + v * t * h.cos();
                        row[idx::Y] = -3.0 + v * t * h.sin();
                        row[idx::HEADING] = h;
                        row
                    })
                    .collect()
            })
            .collect();
        for count in [0, 1, 2, 3, 4, 5, 9] {
            let refs: Vec<&[StateRow]> = references[..count].iter().map(|r| &r[..]).collect();
            let many = simulate_many(&ego, &refs, 3.089, 2.9);
            assert_eq!(many.len(), count);
            let rollouts = simulate_many_rollouts(&ego, &refs, 3.089, 2.9);
            for ((r, got), rollout) in refs.iter().zip(&many).zip(&rollouts) {
                let alone = simulate(&ego, r, 3.089, 2.9);
                let bits = |s: &[StateRow]| s.iter().flatten().map(|v| v.to_bits()).collect::<Vec<u64>>();
                assert_eq!(bits(got), bits(&alone));
                assert_eq!(bits(&rollout.states), bits(&alone));
                // The sines and cosines carried are the states' own.
                let own: Vec<(f64, f64)> = alone.iter().map(|s| s[idx::HEADING].sin_cos()).collect();
                let sc_bits = |v: &[(f64, f64)]| v.iter().map(|(s, c)| (s.to_bits(), c.to_bits())).collect::<Vec<_>>();
                assert_eq!(sc_bits(&rollout.heading_sin_cos), sc_bits(&own));
            }
        }
    }
}

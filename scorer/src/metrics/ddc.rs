//! Driving direction compliance (DDC; NAVSIM `_calculate_driving_direction_compliance`, spec §1.4). Weight 0 in
//! v1.1: computed and reported, not part of PDMS.
//!
//! Contract: rollout boxes + oncoming flags → per-step oncoming progress and the score: the largest sum of centre
//! displacement while oncoming over any 1 s window (11 samples) must stay below 2 m (1.0) or 6 m (0.5), else 0.

use crate::ego_area::EgoAreaFlags;
use crate::ego_box::EgoBox;
use crate::metrics::MetricResult;
use crate::util::numpy_sum::pairwise_sum;

pub const HORIZON_S: f64 = 1.0;
pub const COMPLIANCE_THRESHOLD_M: f64 = 2.0;
pub const VIOLATION_THRESHOLD_M: f64 = 6.0;

/// DDC of one rollout.
#[derive(Clone, Debug, PartialEq)]
pub struct DdcResult {
    pub value: f64,
    /// Per step: the centre's displacement from the previous step while oncoming, else 0, metres.
    pub oncoming_progress_m: Vec<f64>,
    /// The largest sum of `oncoming_progress_m` over a 1 s window, metres.
    pub worst_window_m: f64,
}

/// Computes DDC.
pub fn driving_direction_compliance(boxes: &[EgoBox], areas: &[EgoAreaFlags], dt_s: f64) -> DdcResult {
    let n = boxes.len().min(areas.len());
    let mut progress = vec![0.0; n];
    for t in 1..n {
        if areas[t].oncoming_traffic {
            let d = boxes[t].center - boxes[t - 1].center;
            progress[t] = (d.x * d.x + d.y * d.y).sqrt();
        }
    }
    let horizon = (HORIZON_S / dt_s) as usize;
    let worst =
        (0..n).map(|t| pairwise_sum(&progress[t.saturating_sub(horizon)..=t])).fold(f64::NEG_INFINITY, f64::max);
    let value = if worst < COMPLIANCE_THRESHOLD_M {
        1.0
    } else if worst < VIOLATION_THRESHOLD_M {
        0.5
    } else {
        0.0
    };
    DdcResult { value, oncoming_progress_m: progress, worst_window_m: worst }
}

impl MetricResult for DdcResult {
    const NAVSIM_COLUMN: &'static str = "driving_direction_compliance";

    fn value(&self) -> f64 {
        self.value
    }

    /// The steps that moved the ego while oncoming.
    fn event_steps(&self) -> Vec<usize> {
        (0..self.oncoming_progress_m.len()).filter(|&t| self.oncoming_progress_m[t] > 0.0).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim::geometry::{Point, Quad};

    /// Boxes whose centres move `step_m` along x per state.
    fn boxes(n: usize, step_m: f64) -> Vec<EgoBox> {
        (0..n)
            .map(|i| {
                let center = Point::new(i as f64 * step_m, 0.0);
                EgoBox {
                    quad: Quad::from_center(&center, 0.0, 5.0, 2.0),
                    center,
                    rear_axle: center,
                    heading: 0.0,
                    heading_sin_cos: (0.0, 1.0),
                    speed_mps: 0.0,
                }
            })
            .collect()
    }

    fn oncoming(n: usize, from: usize, to: usize) -> Vec<EgoAreaFlags> {
        (0..n).map(|t| EgoAreaFlags { oncoming_traffic: (from..to).contains(&t), ..Default::default() }).collect()
    }

    #[test]
    fn thresholds_on_the_worst_one_second_window() {
        // 1 m per step (10 m/s): oncoming for 1 step = 1 m (compliant), for 3 steps = 3 m (0.5), 7 steps = 7 m (0).
        for (steps, value) in [(1, 1.0), (3, 0.5), (7, 0.0)] {
            let r = driving_direction_compliance(&boxes(41, 1.0), &oncoming(41, 10, 10 + steps), 0.1);
            assert_eq!(r.value, value, "{steps} oncoming steps");
            assert_eq!(r.worst_window_m, steps as f64);
            assert_eq!(r.event_steps(), (10..10 + steps).collect::<Vec<_>>());
        }
    }

    #[test]
    fn the_window_holds_eleven_samples_and_step_zero_never_counts() {
        // Oncoming everywhere at 0.5 m per step: a window of 11 samples sums 10 steps (5 m) at t = 10, 5.5 m later.
        let r = driving_direction_compliance(&boxes(41, 0.5), &oncoming(41, 0, 41), 0.1);
        assert_eq!(r.oncoming_progress_m[0], 0.0);
        assert_eq!(r.worst_window_m, 5.5);
        assert_eq!(r.value, 0.5);
    }
}

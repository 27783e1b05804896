//! Ego progress (EP; NAVSIM `_calculate_progress` and the normalisation in `_aggregate_scores`, spec §1.5).
//!
//! Contract: rollout boxes + centerline → raw progress (the box centre's arc length at t = 40 minus at t = 0,
//! clipped at 0); normalisation over a set of proposals: r = raw·NC·DAC, R = max r; EP = r / R when R > 5 m,
//! else 1 where NC·DAC ≠ 0 and 0 where it is 0.

use sim::geometry::Polyline;

use crate::ego_box::EgoBox;
use crate::metrics::MetricResult;

/// Below or at this best weighted progress, progress is not discriminative (`progress_distance_threshold`, m).
pub const PROGRESS_DISTANCE_THRESHOLD_M: f64 = 5.0;

/// A rollout's raw progress (EP before normalisation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RawProgress {
    /// Arc length of the box centre's projection at t = 0 and at t = 40, metres.
    pub start_arc_m: f64,
    pub end_arc_m: f64,
    /// `max(end − start, 0)`, metres.
    pub raw_progress_m: f64,
}

/// Raw progress along the centerline.
pub fn ego_progress(boxes: &[EgoBox], centerline: &Polyline) -> RawProgress {
    let (Some(first), Some(last)) = (boxes.first(), boxes.last()) else {
        return RawProgress { start_arc_m: 0.0, end_arc_m: 0.0, raw_progress_m: 0.0 };
    };
    let s0 = centerline.project(&first.center);
    let s1 = centerline.project(&last.center);
    RawProgress { start_arc_m: s0, end_arc_m: s1, raw_progress_m: (s1 - s0).max(0.0) }
}

/// Raw progress along the centerline, metres.
pub fn raw_progress_m(boxes: &[EgoBox], centerline: &Polyline) -> f64 {
    ego_progress(boxes, centerline).raw_progress_m
}

impl MetricResult for RawProgress {
    const NAVSIM_COLUMN: &'static str = "ego_progress";

    /// The raw progress in metres (normalised over proposals by [`normalised_progress`]).
    fn value(&self) -> f64 {
        self.raw_progress_m
    }

    fn event_steps(&self) -> Vec<usize> {
        Vec::new()
    }
}

/// EP for each proposal given its weighted progress `raw·mult` and its multiplier `mult` = NC·DAC.
pub fn normalised_progress(weighted_progress_m: &[f64], multiplier: &[f64]) -> Vec<f64> {
    let max = weighted_progress_m.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if max > PROGRESS_DISTANCE_THRESHOLD_M {
        weighted_progress_m.iter().map(|r| r / max).collect()
    } else {
        multiplier.iter().map(|&m| if m == 0.0 { 0.0 } else { 1.0 }).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_progress_is_clipped_and_projected_on_the_centerline() {
        use sim::geometry::{Point, Quad};
        let line = Polyline::new(vec![Point::new(0.0, 0.0), Point::new(100.0, 0.0)]);
        let at = |x: f64| {
            let center = Point::new(x, 3.0);
            EgoBox {
                quad: Quad::from_center(&center, 0.0, 5.0, 2.0),
                center,
                rear_axle: center,
                heading: 0.0,
                heading_sin_cos: (0.0, 1.0),
                speed_mps: 0.0,
            }
        };
        let forward = ego_progress(&[at(10.0), at(50.0), at(42.0)], &line);
        assert_eq!((forward.start_arc_m, forward.end_arc_m, forward.value()), (10.0, 42.0, 32.0));
        assert_eq!(raw_progress_m(&[at(42.0), at(10.0)], &line), 0.0);
        // Past the end: the projection clamps to the length.
        assert_eq!(raw_progress_m(&[at(90.0), at(130.0)], &line), 10.0);
    }

    #[test]
    fn normalisation_rules() {
        assert_eq!(normalised_progress(&[10.0, 5.0], &[1.0, 1.0]), vec![1.0, 0.5]);
        assert_eq!(normalised_progress(&[4.0, 0.0], &[1.0, 0.0]), vec![1.0, 0.0]);
        assert_eq!(normalised_progress(&[5.0, 2.0], &[1.0, 1.0]), vec![1.0, 1.0]);
    }
}

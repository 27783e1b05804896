//! Drivable area compliance (DAC, multiplicative, {0, 1}; NAVSIM `_calculate_drivable_area_compliance`, spec §1.3).
//!
//! Contract: the ego-area flags of every step → 0 when any state (t = 0 included) has a corner outside every
//! drivable polygon (`NON_DRIVABLE_AREA`), else 1; the off-road steps are the events.

use crate::ego_area::EgoAreaFlags;
use crate::metrics::MetricResult;

/// DAC of one rollout.
#[derive(Clone, Debug, PartialEq)]
pub struct DacResult {
    pub value: f64,
    /// Every step with a corner off the drivable area, ascending.
    pub off_road_steps: Vec<usize>,
}

/// Computes DAC from the per-step flags.
pub fn drivable_area_compliance(areas: &[EgoAreaFlags]) -> DacResult {
    let off_road_steps: Vec<usize> = (0..areas.len()).filter(|&t| areas[t].non_drivable_area).collect();
    DacResult { value: if off_road_steps.is_empty() { 1.0 } else { 0.0 }, off_road_steps }
}

impl MetricResult for DacResult {
    const NAVSIM_COLUMN: &'static str = "drivable_area_compliance";

    fn value(&self) -> f64 {
        self.value
    }

    fn event_steps(&self) -> Vec<usize> {
        self.off_road_steps.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flags(off_road: &[bool]) -> Vec<EgoAreaFlags> {
        off_road.iter().map(|&o| EgoAreaFlags { non_drivable_area: o, ..Default::default() }).collect()
    }

    #[test]
    fn any_off_road_state_fails_including_the_first() {
        let on = drivable_area_compliance(&flags(&[false; 41]));
        assert_eq!((on.value, on.first_event_step()), (1.0, None));
        let mut f = [false; 41];
        f[0] = true;
        f[7] = true;
        let off = drivable_area_compliance(&flags(&f));
        assert_eq!(off.value, 0.0);
        assert_eq!(off.event_steps(), vec![0, 7]);
        // Other flags do not matter.
        let oncoming = vec![EgoAreaFlags { oncoming_traffic: true, ..Default::default() }; 41];
        assert_eq!(drivable_area_compliance(&oncoming).value, 1.0);
    }
}

//! # scorer — NAVSIM v1.1's PDM score (PDMS)
//!
//! Each metric is one module under [`metrics`], named after it, with one contract ([`MetricResult`]: the value,
//! the per-step detail in its result, the event steps a viewer marks):
//!
//! | module | metric | kind |
//! |---|---|---|
//! | [`ego_area`] | multiple lanes / non-drivable / oncoming flags per step | shared input |
//! | [`metrics::nc`] | NC, no at-fault collisions | multiplicative {0, ½, 1} |
//! | [`metrics::dac`] | DAC, drivable area compliance | multiplicative {0, 1} |
//! | [`metrics::ddc`] | DDC, driving direction compliance | weight 0 in v1.1 |
//! | [`metrics::ep`] | EP, ego progress (normalised over proposals) | weight 5 |
//! | [`metrics::ttc`] | TTC, time to collision within bound | weight 5 |
//! | [`metrics::comfort`] | C, comfort (Savitzky–Golay, [`util::savgol`]) | weight 2 |
//!
//! `PDMS = NC · DAC · (5·EP + 5·TTC + 2·C) / 12`.
//!
//! A rollout's metrics except EP depend on that rollout alone ([`score_rollout`]); EP needs the best weighted
//! progress among the proposals scored together ([`aggregate`]). NAVSIM scores each candidate together with the
//! PDM-Closed reference only, so batches of candidates are normalised pairwise with the reference.

pub mod ego_area;
pub mod ego_box;
pub mod metrics;
pub mod util;

pub use metrics::MetricResult;

use sim::drivable_map::DrivableMap;
use sim::geometry::Polyline;
use sim::observation::Observation;
use sim::state::{idx, StateRow};
use sim::VehicleParameters;

use crate::ego_area::EgoAreaFlags;
use crate::ego_box::EgoBox;
use crate::metrics::comfort::{self, ComfortChecks};
use crate::metrics::dac::{self, DacResult};
use crate::metrics::ddc::{self, DdcResult};
use crate::metrics::ep;
use crate::metrics::nc::{self, CollisionResult};
use crate::metrics::ttc::{self, TtcResult};

/// Weights of the weighted metrics (EP, TTC, C, DDC).
pub const WEIGHT_EP: f64 = 5.0;
pub const WEIGHT_TTC: f64 = 5.0;
pub const WEIGHT_COMFORT: f64 = 2.0;
pub const WEIGHT_DDC: f64 = 0.0;

/// What a scene provides to the scorer.
#[derive(Clone, Copy)]
pub struct SceneContext<'a> {
    pub drivable_map: &'a DrivableMap,
    /// Per drivable-map entry: on-route lane?
    pub on_route: &'a [bool],
    pub observation: &'a Observation,
    pub centerline: &'a Polyline,
    /// The vehicle of the scorer's footprint.
    pub vehicle: VehicleParameters,
    /// Proposal step, 0.1 s.
    pub dt_s: f64,
}

/// Every metric of one rollout except the normalised EP.
#[derive(Clone, Debug)]
pub struct RolloutMetrics {
    pub nc: f64,
    pub dac: f64,
    pub ddc: f64,
    pub ttc: f64,
    pub comfort: f64,
    pub raw_progress_m: f64,
    pub collision: CollisionResult,
    pub dac_detail: DacResult,
    pub ddc_detail: DdcResult,
    pub ttc_detail: TtcResult,
    pub comfort_checks: ComfortChecks,
    pub ego_areas: Vec<EgoAreaFlags>,
    pub boxes: Vec<EgoBox>,
    /// Largest oncoming progress over a 1 s window, m.
    pub ddc_worst_window_m: f64,
}

impl RolloutMetrics {
    /// NC · DAC.
    pub fn multiplicative(&self) -> f64 {
        self.nc * self.dac
    }

    /// Raw progress · NC · DAC: what EP is normalised with.
    pub fn weighted_progress_m(&self) -> f64 {
        self.raw_progress_m * self.multiplicative()
    }

    /// First off-road step.
    pub fn first_off_road_step(&self) -> Option<usize> {
        self.dac_detail.first_event_step()
    }
}

/// The final numbers of one proposal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PdmScore {
    pub nc: f64,
    pub dac: f64,
    pub ddc: f64,
    pub ep: f64,
    pub ttc: f64,
    pub comfort: f64,
    pub pdms: f64,
}

/// Scores one simulated rollout (41 states).
pub fn score_rollout(ctx: &SceneContext, states: &[StateRow]) -> RolloutMetrics {
    score_boxes(ctx, states, ego_box::ego_boxes(states, &ctx.vehicle))
}

/// [`score_rollout`] of a simulated rollout, whose heading sines and cosines the ego boxes take as they are (the
/// same bits as computing them again).
pub fn score_simulated(ctx: &SceneContext, rollout: &sim::simulator::Rollout) -> RolloutMetrics {
    let states = rollout.states();
    let boxes = ego_box::ego_boxes_given(states, rollout.heading_sin_cos(), &ctx.vehicle);
    score_boxes(ctx, states, boxes)
}

fn score_boxes(ctx: &SceneContext, states: &[StateRow], boxes: Vec<EgoBox>) -> RolloutMetrics {
    let grid = ctx.drivable_map.grid_for_rollout();
    let ego_areas = ego_area::ego_areas(&boxes, ctx.drivable_map, grid, ctx.on_route);
    let multiple_lanes = ego_area::MultipleLanes::new(ctx.drivable_map, grid);
    let collision = nc::no_at_fault_collisions(&boxes, &ego_areas, &multiple_lanes, ctx.observation);
    let dac_detail = dac::drivable_area_compliance(&ego_areas);
    let ddc_detail = ddc::driving_direction_compliance(&boxes, &ego_areas, ctx.dt_s);
    let raw_progress_m = ep::raw_progress_m(&boxes, ctx.centerline);
    let ttc_detail =
        ttc::time_to_collision(&boxes, &ego_areas, &multiple_lanes, ctx.drivable_map, ctx.observation, ctx.dt_s);
    let heading: Vec<f64> = states.iter().map(|s| s[idx::HEADING]).collect();
    let ax: Vec<f64> = states.iter().map(|s| s[idx::ACCELERATION_X]).collect();
    let ay: Vec<f64> = states.iter().map(|s| s[idx::ACCELERATION_Y]).collect();
    let comfort_checks = comfort::comfort_checks(&comfort::comfort_signals(&heading, &ax, &ay, ctx.dt_s));
    RolloutMetrics {
        nc: collision.score,
        dac: dac_detail.value,
        ddc: ddc_detail.value,
        ttc: ttc_detail.score,
        comfort: comfort_checks.value(),
        raw_progress_m,
        ddc_worst_window_m: ddc_detail.worst_window_m,
        collision,
        dac_detail,
        ddc_detail,
        ttc_detail,
        comfort_checks,
        ego_areas,
        boxes,
    }
}

/// PDMS of one proposal given its normalised EP.
pub fn pdm_score(m: &RolloutMetrics, ep: f64) -> PdmScore {
    let weighted = (WEIGHT_EP * ep + WEIGHT_TTC * m.ttc + WEIGHT_COMFORT * m.comfort + WEIGHT_DDC * m.ddc)
        / (WEIGHT_EP + WEIGHT_TTC + WEIGHT_COMFORT + WEIGHT_DDC);
    PdmScore {
        nc: m.nc,
        dac: m.dac,
        ddc: m.ddc,
        ep,
        ttc: m.ttc,
        comfort: m.comfort,
        pdms: m.multiplicative() * weighted,
    }
}

/// NAVSIM `_aggregate_scores` over proposals scored together.
pub fn aggregate(proposals: &[&RolloutMetrics]) -> Vec<PdmScore> {
    let weighted: Vec<f64> = proposals.iter().map(|m| m.weighted_progress_m()).collect();
    let mult: Vec<f64> = proposals.iter().map(|m| m.multiplicative()).collect();
    let normalised = ep::normalised_progress(&weighted, &mult);
    proposals.iter().zip(normalised).map(|(m, e)| pdm_score(m, e)).collect()
}

/// A candidate scored against a reference's weighted progress (raw · NC · DAC), as NAVSIM's pair.
pub fn score_against_reference(reference_weighted_progress_m: f64, candidate: &RolloutMetrics) -> PdmScore {
    let weighted = [reference_weighted_progress_m, candidate.weighted_progress_m()];
    // The reference's multiplier only matters when the best progress is ≤ 5 m, and only for the reference itself.
    let mult = [1.0, candidate.multiplicative()];
    let normalised = ep::normalised_progress(&weighted, &mult);
    pdm_score(candidate, normalised[1])
}

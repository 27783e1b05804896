//! PDM-Closed exactly as NAVSIM v1.1 runs it inside metric caching (spec §4): 3 paths (centerline, −1 m, +1 m) × 5
//! IDM policies unrolled along their paths against a constant-velocity forecast, simulated with the LQR tracker
//! and bicycle model from the real ego state, scored with the PDM scorer against the forecast (EP normalised over
//! the 15), and the best one unrolled to 50 steps.
//!
//! Quirks of the original reproduced here:
//! * the leading-agent row of step 1 is copied from the all-zero row 0, so every proposal brakes at −3 m/s² in its
//!   first 0.1 s (a phantom stopped leader at progress 0);
//! * the leading agent is recomputed at even steps only (odd steps copy the previous row);
//! * one leading-agent buffer is shared by the 5 proposals of a path and never reset between them: a rear length
//!   or velocity set for one proposal leaks into the following ones;
//! * state 0 of every proposal (and of the output) is the rear axle projected onto the path, with zero velocity.
//!
//! Its parts, named as navsim names them: [`path`] (`PDMPath`), [`idm`] (`BatchIDMPolicy`), [`forecast`]
//! (`PDMObservation`: the constant-velocity forecast), [`corridor`] (the leading-agent search corridor) and
//! [`strtree`] (shapely's STRtree order, which the forecast's iteration follows).

pub mod corridor;
pub mod forecast;
pub mod idm;
pub mod path;
pub mod strtree;

use scorer::{aggregate, score_simulated, SceneContext};
use sim::geometry::{Point, Polygon, Quad};
use sim::interpolation::{InterpolatedTrajectory, TimedState};
use sim::prepare::PreparedScene;
use sim::scenario::Scenario;
use sim::simulator::simulate_many_rollouts;
use sim::state::{idx, StateRow};
use sim::{Pose2, VehicleParameters, DT_S, NUM_STATES};

use crate::pdm_closed::corridor::Corridor;
use crate::pdm_closed::forecast::{build_forecast, Forecast};
use crate::pdm_closed::idm::{propagate, target_velocities, IdmState, LeadingAgent};
use crate::pdm_closed::path::{parallel_discrete_path, PdmPath};

/// Lateral offsets of the 3 paths, m (positive = left).
pub const LATERAL_OFFSETS_M: [f64; 3] = [0.0, -1.0, 1.0];
/// Number of proposals.
pub const NUM_PROPOSALS: usize = 15;
/// Proposal horizon (steps of 0.1 s).
pub const PROPOSAL_STEPS: usize = 40;
/// Output horizon (steps of 0.1 s).
pub const TRAJECTORY_STEPS: usize = 50;
/// Leading agents are recomputed every this many steps.
pub const LEADING_AGENT_UPDATE_RATE: usize = 2;
/// Time step of the output trajectory, µs.
pub const STEP_US: i64 = 100_000;

/// One scored proposal.
#[derive(Clone, Debug)]
pub struct ProposalSummary {
    pub lateral_idx: usize,
    pub longitudinal_idx: usize,
    pub target_velocity_mps: f64,
    pub nc: f64,
    pub dac: f64,
    pub ddc: f64,
    pub ep: f64,
    pub ttc: f64,
    pub c: f64,
    pub score: f64,
    pub raw_progress_m: f64,
    pub multiplicative: f64,
    pub collision_time_s: Option<f64>,
    pub ttc_infraction_time_s: Option<f64>,
    /// The IDM unroll along the path (41 poses, state 0 = projected rear axle).
    pub path_states: Vec<Pose2>,
    /// The 41 simulated states as scored.
    pub states: Vec<StateRow>,
}

/// PDM-Closed's result for one scene.
#[derive(Clone, Debug)]
pub struct PdmClosedOutput {
    /// Rear-axle poses at t = 0.0 … 5.0 s (51), world frame.
    pub trajectory_10hz: Vec<Pose2>,
    pub selected_index: usize,
    pub proposals: Vec<ProposalSummary>,
}

/// Why PDM-Closed cannot run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PdmClosedError {
    #[error("PDM-Closed: no starting lane (no route lane found for the ego; check map.route_roadblock_ids)")]
    NoStartingLane,
    #[error("PDM-Closed: no centerline (check map.route_roadblock_ids)")]
    NoCenterline,
    #[error("PDM-Closed: the centerline has fewer than 2 points")]
    DegenerateCenterline,
}

/// The generator's arrays for the 15 proposals (`PDMGenerator`).
struct Generator<'a> {
    paths: Vec<PdmPath>,
    targets: [f64; 5],
    forecast: &'a Forecast,
    vehicle: VehicleParameters,
    /// [proposal][time] (51)
    poses: Vec<Vec<Pose2>>,
    idm: Vec<Vec<IdmState>>,
    leading: Vec<Vec<LeadingAgent>>,
    corridors: Vec<Option<Corridor>>,
}

impl<'a> Generator<'a> {
    fn corridor(&mut self, lateral: usize, first_proposal: usize) -> &Corridor {
        if self.corridors[lateral].is_none() {
            let path = &self.paths[lateral];
            let s0 = self.idm[first_proposal][0].progress_m;
            let v_max = self.targets.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let end = s0 + v_max.abs() * TRAJECTORY_STEPS as f64 * DT_S;
            let sub = path.substring(s0, end);
            self.corridors[lateral] = Some(Corridor::new(&sub, self.vehicle.width / 2.0));
        }
        self.corridors[lateral].as_ref().expect("just built")
    }

    // `is_multiple_of` needs Rust 1.87; the workspace supports 1.85.
    #[allow(clippy::manual_is_multiple_of)]
    fn update_leading_agents(&mut self, lateral: usize, batch: &[usize], t: usize) {
        if t % LEADING_AGENT_UPDATE_RATE != 0 {
            for &p in batch {
                self.leading[p][t] = self.leading[p][t - 1];
            }
            return;
        }
        let forecast = self.forecast;
        self.corridor(lateral, batch[0]);
        // Borrowed field by field (built just above), so the loop below can write `leading` without a clone.
        let corridor = self.corridors[lateral].as_ref().expect("built by `corridor` above");
        let path = &self.paths[lateral];
        let map = forecast.map_at(t);
        // Objects in the corridor, not collided, with the progress of their centroid.
        // In shapely's STRtree query order (it breaks ties of the nearest-object search below).
        let candidates: Vec<(usize, f64)> = forecast
            .order_at(t)
            .iter()
            .map(|&i| (i, &map[i]))
            .filter(|(i, g)| !forecast.collided[*i] && corridor.intersects(&g.polygon))
            .map(|(i, g)| (i, path.project(&g.centroid)))
            .collect();
        let mut buffer = LeadingAgent::default();
        for &p in batch {
            let current = self.idm[p][t - 1].progress_m;
            let ahead: Vec<(usize, f64)> = candidates.iter().copied().filter(|&(_, s)| s > current).collect();
            if !ahead.is_empty() {
                let pose = self.poses[p][t - 1];
                let ego = footprint(&pose, &self.vehicle);
                let mut best = (f64::INFINITY, usize::MAX);
                for &(i, _) in &ahead {
                    let polygon = &map[i].polygon;
                    // An object whose bounding box is farther than the nearest distance so far is farther itself, so
                    // neither nearer nor tied (argmin keeps the first); the margin covers the distances' rounding,
                    // and NaN never compares greater.
                    let bound = best.0 * (1.0 + 1e-9);
                    if ego.aabb().distance_sq_to(polygon.aabb()) > bound * bound {
                        continue;
                    }
                    let d = ego.distance(polygon);
                    // np.argmin: first minimum (NaN wins).
                    if best.1 == usize::MAX || d < best.0 || (d.is_nan() && !best.0.is_nan()) {
                        best = (d, i);
                    }
                }
                buffer.progress_m = current + best.0;
                let obj = &forecast.objects[best.1];
                if !obj.is_red_light() {
                    buffer.velocity_mps = if obj.is_agent() {
                        let relative = sim::angle::normalize_angle(obj.heading - pose.heading);
                        relative.cos() * obj.velocity[0].hypot(obj.velocity[1])
                    } else {
                        0.0
                    };
                }
            } else {
                buffer.progress_m = path.length();
                buffer.length_rear_m = self.vehicle.length() / 2.0;
            }
            self.leading[p][t] = buffer;
        }
    }

    fn step(&mut self, lateral: usize, batch: &[usize], t: usize) {
        self.update_leading_agents(lateral, batch, t);
        for &p in batch {
            let long = p % 5;
            self.idm[p][t] = propagate(self.idm[p][t - 1], self.leading[p][t], self.targets[long], DT_S);
        }
        for &p in batch {
            self.poses[p][t] = self.paths[lateral].interpolate(self.idm[p][t].progress_m);
        }
    }
}

/// nuPlan `CarFootprint.build_from_rear_axle(pose, vehicle).oriented_box.geometry`.
fn footprint(pose: &Pose2, vehicle: &VehicleParameters) -> Polygon {
    let d = vehicle.rear_axle_to_center();
    let c = Point::new(pose.x + d * pose.heading.cos(), pose.y + d * pose.heading.sin());
    Polygon::from_quad(&Quad::from_center(&c, pose.heading, vehicle.length(), vehicle.width))
}

fn pose_row(p: &Pose2) -> StateRow {
    let mut r = [0.0; idx::SIZE];
    r[idx::X] = p.x;
    r[idx::Y] = p.y;
    r[idx::HEADING] = p.heading;
    r
}

/// Runs PDM-Closed on a prepared scene.
pub fn pdm_closed(scenario: &Scenario, prepared: &PreparedScene) -> Result<PdmClosedOutput, PdmClosedError> {
    let start = prepared.starting_lane.ok_or(PdmClosedError::NoStartingLane)?;
    let centerline = prepared.centerline.as_ref().ok_or(PdmClosedError::NoCenterline)?;
    if centerline.discrete.len() < 2 {
        return Err(PdmClosedError::DegenerateCenterline);
    }
    let speed_limit = scenario.map.lane(start).speed_limit_mps;
    let targets = target_velocities(speed_limit);
    let forecast = build_forecast(scenario, &prepared.route_lanes);

    let mut paths = vec![PdmPath::new(&centerline.discrete)];
    for &offset in &LATERAL_OFFSETS_M[1..] {
        paths.push(PdmPath::new(&parallel_discrete_path(&centerline.discrete, offset)));
    }
    let vehicle = scenario.vehicle;
    let n_t = TRAJECTORY_STEPS + 1;
    let mut g = Generator {
        paths,
        targets,
        forecast: &forecast,
        vehicle,
        poses: vec![vec![Pose2::default(); n_t]; NUM_PROPOSALS],
        idm: vec![vec![IdmState::default(); n_t]; NUM_PROPOSALS],
        leading: vec![vec![LeadingAgent::default(); n_t]; NUM_PROPOSALS],
        corridors: vec![None, None, None],
    };
    let rear_axle = Point::new(scenario.ego.rear_axle.x, scenario.ego.rear_axle.y);
    for lateral in 0..LATERAL_OFFSETS_M.len() {
        let batch: Vec<usize> = (lateral * 5..lateral * 5 + 5).collect();
        let s0 = g.paths[lateral].project(&rear_axle);
        let pose0 = g.paths[lateral].interpolate(s0);
        for &p in &batch {
            g.idm[p][0] = IdmState { progress_m: s0, velocity_mps: scenario.ego.vx_mps };
            g.poses[p][0] = pose0;
        }
        for t in 1..=PROPOSAL_STEPS {
            g.step(lateral, &batch, t);
        }
    }

    // Simulate and score against the forecast.
    let scoring_vehicle = scenario.scoring_vehicle();
    let observation = forecast.scoring_observation();
    let ctx = SceneContext {
        drivable_map: &prepared.drivable_map,
        on_route: &prepared.on_route,
        observation: &observation,
        centerline: &centerline.line,
        vehicle: scoring_vehicle,
        dt_s: DT_S,
    };
    let references: Vec<Vec<StateRow>> =
        (0..NUM_PROPOSALS).map(|p| g.poses[p][..NUM_STATES].iter().map(pose_row).collect()).collect();
    let references: Vec<&[StateRow]> = references.iter().map(|r| &r[..]).collect();
    let simulated = simulate_many_rollouts(&scenario.ego, &references, scoring_vehicle.wheel_base, vehicle.wheel_base);
    let metrics: Vec<_> = simulated.iter().map(|r| score_simulated(&ctx, r)).collect();
    let refs: Vec<&_> = metrics.iter().collect();
    let scores = aggregate(&refs);
    let mut selected = 0;
    for (i, s) in scores.iter().enumerate() {
        // np.argmax: first maximum; a NaN is the maximum.
        let best = scores[selected].pdms;
        if best.is_nan() {
            break;
        }
        if s.pdms > best || s.pdms.is_nan() {
            selected = i;
        }
    }

    // Unroll the chosen proposal to 50 steps.
    let lateral = selected / 5;
    for t in PROPOSAL_STEPS + 1..=TRAJECTORY_STEPS {
        g.step(lateral, &[selected], t);
    }

    let proposals = (0..NUM_PROPOSALS)
        .map(|p| {
            let m = &metrics[p];
            let s = &scores[p];
            ProposalSummary {
                lateral_idx: p / 5,
                longitudinal_idx: p % 5,
                target_velocity_mps: targets[p % 5],
                nc: s.nc,
                dac: s.dac,
                ddc: s.ddc,
                ep: s.ep,
                ttc: s.ttc,
                c: s.comfort,
                score: s.pdms,
                raw_progress_m: m.raw_progress_m,
                multiplicative: m.multiplicative(),
                collision_time_s: m.collision.first_at_fault_step.map(|t| t as f64 * DT_S),
                ttc_infraction_time_s: m.ttc_detail.first_violation_step.map(|t| t as f64 * DT_S),
                path_states: g.poses[p][..NUM_STATES].to_vec(),
                states: simulated[p].states().to_vec(),
            }
        })
        .collect();
    Ok(PdmClosedOutput { trajectory_10hz: g.poses[selected].clone(), selected_index: selected, proposals })
}

/// The 51-state trajectory as the 41 reference states the tracker follows (NAVSIM `get_trajectory_as_array` on the
/// cached `InterpolatedTrajectory`): states at t0 + k·100 000 µs with x, y, heading only (zero velocity,
/// acceleration and steering, state 0 included), sampled at `i·0.1 + t0_s`.
pub fn reference_states_41(scenario: &Scenario, output: &PdmClosedOutput) -> Vec<StateRow> {
    let t0 = scenario.ego.time_us;
    let samples: Vec<TimedState> = output
        .trajectory_10hz
        .iter()
        .enumerate()
        .map(|(k, p)| TimedState {
            time_us: t0 + k as i64 * STEP_US,
            linear: [p.x, p.y, 0.0, 0.0, 0.0, 0.0, 0.0],
            heading: p.heading,
        })
        .collect();
    InterpolatedTrajectory::new(&samples).sample_41(t0)
}

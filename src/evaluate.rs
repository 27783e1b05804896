//! Scenario → rows: scene preparation, reference, simulation of each candidate, scoring.

use scorer::{score_against_reference, score_rollout, PdmScore, RolloutMetrics, SceneContext};
use sim::interpolation::reference_states;
use sim::prepare::{prepare, PreparedScene};
use sim::scenario::{Reference, Scenario, Trajectory};
use sim::simulator::simulate;
use sim::state::StateRow;
use sim::DT_S;

/// One scored (scenario, candidate) pair.
#[derive(Clone, Debug)]
pub struct Row {
    pub token: String,
    pub candidate: String,
    /// `Ok` with the scores, or the reason the row is invalid.
    pub result: Result<PdmScore, String>,
}

impl Row {
    pub fn valid(&self) -> bool {
        self.result.is_ok()
    }

    pub fn invalid(token: impl Into<String>, candidate: impl Into<String>, error: impl Into<String>) -> Row {
        Row { token: token.into(), candidate: candidate.into(), result: Err(error.into()) }
    }
}

/// Everything computed for one candidate, for tests and viewers.
#[derive(Clone, Debug)]
pub struct CandidateRollout {
    pub name: String,
    pub reference_states: Vec<StateRow>,
    pub simulated_states: Vec<StateRow>,
    pub metrics: RolloutMetrics,
    pub score: PdmScore,
}

/// A whole scene evaluated.
#[derive(Clone, Debug)]
pub struct SceneEvaluation {
    pub prepared: PreparedScene,
    /// The reference's weighted progress (raw · NC · DAC) EP is normalised with.
    pub reference_weighted_progress_m: f64,
    /// The reference rollout, when the reference is simulated (PDM-Closed or poses mode).
    pub reference_rollout: Option<(Vec<StateRow>, RolloutMetrics)>,
    pub candidates: Vec<CandidateRollout>,
}

/// Simulates a trajectory from the scene's ego state: 41 reference states, then the tracker and bicycle model.
pub fn simulate_trajectory(scenario: &Scenario, trajectory: &Trajectory) -> (Vec<StateRow>, Vec<StateRow>) {
    let refs = reference_states(&scenario.ego, trajectory);
    let sim = simulate(&scenario.ego, &refs, scenario.scoring_vehicle().wheel_base, scenario.vehicle.wheel_base);
    (refs, sim)
}

/// Evaluates every candidate of a scene. Errors are scene-level (every candidate's row is invalid with it).
pub fn evaluate_scene(scenario: &Scenario) -> Result<SceneEvaluation, String> {
    let prepared = prepare(scenario).map_err(|e| e.to_string())?;
    let centerline = prepared
        .centerline
        .as_ref()
        .ok_or_else(|| "no centerline: no route lane could be found as the starting lane (map.route_roadblock_ids)".to_string())?;
    let ctx = SceneContext {
        drivable_map: &prepared.drivable_map,
        on_route: &prepared.on_route,
        observation: &prepared.observation,
        centerline: &centerline.line,
        vehicle: scenario.scoring_vehicle(),
        dt_s: DT_S,
    };
    let (reference_weighted_progress_m, reference_rollout) = match &scenario.reference {
        Reference::Progress { raw_progress_m } => (*raw_progress_m, None),
        Reference::Poses(traj) => {
            let (_, states) = simulate_trajectory(scenario, traj);
            let m = score_rollout(&ctx, &states);
            (m.weighted_progress_m(), Some((states, m)))
        }
        Reference::PdmClosed => {
            let pdm = planner::pdm_closed(scenario, &prepared).map_err(|e| format!("PDM-Closed reference: {e}"))?;
            let refs = planner::reference_states_41(scenario, &pdm);
            let states = simulate(&scenario.ego, &refs, scenario.scoring_vehicle().wheel_base, scenario.vehicle.wheel_base);
            let m = score_rollout(&ctx, &states);
            (m.weighted_progress_m(), Some((states, m)))
        }
    };
    let candidates = scenario
        .candidates
        .iter()
        .map(|c| {
            let (refs, states) = simulate_trajectory(scenario, &c.trajectory);
            let metrics = score_rollout(&ctx, &states);
            let score = score_against_reference(reference_weighted_progress_m, &metrics);
            CandidateRollout { name: c.name.clone(), reference_states: refs, simulated_states: states, metrics, score }
        })
        .collect();
    Ok(SceneEvaluation { prepared, reference_weighted_progress_m, reference_rollout, candidates })
}

/// The rows of one scene (one per candidate; one invalid row named `*` when the scene has no candidate).
pub fn scene_rows(scenario: &Scenario) -> Vec<Row> {
    if scenario.candidates.is_empty() {
        return vec![Row::invalid(&scenario.token, "*", "candidates: the scene has no candidate trajectory")];
    }
    match evaluate_scene(scenario) {
        Ok(ev) => ev
            .candidates
            .into_iter()
            .map(|c| Row { token: scenario.token.clone(), candidate: c.name, result: Ok(c.score) })
            .collect(),
        Err(e) => scenario.candidates.iter().map(|c| Row::invalid(&scenario.token, &c.name, e.clone())).collect(),
    }
}

//! Scoring NAVSIM's own metric caches (`score --navsim-cache DIR --submission submission.pkl`), as navsim's
//! `pdm_score` does it: nothing of the scene is prepared again.
//!
//! Per token: proposals `[cached PDM-Closed trajectory, candidate]`, both sampled at 41 states (0.1 s) from the
//! cached ego state (`get_trajectory_as_array`; the candidate first composed with the ego rear axle), simulated by
//! the LQR tracker (default Pacifica wheel base, as navsim hard-wires it) and the bicycle model (the ego state's
//! own vehicle parameters), scored with the cached observation, centerline, route lane ids and drivable map and a
//! Pacifica footprint, EP normalised over the pair.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use scenarios::navsim::{list_cache, read_metric_cache, CacheListing, MetricCache};
use scorer::{score_against_reference, score_simulated, PdmScore, RolloutMetrics, SceneContext};
use sim::interpolation::{reference_states, InterpolatedTrajectory};
use sim::scenario::Trajectory;
use sim::simulator::simulate_rollout;
use sim::state::StateRow;
use sim::{VehicleParameters, DT_S};

use crate::error::EvalError;
use crate::evaluate::{checked_finite, Row};
use crate::submission::Submission;

/// Everything computed for one token.
#[derive(Clone, Debug)]
pub struct CacheEvaluation {
    pub reference_states: Vec<StateRow>,
    pub reference_simulated: Vec<StateRow>,
    pub reference_metrics: RolloutMetrics,
    pub candidate_states: Vec<StateRow>,
    pub candidate_simulated: Vec<StateRow>,
    pub candidate_metrics: RolloutMetrics,
    pub score: PdmScore,
}

/// The 41 reference states of the cached PDM-Closed trajectory (`get_trajectory_as_array` at `t0 + i·0.1 s`).
pub fn pdm_closed_reference_states(cache: &MetricCache) -> Vec<StateRow> {
    InterpolatedTrajectory::new(&cache.trajectory).sample_41(cache.ego.time_us)
}

/// Scores `trajectory` (ego rear-axle frame) against one metric cache.
pub fn evaluate_cache(cache: &MetricCache, trajectory: &Trajectory) -> CacheEvaluation {
    let pacifica = VehicleParameters::PACIFICA;
    let on_route = cache.on_route();
    let centerline = cache.centerline_polyline();
    let ctx = SceneContext {
        drivable_map: &cache.drivable_map,
        on_route: &on_route,
        observation: &cache.observation,
        centerline: &centerline,
        vehicle: pacifica,
        dt_s: DT_S,
    };
    let sim = |refs: &[StateRow]| simulate_rollout(&cache.ego, refs, pacifica.wheel_base, cache.ego_vehicle.wheel_base);
    let reference_states = pdm_closed_reference_states(cache);
    let reference_rollout = sim(&reference_states);
    let reference_metrics = score_simulated(&ctx, &reference_rollout);
    let candidate_states = reference_states_of(cache, trajectory);
    let candidate_rollout = sim(&candidate_states);
    let candidate_metrics = score_simulated(&ctx, &candidate_rollout);
    let (reference_simulated, candidate_simulated) = (reference_rollout.into_states(), candidate_rollout.into_states());
    let score = score_against_reference(reference_metrics.weighted_progress_m(), &candidate_metrics);
    CacheEvaluation {
        reference_states,
        reference_simulated,
        reference_metrics,
        candidate_states,
        candidate_simulated,
        candidate_metrics,
        score,
    }
}

fn reference_states_of(cache: &MetricCache, trajectory: &Trajectory) -> Vec<StateRow> {
    reference_states(&cache.ego, trajectory)
}

/// One token's row: the cache read, the submission's trajectory looked up, scored.
pub fn cache_row(token: &str, file: &Result<PathBuf, String>, submission: &Submission) -> Row {
    let name = submission.planner.clone();
    let result = (|| {
        let file = file.as_ref().map_err(|e| EvalError::input(e.clone()))?;
        let trajectory = submission.trajectory_for(token)?;
        let cache = read_metric_cache(file).map_err(|e| EvalError::input(e.to_string()))?;
        checked_finite(evaluate_cache(&cache, &trajectory).score).map_err(|e| e.in_file(file))
    })();
    Row { token: token.to_string(), candidate: name, result }
}

/// The rows of a navsim cache folder scored against a submission, in the metadata's order, on the current rayon
/// pool; `on_done` is called once per token. Returns the rows and warnings (no metadata, duplicates, submission
/// tokens without a cache entry).
pub fn score_navsim_cache(
    dir: &Path,
    listing: &CacheListing,
    submission: &Submission,
    on_done: &(dyn Fn() + Sync),
) -> (Vec<Row>, Vec<String>) {
    let rows: Vec<Row> = listing
        .entries
        .par_iter()
        .map(|e| {
            let r = cache_row(&e.token, &e.file, submission);
            on_done();
            r
        })
        .collect();
    let mut warnings = listing.warnings.clone();
    let extra = crate::plan::extra_tokens(submission, &rows);
    if !extra.is_empty() {
        let shown: Vec<&str> = extra.iter().take(10).map(|t| t.as_str()).collect();
        let more = if extra.len() > shown.len() {
            format!(", … ({} more)", extra.len() - shown.len())
        } else {
            String::new()
        };
        warnings.push(format!(
            "the submission holds {} token(s) without a cache entry in {} (ignored): {}{more}",
            extra.len(),
            dir.display(),
            shown.join(", ")
        ));
    }
    (rows, warnings)
}

/// Lists a cache folder and scores it (see [`score_navsim_cache`]); `Err` when `dir` is not a folder.
pub fn score_navsim_dir(dir: &Path, submission: &Submission) -> Result<(Vec<Row>, Vec<String>), EvalError> {
    let listing = list_cache(dir).map_err(EvalError::input)?;
    Ok(score_navsim_cache(dir, &listing, submission, &|| {}))
}

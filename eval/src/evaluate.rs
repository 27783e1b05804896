//! Scenario → rows: scene preparation, the EP reference, simulation of each candidate, scoring.

use scorer::{score_against_reference, score_simulated, PdmScore, RolloutMetrics, SceneContext};
use sim::interpolation::reference_states;
use sim::prepare::PreparedScene;
use sim::scenario::{Reference, Scenario, Trajectory};
use sim::simulator::{simulate_rollout, Rollout};
use sim::state::StateRow;
use sim::DT_S;

use crate::error::EvalError;
use crate::inputs::{prepared_scene, Known};
use crate::reference_cache::{scene_key, CachedReference, ReferenceCache, CACHE_SCHEMA};

/// One scored (scenario, candidate) pair.
#[derive(Clone, Debug)]
pub struct Row {
    pub token: String,
    pub candidate: String,
    /// `Ok` with the scores, or the reason the row is invalid.
    pub result: Result<PdmScore, EvalError>,
}

impl Row {
    pub fn valid(&self) -> bool {
        self.result.is_ok()
    }

    /// An invalid row; quoted values in `error` are cut short (sim::limits::clip_quoted) so a cell stays small.
    pub fn invalid(token: impl Into<String>, candidate: impl Into<String>, error: EvalError) -> Row {
        Row { token: token.into(), candidate: candidate.into(), result: Err(error.clipped()) }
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

/// The EP reference of a scene.
#[derive(Clone, Debug)]
pub struct SceneReference {
    /// Raw progress · NC · DAC of the reference, what EP is normalised with.
    pub weighted_progress_m: f64,
    /// The simulated reference rollout (PDM-Closed or poses mode), unless it came from the cache or `progress` mode.
    pub rollout: Option<(Vec<StateRow>, RolloutMetrics)>,
    /// PDM-Closed's output, when it ran.
    pub pdm_closed: Option<planner::PdmClosedOutput>,
    /// The cache entry describing it.
    pub entry: CachedReference,
}

/// A whole scene evaluated.
#[derive(Clone, Debug)]
pub struct SceneEvaluation {
    pub prepared: PreparedScene,
    pub reference: SceneReference,
    pub candidates: Vec<CandidateRollout>,
}

impl SceneEvaluation {
    /// The reference's weighted progress.
    pub fn reference_weighted_progress_m(&self) -> f64 {
        self.reference.weighted_progress_m
    }

    /// The simulated reference rollout, when there is one.
    pub fn reference_rollout(&self) -> Option<&(Vec<StateRow>, RolloutMetrics)> {
        self.reference.rollout.as_ref()
    }
}

/// Simulates a trajectory from the scene's ego state: 41 reference states, then the tracker and bicycle model.
pub fn simulate_trajectory(scenario: &Scenario, trajectory: &Trajectory) -> (Vec<StateRow>, Rollout) {
    let refs = reference_states(&scenario.ego, trajectory);
    let sim = simulate_reference_states(scenario, &refs);
    (refs, sim)
}

/// [`simulate_trajectory`] for several trajectories: the reference states and rollout of each, in their order,
/// each bit-identical to its own (the trackers' fits are solved four at a time, [`sim::simulator::simulate_many`]).
pub fn simulate_trajectories<'a>(
    scenario: &Scenario,
    trajectories: impl IntoIterator<Item = &'a Trajectory>,
) -> Vec<(Vec<StateRow>, Rollout)> {
    let refs: Vec<Vec<StateRow>> = trajectories.into_iter().map(|t| reference_states(&scenario.ego, t)).collect();
    let views: Vec<&[StateRow]> = refs.iter().map(|r| &r[..]).collect();
    let states = sim::simulator::simulate_many_rollouts(
        &scenario.ego,
        &views,
        scenario.scoring_vehicle().wheel_base,
        scenario.vehicle.wheel_base,
    );
    refs.into_iter().zip(states).collect()
}

fn simulate_reference_states(scenario: &Scenario, refs: &[StateRow]) -> Rollout {
    simulate_rollout(&scenario.ego, refs, scenario.scoring_vehicle().wheel_base, scenario.vehicle.wheel_base)
}

/// The scorer's view of a prepared scene.
pub fn scene_context<'a>(scenario: &Scenario, prepared: &'a PreparedScene) -> Result<SceneContext<'a>, EvalError> {
    let centerline = prepared.centerline.as_ref().ok_or_else(|| {
        EvalError::scene("no centerline: no route lane could be found as the starting lane (map.route_roadblock_ids)")
    })?;
    Ok(SceneContext {
        drivable_map: &prepared.drivable_map,
        on_route: &prepared.on_route,
        observation: &prepared.observation,
        centerline: &centerline.line,
        vehicle: scenario.scoring_vehicle(),
        dt_s: DT_S,
    })
}

/// Computes the scene's EP reference (no cache). Its `entry.key` is empty: hashing the scene costs time, so the
/// callers that cache it set the key ([`crate::reference_cache::scene_key`]).
pub fn compute_reference(
    scenario: &Scenario,
    prepared: &PreparedScene,
    ctx: &SceneContext,
) -> Result<SceneReference, EvalError> {
    let entry = |weighted: f64, raw: f64, nc: f64, dac: f64, traj: Vec<[f64; 3]>| CachedReference {
        schema: CACHE_SCHEMA.into(),
        s2sim_version: env!("CARGO_PKG_VERSION").into(),
        // The cache key hashes the whole scene: computed only by callers that use a cache (`with_key`).
        key: String::new(),
        token: scenario.token.clone(),
        weighted_progress_m: weighted,
        raw_progress_m: raw,
        nc,
        dac,
        pdm_closed_trajectory_10hz: traj,
    };
    match &scenario.reference {
        Reference::Progress { raw_progress_m } => Ok(SceneReference {
            weighted_progress_m: *raw_progress_m,
            rollout: None,
            pdm_closed: None,
            entry: entry(*raw_progress_m, *raw_progress_m, 1.0, 1.0, Vec::new()),
        }),
        Reference::Poses(traj) => {
            let (_, rollout) = simulate_trajectory(scenario, traj);
            let m = score_simulated(ctx, &rollout);
            Ok(SceneReference {
                weighted_progress_m: m.weighted_progress_m(),
                entry: entry(m.weighted_progress_m(), m.raw_progress_m, m.nc, m.dac, Vec::new()),
                rollout: Some((rollout.into_states(), m)),
                pdm_closed: None,
            })
        }
        Reference::PdmClosed => {
            let pdm = planner::pdm_closed(scenario, prepared)
                .map_err(|e| EvalError::scene(format!("PDM-Closed reference: {e}")))?;
            let refs = planner::reference_states_41(scenario, &pdm);
            let rollout = simulate_reference_states(scenario, &refs);
            let m = score_simulated(ctx, &rollout);
            let traj = pdm.trajectory_10hz.iter().map(|p| [p.x, p.y, p.heading]).collect();
            Ok(SceneReference {
                weighted_progress_m: m.weighted_progress_m(),
                entry: entry(m.weighted_progress_m(), m.raw_progress_m, m.nc, m.dac, traj),
                rollout: Some((rollout.into_states(), m)),
                pdm_closed: Some(pdm),
            })
        }
    }
}

/// The scene's EP reference: the numbers `known` holds (stored in the prepared-scene cache by `prepare`), else
/// taken from `cache` when it holds the scene (under `known`'s reference key, which must be
/// [`scene_key`]`(scenario)`, or the key computed here), else computed and, with a cache, stored.
pub fn cached_reference(
    scenario: &Scenario,
    prepared: &PreparedScene,
    ctx: &SceneContext,
    cache: Option<&ReferenceCache>,
    known: Known,
) -> Result<SceneReference, EvalError> {
    // A reference known without running it: its entry's numbers, no rollout.
    let stored = |entry: CachedReference| SceneReference {
        weighted_progress_m: entry.weighted_progress_m,
        rollout: None,
        pdm_closed: None,
        entry,
    };
    if let Some(&v) = known.reference {
        let key = known.reference_key.map_or_else(|| scene_key(scenario), str::to_owned);
        return Ok(stored(CachedReference::from_values(key, scenario.token.clone(), v)));
    }
    let key = cache.map(|_| known.reference_key.map_or_else(|| scene_key(scenario), str::to_owned));
    if let Some(entry) = cache.zip(key.as_ref()).and_then(|(c, k)| c.get(k)) {
        return Ok(stored(entry));
    }
    let mut r = compute_reference(scenario, prepared, ctx)?;
    if let (Some(c), Some(k)) = (cache, key) {
        r.entry.key = k;
        // A cache that cannot be written only costs time later; the scores are unaffected.
        if let Err(e) = c.put(&r.entry) {
            eprintln!("warning: reference cache not written for {}: {e}", scenario.token);
        }
    }
    Ok(r)
}

/// Evaluates every candidate of a scene. Errors are scene-level (every candidate's row is invalid with it).
pub fn evaluate_scene(scenario: &Scenario) -> Result<SceneEvaluation, EvalError> {
    evaluate_scene_cached(scenario, None)
}

/// [`evaluate_scene`], taking the reference from `cache` when it holds this scene (and storing it otherwise).
pub fn evaluate_scene_cached(
    scenario: &Scenario,
    cache: Option<&ReferenceCache>,
) -> Result<SceneEvaluation, EvalError> {
    evaluate_scene_keyed(scenario, cache, Known::default())
}

/// [`evaluate_scene_cached`] given what the caches know of the scene ([`crate::inputs::LoadedScene`]: the
/// prepared-scene cache stores its reference key and prepared parts), so that it is neither hashed nor searched
/// again.
pub fn evaluate_scene_keyed(
    scenario: &Scenario,
    cache: Option<&ReferenceCache>,
    known: Known,
) -> Result<SceneEvaluation, EvalError> {
    let prepared = prepared_scene(scenario, known)?;
    let ctx = scene_context(scenario, &prepared)?;
    let reference = cached_reference(scenario, &prepared, &ctx, cache, known)?;
    let rollouts = simulate_trajectories(scenario, scenario.candidates.iter().map(|c| &c.trajectory));
    let candidates = scenario
        .candidates
        .iter()
        .zip(rollouts)
        .map(|(c, (refs, rollout))| {
            let metrics = score_simulated(&ctx, &rollout);
            let score = score_against_reference(reference.weighted_progress_m, &metrics);
            let simulated_states = rollout.into_states();
            CandidateRollout { name: c.name.clone(), reference_states: refs, simulated_states, metrics, score }
        })
        .collect();
    Ok(SceneEvaluation { prepared, reference, candidates })
}

/// A score whose every number is finite, or the error naming the first that is not: a valid row never holds NaN
/// or ±inf (extreme but finite inputs, e.g. a centerline coordinate of 1e300, can still overflow inside).
pub fn checked_finite(s: PdmScore) -> Result<PdmScore, EvalError> {
    let fields = [
        ("no_at_fault_collisions", s.nc),
        ("drivable_area_compliance", s.dac),
        ("driving_direction_compliance", s.ddc),
        ("ego_progress", s.ep),
        ("time_to_collision", s.ttc),
        ("comfort", s.comfort),
        ("score", s.pdms),
    ];
    match fields.iter().find(|(_, v)| !v.is_finite()) {
        None => Ok(s),
        Some(&(metric, value)) => Err(EvalError::NonFinite { metric, value }),
    }
}

/// The rows of one scene (one per candidate; one invalid row named `*` when the scene has no candidate).
pub fn scene_rows(scenario: &Scenario, cache: Option<&ReferenceCache>) -> Vec<Row> {
    scene_rows_observed(scenario, cache, None)
}

/// Something that sees each evaluated scene (e.g. the Rerun recorder of `score --rerun`), on the worker thread.
pub type SceneObserver<'a> = &'a (dyn Fn(&Scenario, &SceneEvaluation) + Sync);

/// [`scene_rows`], handing the full evaluation to `observer` (when given) before it is reduced to rows.
pub fn scene_rows_observed(
    scenario: &Scenario,
    cache: Option<&ReferenceCache>,
    observer: Option<SceneObserver>,
) -> Vec<Row> {
    scene_rows_keyed(scenario, Known::default(), cache, observer)
}

/// [`scene_rows_observed`] given what the caches know of the scene ([`evaluate_scene_keyed`]).
pub fn scene_rows_keyed(
    scenario: &Scenario,
    known: Known,
    cache: Option<&ReferenceCache>,
    observer: Option<SceneObserver>,
) -> Vec<Row> {
    if scenario.candidates.is_empty() {
        return vec![Row::invalid(
            &scenario.token,
            "*",
            EvalError::scene("candidates: the scene has no candidate trajectory"),
        )];
    }
    match evaluate_scene_keyed(scenario, cache, known) {
        Ok(ev) => {
            if let Some(observe) = observer {
                observe(scenario, &ev);
            }
            ev.candidates
                .into_iter()
                .map(|c| Row { token: scenario.token.clone(), candidate: c.name, result: checked_finite(c.score) })
                .collect()
        }
        Err(e) => scenario.candidates.iter().map(|c| Row::invalid(&scenario.token, &c.name, e.clone())).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_non_finite_score_is_an_error_naming_the_metric() {
        let ok = PdmScore { nc: 1.0, dac: 1.0, ddc: 1.0, ep: 0.5, ttc: 1.0, comfort: 1.0, pdms: 0.79 };
        assert_eq!(checked_finite(ok), Ok(ok));
        let e = checked_finite(PdmScore { ep: f64::NAN, pdms: f64::NAN, ..ok }).unwrap_err();
        assert!(e.to_string().starts_with("ego_progress is NaN"), "{e}");
        let e = checked_finite(PdmScore { ttc: f64::INFINITY, ..ok }).unwrap_err();
        assert!(e.to_string().starts_with("time_to_collision is inf"), "{e}");
    }

    /// Prepared parts that fit the map but not the scene (an edited cache entry) give rows — valid with finite
    /// numbers, or invalid — never a panic: a centerline of one repeated point, none at all, no lanes, every
    /// roadblock, the starting lane off the route, the route reversed.
    #[test]
    fn parts_that_fit_the_map_but_not_the_scene_give_rows_not_panics() {
        use sim::drivable_map::DrivableSource;
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/scenes/highway_cut_in.json");
        let scenario = sim::format::load_scenario(std::path::Path::new(path)).unwrap();
        let (_, parts) = sim::prepare::prepare_with_parts(&scenario).unwrap();
        let blocks = scenario.map.roadblocks.len();
        let edits: Vec<Box<dyn Fn(&mut sim::prepared_parts::PreparedParts)>> = vec![
            Box::new(|p| {
                let c = p.centerline.as_mut().unwrap();
                let first = c[0];
                c.iter_mut().for_each(|q| *q = first);
            }),
            Box::new(|p| p.centerline = None),
            Box::new(|p| {
                p.route_lanes.clear();
                p.starting_lane = None;
            }),
            Box::new(move |p| {
                p.drivable = (0..blocks).map(DrivableSource::Roadblock).collect();
            }),
            Box::new(|p| p.drivable.clear()),
            Box::new(|p| p.route.reverse()),
            Box::new(|p| p.route_lanes.truncate(1)),
        ];
        for (k, edit) in edits.iter().enumerate() {
            let mut odd = parts.clone();
            edit(&mut odd);
            if odd.check(&scenario.map).is_err() {
                continue;
            }
            let known = Known { reference_key: None, prepared: Some(&odd), reference: None };
            for row in scene_rows_keyed(&scenario, known, None, None) {
                if let Ok(s) = row.result {
                    let v = [s.nc, s.dac, s.ddc, s.ep, s.ttc, s.comfort, s.pdms];
                    assert!(v.iter().all(|x| x.is_finite()), "edit {k}: {s:?}");
                }
            }
        }
    }
}

//! Running planners over scenes: `s2sim score --planner NAME`, `s2sim score --submission FILE` and `s2sim plan`.
//!
//! * With a planner or a submission, a scene's own candidates are replaced by one candidate named after the
//!   planner before the scene is scored as usual (same EP reference, same cache), so its rows carry
//!   `candidate = NAME`.
//! * A planner that fails on a scene (or a submission without that scene's token) gives that scene one invalid row
//!   saying why; the batch goes on.
//! * `s2sim plan` writes the planner's trajectories as a submission file (`docs/submission.md`); scoring that file
//!   gives the same rows as `score --planner`.

use std::collections::BTreeSet;

use rayon::prelude::*;
use sim::scenario::{Candidate, Trajectory};
use sim::Scenario;

use planner::{plan_scenario, Planner};

use crate::error::EvalError;
use crate::evaluate::{scene_rows_keyed, Row, SceneObserver};
use crate::inputs::{fallback_token, load_all_cached, Images, Input, Known, LoadedScene};
use crate::reference_cache::ReferenceCache;
use crate::submission::{Submission, SubmittedTrajectory};

/// Where the trajectories to score come from.
#[derive(Clone, Copy)]
pub enum CandidateSource<'a> {
    /// The candidates stored in the scene files (the default).
    Files,
    /// A planner run on every scene.
    Planner(&'a dyn Planner),
    /// A submission file's trajectories, by token.
    Submission(&'a Submission),
}

impl CandidateSource<'_> {
    /// The candidate name rows get (`None` for the files' own candidates).
    pub fn candidate_name(&self) -> Option<&str> {
        match self {
            CandidateSource::Files => None,
            CandidateSource::Planner(p) => Some(p.name()),
            CandidateSource::Submission(s) => Some(&s.planner),
        }
    }
}

/// Runs `planner` on one scene: its trajectory, or the row error.
pub fn plan_one(planner: &dyn Planner, scenario: &Scenario) -> Result<Trajectory, EvalError> {
    plan_scenario(planner, scenario, None).map_err(|e| EvalError::planner(planner.name(), e.to_string()))
}

/// The rows of one scene with its candidates taken from `source`.
pub fn scene_rows_from(
    scenario: Scenario,
    source: CandidateSource,
    cache: Option<&ReferenceCache>,
    observer: Option<SceneObserver>,
) -> Vec<Row> {
    scene_rows_from_loaded(LoadedScene::new(scenario), source, cache, observer)
}

/// [`scene_rows_from`] for a loaded scene (its reference key, when known, spares hashing it).
pub fn scene_rows_from_loaded(
    loaded: LoadedScene,
    source: CandidateSource,
    cache: Option<&ReferenceCache>,
    observer: Option<SceneObserver>,
) -> Vec<Row> {
    let LoadedScene { mut scenario, reference_key, prepared, reference } = loaded;
    // The reference key and the prepared parts leave the candidates out, so they still hold for new candidates.
    let known =
        Known { reference_key: reference_key.as_deref(), prepared: prepared.as_ref(), reference: reference.as_ref() };
    let trajectory = match source {
        CandidateSource::Files => return scene_rows_keyed(&scenario, known, cache, observer),
        CandidateSource::Planner(p) => plan_one(p, &scenario),
        CandidateSource::Submission(s) => s.trajectory_for(&scenario.token),
    };
    let name = source.candidate_name().expect("planner or submission").to_string();
    match trajectory {
        Ok(trajectory) => {
            scenario.candidates = vec![Candidate { name, trajectory }];
            scene_rows_keyed(&scenario, known, cache, observer)
        }
        Err(e) => vec![Row::invalid(&scenario.token, name, e)],
    }
}

/// Applies `per_scene` to every scene of every input, in parallel, results in input (then file) order;
/// `problem(token, error)` stands for an input that yields no scene. `on_done` is called once per input.
pub fn map_scenes<T: Send>(
    inputs: &[Input],
    on_done: &(dyn Fn() + Sync),
    problem: &(dyn Fn(String, EvalError) -> T + Sync),
    per_scene: &(dyn Fn(Scenario) -> Vec<T> + Sync),
) -> Vec<T> {
    map_loaded_scenes(inputs, None, on_done, problem, &|l| per_scene(l.scenario))
}

/// [`map_scenes`] loading through `cache`'s prepared-scene cache ([`load_all_cached`], images decoded).
pub fn map_loaded_scenes<T: Send>(
    inputs: &[Input],
    cache: Option<&ReferenceCache>,
    on_done: &(dyn Fn() + Sync),
    problem: &(dyn Fn(String, EvalError) -> T + Sync),
    per_scene: &(dyn Fn(LoadedScene) -> Vec<T> + Sync),
) -> Vec<T> {
    let per_input: Vec<Vec<T>> = inputs
        .par_iter()
        .map(|input| {
            let out = match input {
                Input::Problem { path, error } => {
                    vec![problem(fallback_token(path), EvalError::input(error.clone()).in_file(path))]
                }
                Input::File(path) => match load_all_cached(path, Images::Decode, cache) {
                    Ok(scenes) => scenes.into_par_iter().flat_map_iter(per_scene).collect(),
                    Err(e) => vec![problem(fallback_token(path), e)],
                },
            };
            on_done();
            out
        })
        .collect();
    per_input.into_iter().flatten().collect()
}

/// Scores every input with its candidates from `source` (on the current rayon pool).
pub fn score_inputs_from(
    inputs: &[Input],
    source: CandidateSource,
    cache: Option<&ReferenceCache>,
    on_done: &(dyn Fn() + Sync),
    observer: Option<SceneObserver>,
) -> Vec<Row> {
    let name = source.candidate_name().unwrap_or("*").to_string();
    let per_input: Vec<Vec<Row>> = inputs
        .par_iter()
        .map(|input| {
            let one = std::slice::from_ref(input);
            let problem = |token, e| Row::invalid(token, name.clone(), e);
            let rows = map_loaded_scenes(one, cache, &|| {}, &problem, &|s| {
                scene_rows_from_loaded(s, source, cache, observer)
            });
            on_done();
            crate::run::name_the_file(input, rows)
        })
        .collect();
    per_input.into_iter().flatten().collect()
}

/// Submission tokens that no scored row names (for the "extra tokens" warning), sorted.
pub fn extra_tokens(submission: &Submission, rows: &[Row]) -> Vec<String> {
    let seen: BTreeSet<&str> = rows.iter().map(|r| r.token.as_str()).collect();
    submission
        .trajectories
        .keys()
        .chain(submission.failures.keys())
        .filter(|t| !seen.contains(t.as_str()))
        .cloned()
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect()
}

/// The outcome of `s2sim plan`.
#[derive(Clone, Debug)]
pub struct PlanRun {
    pub submission: Submission,
    /// One line per problem: inputs that yield no scene, planner failures, repeated tokens.
    pub problems: Vec<String>,
    /// Scenes planned successfully.
    pub planned: usize,
}

/// Runs `planner` on every scene of `inputs` and collects a submission. Planner failures are recorded in the
/// submission's `failures` (and in `problems`); a token seen twice keeps its first scene.
pub fn plan_inputs(inputs: &[Input], planner: &dyn Planner, on_done: &(dyn Fn() + Sync)) -> PlanRun {
    enum Outcome {
        Problem(String),
        Scene(String, Result<Trajectory, String>),
    }
    let outcomes = map_scenes(inputs, on_done, &|token, e| Outcome::Problem(format!("{token}: {e}")), &|s| {
        vec![Outcome::Scene(s.token.clone(), plan_scenario(planner, &s, None).map_err(|e| e.to_string()))]
    });
    let mut run = PlanRun { submission: Submission::new(planner.name()), problems: Vec::new(), planned: 0 };
    for o in outcomes {
        match o {
            Outcome::Problem(p) => run.problems.push(p),
            Outcome::Scene(token, r) => {
                if run.submission.trajectories.contains_key(&token) || run.submission.failures.contains_key(&token) {
                    run.problems.push(format!("{token}: token repeated; the first scene with it is kept"));
                    continue;
                }
                match r {
                    Ok(t) => {
                        run.submission.trajectories.insert(token, SubmittedTrajectory::from_trajectory(&t));
                        run.planned += 1;
                    }
                    Err(e) => {
                        run.problems.push(format!("{token}: {}", EvalError::planner(planner.name(), e.clone())));
                        run.submission.failures.insert(token, e);
                    }
                }
            }
        }
    }
    run
}

// ---------------------------------------------------------------------------------------------------------------
// Command-line glue
// ---------------------------------------------------------------------------------------------------------------

/// `s2sim score` options choosing where trajectories come from (default: the files' candidates).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct SourceArgs {
    /// Run this planner on every scene and score its output instead of the files' candidates; rows carry the
    /// planner's name as candidate. One of: constant-velocity, log-replay, pdm-closed, and the learned ego-mlp
    /// and s2planner (they need `--checkpoint` and a build with `--features torch`).
    #[arg(long, value_name = "NAME", conflicts_with = "submission")]
    pub planner: Option<String>,
    /// The planner's checkpoint, for the learned planners: a `.safetensors` file written by `s2sim train`
    /// (`ego-mlp`) or `s2sim train --planner s2planner` (`s2planner`).
    #[arg(long, value_name = "FILE", requires = "planner")]
    pub checkpoint: Option<std::path::PathBuf>,
    /// Where `s2planner` runs: cpu (default), cuda or cuda:N (a build with a CUDA libtorch and a visible GPU; an
    /// unavailable device is a run error). Other planners run on the CPU.
    #[arg(long, value_name = "DEVICE", requires = "planner")]
    pub device: Option<String>,
    /// Score the trajectories of this submission file (`s2sim-submission/1`, see docs/submission.md) instead of the
    /// files' candidates: scenes it lacks get an invalid row, tokens it has beyond the scenes a warning.
    #[arg(long, value_name = "FILE")]
    pub submission: Option<std::path::PathBuf>,
}

/// [`SourceArgs`] resolved: the planner looked up, the submission read.
pub enum LoadedSource {
    Files,
    Planner(Box<dyn Planner>),
    Submission(Submission),
}

impl SourceArgs {
    /// Looks the planner up or reads the submission (an unknown name or an unreadable file is a run error).
    pub fn open(&self) -> Result<LoadedSource, EvalError> {
        if let Some(name) = &self.planner {
            let options = planner::PlannerOptions { checkpoint: self.checkpoint.clone(), device: self.device.clone() };
            let planner = planner::planner_with_options(name, &options).map_err(|e| EvalError::Usage(e.to_string()))?;
            return Ok(LoadedSource::Planner(planner));
        }
        if let Some(path) = &self.submission {
            return Ok(LoadedSource::Submission(Submission::load(path)?));
        }
        Ok(LoadedSource::Files)
    }
}

impl LoadedSource {
    pub fn as_source(&self) -> CandidateSource<'_> {
        match self {
            LoadedSource::Files => CandidateSource::Files,
            LoadedSource::Planner(p) => CandidateSource::Planner(p.as_ref()),
            LoadedSource::Submission(s) => CandidateSource::Submission(s),
        }
    }

    /// Whether the files' own candidates are scored.
    pub fn is_files(&self) -> bool {
        matches!(self, LoadedSource::Files)
    }

    /// Warns on stderr about submission tokens no scene had.
    pub fn warn_extra(&self, rows: &[Row]) {
        if let LoadedSource::Submission(s) = self {
            let extra = extra_tokens(s, rows);
            if !extra.is_empty() {
                let shown: Vec<&str> = extra.iter().take(10).map(|t| t.as_str()).collect();
                let more = if extra.len() > shown.len() {
                    format!(", … ({} more)", extra.len() - shown.len())
                } else {
                    String::new()
                };
                eprintln!(
                    "warning: the submission holds {} token(s) that no scored scene has (ignored): {}{more}",
                    extra.len(),
                    shown.join(", ")
                );
            }
        }
    }
}

/// `s2sim plan`.
#[derive(clap::Args, Debug, Clone)]
pub struct PlanArgs {
    /// Scenario files or folders (searched recursively).
    #[arg(required = true)]
    pub paths: Vec<std::path::PathBuf>,
    /// The planner: constant-velocity, log-replay, pdm-closed, ego-mlp or s2planner (the last two need
    /// `--checkpoint` and a build with `--features torch`).
    #[arg(long, value_name = "NAME")]
    pub planner: String,
    /// The planner's checkpoint (learned planners: `ego-mlp`, `s2planner`; written by `s2sim train`).
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<std::path::PathBuf>,
    /// The submission file to write (atomically), s2sim's JSON (`s2sim-submission/1`).
    #[arg(long, value_name = "FILE", required_unless_present = "navsim_submission")]
    pub out: Option<std::path::PathBuf>,
    /// Also (or instead) write navsim's submission pickle (`submission.pkl`: navsim's `Trajectory` classes,
    /// numpy float32 poses), read by navsim's own `run_pdm_score_from_submission.py` and by
    /// `s2sim score --navsim-cache DIR --submission FILE.pkl`.
    #[arg(long, value_name = "FILE.pkl")]
    pub navsim_submission: Option<std::path::PathBuf>,
    /// Worker threads (0 = one per core). The file does not depend on it.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// A submission as navsim's pickle (tokens sorted; all trajectories must share one interval, as a navsim
/// `TrajectorySampling` per file does in practice).
pub fn navsim_submission_bytes(submission: &Submission) -> Result<Vec<u8>, EvalError> {
    let interval = submission.trajectories.values().next().map(|t| t.interval_length).unwrap_or(0.5);
    if let Some((token, t)) = submission.trajectories.iter().find(|(_, t)| t.interval_length != interval) {
        return Err(EvalError::submission(format!(
            "trajectory of {token} has interval {} s, others {interval} s",
            t.interval_length
        )));
    }
    let trajectories: Vec<(String, Vec<[f64; 3]>)> =
        submission.trajectories.iter().map(|(k, t)| (k.clone(), t.poses.clone())).collect();
    Ok(scenarios::navsim::write_submission(&submission.planner, &trajectories, interval))
}

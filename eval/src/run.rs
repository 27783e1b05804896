//! A batch scoring run: inputs → rows, in parallel, in input order.

use std::path::PathBuf;

use rayon::prelude::*;

use crate::error::EvalError;
use crate::evaluate::{scene_rows_keyed, Row, SceneObserver};
use crate::inputs::{collect, fallback_token, load_all_cached, Images, Input, LoadedScene};
use crate::reference_cache::{CachedReference, ReferenceCache};

/// Scores every input on the current rayon pool; `on_done` is called once per input (for progress bars).
pub fn score_inputs(inputs: &[Input], cache: Option<&ReferenceCache>, on_done: &(dyn Fn() + Sync)) -> Vec<Row> {
    score_inputs_observed(inputs, cache, on_done, None)
}

/// [`score_inputs`], showing each evaluated scene to `observer` on the worker that scored it (`score --rerun`).
pub fn score_inputs_observed(
    inputs: &[Input],
    cache: Option<&ReferenceCache>,
    on_done: &(dyn Fn() + Sync),
    observer: Option<SceneObserver>,
) -> Vec<Row> {
    let per_input: Vec<Vec<Row>> = inputs
        .par_iter()
        .map(|input| {
            let rows = match input {
                Input::Problem { path, error } => {
                    vec![Row::invalid(fallback_token(path), "*", EvalError::input(error.clone()).in_file(path))]
                }
                // Scoring a scene's own candidates never looks at its pixels: image headers are checked only.
                Input::File(path) => match load_all_cached(path, Images::CheckHeaders, cache) {
                    // One file may hold several scenes (MCAP): score them in parallel, rows in file order.
                    Ok(scenes) => scenes
                        .par_iter()
                        .flat_map_iter(|s| scene_rows_keyed(&s.scenario, s.known(), cache, observer))
                        .collect(),
                    Err(e) => vec![Row::invalid(fallback_token(path), "*", e)],
                },
            };
            on_done();
            name_the_file(input, rows)
        })
        .collect();
    per_input.into_iter().flatten().collect()
}

/// Every invalid row of `input` names its file: scene-level errors ("no centerline", "no candidate") are
/// prefixed with the path unless they already hold it.
pub fn name_the_file(input: &Input, mut rows: Vec<Row>) -> Vec<Row> {
    if let Input::File(path) = input {
        for r in &mut rows {
            if let Err(e) = &mut r.result {
                *e = e.clone().in_file(path);
            }
        }
    }
    rows
}

/// Most worker threads a run may ask for (`--threads`): beyond it threads only cost start-up time and memory.
pub const MAX_THREADS: usize = 1024;

/// The worker pool of a run: `threads` threads (0 = one per core), at most [`MAX_THREADS`].
pub fn thread_pool(threads: usize) -> Result<rayon::ThreadPool, EvalError> {
    if threads > MAX_THREADS {
        return Err(EvalError::Usage(format!(
            "--threads {threads}: at most {MAX_THREADS} worker threads (0 = one per core)"
        )));
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| EvalError::Usage(format!("building the thread pool: {e}")))
}

/// Convenience: collect and score paths on a pool of `threads` threads (0 = all cores).
pub fn score_paths(paths: &[PathBuf], threads: usize) -> Result<Vec<Row>, rayon::ThreadPoolBuildError> {
    let inputs = collect(paths);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    Ok(pool.install(|| score_inputs(&inputs, None, &|| {})))
}

/// Computes and stores each scene's reference: one `(token, entry or error)` per scene, in input order. Scene
/// files are stored in the prepared-scene cache on the way ([`load_all_cached`]).
pub fn prepare_inputs(
    inputs: &[Input],
    cache: &ReferenceCache,
    on_done: &(dyn Fn() + Sync),
) -> Vec<(String, Result<CachedReference, EvalError>)> {
    let per_input: Vec<Vec<(String, Result<CachedReference, EvalError>)>> = inputs
        .par_iter()
        .map(|input| {
            let out = match input {
                Input::Problem { path, error } => {
                    vec![(fallback_token(path), Err(EvalError::input(error.clone()).in_file(path)))]
                }
                Input::File(path) => match load_all_cached(path, Images::CheckHeaders, Some(cache)) {
                    Err(e) => vec![(fallback_token(path), Err(e))],
                    Ok(scenes) => {
                        let out: Vec<(String, Result<CachedReference, EvalError>)> = scenes
                            .par_iter()
                            .map(|s| {
                                let r = evaluate_reference(s, cache).map_err(|e| e.in_file(path));
                                (s.scenario.token.clone(), r)
                            })
                            .collect();
                        // The file's entry keeps its references' numbers too, so that a cached run reads no
                        // reference file (stored again only when one of them is new to it).
                        if scenes.iter().zip(&out).any(|(s, (_, r))| s.reference.is_none() && r.is_ok()) {
                            let known: Vec<CachedReference> = out.iter().filter_map(|(_, r)| r.clone().ok()).collect();
                            crate::inputs::store_references(path, cache, &known);
                        }
                        out
                    }
                },
            };
            on_done();
            out
        })
        .collect();
    per_input.into_iter().flatten().collect()
}

fn evaluate_reference(loaded: &LoadedScene, cache: &ReferenceCache) -> Result<CachedReference, EvalError> {
    let scenario = &loaded.scenario;
    let key = loaded.reference_key.clone().unwrap_or_else(|| crate::reference_cache::scene_key(scenario));
    if let Some(v) = loaded.reference {
        return Ok(CachedReference::from_values(key, scenario.token.clone(), v));
    }
    if let Some(entry) = cache.get(&key) {
        return Ok(entry);
    }
    let prepared = crate::inputs::prepared_scene(scenario, loaded.known())?;
    let ctx = crate::evaluate::scene_context(scenario, &prepared)?;
    let mut r = crate::evaluate::compute_reference(scenario, &prepared, &ctx)?;
    r.entry.key = key;
    cache.put(&r.entry).map_err(|e| EvalError::Output(format!("writing the cache entry: {e}")))?;
    Ok(r.entry)
}

//! A batch scoring run: inputs → rows, in parallel, in input order.

use std::path::PathBuf;

use rayon::prelude::*;

use crate::evaluate::{scene_rows, Row};
use crate::inputs::{collect, fallback_token, load, Input};

/// Scores every input on the current rayon pool; `on_done` is called once per input (for progress bars).
pub fn score_inputs(inputs: &[Input], on_done: &(dyn Fn() + Sync)) -> Vec<Row> {
    let per_input: Vec<Vec<Row>> = inputs
        .par_iter()
        .map(|input| {
            let rows = match input {
                Input::Problem { path, error } => {
                    vec![Row::invalid(fallback_token(path), "*", format!("{}: {error}", path.display()))]
                }
                Input::File(path) => match load(path) {
                    Ok(scenario) => scene_rows(&scenario),
                    Err(e) => vec![Row::invalid(fallback_token(path), "*", e)],
                },
            };
            on_done();
            rows
        })
        .collect();
    per_input.into_iter().flatten().collect()
}

/// Convenience: collect and score paths on a pool of `threads` threads (0 = all cores).
pub fn score_paths(paths: &[PathBuf], threads: usize) -> Result<Vec<Row>, rayon::ThreadPoolBuildError> {
    let inputs = collect(paths);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    Ok(pool.install(|| score_inputs(&inputs, &|| {})))
}

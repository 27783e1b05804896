//! `s2sim split`: a three-way train / validation / test split of scenes, disjoint by place
//! (`planner::split`), written as JSON for `s2sim train --split` and `s2sim compare --split … --side test`.

use std::path::PathBuf;

use anyhow::Context;
use planner::split::{split_by_place, SceneKey};

use crate::inputs::{collect, load_all_with, Images, Input};

/// `s2sim split`.
#[derive(clap::Args, Debug, Clone)]
pub struct SplitArgs {
    /// Scenario files or folders (recursively).
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// The split file to write (JSON, schema `s2sim-split/2`).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Seed of the place order.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Fraction of scenes (whole places) for validation (checkpoint and model selection).
    #[arg(long, default_value_t = 0.2)]
    pub val_fraction: f64,
    /// Fraction of scenes (whole places) for test (reported numbers only).
    #[arg(long, default_value_t = 0.2)]
    pub test_fraction: f64,
}

/// Runs `s2sim split`; `false` when some input could not be read (the split covers the rest).
pub fn run_split(args: &SplitArgs) -> anyhow::Result<bool> {
    let mut keys = Vec::new();
    let mut ok = true;
    for i in collect(&args.paths) {
        match i {
            Input::File(p) => match load_all_with(&p, Images::CheckHeaders) {
                Ok(scenes) => keys.extend(scenes.into_iter().map(|s| SceneKey { token: s.token, log_id: s.log_id })),
                Err(e) => {
                    eprintln!("error: {e}");
                    ok = false;
                }
            },
            Input::Problem { path, error } => {
                eprintln!("error: {}: {error}", path.display());
                ok = false;
            }
        }
    }
    let split = split_by_place(&keys, args.seed, args.val_fraction, args.test_fraction)?;
    let json = serde_json::to_string_pretty(&split).context("split to JSON")?;
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    crate::report::write_atomic(&args.out, format!("{json}\n").as_bytes())
        .with_context(|| format!("writing {}", args.out.display()))?;
    let n = keys.len() as f64;
    for (side, places, tokens) in [
        ("train", &split.train_places, &split.train_tokens),
        ("val", &split.val_places, &split.val_tokens),
        ("test", &split.test_places, &split.test_tokens),
    ] {
        eprintln!(
            "split: {side:<5} {:>5} scenes ({:>5.1} %), {} places: {}",
            tokens.len(),
            100.0 * tokens.len() as f64 / n,
            places.len(),
            places.join(", ")
        );
    }
    eprintln!("split: wrote {}", args.out.display());
    Ok(ok)
}

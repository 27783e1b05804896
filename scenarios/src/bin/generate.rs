//! `generate --out DIR [--seed N] [--reference pdm_closed|poses]`: writes the synthetic scenes.
//!
//! The shipped scenes (`scenarios/scenes/`) are `generate --out scenarios/scenes` (default seed, PDM-Closed
//! reference). `--reference poses` writes the scenes with their `lane_follow` candidate as the EP reference, so
//! they can be scored without PDM-Closed.

use std::path::PathBuf;
use std::process::ExitCode;

use scenarios::synthetic::{write_scenes, Options, ReferenceMode, DEFAULT_SEED};

const USAGE: &str = "usage: generate --out DIR [--seed N] [--reference pdm_closed|poses]";

fn parse(args: &[String]) -> Result<(PathBuf, Options), String> {
    let mut out = None;
    let mut opts = Options::default();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = |name: &str| it.next().cloned().ok_or_else(|| format!("{name} needs a value"));
        match a.as_str() {
            "--out" => out = Some(PathBuf::from(value("--out")?)),
            "--seed" => {
                let v = value("--seed")?;
                opts.seed = v.parse().map_err(|_| format!("--seed: not an unsigned integer: {v}"))?;
            }
            "--reference" => {
                opts.reference = match value("--reference")?.as_str() {
                    "pdm_closed" => ReferenceMode::PdmClosed,
                    "poses" => ReferenceMode::Poses,
                    other => return Err(format!("--reference: expected pdm_closed or poses, got {other}")),
                }
            }
            "-h" | "--help" => return Err(String::new()),
            other => return Err(format!("unexpected argument {other}")),
        }
    }
    Ok((out.ok_or("--out is required")?, opts))
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (dir, opts) = match parse(&args) {
        Ok(v) => v,
        Err(e) => {
            if !e.is_empty() {
                eprintln!("error: {e}");
            }
            eprintln!("{USAGE}\n(default seed {DEFAULT_SEED})");
            return ExitCode::from(2);
        }
    };
    match write_scenes(&dir, &opts) {
        Ok(paths) => {
            for p in &paths {
                println!("{}", p.display());
            }
            eprintln!("wrote {} scenes (seed {}, reference {:?})", paths.len(), opts.seed, opts.reference);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: writing {}: {e}", dir.display());
            ExitCode::from(2)
        }
    }
}

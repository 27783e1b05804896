//! `s2sim bench --navsim-cache DIR --submission FILE`: the cost of scoring NAVSIM's own metric caches, per token,
//! single-threaded: reading the file, lzma decompression, unpickling into s2sim types, and scoring (both proposals:
//! the cached PDM-Closed trajectory and the candidate, simulated and scored). Medians over iterations.

use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use scenarios::navsim::metric_cache::{decompress_xz, parse_metric_cache, MAX_PICKLE_BYTES};

use crate::navsim_cache::evaluate_cache;
use crate::submission::Submission;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// Runs the benchmark and returns a Markdown report.
pub fn run_navsim_bench(dir: &Path, submission: &Path, iterations: usize) -> anyhow::Result<String> {
    let submission = Submission::load(submission).map_err(anyhow::Error::msg)?;
    let listing = scenarios::navsim::list_cache(dir).map_err(anyhow::Error::msg)?;
    let mut files = Vec::new();
    for e in &listing.entries {
        let Ok(f) = &e.file else { continue };
        let Ok(t) = submission.trajectory_for(&e.token) else { continue };
        files.push((f.clone(), std::fs::read(f).with_context(|| format!("reading {}", f.display()))?, t));
    }
    anyhow::ensure!(!files.is_empty(), "{}: no token has both a cache file and a submitted trajectory", dir.display());
    let n = files.len() as f64;
    let (mut read_us, mut lzma_us, mut unpickle_us, mut score_us) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut checksum = 0.0;
    for _ in 0..iterations.max(1) {
        let t = Instant::now();
        for (f, _, _) in &files {
            checksum += std::fs::read(f).map(|b| b.len() as f64).unwrap_or(0.0);
        }
        read_us.push(t.elapsed().as_secs_f64() * 1e6 / n);
        let t = Instant::now();
        let raw: Vec<Vec<u8>> = files
            .iter()
            .map(|(f, b, _)| decompress_xz(&f.display().to_string(), b, MAX_PICKLE_BYTES))
            .collect::<Result<_, _>>()?;
        lzma_us.push(t.elapsed().as_secs_f64() * 1e6 / n);
        let t = Instant::now();
        let caches: Vec<_> = files
            .iter()
            .zip(&raw)
            .map(|((f, _, _), r)| parse_metric_cache(&f.display().to_string(), r))
            .collect::<Result<_, _>>()?;
        unpickle_us.push(t.elapsed().as_secs_f64() * 1e6 / n);
        let t = Instant::now();
        for (c, (_, _, traj)) in caches.iter().zip(&files) {
            checksum += evaluate_cache(c, traj).score.pdms;
        }
        score_us.push(t.elapsed().as_secs_f64() * 1e6 / n);
    }
    let (r, l, u, s) = (median(read_us), median(lzma_us), median(unpickle_us), median(score_us));
    let total = r + l + u + s;
    let mut out = String::new();
    out.push_str(&format!(
        "# s2sim bench --navsim-cache ({} tokens, {} iterations, 1 thread)\n\n",
        files.len(),
        iterations.max(1)
    ));
    out.push_str("| stage (median) | per token |\n|---|---:|\n");
    out.push_str(&format!(
        "| read file | {r:.0} µs |\n| lzma decompress | {l:.0} µs |\n| unpickle → s2sim types | {u:.0} µs |\n"
    ));
    out.push_str(&format!(
        "| score (2 proposals: simulate + metrics) | {s:.0} µs |\n| **total** | **{total:.0} µs** |\n\n"
    ));
    out.push_str(&format!(
        "Against navsim's `pdm_score` (20–40 ms per token on this machine): {:.0}–{:.0}× for load + score.\n",
        20_000.0 / total,
        40_000.0 / total
    ));
    out.push_str(&format!("\n(checksum {checksum:.6})\n"));
    Ok(out)
}

//! `s2sim compare`: a paired, scene-level comparison of two scoring runs (the S²Planner paper's protocol asks for
//! paired comparisons on the same scenes rather than two unpaired means).
//!
//! Rows are paired by token; only scenes valid in both runs count. For every metric: both means, the mean of the
//! per-scene differences (new − base) with a percentile bootstrap 95 % interval (resampling scenes with a seeded
//! SplitMix64, so the same inputs give the same interval), and how many scenes got better, worse or tied.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use sim::rng::SplitMix64;

/// Which side of a split file to keep.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Side {
    Val,
    Train,
    /// The test side of a three-way split written by `s2sim split`.
    Test,
}

/// `s2sim compare`.
#[derive(clap::Args, Debug, Clone)]
pub struct CompareArgs {
    /// The baseline's rows (CSV written by `s2sim score`).
    pub base: PathBuf,
    /// The rows compared against it.
    pub new: PathBuf,
    /// Keep only the scenes of one side of a split file written by `s2sim train` (`<stem>.split.json`) or by
    /// `s2sim split` (which also has a test side).
    #[arg(long, value_name = "FILE")]
    pub split: Option<PathBuf>,
    /// The side of `--split` to keep.
    #[arg(long, value_enum, default_value = "val")]
    pub side: Side,
    /// Bootstrap resamples.
    #[arg(long, default_value_t = 10_000)]
    pub bootstrap: usize,
    /// Bootstrap seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write the table (Markdown) here as well as to stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// The metric columns compared, with their labels.
pub const METRICS: [(&str, &str); 7] = [
    ("no_at_fault_collisions", "NC"),
    ("drivable_area_compliance", "DAC"),
    ("driving_direction_compliance", "DDC"),
    ("ego_progress", "EP"),
    ("time_to_collision", "TTC"),
    ("comfort", "C"),
    ("score", "PDMS"),
];

/// The valid rows of a score CSV: token → metric values in [`METRICS`] order, and the candidate names seen.
pub fn read_rows(path: &Path) -> anyhow::Result<(BTreeMap<String, [f64; 7]>, BTreeSet<String>)> {
    let mut reader = csv::Reader::from_path(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let headers = reader.headers().with_context(|| format!("{}: no CSV header", path.display()))?.clone();
    let col = |name: &str| {
        headers
            .iter()
            .position(|h| h == name)
            .with_context(|| format!("{}: no column `{name}` (not a `s2sim score` CSV)", path.display()))
    };
    let (tok, cand, valid) = (col("token")?, col("candidate")?, col("valid")?);
    let metric_cols: Vec<usize> = METRICS.iter().map(|(m, _)| col(m)).collect::<anyhow::Result<_>>()?;
    let mut rows = BTreeMap::new();
    let mut candidates = BTreeSet::new();
    for (i, rec) in reader.records().enumerate() {
        let rec = rec.with_context(|| format!("{}: row {}", path.display(), i + 2))?;
        let token = rec.get(tok).unwrap_or_default();
        if token == "average" || rec.get(valid) != Some("true") {
            continue;
        }
        let mut v = [0.0; 7];
        for (k, &c) in metric_cols.iter().enumerate() {
            let s = rec.get(c).unwrap_or_default();
            v[k] = s.parse().with_context(|| {
                format!("{}: row {}, column `{}`: `{s}` is not a number", path.display(), i + 2, METRICS[k].0)
            })?;
        }
        candidates.insert(rec.get(cand).unwrap_or_default().to_string());
        if rows.insert(token.to_string(), v).is_some() {
            anyhow::bail!("{}: token `{token}` has more than one valid row; compare runs with one candidate per scene (e.g. `score --planner`)", path.display());
        }
    }
    Ok((rows, candidates))
}

/// One metric's paired statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct Paired {
    pub base_mean: f64,
    pub new_mean: f64,
    pub mean_diff: f64,
    pub ci_low: f64,
    pub ci_high: f64,
    pub better: usize,
    pub worse: usize,
    pub tied: usize,
}

/// Paired statistics of `diffs` (new − base per scene) with a seeded percentile bootstrap.
pub fn paired(base: &[f64], new: &[f64], resamples: usize, seed: u64) -> Paired {
    let n = base.len();
    let diffs: Vec<f64> = new.iter().zip(base).map(|(a, b)| a - b).collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let mut rng = SplitMix64::new(seed);
    let mut boots: Vec<f64> =
        (0..resamples).map(|_| (0..n).map(|_| diffs[rng.below(n)]).sum::<f64>() / n as f64).collect();
    boots.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| if boots.is_empty() { f64::NAN } else { boots[((boots.len() - 1) as f64 * p).round() as usize] };
    Paired {
        base_mean: mean(base),
        new_mean: mean(new),
        mean_diff: mean(&diffs),
        ci_low: q(0.025),
        ci_high: q(0.975),
        better: diffs.iter().filter(|d| **d > 1e-12).count(),
        worse: diffs.iter().filter(|d| **d < -1e-12).count(),
        tied: diffs.iter().filter(|d| d.abs() <= 1e-12).count(),
    }
}

pub fn run_compare(args: &CompareArgs) -> anyhow::Result<bool> {
    anyhow::ensure!(args.bootstrap > 0, "--bootstrap must be ≥ 1");
    let (base, base_names) = read_rows(&args.base)?;
    let (new, new_names) = read_rows(&args.new)?;
    let keep: Option<BTreeSet<String>> = match &args.split {
        None => None,
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("{}: cannot read", p.display()))?;
            let v: serde_json::Value =
                serde_json::from_str(&text).with_context(|| format!("{}: not JSON", p.display()))?;
            let field = match args.side {
                Side::Val => "val_tokens",
                Side::Train => "train_tokens",
                Side::Test => "test_tokens",
            };
            let tokens = v[field]
                .as_array()
                .with_context(|| format!("{}: no `{field}` list (not a split file of `s2sim train`)", p.display()))?;
            Some(tokens.iter().filter_map(|t| t.as_str().map(String::from)).collect())
        }
    };
    let wanted = |t: &String| keep.as_ref().is_none_or(|k| k.contains(t));
    let paired_tokens: Vec<&String> = base.keys().filter(|t| new.contains_key(*t) && wanted(t)).collect();
    anyhow::ensure!(
        !paired_tokens.is_empty(),
        "no scene is valid in both {} and {}{}",
        args.base.display(),
        args.new.display(),
        if keep.is_some() { " on that side of the split" } else { "" }
    );
    let only_base = base.keys().filter(|t| !new.contains_key(*t) && wanted(t)).count();
    let only_new = new.keys().filter(|t| !base.contains_key(*t) && wanted(t)).count();
    let names = |s: &BTreeSet<String>| s.iter().cloned().collect::<Vec<_>>().join(", ");
    let mut text = format!(
        "{} scenes paired (valid in both){}; {only_base} valid only in base, {only_new} only in new. base = {} ({}), new = {} ({}); {} bootstrap resamples, seed {}.\n\n",
        paired_tokens.len(),
        match (&args.split, args.side) {
            (Some(p), Side::Val) => format!(", validation side of {}", p.display()),
            (Some(p), Side::Train) => format!(", training side of {}", p.display()),
            (Some(p), Side::Test) => format!(", test side of {}", p.display()),
            (None, _) => String::new(),
        },
        args.base.display(),
        names(&base_names),
        args.new.display(),
        names(&new_names),
        args.bootstrap,
        args.seed
    );
    text.push_str(
        "| metric | base | new | new − base | 95 % CI | better | worse | tied |\n|---|---|---|---|---|---|---|---|\n",
    );
    for (k, (_, label)) in METRICS.iter().enumerate() {
        let b: Vec<f64> = paired_tokens.iter().map(|t| base[*t][k]).collect();
        let n: Vec<f64> = paired_tokens.iter().map(|t| new[*t][k]).collect();
        let p = paired(&b, &n, args.bootstrap, args.seed);
        text.push_str(&format!(
            "| {label} | {:.4} | {:.4} | {:+.4} | {:+.4} … {:+.4} | {} | {} | {} |\n",
            p.base_mean, p.new_mean, p.mean_diff, p.ci_low, p.ci_high, p.better, p.worse, p.tied
        ));
    }
    std::io::stdout().write_all(text.as_bytes()).context("writing to stdout")?;
    if let Some(path) = &args.out {
        crate::report::write_atomic(path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paired_statistics_by_hand() {
        let p = paired(&[0.5, 0.5, 1.0, 0.2], &[0.7, 0.5, 0.8, 0.6], 2000, 1);
        assert!((p.mean_diff - (0.2 + 0.0 - 0.2 + 0.4) / 4.0).abs() < 1e-12);
        assert_eq!((p.better, p.worse, p.tied), (2, 1, 1));
        assert!(p.ci_low <= p.mean_diff && p.mean_diff <= p.ci_high && p.ci_low < p.ci_high);
        assert_eq!(p, paired(&[0.5, 0.5, 1.0, 0.2], &[0.7, 0.5, 0.8, 0.6], 2000, 1), "seeded");
        // All differences equal: the interval collapses onto them.
        let q = paired(&[0.1, 0.2], &[0.3, 0.4], 100, 0);
        assert!((q.ci_low - 0.2).abs() < 1e-12 && (q.ci_high - 0.2).abs() < 1e-12);
    }
}

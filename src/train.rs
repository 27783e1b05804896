//! `s2sim train` (the learned planners `ego-mlp` and, in `crate::train_s2planner`, `s2planner`) and
//! `s2sim compute-report` (a planner's compute cost).
//! Both need a build with `--features torch` (after `bash scripts/setup.sh && source scripts/env.sh`); without it
//! they are run errors that say so.

use std::path::PathBuf;

/// `s2sim train`.
#[derive(clap::Args, Debug, Clone)]
pub struct TrainArgs {
    /// Scenario files or folders (recursively) to learn from; scenes need an `expert` candidate (scenes converted
    /// from real logs carry one) and, for the split, a `log_id`.
    #[arg(long, required = true, num_args = 1.., value_name = "DIR")]
    pub scenes: Vec<PathBuf>,
    /// The checkpoint to write (`.safetensors`); the split goes to `<stem>.split.json`, the loss history to
    /// `<stem>.history.csv` next to it.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// The planner to train: `ego-mlp` (ego state only) or `s2planner` (cameras + ego state; views rendered from
    /// the scene when it has no images).
    #[arg(long, default_value = "ego-mlp", value_name = "NAME")]
    pub planner: String,
    /// `s2planner`: its configuration, a JSON file or a built-in name (`tiny`, `s16`, `b16`; planner/configs/).
    #[arg(long, default_value = "tiny", value_name = "FILE|NAME")]
    pub config: String,
    /// `s2planner`: start the backbone from DINOv3 weights (safetensors, official or Hugging Face layout).
    #[arg(long, value_name = "FILE")]
    pub backbone_checkpoint: Option<PathBuf>,
    /// Training epochs (default: 200 for ego-mlp, the configuration's for s2planner); the kept weights are those
    /// of the epoch with the lowest validation loss.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Seed of the split, the initialisation and the batch order.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Fraction of scenes (whole logs, chosen by `log_id` from the seed) held out for validation.
    #[arg(long, default_value_t = 0.2)]
    pub val_fraction: f64,
    /// Use the train and validation sides of a place-disjoint split written by `s2sim split` instead (its test
    /// scenes, and scenes it does not list, are left out of training entirely; `--val-fraction` is unused).
    #[arg(long, value_name = "FILE")]
    pub split: Option<PathBuf>,
    /// `ego-mlp`: width of the hidden layers (the defaults, 128 × 1, had the lowest validation L1 of 7 settings
    /// tried on the scenes converted from ../shared/data, seeds 0–2; docs/ego_mlp.md).
    #[arg(long, default_value_t = 128)]
    pub hidden_dim: usize,
    /// `ego-mlp`: number of hidden layers.
    #[arg(long, default_value_t = 1)]
    pub hidden_layers: usize,
    /// Batch size (default: 64 for ego-mlp, the configuration's for s2planner).
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// AdamW learning rate (default: 1e-3 for ego-mlp, the configuration's for s2planner).
    #[arg(long)]
    pub lr: Option<f64>,
    /// AdamW weight decay (default: 1e-4 for ego-mlp, the configuration's for s2planner).
    #[arg(long)]
    pub weight_decay: Option<f64>,
    /// libtorch threads (results are deterministic for a seed and a thread count).
    #[arg(long, default_value_t = 1)]
    pub threads: i32,
    /// Where `--planner s2planner` trains: cpu (default), cuda or cuda:N (a CUDA libtorch and a visible GPU; an
    /// unavailable device is an error before anything is read). ego-mlp trains on the CPU.
    #[arg(long, default_value = "cpu", value_name = "DEVICE")]
    pub device: String,
    /// `s2planner`: continue the run whose state is in `<stem>.epochs/resume.safetensors` beside `--out` (written
    /// after every epoch with a checkpoint per epoch, `<stem>.epochs/epoch-NNN.safetensors`); the same scenes,
    /// configuration and options are required, and the result is bit-identical to an uninterrupted run.
    #[arg(long)]
    pub resume: bool,
    /// `s2planner`: read each batch's scenes from their files and prepare their views when the batch needs them
    /// (a loader thread, the batch's scenes in parallel, `--prefetch` batches ahead) instead of holding every
    /// scene's views: memory stays flat whatever the number of scenes, and the weights are the same.
    #[arg(long)]
    pub stream: bool,
    /// `--stream`: batches prepared ahead of the one being trained.
    #[arg(long, default_value_t = 2, value_name = "BATCHES")]
    pub prefetch: usize,
    /// `s2planner` with the DINOv3 backbone: the ViT's matrix products in `fp32` or `bf16` (mixed precision; the
    /// weights stay float32), in training and validation (default: the configuration's `training.precision`).
    #[cfg(feature = "torch")]
    #[arg(long, value_name = "fp32|bf16", value_parser = parse_precision)]
    pub precision: Option<planner::s2planner::config::Precision>,
    /// `s2planner` with the DINOv3 backbone: gradient checkpointing of the ViT blocks (each block recomputed in
    /// the backward pass instead of keeping its activations; the same gradients; also set by the
    /// configuration's `training.checkpoint_vit_blocks`).
    #[arg(long)]
    pub checkpoint_vit_blocks: bool,
}

#[cfg(feature = "torch")]
fn parse_precision(s: &str) -> Result<planner::s2planner::config::Precision, String> {
    use planner::s2planner::config::Precision;
    match s {
        "fp32" => Ok(Precision::Fp32),
        "bf16" => Ok(Precision::Bf16),
        other => Err(format!("`{other}`: expected fp32 or bf16")),
    }
}

/// `s2sim compute-report`.
#[derive(clap::Args, Debug, Clone)]
pub struct ComputeReportArgs {
    /// Scenario files or folders whose agent inputs are planned (default: one synthetic input, ego at rest).
    pub paths: Vec<PathBuf>,
    /// The planner (any registry name; parameters are reported for learned planners).
    #[arg(long, value_name = "NAME")]
    pub planner: String,
    /// The planner's checkpoint (`ego-mlp`, `s2planner`). Without one, `s2planner` is built from `--config` with
    /// random weights (compute cost only).
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// `s2planner` without a checkpoint: the configuration (a JSON file or `tiny`, `s16`, `b16`).
    #[arg(long, default_value = "tiny", value_name = "FILE|NAME")]
    pub config: String,
    /// Timed batch-1 calls (after 10% warm-up).
    #[arg(long, default_value_t = 2000)]
    pub iterations: usize,
    /// Batch size of the batched-throughput measurement.
    #[arg(long, default_value_t = 256)]
    pub batch: usize,
    /// libtorch threads (0 = libtorch's default).
    #[arg(long, default_value_t = 1)]
    pub threads: i32,
    /// Write the report (Markdown) here as well as to stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Where `s2planner` runs: cpu (default), cuda or cuda:N. Other planners run on the CPU.
    #[arg(long, value_name = "DEVICE")]
    pub device: Option<String>,
}

#[cfg(not(feature = "torch"))]
const NO_TORCH: &str = "this s2sim was built without the `torch` feature; run `bash scripts/setup.sh && source scripts/env.sh`, then build with `cargo build --release --features torch`";

/// Runs `s2sim train`.
#[cfg(not(feature = "torch"))]
pub fn run_train(_args: &TrainArgs) -> anyhow::Result<bool> {
    anyhow::bail!("{NO_TORCH}")
}

/// Runs `s2sim compute-report`.
#[cfg(not(feature = "torch"))]
pub fn run_compute_report(_args: &ComputeReportArgs) -> anyhow::Result<bool> {
    anyhow::bail!("{NO_TORCH}")
}

#[cfg(feature = "torch")]
pub(crate) use with_torch::{
    cpu_name, create_out_dir, percentile, report_left_out, report_scenes, sidecar, training_split, write_sidecars,
};
#[cfg(feature = "torch")]
pub use with_torch::{run_compute_report, run_train};

/// Peak and current resident memory of this process (`VmHWM`, `VmRSS` of /proc/self/status), KiB.
pub fn memory_kib() -> (Option<u64>, Option<u64>) {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| {
        s.lines().find(|l| l.starts_with(name)).and_then(|l| l.split_whitespace().nth(1)).and_then(|v| v.parse().ok())
    };
    (field("VmHWM:"), field("VmRSS:"))
}

#[cfg(feature = "torch")]
mod with_torch {
    use std::collections::BTreeSet;
    use std::io::Write;
    use std::time::Instant;

    use anyhow::Context;
    use planner::ego_mlp::{self, EgoMlpPlanner, Sample, TrainOptions};
    use planner::{plan_scenario, Planner};
    use rayon::prelude::*;

    use super::{memory_kib, ComputeReportArgs, TrainArgs};
    use crate::inputs::{collect, load_all, load_all_with, Images, Input};

    pub(crate) fn sidecar(out: &std::path::Path, suffix: &str) -> std::path::PathBuf {
        let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "checkpoint".into());
        out.with_file_name(format!("{stem}{suffix}"))
    }

    /// The train / validation split of a training run over `samples` (sorted by token): `--split FILE`'s train and
    /// validation sides restricted to these scenes (the rest is left out, and said so), or a log-disjoint split
    /// from `--seed` and `--val-fraction`. Both token lists come back sorted.
    pub(crate) fn training_split(args: &TrainArgs, samples: &[Sample]) -> anyhow::Result<ego_mlp::Split> {
        let Some(path) = &args.split else {
            return Ok(ego_mlp::split_by_log(samples, args.seed, args.val_fraction)?);
        };
        let text = std::fs::read_to_string(path).with_context(|| format!("--split {}: cannot read", path.display()))?;
        let file =
            planner::split::PlaceSplit::from_json(&text).with_context(|| format!("--split {}", path.display()))?;
        let (train, val, test): (BTreeSet<&str>, BTreeSet<&str>, BTreeSet<&str>) = (
            file.train_tokens.iter().map(|s| s.as_str()).collect(),
            file.val_tokens.iter().map(|s| s.as_str()).collect(),
            file.test_tokens.iter().map(|s| s.as_str()).collect(),
        );
        let pick = |side: &BTreeSet<&str>| -> Vec<String> {
            samples.iter().filter(|s| side.contains(s.token.as_str())).map(|s| s.token.clone()).collect()
        };
        let (train_tokens, val_tokens) = (pick(&train), pick(&val));
        let in_test = samples.iter().filter(|s| test.contains(s.token.as_str())).count();
        let unlisted = samples.len() - train_tokens.len() - val_tokens.len() - in_test;
        eprintln!(
            "train: split {}: {} training and {} validation scenes; left out {in_test} test scenes and {unlisted} scenes the split does not list",
            path.display(),
            train_tokens.len(),
            val_tokens.len()
        );
        anyhow::ensure!(
            !train_tokens.is_empty() && !val_tokens.is_empty(),
            "--split {}: none of the given scenes is on its {} side",
            path.display(),
            if train_tokens.is_empty() { "training" } else { "validation" }
        );
        Ok(ego_mlp::Split {
            schema: "s2sim-split/1".into(),
            key: "place".into(),
            seed: file.seed,
            val_fraction: file.val_fraction,
            train_logs: file.train_places.clone(),
            val_logs: file.val_places.clone(),
            train_tokens,
            val_tokens,
        })
    }

    /// Prints the inputs that could not be read (errors) and the scenes left out of training (a warning).
    pub(crate) fn report_left_out(problems: &[String], skipped: &[String]) {
        for p in problems {
            eprintln!("error: {p}");
        }
        if !skipped.is_empty() {
            eprintln!("warning: {} scene(s) left out (first: {})", skipped.len(), skipped[0]);
        }
    }

    /// Creates the folder the checkpoint `out` goes into.
    pub(crate) fn create_out_dir(out: &std::path::Path) -> anyhow::Result<()> {
        if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        Ok(())
    }

    /// Writes the split (`<stem>.split.json`) and the loss history (`<stem>.history.csv`) next to the checkpoint
    /// `out`, atomically; returns their paths.
    pub(crate) fn write_sidecars(
        out: &std::path::Path,
        split: &ego_mlp::Split,
        history: &str,
    ) -> anyhow::Result<(std::path::PathBuf, std::path::PathBuf)> {
        let split_path = sidecar(out, ".split.json");
        let split_json = serde_json::to_string_pretty(split).context("split to JSON")?;
        crate::report::write_atomic(&split_path, format!("{split_json}\n").as_bytes())
            .with_context(|| format!("writing {}", split_path.display()))?;
        let hist_path = sidecar(out, ".history.csv");
        crate::report::write_atomic(&hist_path, history.as_bytes())
            .with_context(|| format!("writing {}", hist_path.display()))?;
        Ok((split_path, hist_path))
    }

    /// The scenes of a compute report (their agent views are planned), or one synthetic scene when none is given.
    pub(crate) fn report_scenes(paths: &[std::path::PathBuf]) -> anyhow::Result<Vec<sim::Scenario>> {
        let mut scenes = Vec::new();
        for i in collect(paths) {
            match i {
                Input::File(p) => scenes.extend(load_all(&p).map_err(anyhow::Error::msg)?),
                Input::Problem { path, error } => anyhow::bail!("{}: {error}", path.display()),
            }
        }
        if scenes.is_empty() {
            scenes.push(synthetic_scene()?);
        }
        Ok(scenes)
    }

    pub fn run_train(args: &TrainArgs) -> anyhow::Result<bool> {
        ego_mlp::tch::set_num_threads(args.threads.max(1));
        if args.planner == planner::s2planner::NAME {
            return crate::train_s2planner::run_train(args);
        }
        anyhow::ensure!(
            args.planner == ego_mlp::NAME,
            "`s2sim train --planner {}`: trainable planners are {} and {}",
            args.planner,
            ego_mlp::NAME,
            planner::s2planner::NAME
        );
        anyhow::ensure!(
            args.device.trim() == "cpu",
            "--device {}: ego-mlp trains on the CPU (--device applies to --planner s2planner)",
            args.device
        );
        anyhow::ensure!(!args.resume, "--resume applies to --planner s2planner (ego-mlp trains in seconds)");
        anyhow::ensure!(
            args.precision.is_none() && !args.checkpoint_vit_blocks,
            "--precision and --checkpoint-vit-blocks apply to --planner s2planner (its ViT backbone)"
        );
        let inputs = collect(&args.scenes);
        let mut problems = Vec::new();
        let loaded: Vec<Result<Vec<Result<Sample, String>>, String>> = inputs
            .par_iter()
            .map(|i| match i {
                // ego-mlp sees the ego state only: images are checked, not decoded.
                Input::File(p) => load_all_with(p, Images::CheckHeaders)
                    .map(|ss| ss.iter().map(|s| ego_mlp::sample_from(s).map_err(|e| e.to_string())).collect())
                    .map_err(|e| e.to_string()),
                Input::Problem { path, error } => Err(format!("{}: {error}", path.display())),
            })
            .collect();
        let mut samples = Vec::new();
        let mut skipped = Vec::new();
        for r in loaded {
            match r {
                Err(e) => problems.push(e),
                Ok(v) => {
                    for s in v {
                        match s {
                            Ok(s) => samples.push(s),
                            Err(e) => skipped.push(e),
                        }
                    }
                }
            }
        }
        report_left_out(&problems, &skipped);
        anyhow::ensure!(
            !samples.is_empty(),
            "no scene with an `expert` candidate (8 poses at 0.5 s) in the given paths"
        );
        samples.sort_by(|a, b| a.token.cmp(&b.token));
        let split = training_split(args, &samples)?;
        samples.retain(|s| {
            split.train_tokens.binary_search(&s.token).is_ok() || split.val_tokens.binary_search(&s.token).is_ok()
        });
        eprintln!(
            "train: {} scenes ({} logs) for training, {} scenes ({} logs: {}) for validation; seed {}",
            split.train_tokens.len(),
            split.train_logs.len(),
            split.val_tokens.len(),
            split.val_logs.len(),
            split.val_logs.join(", "),
            args.seed
        );
        let opts = TrainOptions {
            epochs: args.epochs.unwrap_or(200),
            seed: args.seed,
            val_fraction: args.val_fraction,
            hidden_dim: args.hidden_dim,
            hidden_layers: args.hidden_layers,
            batch_size: args.batch_size.unwrap_or(64),
            learning_rate: args.lr.unwrap_or(1e-3),
            weight_decay: args.weight_decay.unwrap_or(1e-4),
        };
        let bar = crate::progress::Progress::new(opts.epochs, "training", "epochs")?;
        let mut best = f64::INFINITY;
        let mut history = String::from("epoch,train_l1,val_l1,best\n");
        let started = Instant::now();
        let trained = ego_mlp::train(&samples, &split, &opts, &mut |e| {
            if e.best {
                best = e.val_loss;
            }
            history.push_str(&format!("{},{:.6},{:.6},{}\n", e.epoch, e.train_loss, e.val_loss, e.best));
            bar.set_message(format!("train L1 {:.4} · val L1 {:.4} · best val {:.4}", e.train_loss, e.val_loss, best));
            bar.inc();
        })?;
        bar.finish();
        let elapsed = started.elapsed().as_secs_f64();
        create_out_dir(&args.out)?;
        trained.model.save(&args.out)?;
        let (split_path, hist_path) = write_sidecars(&args.out, &split, &history)?;
        let info = trained.model.meta().training.clone().expect("trained");
        eprintln!(
            "train: {} epochs in {elapsed:.1} s; validation L1 {:.4} (untrained) → {:.4} at epoch {} (kept); {} parameters",
            info.epochs,
            info.initial_val_loss,
            info.best_val_loss,
            info.best_epoch,
            trained.model.num_parameters()
        );
        eprintln!("train: wrote {}, {}, {}", args.out.display(), split_path.display(), hist_path.display());
        Ok(problems.is_empty())
    }

    pub(crate) fn percentile(sorted: &[f64], q: f64) -> f64 {
        let i = ((sorted.len() - 1) as f64 * q).round() as usize;
        sorted[i]
    }

    pub(crate) fn cpu_name() -> String {
        std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split(':').nth(1))
                    .map(|s| s.trim().to_string())
            })
            .unwrap_or_else(|| "unknown CPU".into())
    }

    pub fn run_compute_report(args: &ComputeReportArgs) -> anyhow::Result<bool> {
        if args.threads > 0 {
            ego_mlp::tch::set_num_threads(args.threads);
        }
        if args.planner == planner::s2planner::NAME {
            return crate::train_s2planner::run_compute_report(args);
        }
        anyhow::ensure!(args.iterations > 0 && args.batch > 0, "--iterations and --batch must be ≥ 1");
        let (_, rss_start) = memory_kib();
        let options = planner::PlannerOptions { checkpoint: args.checkpoint.clone(), device: args.device.clone() };
        let planner = planner::planner_with_options(&args.planner, &options)?;
        let ego = if args.planner == ego_mlp::NAME {
            Some(EgoMlpPlanner::load(args.checkpoint.as_ref().expect("checked by the registry"))?)
        } else {
            None
        };
        let (_, rss_loaded) = memory_kib();
        let scenes = report_scenes(&args.paths)?;
        let warm = (args.iterations / 10).max(1);
        let mut lat = Vec::with_capacity(args.iterations);
        for k in 0..warm + args.iterations {
            let s = &scenes[k % scenes.len()];
            let t = Instant::now();
            let out = plan_scenario(planner.as_ref(), s, None);
            let dt = t.elapsed().as_secs_f64();
            out.map_err(|e| anyhow::anyhow!("{}: {e}", s.token))?;
            if k >= warm {
                lat.push(dt);
            }
        }
        let total: f64 = lat.iter().sum();
        lat.sort_by(|a, b| a.partial_cmp(b).expect("finite"));
        let mut rows: Vec<(String, String)> = vec![
            ("planner".into(), planner.name().into()),
            (
                "checkpoint".into(),
                args.checkpoint.as_ref().map(|p| p.display().to_string()).unwrap_or_else(|| "—".into()),
            ),
            (
                "CPU".into(),
                format!(
                    "{} ({} logical CPUs visible)",
                    cpu_name(),
                    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
                ),
            ),
            ("libtorch threads".into(), ego_mlp::tch::get_num_threads().to_string()),
        ];
        if let Some(p) = &ego {
            let (n, meta) = p.with_model(|m| (m.num_parameters(), m.meta().clone()));
            rows.push(("parameters".into(), format!("{n} ({:.1} KiB as float32)", n as f64 * 4.0 / 1024.0)));
            rows.push((
                "architecture".into(),
                format!(
                    "MLP {} → {}×{} (ReLU) → {}",
                    meta.input_dim, meta.hidden_layers, meta.hidden_dim, meta.output_dim
                ),
            ));
            let flops = 2 * n;
            rows.push(("FLOPs per scene (multiply-adds × 2, approx.)".into(), flops.to_string()));
        }
        rows.push((
            format!(
                "batch-1 latency, end to end (features + forward + checks; {} scenes cycled, {} calls)",
                scenes.len(),
                lat.len()
            ),
            format!(
                "mean {:.1} µs, p50 {:.1} µs, p90 {:.1} µs, p99 {:.1} µs",
                total / lat.len() as f64 * 1e6,
                percentile(&lat, 0.5) * 1e6,
                percentile(&lat, 0.9) * 1e6,
                percentile(&lat, 0.99) * 1e6
            ),
        ));
        rows.push(("batch-1 throughput".into(), format!("{:.0} scenes/s", lat.len() as f64 / total)));
        if let Some(p) = &ego {
            let inputs: Vec<planner::PlannerInput> = scenes.iter().map(planner::PlannerInput::agent_view).collect();
            let feats: Vec<[f32; ego_mlp::INPUT_DIM]> =
                (0..args.batch).map(|i| ego_mlp::features(&inputs[i % inputs.len()])).collect();
            // Forward only, batch 1.
            let one = [feats[0]];
            let reps = args.iterations;
            for _ in 0..warm {
                p.with_model(|m| m.predict(&one));
            }
            let t = Instant::now();
            for _ in 0..reps {
                p.with_model(|m| m.predict(&one));
            }
            let fwd1 = t.elapsed().as_secs_f64() / reps as f64;
            rows.push((
                "batch-1 latency, forward only (tensor in → poses out; mean)".into(),
                format!("{:.1} µs", fwd1 * 1e6),
            ));
            // Batched throughput through the planner's batch form.
            let batch_inputs: Vec<planner::PlannerInput> = (0..args.batch).map(|i| inputs[i % inputs.len()]).collect();
            let reps_b = (reps / 20).max(5);
            p.plan_batch(&batch_inputs);
            let t = Instant::now();
            for _ in 0..reps_b {
                let out = p.plan_batch(&batch_inputs);
                assert_eq!(out.len(), args.batch);
            }
            let per_batch = t.elapsed().as_secs_f64() / reps_b as f64;
            rows.push((
                format!("batch-{} throughput (plan_batch, features + one forward)", args.batch),
                format!("{:.0} scenes/s ({:.2} ms per batch)", args.batch as f64 / per_batch, per_batch * 1e3),
            ));
        }
        let (hwm, rss_end) = memory_kib();
        let mib = |k: Option<u64>| k.map(|k| format!("{:.1} MiB", k as f64 / 1024.0)).unwrap_or_else(|| "n/a".into());
        rows.push(("peak memory (VmHWM of the whole process: libtorch, scenes loaded, model)".into(), mib(hwm)));
        rows.push((
            "resident memory: at start / after loading the planner / at the end (VmRSS)".into(),
            format!("{} / {} / {}", mib(rss_start), mib(rss_loaded), mib(rss_end)),
        ));
        let mut text = String::from("| quantity | value |\n|---|---|\n");
        for (k, v) in &rows {
            text.push_str(&format!("| {k} | {v} |\n"));
        }
        std::io::stdout().write_all(text.as_bytes()).context("writing to stdout")?;
        if let Some(path) = &args.out {
            crate::report::write_atomic(path, text.as_bytes())
                .with_context(|| format!("writing {}", path.display()))?;
        }
        Ok(true)
    }

    /// A scene with the ego at rest on a straight road, for reports without scene files.
    pub(crate) fn synthetic_scene() -> anyhow::Result<sim::Scenario> {
        let j = serde_json::json!({
            "schema": "s2sim-scenario/1", "token": "synthetic",
            "ego": {"x": 0.0, "y": 0.0, "heading": 0.0, "vx": 0.0, "vy": 0.0, "ax": 0.0, "ay": 0.0},
            "ego_history_xyh_2hz": [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
            "driving_command": "straight",
            "map": {"drivable_areas": [{"id": "road", "type": "roadblock", "polygon": [[-50.0, -4.0], [200.0, -4.0], [200.0, 4.0], [-50.0, 4.0]]}],
                    "route_centerline": [[-50.0, 0.0], [200.0, 0.0]], "speed_limit_mps": 12.0},
            "agents": {"frames": (0..11).map(|k| serde_json::json!({"time_s": k as f64 * 0.5, "boxes": []})).collect::<Vec<_>>()},
            "candidates": [],
            "reference": {"mode": "pdm_closed"}
        });
        sim::format::parse_scenario(j.to_string().as_bytes()).map_err(|e| anyhow::anyhow!("synthetic scene: {e}"))
    }
}

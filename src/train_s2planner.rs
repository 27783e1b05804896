//! `s2sim train --planner s2planner` and `s2sim compute-report --planner s2planner` (feature `torch`).

#![cfg(feature = "torch")]

use std::borrow::Cow;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use planner::ego_mlp::tch;
use planner::ego_mlp::{self, Sample};
use planner::s2planner::input::SceneInput;
use planner::s2planner::input::{batch_of, model_input};
use planner::s2planner::train::{train, EpochFiles, SceneSource, TrainOptions, TrainScene};
use planner::s2planner::S2PlannerError;
use planner::s2planner::{S2Planner, S2PlannerConfig};
use planner::PlannerInput;
use rayon::prelude::*;

use crate::inputs::{collect, load_all, load_all_with, Images, Input};
use crate::train::{
    cpu_name, create_out_dir, memory_kib, percentile, report_left_out, report_scenes, write_sidecars,
    ComputeReportArgs, TrainArgs,
};

/// A configuration from a file or a built-in name.
pub fn resolve_config(spec: &str) -> anyhow::Result<S2PlannerConfig> {
    if let Some(c) = S2PlannerConfig::builtin(spec) {
        return Ok(c);
    }
    let path = Path::new(spec);
    let text = std::fs::read_to_string(path).with_context(|| {
        format!("--config {spec}: neither a built-in configuration (tiny, s16, b16) nor a readable file")
    })?;
    S2PlannerConfig::from_json(&text).with_context(|| format!("configuration {}", path.display()))
}

/// A training scene as read: its sample, where it is (file, position in the file), whether its views are
/// rendered, and its prepared input unless training streams.
struct Scanned {
    sample: Sample,
    file: PathBuf,
    index: usize,
    rendered: bool,
    input: Option<SceneInput>,
}

/// Reads every scene of `args.scenes` once, files in parallel, each file's scenes dropped once their samples (and,
/// without `--stream`, their inputs) are taken: (unreadable files, scenes left out, scenes sorted by token).
fn read_scenes(args: &TrainArgs, cfg: &S2PlannerConfig) -> anyhow::Result<(Vec<String>, Vec<String>, Vec<Scanned>)> {
    let inputs = collect(&args.scenes);
    let bar = crate::progress::Progress::new(inputs.len(), "reading scenes", "files")?;
    let images = if args.stream { Images::CheckHeaders } else { Images::Decode };
    type FileScan = Result<Vec<Result<Scanned, String>>, String>;
    let read: Vec<FileScan> = inputs
        .par_iter()
        .map(|i| {
            let r = match i {
                // Streaming prepares inputs per batch, so this pass only checks the images' headers.
                Input::File(p) => load_all_with(p, images).map_err(|e| e.to_string()).map(|scenes| {
                    scenes.iter().enumerate().map(|(index, s)| scan(p, index, s, cfg, args.stream)).collect()
                }),
                Input::Problem { path, error } => Err(format!("{}: {error}", path.display())),
            };
            bar.inc();
            r
        })
        .collect();
    bar.finish();
    let (mut problems, mut skipped, mut data) = (Vec::new(), Vec::new(), Vec::new());
    for r in read {
        match r {
            Ok(v) => {
                for s in v {
                    match s {
                        Ok(s) => data.push(s),
                        Err(e) => skipped.push(e),
                    }
                }
            }
            Err(e) => problems.push(e),
        }
    }
    data.sort_by(|a, b| a.sample.token.cmp(&b.sample.token));
    Ok((problems, skipped, data))
}

fn scan(file: &Path, index: usize, s: &sim::Scenario, cfg: &S2PlannerConfig, stream: bool) -> Result<Scanned, String> {
    let sample: Sample = ego_mlp::sample_from(s).map_err(|e| e.to_string())?;
    let rendered = cfg.variant().has_images() && s.cameras.is_none();
    let input = match stream {
        true => None,
        false => Some(model_input(&PlannerInput::agent_view(s), cfg).map_err(|e| format!("{}: {e}", s.token))?),
    };
    Ok(Scanned { sample, file: file.to_path_buf(), index, rendered, input })
}

/// The training scenes, held (inputs prepared once) or streamed.
enum Source {
    Held(Vec<TrainScene>),
    Streamed(Box<Streamed>),
}

impl Source {
    fn new(data: Vec<Scanned>, cfg: &S2PlannerConfig, prefetch: Option<usize>) -> Source {
        match prefetch {
            None => Source::Held(
                data.into_iter().filter_map(|d| d.input.map(|input| TrainScene { sample: d.sample, input })).collect(),
            ),
            Some(prefetch) => Source::Streamed(Box::new(Streamed {
                rendered: data.iter().all(|d| d.rendered),
                entries: data.iter().map(|d| (d.file.clone(), d.index)).collect(),
                samples: data.into_iter().map(|d| d.sample).collect(),
                config: cfg.clone(),
                prefetch,
            })),
        }
    }

    fn get(&self) -> &dyn SceneSource {
        match self {
            Source::Held(v) => v,
            Source::Streamed(s) => s.as_ref(),
        }
    }
}

/// `train --stream`: samples in memory; each scene's file read again and its input prepared when a batch needs it
/// (an MCAP log of many scenes is read whole for each of its scenes).
struct Streamed {
    entries: Vec<(PathBuf, usize)>,
    samples: Vec<Sample>,
    config: S2PlannerConfig,
    rendered: bool,
    prefetch: usize,
}

impl SceneSource for Streamed {
    fn len(&self) -> usize {
        self.samples.len()
    }
    fn sample(&self, i: usize) -> &Sample {
        &self.samples[i]
    }
    fn input(&self, i: usize) -> Result<Cow<'_, SceneInput>, S2PlannerError> {
        let (path, index) = &self.entries[i];
        let token = &self.samples[i].token;
        let gone = |what: String| S2PlannerError::Data(format!("{}: {what} since training began", path.display()));
        let mut scenes = load_all(path).map_err(|e| S2PlannerError::Data(format!("{e} (read again for a batch)")))?;
        if *index >= scenes.len() {
            return Err(gone(format!("scene {index} (`{token}`) is no longer there")));
        }
        let scene = scenes.swap_remove(*index);
        if scene.token != *token {
            return Err(gone(format!("scene {index} changed from `{token}` to `{}`", scene.token)));
        }
        model_input(&PlannerInput::agent_view(&scene), &self.config)
            .map(Cow::Owned)
            .map_err(|e| S2PlannerError::Data(format!("{}: {e}", path.display())))
    }
    fn all_rendered(&self) -> bool {
        self.rendered
    }
    fn prefetch(&self) -> usize {
        self.prefetch
    }
}

pub fn run_train(args: &TrainArgs) -> anyhow::Result<bool> {
    // An unavailable device fails here, before any scene is read.
    let device = planner::s2planner::resolve_device(&args.device)?;
    let mut cfg = resolve_config(&args.config)?;
    // The command line's training switches go into the configuration (and so into the checkpoint's record), whose
    // validation refuses them for a variant without the ViT, naming the field.
    cfg.training.precision = args.precision.unwrap_or(cfg.training.precision);
    cfg.training.checkpoint_vit_blocks |= args.checkpoint_vit_blocks;
    cfg.validate().context("--precision / --checkpoint-vit-blocks")?;
    let (problems, skipped, data) = read_scenes(args, &cfg)?;
    report_left_out(&problems, &skipped);
    anyhow::ensure!(!data.is_empty(), "no scene with an `expert` candidate (8 poses at 0.5 s) in the given paths");
    let samples: Vec<Sample> = data.iter().map(|d| d.sample.clone()).collect();
    let split = crate::train::training_split(args, &samples)?;
    let used = |t: &String| split.train_tokens.binary_search(t).is_ok() || split.val_tokens.binary_search(t).is_ok();
    let data: Vec<Scanned> = data.into_iter().filter(|d| used(&d.sample.token)).collect();
    let rendered = data.iter().filter(|d| d.rendered).count();
    eprintln!(
        "train s2planner ({}): {} scenes ({} logs) for training, {} scenes ({} logs) for validation; {} with rendered views; seed {}",
        cfg.name,
        split.train_tokens.len(),
        split.train_logs.len(),
        split.val_tokens.len(),
        split.val_logs.len(),
        rendered,
        args.seed
    );
    tch::manual_seed(args.seed as i64);
    let mut model = S2Planner::new_on(cfg.clone(), device)?;
    if let Some(b) = &args.backbone_checkpoint {
        let (layout, report) = model.load_backbone(b)?;
        eprintln!("train: backbone from {} ({layout:?} layout, {} keys)", b.display(), report.loaded.len());
    }
    let mut opts = TrainOptions::from_config(&cfg.training, args.seed);
    opts.epochs = args.epochs.unwrap_or(opts.epochs);
    opts.batch_size = args.batch_size.unwrap_or(opts.batch_size);
    opts.learning_rate = args.lr.unwrap_or(opts.learning_rate);
    opts.weight_decay = args.weight_decay.unwrap_or(opts.weight_decay);
    create_out_dir(&args.out)?;
    let files = EpochFiles { dir: crate::train::sidecar(&args.out, ".epochs"), resume: args.resume };
    std::fs::create_dir_all(&files.dir).with_context(|| format!("creating {}", files.dir.display()))?;
    let bar = crate::progress::Progress::new(opts.epochs, "training", "epochs")?;
    let mut history = String::from("epoch,train_loss,val_loss,val_pred_l1,best\n");
    let started = Instant::now();
    let mut restored = 0;
    let mut step_times_s: Vec<f64> = Vec::new();
    let source = Source::new(data, &cfg, args.stream.then_some(args.prefetch.max(1)));
    train(&mut model, source.get(), &split, &opts, Some(&files), &mut |e| {
        if e.restored {
            restored = e.epoch;
        }
        step_times_s.extend(&e.step_times_s);
        history
            .push_str(&format!("{},{:.6},{:.6},{:.6},{}\n", e.epoch, e.train_loss, e.val_loss, e.val_pred_l1, e.best));
        bar.set_message(format!(
            "train {:.3} · val {:.3} · val planned L1 {:.3}",
            e.train_loss, e.val_loss, e.val_pred_l1
        ));
        bar.inc();
    })?;
    bar.finish();
    if args.resume {
        eprintln!("train: resumed after epoch {restored} of {} ({})", opts.epochs, files.resume_path().display());
    }
    let elapsed = started.elapsed().as_secs_f64();
    model.save(&args.out)?;
    if let (Some(peak_kib), _) = crate::train::memory_kib() {
        let how = if args.stream { "views streamed per batch" } else { "views held in memory" };
        eprintln!("train: peak memory {:.1} MiB ({how})", peak_kib as f64 / 1024.0);
    }
    if let Some(line) = step_summary(&step_times_s, opts.batch_size, split.train_tokens.len()) {
        eprintln!("train: {line}");
    }
    let (split_path, hist_path) = write_sidecars(&args.out, &split, &history)?;
    let info = model.meta().training.clone().context("training summary")?;
    eprintln!(
        "train: {} epochs in {elapsed:.1} s; validation loss {:.4} (untrained) → {:.4} at epoch {} (kept); {} parameters",
        info.epochs,
        info.initial_val_loss,
        info.best_val_loss,
        info.best_epoch,
        model.num_parameters()
    );
    eprintln!(
        "train: wrote {}, {}, {} and a checkpoint per epoch in {}",
        args.out.display(),
        split_path.display(),
        hist_path.display(),
        files.dir.display()
    );
    Ok(problems.is_empty())
}

pub fn run_compute_report(args: &ComputeReportArgs) -> anyhow::Result<bool> {
    anyhow::ensure!(args.iterations > 0 && args.batch > 0, "--iterations and --batch must be ≥ 1");
    let device = planner::s2planner::resolve_device(args.device.as_deref().unwrap_or("cpu"))?;
    let (_, rss_start) = memory_kib();
    let model = match &args.checkpoint {
        Some(c) => S2Planner::load_on(c, device)?,
        None => {
            tch::manual_seed(0);
            S2Planner::new_on(resolve_config(&args.config)?, device)?
        }
    };
    let (_, rss_loaded) = memory_kib();
    let cfg = model.config().clone();
    let scenes = report_scenes(&args.paths)?;
    let warm = (args.iterations / 10).max(1);
    let (mut prep, mut fwd, mut total) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..warm + args.iterations {
        let s = &scenes[k % scenes.len()];
        let t0 = Instant::now();
        let input = model_input(&PlannerInput::agent_view(s), &cfg).map_err(|e| anyhow::anyhow!("{}: {e}", s.token))?;
        let t1 = Instant::now();
        let rows = model.plan(&batch_of(&[&input]));
        let t2 = Instant::now();
        anyhow::ensure!(rows.len() == 1, "one trajectory per scene");
        if k >= warm {
            prep.push((t1 - t0).as_secs_f64());
            fwd.push((t2 - t1).as_secs_f64());
            total.push((t2 - t0).as_secs_f64());
        }
    }
    let stats = |v: &mut Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        format!(
            "mean {:.1} ms, p50 {:.1} ms, p90 {:.1} ms",
            mean * 1e3,
            percentile(v, 0.5) * 1e3,
            percentile(v, 0.9) * 1e3
        )
    };
    let (h, w) = (cfg.image.height_px as usize, cfg.image.width_px as usize);
    let b = &cfg.backbone;
    let variant = cfg.variant();
    use planner::s2planner::config::{AdapterKind, BackboneKind};
    let (f_vit, dims) = match variant.backbone {
        BackboneKind::Dinov3Vit => (planner::s2planner::vit::flops(b, h, 3 * w), Some([b.embed_dim; 3])),
        BackboneKind::Resnet34 => {
            (planner::s2planner::resnet::flops(h, 3 * w), Some(planner::s2planner::resnet::LEVEL_CHANNELS))
        }
        BackboneKind::None => (0, None),
    };
    let d = cfg.decoder.d_model;
    let f_sta = match (dims, variant.adapter) {
        (None, _) => 0,
        (Some(dims), AdapterKind::Sta) => planner::s2planner::sta::flops(dims, cfg.adapter.conv_inplane, d, h, 3 * w),
        (Some(dims), AdapterKind::Projection) => planner::s2planner::neck::flops(dims, d, h, 3 * w),
    };
    let px: Vec<u64> = if dims.is_some() {
        [8usize, 16, 32].iter().map(|s| (h / s * (3 * w / s)) as u64).collect()
    } else {
        Vec::new()
    };
    let f_dec = planner::s2planner::decoder::flops(&cfg.decoder, &px, variant.cross_attention);
    let g = |f: u64| format!("{:.2}", f as f64 / 1e9);
    let mut rows: Vec<(String, String)> = vec![
        ("planner".into(), format!("s2planner, configuration `{}`", cfg.name)),
        (
            "weights".into(),
            args.checkpoint
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or_else(|| "random init (compute cost only)".into()),
        ),
        ("input".into(), format!("3 cameras × {w} × {h} px, stitched {} × {h}", 3 * w)),
        (
            "backbone".into(),
            match variant.backbone {
                BackboneKind::Dinov3Vit => format!(
                    "DINOv3 ViT D={} depth={} heads={} taps {:?}; {} tokens",
                    b.embed_dim,
                    b.depth,
                    b.heads,
                    b.taps,
                    (h / 16) * (3 * w / 16) + 1 + b.registers
                ),
                BackboneKind::Resnet34 => "ResNet-34 (stages 2–4)".into(),
                BackboneKind::None => "none (ego-state-only control)".into(),
            },
        ),
        ("variant".into(), format!("{:?}", variant)),
        (
            "decoder".into(),
            format!(
                "M={} L={} D={} K={} heads={} pillars {:?} TSA points {} SCA points {}",
                cfg.decoder.modes,
                cfg.decoder.waypoints,
                cfg.decoder.d_model,
                cfg.decoder.blocks,
                cfg.decoder.heads,
                cfg.decoder.pillar_heights_m,
                cfg.decoder.tsa_points,
                cfg.decoder.sca_points
            ),
        ),
        (
            "CPU".into(),
            format!(
                "{} ({} logical CPUs visible)",
                cpu_name(),
                std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
            ),
        ),
        ("libtorch threads".into(), tch::get_num_threads().to_string()),
    ];
    let parts = model.parameters_by_part();
    rows.push((
        "parameters (trainable)".into(),
        format!(
            "{} ({})",
            model.num_parameters(),
            parts.iter().map(|(k, n)| format!("{k} {n}")).collect::<Vec<_>>().join(", ")
        ),
    ));
    rows.push((
        "GFLOPs per scene (2 × multiply-adds, analytic)".into(),
        format!("{} (backbone {}, adapter {}, decoder {})", g(f_vit + f_sta + f_dec), g(f_vit), g(f_sta), g(f_dec)),
    ));
    rows.push((
        format!("batch-1 latency, end to end ({} scenes cycled, {} calls)", scenes.len(), total.len()),
        stats(&mut total),
    ));
    rows.push(("of which: views (render or resize) + features".into(), stats(&mut prep)));
    rows.push(("of which: forward (model, no autograd)".into(), stats(&mut fwd)));
    let (hwm, rss_end) = memory_kib();
    let mib = |k: Option<u64>| k.map(|k| format!("{:.1} MiB", k as f64 / 1024.0)).unwrap_or_else(|| "n/a".into());
    rows.push(("peak memory (VmHWM of the whole process)".into(), mib(hwm)));
    rows.push((
        "resident memory: at start / after building the model / at the end (VmRSS)".into(),
        format!("{} / {} / {}", mib(rss_start), mib(rss_loaded), mib(rss_end)),
    ));
    let mut text = String::from("| quantity | value |\n|---|---|\n");
    for (k, v) in &rows {
        text.push_str(&format!("| {k} | {v} |\n"));
    }
    std::io::stdout().write_all(text.as_bytes()).context("writing to stdout")?;
    if let Some(path) = &args.out {
        crate::report::write_atomic(path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(true)
}

/// `N optimiser steps: step time median …, mean …; … scenes/s (… camera images/s)`, the first step left out of
/// the figures when there are more (it pays for allocator and kernel warm-up). `None` without steps.
fn step_summary(step_times_s: &[f64], batch_size: usize, train_scenes: usize) -> Option<String> {
    let timed = if step_times_s.len() > 1 { &step_times_s[1..] } else { step_times_s };
    if timed.is_empty() {
        return None;
    }
    let mut sorted = timed.to_vec();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let median = sorted[sorted.len() / 2];
    let mean = timed.iter().sum::<f64>() / timed.len() as f64;
    // Full batches only in the rate: the last one of an epoch may be short.
    let per_step = batch_size.min(train_scenes.max(1)) as f64;
    let scenes_per_s = per_step / median;
    Some(format!(
        "{} optimiser steps of {} scenes: step time median {:.1} ms, mean {:.1} ms{}; {:.2} scenes/s ({:.2} camera \
         images/s, 3 per scene)",
        step_times_s.len(),
        per_step,
        median * 1e3,
        mean * 1e3,
        if timed.len() < step_times_s.len() { " (first step left out)" } else { "" },
        scenes_per_s,
        3.0 * scenes_per_s
    ))
}

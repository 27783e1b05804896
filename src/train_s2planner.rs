//! `s2sim train --planner s2planner` and `s2sim compute-report --planner s2planner` (feature `torch`).

#![cfg(feature = "torch")]

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use planner::ego_mlp::tch;
use planner::ego_mlp::{self, Sample};
use planner::s2planner::input::{batch_of, scene_input};
use planner::s2planner::train::{train, TrainOptions, TrainScene};
use planner::s2planner::{S2Planner, S2PlannerConfig};
use planner::PlannerInput;
use rayon::prelude::*;

use crate::inputs::{collect, load_all, Input};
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

pub fn run_train(args: &TrainArgs) -> anyhow::Result<bool> {
    // An unavailable device fails here, before any scene is read.
    let device = planner::s2planner::resolve_device(&args.device)?;
    let cfg = resolve_config(&args.config)?;
    let inputs = collect(&args.scenes);
    let mut problems = Vec::new();
    let mut skipped = Vec::new();
    let mut data: Vec<TrainScene> = Vec::new();
    let loaded: Vec<Result<Vec<sim::Scenario>, String>> = inputs
        .par_iter()
        .map(|i| match i {
            Input::File(p) => load_all(p).map_err(|e| e.to_string()),
            Input::Problem { path, error } => Err(format!("{}: {error}", path.display())),
        })
        .collect();
    let mut scenes = Vec::new();
    for r in loaded {
        match r {
            Ok(v) => scenes.extend(v),
            Err(e) => problems.push(e),
        }
    }
    let bar = crate::progress::Progress::new(scenes.len(), "preparing views", "scenes")?;
    let prepared: Vec<Result<TrainScene, String>> = scenes
        .par_iter()
        .map(|s| {
            let sample: Sample = ego_mlp::sample_from(s).map_err(|e| e.to_string())?;
            let input =
                scene_input(&PlannerInput::agent_view(s), &cfg.image).map_err(|e| format!("{}: {e}", s.token))?;
            bar.inc();
            Ok(TrainScene { sample, input })
        })
        .collect();
    bar.finish();
    for p in prepared {
        match p {
            Ok(t) => data.push(t),
            Err(e) => skipped.push(e),
        }
    }
    report_left_out(&problems, &skipped);
    anyhow::ensure!(!data.is_empty(), "no scene with an `expert` candidate (8 poses at 0.5 s) in the given paths");
    data.sort_by(|a, b| a.sample.token.cmp(&b.sample.token));
    let samples: Vec<Sample> = data.iter().map(|d| d.sample.clone()).collect();
    let split = ego_mlp::split_by_log(&samples, args.seed, args.val_fraction)?;
    let rendered = data.iter().filter(|d| d.input.rendered).count();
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
    let opts = TrainOptions {
        epochs: args.epochs.unwrap_or(cfg.training.epochs),
        seed: args.seed,
        batch_size: args.batch_size.unwrap_or(cfg.training.batch_size),
        learning_rate: args.lr.unwrap_or(cfg.training.learning_rate),
        weight_decay: args.weight_decay.unwrap_or(cfg.training.weight_decay),
        grad_clip_norm: cfg.training.grad_clip_norm,
        final_learning_rate: cfg.training.final_learning_rate,
        decay_power: cfg.training.decay_power,
    };
    let bar = crate::progress::Progress::new(opts.epochs, "training", "epochs")?;
    let mut history = String::from("epoch,train_loss,val_loss,val_pred_l1,best\n");
    let started = Instant::now();
    train(&mut model, &data, &split, &opts, &mut |e| {
        history
            .push_str(&format!("{},{:.6},{:.6},{:.6},{}\n", e.epoch, e.train_loss, e.val_loss, e.val_pred_l1, e.best));
        bar.set_message(format!(
            "train {:.3} · val {:.3} · val planned L1 {:.3}",
            e.train_loss, e.val_loss, e.val_pred_l1
        ));
        bar.inc();
    })?;
    bar.finish();
    let elapsed = started.elapsed().as_secs_f64();
    create_out_dir(&args.out)?;
    model.save(&args.out)?;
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
    eprintln!("train: wrote {}, {}, {}", args.out.display(), split_path.display(), hist_path.display());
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
        let input =
            scene_input(&PlannerInput::agent_view(s), &cfg.image).map_err(|e| anyhow::anyhow!("{}: {e}", s.token))?;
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
    let f_vit = planner::s2planner::vit::flops(b, h, 3 * w);
    let f_sta = planner::s2planner::sta::flops(b.embed_dim, cfg.adapter.conv_inplane, cfg.decoder.d_model, h, 3 * w);
    let px: Vec<u64> = [8usize, 16, 32].iter().map(|s| (h / s * (3 * w / s)) as u64).collect();
    let f_dec = planner::s2planner::decoder::flops(&cfg.decoder, &px);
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
            format!(
                "DINOv3 ViT D={} depth={} heads={} taps {:?}; {} tokens",
                b.embed_dim,
                b.depth,
                b.heads,
                b.taps,
                (h / 16) * (3 * w / 16) + 1 + b.registers
            ),
        ),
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

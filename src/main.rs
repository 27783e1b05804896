//! The `s2sim` command line.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use s2sim::bench::{run_bench, BenchOptions};
use s2sim::inputs::collect;
use s2sim::report::{render, write_atomic, Format, Summary};
use s2sim::reference_cache::ReferenceCache;
use s2sim::run::{prepare_inputs, score_inputs_observed};

/// Simulation-in-the-loop evaluation of driving planners with NAVSIM v1.1's PDM score.
#[derive(Parser)]
#[command(name = "s2sim", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Score scenario files and folders (recursively): one row per scenario and candidate, then a summary.
    ///
    /// Exit status: 0 when every row is valid, 1 when some row is invalid (a file that fails to parse or validate,
    /// a scene that cannot be scored), 2 when the run itself fails (bad arguments, output not writable).
    Score {
        /// Scenario files (`*.json`) or folders to search recursively.
        #[arg(required = true)]
        paths: Vec<PathBuf>,
        /// Write the result here (atomically) instead of to stdout.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Output format.
        #[arg(long, value_enum, default_value_t = Format::Csv)]
        format: Format,
        /// Worker threads (0 = one per core). The output does not depend on it.
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Reuse EP references (PDM-Closed) stored in this folder, and store the ones computed (see `prepare`).
        #[arg(long)]
        cache: Option<PathBuf>,
        #[command(flatten)]
        rerun: s2sim::viewer::RerunArgs,
        #[command(flatten)]
        source: s2sim::plan::SourceArgs,
    },
    /// Run a planner on scenario files and folders and write its trajectories as a submission file
    /// (`s2sim-submission/1`, docs/submission.md), to be scored later with `score --submission FILE`.
    ///
    /// Exit status: 0 when every scene was planned, 1 when some were not (reported on stderr and recorded in the
    /// file's `failures`), 2 on a run error (unknown planner, output not writable).
    Plan(s2sim::plan::PlanArgs),
    /// Write a Rerun recording (`.rrd`) of scenes: map, agents, each candidate's rollout, the reference, the
    /// failing moments and the metrics (needs a build with `--features viewer`; open with `rerun FILE.rrd`).
    ///
    /// Exit status: 0 when every row is valid, 1 when some row is invalid, 2 on a run error.
    View(s2sim::viewer::ViewArgs),
    /// Compute each scene's EP reference (PDM-Closed) once and store it in a cache folder for later `score --cache`.
    ///
    /// One JSON file per scene, keyed by a hash of the s2sim version and the scene without its candidates, so
    /// editing candidates keeps an entry valid and anything else invalidates it. Exit status as for `score`.
    Prepare {
        /// Scenario files or folders.
        #[arg(required = true)]
        paths: Vec<PathBuf>,
        /// The cache folder (created if missing).
        #[arg(long)]
        cache: PathBuf,
        /// Worker threads (0 = one per core).
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
    /// Convert recorded logs (Argoverse 2, CommonRoad) into scenes, and scenario files to and from MCAP.
    ///
    /// Exit status: 0 when every source converted, 1 when some source failed (each reported), 2 on a run error.
    #[command(subcommand)]
    Convert(s2sim::convert::ConvertCommand),
    /// Run a planner closed loop in reactive traffic (highway-env: highway, merge, roundabout, intersection),
    /// tracked by s2sim's LQR + bicycle model and scored by s2sim's scorer; one row per episode plus a summary
    /// (needs a build with `--features reactive` and `bash scripts/setup.sh`).
    ///
    /// Exit status: 0 when every episode ran, 1 when some ended in an error row, 2 on a run error.
    Stress(s2sim::stress::StressArgs),
    /// Train a learned planner (`ego-mlp`, or `s2planner` with `--planner s2planner`) on scenes with an `expert`
    /// candidate (needs `--features torch`): log-disjoint train/validation split by `log_id`, the epoch with the
    /// lowest validation loss kept.
    ///
    /// Exit status: 0 on success, 1 when some input could not be read (training used the rest), 2 on a run error.
    Train(s2sim::train::TrainArgs),
    /// A planner's compute cost on this CPU: parameters, FLOPs (s2planner), batch-1 latency and throughput,
    /// batched throughput, peak memory (needs `--features torch`).
    ComputeReport(s2sim::train::ComputeReportArgs),
    /// Compare two scoring runs scene by scene (paired): per metric the two means, the mean difference with a
    /// seeded bootstrap 95 % interval, and how many scenes got better, worse or tied; `--split` keeps one side of
    /// a training split (e.g. the held-out logs).
    ///
    /// Exit status: 0 on success, 2 on a run error.
    Compare(s2sim::compare::CompareArgs),
    /// Render the three front camera views of scenes (what `s2planner` sees when a scene has no images) as one
    /// stitched PNG per scene: road surface, lane boundaries and object boxes from the scene itself, a stand-in
    /// for real images.
    ///
    /// Exit status: 0 when every input was read, 1 when some could not be, 2 on a run error.
    Render(s2sim::render::RenderArgs),
    /// Measure preparation and scoring cost per scene and per trajectory on scenario files (single thread).
    Bench {
        /// Scenario files or folders.
        #[arg(required = true)]
        paths: Vec<PathBuf>,
        /// Repetitions of the whole set.
        #[arg(long, default_value_t = 20)]
        iterations: usize,
        /// Write the report (Markdown) here as well as to stdout.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

fn progress_bar(len: usize, what: &str) -> anyhow::Result<ProgressBar> {
    let bar = ProgressBar::new(len as u64);
    bar.set_style(
        ProgressStyle::with_template(&format!("{{spinner}} {what} [{{bar:40}}] {{pos}}/{{len}} files ({{per_sec}}, eta {{eta}})"))
            .context("progress bar template")?
            .progress_chars("=> "),
    );
    Ok(bar)
}

fn open_cache(dir: &Option<PathBuf>) -> anyhow::Result<Option<ReferenceCache>> {
    dir.as_ref()
        .map(|d| ReferenceCache::open(d).with_context(|| format!("opening the reference cache {}", d.display())))
        .transpose()
}

fn score(
    paths: Vec<PathBuf>,
    out: Option<PathBuf>,
    format: Format,
    threads: usize,
    cache: Option<PathBuf>,
    rerun: s2sim::viewer::RerunArgs,
    source: s2sim::plan::SourceArgs,
) -> anyhow::Result<bool> {
    let source = source.open()?;
    let recorder = rerun.open()?;
    let observe = recorder.as_ref().map(|r| r.as_observer());
    let observer = observe.as_ref().map(|f| f as s2sim::evaluate::SceneObserver);
    let inputs = collect(&paths);
    let cache = open_cache(&cache)?;
    let bar = progress_bar(inputs.len(), "scoring")?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().context("building the thread pool")?;
    let rows = pool.install(|| match source.is_files() {
        true => score_inputs_observed(&inputs, cache.as_ref(), &|| bar.inc(1), observer),
        false => s2sim::plan::score_inputs_from(&inputs, source.as_source(), cache.as_ref(), &|| bar.inc(1), observer),
    });
    source.warn_extra(&rows);
    bar.finish_and_clear();
    drop(observe); // ends the recorder's borrow
    if let Some(r) = recorder {
        rerun.finish(r)?;
    }
    let text = render(&rows, format);
    match &out {
        Some(path) => write_atomic(path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))?,
        None => std::io::stdout().write_all(text.as_bytes()).context("writing to stdout")?,
    }
    let s = Summary::of(&rows);
    let mean = s.score.map(|v| format!("{v:.4}")).unwrap_or_else(|| "n/a".into());
    eprintln!("{} rows: {} valid, {} invalid; mean PDMS over valid rows {mean}", s.rows, s.valid, s.invalid);
    Ok(s.invalid == 0)
}

fn prepare_cmd(paths: Vec<PathBuf>, cache: PathBuf, threads: usize) -> anyhow::Result<bool> {
    let inputs = collect(&paths);
    let cache = open_cache(&Some(cache))?.context("cache folder")?;
    let bar = progress_bar(inputs.len(), "preparing")?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().context("building the thread pool")?;
    let lines = pool.install(|| prepare_inputs(&inputs, &cache, &|| bar.inc(1)));
    bar.finish_and_clear();
    let mut ok = true;
    let mut out = String::from("token,key,reference_weighted_progress_m,error\n");
    for (token, result) in &lines {
        match result {
            Ok(entry) => out.push_str(&format!("{token},{},{},\n", entry.key, entry.weighted_progress_m)),
            Err(e) => {
                ok = false;
                out.push_str(&format!("{token},,,\"{}\"\n", e.replace('"', "\"\"")));
            }
        }
    }
    std::io::stdout().write_all(out.as_bytes()).context("writing to stdout")?;
    Ok(ok)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Score { paths, out, format, threads, cache, rerun, source } => {
            score(paths, out, format, threads, cache, rerun, source)
        }
        Command::Plan(args) => s2sim::plan::run_plan(&args),
        Command::View(args) => s2sim::viewer::run_view(&args),
        Command::Prepare { paths, cache, threads } => prepare_cmd(paths, cache, threads),
        Command::Convert(cmd) => s2sim::convert::run_convert(cmd),
        Command::Train(args) => s2sim::train::run_train(&args),
        Command::ComputeReport(args) => s2sim::train::run_compute_report(&args),
        Command::Stress(args) => s2sim::stress::run_stress(&args),
        Command::Render(args) => s2sim::render::run_render(&args),
        Command::Compare(args) => s2sim::compare::run_compare(&args),
        Command::Bench { paths, iterations, out } => run_bench(&BenchOptions { paths, iterations }).and_then(|report| {
            print!("{report}");
            if let Some(path) = out {
                write_atomic(&path, report.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
            }
            Ok(true)
        }),
    };
    match result {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

//! The `s2sim` command line.

/// mimalloc for the whole process (Cargo.toml says why); numbers do not depend on the allocator.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use s2sim::progress::Progress;

use s2sim::bench::{run_bench, BenchOptions};
use s2sim::inputs::collect;
use s2sim::reference_cache::ReferenceCache;
use s2sim::report::{csv_field, render, write_atomic, Format, Summary};
use s2sim::run::{prepare_inputs, score_inputs_observed};

/// Simulation-in-the-loop evaluation of driving planners with NAVSIM v1.1's PDM score.
#[derive(Parser)]
#[command(name = "s2sim", version, about, long_about = None, after_help = examples::TOP)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Largest input file read, in MiB (scene, MCAP, CommonRoad, AV2 and cache files; default 256, also
    /// S2SIM_MAX_FILE_MB): a bigger file is an error row, not an unbounded read.
    #[arg(long, global = true, value_name = "MB")]
    max_file_mb: Option<u64>,
    /// Follow symbolic links inside folders (each folder is searched once, so link loops end); by default links
    /// inside folders are reported and not followed.
    #[arg(long, global = true)]
    follow_symlinks: bool,
}

#[derive(Subcommand)]
enum Command {
    /// Score scenario files and folders (recursively): one row per scenario and candidate, then a summary.
    ///
    /// Exit status: 0 when every row is valid, 1 when some row is invalid (a file that fails to parse or validate,
    /// a scene that cannot be scored), 2 when the run itself fails (bad arguments, a path that does not exist,
    /// output not writable).
    #[command(after_help = examples::SCORE)]
    Score {
        /// Scenario files (`*.json`) or folders to search recursively.
        #[arg(required_unless_present = "navsim_cache")]
        paths: Vec<PathBuf>,
        /// Score a NAVSIM metric cache folder (`run_metric_caching.py`'s output: `<log>/<type>/<token>/metric_cache.pkl`
        /// and `metadata/*.csv`) against `--submission` (navsim's `submission.pkl`, or s2sim's JSON), as navsim's
        /// `run_pdm_score_from_submission.py` does; tokens in the metadata's order.
        #[arg(long, value_name = "DIR", requires = "submission", conflicts_with_all = ["paths", "cache", "planner"])]
        navsim_cache: Option<PathBuf>,
        /// Score these N proposals on every scene instead of its candidates (a `.npy` (N, 8, 3) array in the ego
        /// frame, or JSON): every sub-metric per scene × proposal, streamed to `--out F.npz` (arrays `nc`, `dac`,
        /// `ddc`, `ep`, `ttc`, `comfort`, `pdms`, `raw_progress_m` of shape (scenes, N), `tokens`, `valid`,
        /// `errors`) or `--out F.csv`; a scene's proposals are scored on all threads.
        #[arg(long, value_name = "FILE", requires = "out", conflicts_with_all = ["planner", "submission", "navsim_cache"])]
        vocabulary: Option<PathBuf>,
        /// Write the result here (atomically) instead of to stdout.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Output format.
        #[arg(long, value_enum, default_value_t = Format::Csv)]
        format: Format,
        /// Worker threads (0 = one per core). The output does not depend on it.
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Reuse EP references (PDM-Closed) and parsed scene files stored in this folder, and store the ones
        /// computed (see `prepare`).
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
    #[command(after_help = examples::PLAN)]
    Plan(s2sim::plan::PlanArgs),
    /// Write a Rerun recording (`.rrd`) of scenes: map, agents, each candidate's rollout, the reference, the
    /// failing moments and the metrics (needs a build with `--features viewer`; open with `rerun FILE.rrd`, which
    /// `bash scripts/setup.sh` installs as .venv/bin/rerun).
    ///
    /// Exit status: 0 when every row is valid, 1 when some row is invalid, 2 on a run error.
    #[command(after_help = examples::VIEW)]
    View(s2sim::viewer::ViewArgs),
    /// Compute each scene's EP reference (PDM-Closed) once and store it in a cache folder for later `score --cache`,
    /// with each scene file in binary so that later runs skip parsing it.
    ///
    /// References: one JSON file per scene, keyed by a hash of the s2sim version and the scene without its
    /// candidates, so editing candidates keeps an entry valid and anything else invalidates it. Scene files:
    /// `scenes/<hash of the file's bytes>.msgpack`, so any change to a file reads it afresh. Prints a summary
    /// (and every scene that failed) on stderr. Exit status as for `score`.
    #[command(after_help = examples::PREPARE)]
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
        /// Also print one CSV line per scene on stdout: `token,key,reference_weighted_progress_m,error`.
        #[arg(long)]
        print_keys: bool,
    },
    /// Convert recorded logs (Argoverse 2, CommonRoad) into scenes, and scenario files to and from MCAP.
    ///
    /// Exit status: 0 when every source converted, 1 when some source failed (each reported), 2 on a run error.
    #[command(subcommand, after_help = examples::CONVERT)]
    Convert(s2sim::convert::ConvertCommand),
    /// Run a planner closed loop in reactive traffic (highway-env: highway, merge, roundabout, intersection),
    /// tracked by s2sim's LQR + bicycle model and scored by s2sim's scorer; one row per episode plus a summary
    /// (needs a build with `--features reactive` and `bash scripts/setup.sh`).
    ///
    /// Exit status: 0 when every episode ran, 1 when some ended in an error row, 2 on a run error.
    #[command(after_help = examples::STRESS)]
    Stress(s2sim::stress::StressArgs),
    /// Train a learned planner (`ego-mlp`, or `s2planner` with `--planner s2planner`) on scenes with an `expert`
    /// candidate (needs `--features torch`): log-disjoint train/validation split by `log_id`, the epoch with the
    /// lowest validation loss kept.
    ///
    /// Exit status: 0 on success, 1 when some input could not be read (training used the rest), 2 on a run error.
    #[command(after_help = examples::TRAIN)]
    Train(s2sim::train::TrainArgs),
    /// A planner's compute cost on this CPU: parameters, FLOPs (s2planner), batch-1 latency and throughput,
    /// batched throughput, peak memory (needs `--features torch`).
    #[command(after_help = examples::COMPUTE_REPORT)]
    ComputeReport(s2sim::train::ComputeReportArgs),
    /// Split scenes three ways (train / validation / test), disjoint by place: a CommonRoad map section or an
    /// Argoverse 2 log stays on one side; for `s2sim train --split` and `s2sim compare --split F --side test`.
    ///
    /// Exit status: 0 on success, 1 when some input could not be read (the split covers the rest), 2 on a run error.
    #[command(after_help = examples::SPLIT)]
    Split(s2sim::split_cmd::SplitArgs),
    /// Compare two scoring runs scene by scene (paired): per metric the two means, the mean difference with a
    /// seeded bootstrap 95 % interval, and how many scenes got better, worse or tied; `--split` keeps one side of
    /// a training split (e.g. the held-out logs).
    ///
    /// Exit status: 0 on success, 2 on a run error.
    #[command(after_help = examples::COMPARE)]
    Compare(s2sim::compare::CompareArgs),
    /// Render the three front camera views of scenes (what `s2planner` sees when a scene has no images) as one
    /// stitched PNG per scene: road surface, lane boundaries and object boxes from the scene itself, a stand-in
    /// for real images.
    ///
    /// Exit status: 0 when every input was read, 1 when some could not be, 2 on a run error.
    #[command(after_help = examples::RENDER)]
    Render(s2sim::render::RenderArgs),
    /// Turn scoring runs (CSVs of `score`, navsim's result CSV, `stress --out`) into one self-contained HTML page:
    /// summary tables, PDMS histograms, failure rates, EP quantiles, worst scenes with their Rerun commands, and
    /// for two runs the paired comparison and a scatter of scene PDMS.
    ///
    /// Exit status: 0 on success, 2 on a run error (a CSV s2sim does not read, an empty run).
    #[command(after_help = examples::REPORT)]
    Report(s2sim::html_report::ReportArgs),
    /// Measure preparation and scoring cost per scene and per trajectory on scenario files (single thread).
    #[command(after_help = examples::BENCH)]
    Bench {
        /// Scenario files or folders.
        #[arg(required_unless_present = "navsim_cache")]
        paths: Vec<PathBuf>,
        /// Time scoring a NAVSIM metric cache folder against `--submission` instead (read, lzma, unpickle, score).
        #[arg(long, value_name = "DIR", requires = "submission", conflicts_with = "paths")]
        navsim_cache: Option<PathBuf>,
        /// The submission (navsim's `submission.pkl` or s2sim's JSON) for `--navsim-cache`.
        #[arg(long, value_name = "FILE", requires = "navsim_cache")]
        submission: Option<PathBuf>,
        /// Repetitions of the whole set.
        #[arg(long, default_value_t = 20)]
        iterations: usize,
        /// Write the report (Markdown) here as well as to stdout.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// The examples every `--help` ends with (README commands; `D` a folder of scenes, `C` a cache folder).
mod examples {
    pub const TOP: &str = "\
Examples:
  s2sim score scenarios/scenes                       # score the shipped scenes (CSV on stdout)
  s2sim score D --planner pdm-closed --out rows.csv  # a built-in planner on every scene
  s2sim convert av2 LOG_DIR --out D                  # real logs -> scenes
  s2sim <COMMAND> --help                             # each command's options and examples";
    pub const SCORE: &str = "\
Examples:
  s2sim score scenarios/scenes
  s2sim score scenarios/scenes --format json --out rows.json
  s2sim score D --planner constant-velocity --cache C
  s2sim score D --planner ego-mlp --checkpoint m.safetensors       # build with --features torch
  s2sim score D --planner s2planner --checkpoint s2p.safetensors   # build with --features torch
  s2sim score D --submission my_planner.json
  s2sim score --navsim-cache exp/metric_cache --submission submission.pkl --format navsim-csv
  s2sim score D --vocabulary vocab_8192.npy --out targets.npz --cache C       # per scene x proposal
  s2sim score D --rerun failed.rrd                                 # build with --features viewer";
    pub const PLAN: &str = "\
Examples:
  s2sim plan scenarios/scenes --planner constant-velocity --out cv.json
  s2sim plan D --planner pdm-closed --navsim-submission submission.pkl   # navsim's pickle format
  s2sim score scenarios/scenes --submission cv.json";
    pub const VIEW: &str = "\
Examples:
  s2sim view scenarios/scenes/highway_cut_in.json --out cut_in.rrd
  s2sim view D --planner pdm-closed --out d.rrd --focus-time 2.4
  .venv/bin/rerun cut_in.rrd                                       # open it (bash scripts/setup.sh installs it)";
    pub const PREPARE: &str = "\
Examples:
  s2sim prepare D --cache C
  s2sim prepare D --cache C --print-keys > keys.csv
  s2sim score D --planner pdm-closed --cache C";
    pub const CONVERT: &str = "\
Examples:
  s2sim convert av2 ../shared/data/av2/*/ --out D/av2
  s2sim convert commonroad ../shared/data/commonroad/*.xml --out D/commonroad
  s2sim convert av2 LOG_DIR --mcap log.mcap
  s2sim convert json scenarios/scenes --mcap scenes.mcap
  s2sim convert mcap scenes.mcap --out unpacked/
  s2sim convert navsim-cache exp/metric_cache --out D/navsim --submission submission.pkl
  s2sim convert openscene navsim_logs/mini --sensor-blobs sensor_blobs/mini --out D/openscene";
    pub const CONVERT_AV2: &str = "\
Examples:
  s2sim convert av2 ../shared/data/av2/*/ --out D/av2
  s2sim convert av2 LOG_DIR --mcap log.mcap --stride-s 0.5 --agents-10hz";
    pub const CONVERT_COMMONROAD: &str = "\
Examples:
  s2sim convert commonroad ../shared/data/commonroad/*.xml --out D/commonroad
  s2sim convert commonroad FILE.xml --out D --keep-off-map-egos";
    pub const CONVERT_JSON: &str = "\
Examples:
  s2sim convert json scenarios/scenes --mcap scenes.mcap
  s2sim convert json D --out packed/ --format mcap";
    pub const CONVERT_MCAP: &str = "\
Examples:
  s2sim convert mcap scenes.mcap --out unpacked/";
    pub const CONVERT_NAVSIM_CACHE: &str = "\
Examples:
  s2sim convert navsim-cache exp/metric_cache --out D/navsim
  s2sim convert navsim-cache exp/metric_cache --out D/navsim --submission submission.pkl";
    pub const CONVERT_OPENSCENE: &str = "\
Examples:
  s2sim convert openscene navsim_logs/trainval --sensor-blobs sensor_blobs/trainval --out D/openscene
  s2sim convert openscene LOG.pkl --sensor-blobs sensor_blobs/mini --out D --frame-interval 14
  s2sim train --planner s2planner --scenes D/openscene --out s2p.safetensors --stream";
    pub const STRESS: &str = "\
Examples (build with --features reactive, after bash scripts/setup.sh):
  s2sim stress --env highway --planner pdm-closed --episodes 10 --seed 0 --density 0.5 1 2
  s2sim stress --env merge roundabout --aggressiveness 0 1 --out episodes.csv";
    pub const TRAIN: &str = "\
Examples (build with --features torch, after bash scripts/setup.sh && source scripts/env.sh):
  s2sim train --scenes D --out m.safetensors --seed 0
  s2sim train --planner s2planner --config tiny --scenes D --out s2p.safetensors --seed 0
  s2sim score D --planner ego-mlp --checkpoint m.safetensors";
    pub const COMPUTE_REPORT: &str = "\
Examples (build with --features torch):
  s2sim compute-report D --planner ego-mlp --checkpoint m.safetensors
  s2sim compute-report --planner s2planner --config s16 --iterations 5";
    pub const COMPARE: &str = "\
Examples:
  s2sim score D --planner constant-velocity --out cv.csv
  s2sim score D --planner s2planner --checkpoint s2p.safetensors --out s2p.csv
  s2sim compare cv.csv s2p.csv --split s2p.split.json --side val
  s2sim compare cv.csv s2p.csv --split split.json --side test";
    pub const SPLIT: &str = "\
Examples:
  s2sim split D --out split.json --seed 0 --val-fraction 0.2 --test-fraction 0.2
  s2sim train --planner s2planner --scenes D --split split.json --out s2p.safetensors";
    pub const RENDER: &str = "\
Examples:
  s2sim render scenarios/scenes --out views/
  s2sim render D --out views/ --width 256 --height 144";
    pub const REPORT: &str = "\
Examples:
  s2sim score D --planner constant-velocity --out cv.csv
  s2sim score D --planner pdm-closed --out pdm.csv
  s2sim report cv.csv pdm.csv --names CV PDM-Closed --scenes D --out report.html
  s2sim report episodes.csv --out stress.html                    # s2sim stress --out episodes.csv";
    pub const BENCH: &str = "\
Examples:
  s2sim bench scenarios/scenes --iterations 20 --out bench.md
  s2sim bench --navsim-cache exp/metric_cache --submission submission.pkl --iterations 10";
}

/// The command line, with examples added to the help of the subcommands defined outside this file.
fn command() -> clap::Command {
    use clap::CommandFactory;
    Cli::command().mut_subcommand("convert", |c| {
        c.mut_subcommand("av2", |s| s.after_help(examples::CONVERT_AV2))
            .mut_subcommand("commonroad", |s| s.after_help(examples::CONVERT_COMMONROAD))
            .mut_subcommand("json", |s| s.after_help(examples::CONVERT_JSON))
            .mut_subcommand("mcap", |s| s.after_help(examples::CONVERT_MCAP))
            .mut_subcommand("navsim-cache", |s| s.after_help(examples::CONVERT_NAVSIM_CACHE))
            .mut_subcommand("openscene", |s| s.after_help(examples::CONVERT_OPENSCENE))
    })
}

/// Every path named on the command line must exist: a mistyped one is a run error (exit status 2) naming it, not
/// an invalid row. (A folder without scenario files is still an invalid row: the path itself is right.)
fn require_existing(paths: &[PathBuf]) -> anyhow::Result<()> {
    let missing: Vec<String> = paths.iter().filter(|p| !p.exists()).map(|p| p.display().to_string()).collect();
    match missing.len() {
        0 => Ok(()),
        1 => anyhow::bail!("{}: no such file or folder", missing[0]),
        _ => anyhow::bail!("no such files or folders: {}", missing.join(", ")),
    }
}

/// How many invalid rows' reasons `score --out` also prints on stderr.
const SHOWN_INVALID: usize = 5;

/// The first [`SHOWN_INVALID`] invalid rows' reasons, one line each, then how many more there are.
fn invalid_lines(rows: &[s2sim::evaluate::Row], out: &std::path::Path) -> Vec<String> {
    let invalid: Vec<_> = rows.iter().filter_map(|r| r.result.as_ref().err().map(|e| (r, e))).collect();
    let mut lines: Vec<String> = invalid
        .iter()
        .take(SHOWN_INVALID)
        .map(|(r, e)| format!("invalid: {} / {}: {e}", r.token, r.candidate))
        .collect();
    if invalid.len() > SHOWN_INVALID {
        lines.push(format!("… and {} more invalid rows in {}", invalid.len() - SHOWN_INVALID, out.display()));
    }
    lines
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
    require_existing(&paths)?;
    let source = source.open()?;
    let recorder = rerun.open()?;
    let observe = recorder.as_ref().map(|r| r.as_observer());
    let observer = observe.as_ref().map(|f| f as s2sim::evaluate::SceneObserver);
    if let Some(path) = &out {
        // Before the batch, not after it: an unwritable --out is a run error at once.
        s2sim::report::check_writable(path).with_context(|| format!("--out {}", path.display()))?;
    }
    let pool = s2sim::run::thread_pool(threads)?;
    let inputs = collect(&paths);
    let cache = open_cache(&cache)?;
    let bar = Progress::new(inputs.len(), "scoring", "files")?;
    let rows = pool.install(|| match source.is_files() {
        true => score_inputs_observed(&inputs, cache.as_ref(), &|| bar.inc(), observer),
        false => s2sim::plan::score_inputs_from(&inputs, source.as_source(), cache.as_ref(), &|| bar.inc(), observer),
    });
    source.warn_extra(&rows);
    bar.finish();
    drop(observe); // ends the recorder's borrow
    if let Some(r) = recorder {
        rerun.finish(r)?;
    }
    let text = render(&rows, format);
    match &out {
        Some(path) => write_atomic(path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))?,
        None => s2sim::report::write_stdout(text.as_bytes()).context("writing to stdout")?,
    }
    if let Some(path) = &out {
        // The rows went to a file: show why the first invalid ones are invalid here too.
        for line in invalid_lines(&rows, path) {
            s2sim::report::note(&line);
        }
    }
    let s = Summary::of(&rows);
    let mean = s.score.map(|v| format!("{v:.4}")).unwrap_or_else(|| "n/a".into());
    s2sim::report::note(&format!(
        "{} rows: {} valid, {} invalid; mean PDMS over valid rows {mean}",
        s.rows, s.valid, s.invalid
    ));
    Ok(s.invalid == 0)
}

/// `score PATH... --vocabulary FILE --out F.npz|F.csv`: every scene × proposal, streamed.
fn score_vocabulary(
    vocab: &std::path::Path,
    paths: Vec<PathBuf>,
    out: &std::path::Path,
    threads: usize,
    cache: Option<PathBuf>,
) -> anyhow::Result<bool> {
    let mut all = paths.clone();
    all.push(vocab.to_path_buf());
    require_existing(&all)?;
    let vocabulary = s2sim::vocabulary::read_vocabulary(vocab)?;
    sim::output::check_writable(out).with_context(|| format!("{}: cannot be written", out.display()))?;
    let inputs = collect(&paths);
    let cache = open_cache(&cache)?;
    let bar = Progress::new(inputs.len(), "scoring", "files")?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().context("building the thread pool")?;
    let n = vocabulary.proposals.len();
    let (invalid, scenes) = pool.install(|| -> anyhow::Result<(usize, usize)> {
        let counted = std::cell::Cell::new(0usize);
        let tick = || bar.inc();
        let iter = s2sim::vocabulary::score_inputs(&inputs, &vocabulary, cache.as_ref(), &tick).inspect(|s| {
            counted.set(counted.get() + 1);
            if let Err(e) = &s.result {
                eprintln!("invalid: {}: {e}", s.token);
            }
        });
        let invalid = s2sim::vocabulary::write_scores(out, n, iter)?;
        Ok((invalid, counted.get()))
    })?;
    bar.finish();
    eprintln!("{scenes} scenes × {n} proposals: {} scenes invalid; wrote {}", invalid, out.display());
    Ok(invalid == 0)
}

/// `score --navsim-cache DIR --submission FILE`: NAVSIM's metric caches scored against a submission.
fn score_navsim(
    dir: &std::path::Path,
    out: Option<PathBuf>,
    format: Format,
    threads: usize,
    source: &s2sim::plan::SourceArgs,
) -> anyhow::Result<bool> {
    let Some(sub_path) = &source.submission else { anyhow::bail!("--navsim-cache needs --submission FILE") };
    require_existing(&[dir.to_path_buf(), sub_path.clone()])?;
    let submission = s2sim::submission::Submission::load(sub_path).map_err(anyhow::Error::msg)?;
    let listing = scenarios::navsim::list_cache(dir).map_err(anyhow::Error::msg)?;
    let bar = Progress::new(listing.entries.len(), "scoring", "tokens")?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().context("building the thread pool")?;
    let (rows, warnings) =
        pool.install(|| s2sim::navsim_cache::score_navsim_cache(dir, &listing, &submission, &|| bar.inc()));
    bar.finish();
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    let text = render(&rows, format);
    match &out {
        Some(path) => write_atomic(path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))?,
        None => std::io::stdout().write_all(text.as_bytes()).context("writing to stdout")?,
    }
    if let Some(path) = &out {
        for line in invalid_lines(&rows, path) {
            eprintln!("{line}");
        }
    }
    let s = Summary::of(&rows);
    let mean = s.score.map(|v| format!("{v:.4}")).unwrap_or_else(|| "n/a".into());
    eprintln!("{} tokens: {} valid, {} invalid; mean PDMS over valid rows {mean}", s.rows, s.valid, s.invalid);
    Ok(s.invalid == 0)
}

fn prepare_cmd(paths: Vec<PathBuf>, cache_dir: PathBuf, threads: usize, print_keys: bool) -> anyhow::Result<bool> {
    require_existing(&paths)?;
    let pool = s2sim::run::thread_pool(threads)?;
    let inputs = collect(&paths);
    let cache = open_cache(&Some(cache_dir.clone()))?.context("cache folder")?;
    let bar = Progress::new(inputs.len(), "preparing", "files")?;
    let lines = pool.install(|| prepare_inputs(&inputs, &cache, &|| bar.inc()));
    bar.finish();
    let mut out = String::from("token,key,reference_weighted_progress_m,error\n");
    let mut failed = 0;
    for (token, result) in &lines {
        match result {
            Ok(entry) => out.push_str(&format!("{},{},{},\n", csv_field(token), entry.key, entry.weighted_progress_m)),
            Err(e) => {
                failed += 1;
                s2sim::report::note(&format!("error: {token}: {e}"));
                out.push_str(&format!("{},,,{}\n", csv_field(token), csv_field(&e.to_string())));
            }
        }
    }
    if print_keys {
        s2sim::report::write_stdout(out.as_bytes()).context("writing to stdout")?;
    }
    eprintln!(
        "prepare: {} scenes, {} references in {}, {failed} failed{}",
        lines.len(),
        lines.len() - failed,
        cache_dir.display(),
        if print_keys { "" } else { " (--print-keys lists each scene's cache key)" }
    );
    Ok(failed == 0)
}

fn main() -> ExitCode {
    s2sim::report::guard_std_fds();
    let cli = match command().try_get_matches().and_then(|m| <Cli as clap::FromArgMatches>::from_arg_matches(&m)) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    s2sim::report::quiet_broken_stderr();
    if let Some(mb) = cli.max_file_mb {
        sim::limits::set_max_file_mb(mb);
    }
    s2sim::inputs::set_follow_symlinks(cli.follow_symlinks);
    let result = match cli.command {
        Command::Score { navsim_cache: Some(dir), out, format, threads, source, .. } => {
            score_navsim(&dir, out, format, threads, &source)
        }
        Command::Score { vocabulary: Some(vocab), paths, out: Some(out), threads, cache, .. } => {
            score_vocabulary(&vocab, paths, &out, threads, cache)
        }
        Command::Score { paths, out, format, threads, cache, rerun, source, navsim_cache: None, .. } => {
            score(paths, out, format, threads, cache, rerun, source)
        }
        Command::Plan(args) => require_existing(&args.paths).and_then(|()| s2sim::plan_cmd::run_plan(&args)),
        Command::View(args) => require_existing(&args.paths).and_then(|()| s2sim::viewer::run_view(&args)),
        Command::Prepare { paths, cache, threads, print_keys } => prepare_cmd(paths, cache, threads, print_keys),
        Command::Convert(cmd) => s2sim::convert::run_convert(cmd),
        Command::Train(args) => require_existing(&args.scenes).and_then(|()| s2sim::train::run_train(&args)),
        Command::ComputeReport(args) => {
            require_existing(&args.paths).and_then(|()| s2sim::train::run_compute_report(&args))
        }
        Command::Stress(args) => s2sim::stress::run_stress(&args),
        Command::Render(args) => require_existing(&args.paths).and_then(|()| s2sim::render::run_render(&args)),
        Command::Compare(args) => s2sim::compare::run_compare(&args),
        Command::Split(args) => require_existing(&args.paths).and_then(|()| s2sim::split_cmd::run_split(&args)),
        Command::Report(args) => require_existing(&args.runs).and_then(|()| s2sim::html_report::run_report(&args)),
        Command::Bench { paths, iterations, out, navsim_cache, submission } => match (navsim_cache, submission) {
            (Some(dir), Some(sub)) => require_existing(&[dir.clone(), sub.clone()])
                .and_then(|()| s2sim::navsim_bench::run_navsim_bench(&dir, &sub, iterations)),
            _ => require_existing(&paths).and_then(|()| run_bench(&BenchOptions { paths, iterations })),
        }
        .and_then(|report| {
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
            s2sim::report::note(&format!("error: {e:#}"));
            ExitCode::from(2)
        }
    }
}

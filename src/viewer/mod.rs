//! Rollout inspection in the Rerun viewer: `s2sim view` and `s2sim score --rerun` (README "Viewing rollouts").
//!
//! One run writes one recording (`.rrd`), streamed to the file as scenes are logged; each scene is an entity
//! subtree `/scenes/<token>/…` on the timelines `step` (0…40) and `sim_time` (seconds, 0.1 s per step).
//!
//! The writer itself ([`rrd`]) needs the cargo feature `viewer` (the `rerun` crate, ~19 CPU-minutes to build).
//! Without it the command and the flags still parse, and fail with [`FEATURE_MISSING`] before any work is done.
//!
//! Parallel scoring: each scene is logged by the rayon worker that scored it, right after scoring, through the
//! shared (thread-safe) recording stream, with rerun's per-thread time cursor. Scenes never share entities, so
//! the recording's content does not depend on the thread count; only the order of the chunks in the file does
//! (with `--threads 1` the file order is the input order). Nothing is kept after a scene is logged: rerun's
//! batcher and file sink stream the chunks to disk. With logging off no observer is installed at all.

use std::path::{Path, PathBuf};

use sim::Scenario;

use sim::scenario::Candidate;

use crate::evaluate::{Row, SceneEvaluation, SceneObserver};

#[cfg(feature = "viewer")]
pub mod rrd;

/// Error text of the viewer commands and flags in a build without the `viewer` feature.
pub const FEATURE_MISSING: &str = "this s2sim was built without Rerun support: rebuild with \
`cargo build --release --features viewer` (adds the `rerun` crate, ~19 CPU-minutes) to use `s2sim view` and \
`score --rerun`";

/// Whether this build can write recordings.
pub const ENABLED: bool = cfg!(feature = "viewer");

/// How to open `file` from a shell, as the commands print it: `open with `rerun FILE`` when a `rerun` is on
/// `PATH` (e.g. after `source scripts/env.sh`), else with the `.venv/bin/rerun` that `bash scripts/setup.sh`
/// installs (in the current folder or the clone this binary was built from), else how to get one.
pub fn open_hint(file: &Path) -> String {
    let venvs = [PathBuf::from(".venv"), Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv")];
    open_hint_in(file, std::env::var_os("PATH").as_deref(), &venvs)
}

/// [`open_hint`] for a given `PATH` value and candidate venv folders (in order).
pub fn open_hint_in(file: &Path, path_var: Option<&std::ffi::OsStr>, venvs: &[PathBuf]) -> String {
    let on_path = path_var.is_some_and(|v| std::env::split_paths(v).any(|d| d.join("rerun").is_file()));
    let command = if on_path {
        Some("rerun".to_string())
    } else {
        venvs.iter().map(|v| v.join("bin").join("rerun")).find(|p| p.is_file()).map(|p| p.display().to_string())
    };
    match command {
        Some(c) => format!("open with `{c} {}`", file.display()),
        None => format!(
            "open with `rerun {}` after `bash scripts/setup.sh`, which installs it as .venv/bin/rerun (no `rerun` on PATH)",
            file.display()
        ),
    }
}

/// Which scored scenes `score --rerun` logs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RerunFilter {
    /// Only scenes where some candidate's PDMS is below the threshold.
    Failed,
    /// Every scene that could be scored.
    All,
}

/// Which scenes to log.
#[derive(Clone, Copy, Debug)]
pub struct LogFilter {
    pub filter: RerunFilter,
    /// `failed` logs a scene when a candidate's PDMS is `< threshold`.
    pub threshold: f64,
}

impl LogFilter {
    pub const ALL: LogFilter = LogFilter { filter: RerunFilter::All, threshold: 1.0 };

    /// Whether this evaluated scene is logged.
    pub fn wants(&self, eval: &SceneEvaluation) -> bool {
        match self.filter {
            RerunFilter::All => true,
            RerunFilter::Failed => {
                eval.candidates.iter().any(|c| c.score.pdms < self.threshold || c.score.pdms.is_nan())
            }
        }
    }
}

/// A recording being written (a no-op shell without the `viewer` feature, which [`Recorder::create`] refuses).
pub struct Recorder {
    #[cfg(feature = "viewer")]
    inner: rrd::RrdWriter,
    filter: LogFilter,
}

impl Recorder {
    /// Creates (truncates) the recording file.
    pub fn create(path: &Path, filter: LogFilter) -> anyhow::Result<Recorder> {
        #[cfg(feature = "viewer")]
        {
            Ok(Recorder { inner: rrd::RrdWriter::create(path)?, filter })
        }
        #[cfg(not(feature = "viewer"))]
        {
            let _ = (path, filter);
            anyhow::bail!("{FEATURE_MISSING}")
        }
    }

    /// Logs one evaluated scene if the filter wants it (callable from any thread). Returns whether it was logged.
    pub fn observe(&self, scenario: &Scenario, eval: &SceneEvaluation) -> bool {
        if !self.filter.wants(eval) {
            return false;
        }
        #[cfg(feature = "viewer")]
        {
            if let Err(e) = self.inner.log_scene(scenario, eval) {
                eprintln!("warning: rerun: scene {} not fully logged: {e}", scenario.token);
            }
            true
        }
        #[cfg(not(feature = "viewer"))]
        {
            let _ = scenario;
            false
        }
    }

    /// Scenes logged so far.
    pub fn logged(&self) -> usize {
        #[cfg(feature = "viewer")]
        {
            self.inner.logged()
        }
        #[cfg(not(feature = "viewer"))]
        {
            0
        }
    }

    /// Writes the layout (one tab per scene) and flushes the file.
    pub fn finish(self) -> anyhow::Result<()> {
        #[cfg(feature = "viewer")]
        {
            self.inner.finish()
        }
        #[cfg(not(feature = "viewer"))]
        {
            Ok(())
        }
    }
}

/// `s2sim view`: write a Rerun recording of scenes (every scene of the inputs, each candidate and the reference).
#[derive(Clone, Debug, clap::Args)]
pub struct ViewArgs {
    /// Scenario files or folders (recursively).
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Also run this planner on each scene and show its rollout as one more candidate, named after the planner
    /// (one of: constant-velocity, log-replay, pdm-closed).
    #[arg(long)]
    pub planner: Option<String>,
    /// The recording to write (open it with `rerun FILE.rrd`; `bash scripts/setup.sh` installs .venv/bin/rerun).
    #[arg(long, default_value = "s2sim.rrd")]
    pub out: PathBuf,
    /// Worker threads (0 = one per core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Open the recording at this scene time (s): it plays fast up to it, then loops over [t, t + 0.09 s].
    #[arg(long, value_name = "SECONDS")]
    pub focus_time: Option<f64>,
}

/// The `score` flags that add a recording (`#[command(flatten)]`).
#[derive(Clone, Debug, clap::Args)]
pub struct RerunArgs {
    /// Also write a Rerun recording of the scored scenes to this file (build with `--features viewer`).
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
    /// Which scenes to log: `failed` (some candidate's PDMS below --rerun-threshold) or `all`.
    #[arg(long, value_enum, default_value_t = RerunFilter::Failed, requires = "rerun")]
    pub rerun_filter: RerunFilter,
    /// PDMS below which a scene counts as failed.
    #[arg(long, default_value_t = 1.0, requires = "rerun")]
    pub rerun_threshold: f64,
}

impl RerunArgs {
    /// The recorder when `--rerun` is given (an error in a build without the feature, before any scoring).
    pub fn open(&self) -> anyhow::Result<Option<Recorder>> {
        self.rerun
            .as_ref()
            .map(|p| Recorder::create(p, LogFilter { filter: self.rerun_filter, threshold: self.rerun_threshold }))
            .transpose()
    }

    /// Finishes the recording and says where it is.
    pub fn finish(&self, recorder: Recorder) -> anyhow::Result<()> {
        use anyhow::Context;
        let n = recorder.logged();
        let path = self.rerun.as_ref().map(|p| p.display().to_string()).unwrap_or_default();
        recorder.finish().with_context(|| format!("writing {path}"))?;
        eprintln!("rerun: {n} scenes logged to {path} ({})", open_hint(Path::new(&path)));
        Ok(())
    }
}

impl Recorder {
    /// This recorder as a scoring observer.
    pub fn as_observer(&self) -> impl Fn(&Scenario, &SceneEvaluation) + Sync + '_ {
        move |s, e| {
            self.observe(s, e);
        }
    }
}

/// `s2sim view`: evaluates every scene of the inputs and logs all of them. `Ok(false)` when some row is invalid.
pub fn run_view(opts: &ViewArgs) -> anyhow::Result<bool> {
    use anyhow::Context;
    if !ENABLED {
        anyhow::bail!("{FEATURE_MISSING}");
    }
    let planner = opts.planner.as_deref().map(planner::planner_by_name).transpose()?;
    let inputs = crate::inputs::collect(&opts.paths);
    #[allow(unused_mut)]
    let mut recorder = Recorder::create(&opts.out, LogFilter::ALL)?;
    #[cfg(feature = "viewer")]
    {
        recorder.inner.focus_time_s = opts.focus_time;
    }
    let pool = crate::run::thread_pool(opts.threads)?;
    let rows = {
        let observer = recorder.as_observer();
        let observer: SceneObserver = &observer;
        pool.install(|| match planner.as_deref() {
            None => crate::run::score_inputs_observed(&inputs, None, &|| {}, Some(observer)),
            // The planner's trajectory is added to the scene's own candidates, named after the planner.
            Some(p) => {
                crate::plan::map_scenes(&inputs, &|| {}, &|token, e| Row::invalid(token, p.name(), e), &|mut s| {
                    let mut rows = Vec::new();
                    match crate::plan::plan_one(p, &s) {
                        Ok(trajectory) => s.candidates.push(Candidate { name: p.name().to_string(), trajectory }),
                        Err(e) => rows.push(Row::invalid(&s.token, p.name(), e)),
                    }
                    rows.extend(crate::evaluate::scene_rows_observed(&s, None, Some(observer)));
                    rows
                })
            }
        })
    };
    let logged = recorder.logged();
    recorder.finish().with_context(|| format!("writing {}", opts.out.display()))?;
    let mut ok = true;
    for r in &rows {
        match &r.result {
            Ok(s) => eprintln!("{} / {}: PDMS {:.4}", r.token, r.candidate, s.pdms),
            Err(e) => {
                ok = false;
                eprintln!("{} / {}: invalid: {e}", r.token, r.candidate);
            }
        }
    }
    eprintln!("{logged} scenes logged to {} ({})", opts.out.display(), open_hint(&opts.out));
    Ok(ok)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn open_hint_names_the_rerun_that_exists() {
        let root = std::env::temp_dir().join(format!("s2sim-open-hint-{}", std::process::id()));
        let venv = root.join("venv");
        let other = root.join("other-bin");
        std::fs::create_dir_all(venv.join("bin")).unwrap();
        std::fs::create_dir_all(&other).unwrap();
        std::fs::write(venv.join("bin").join("rerun"), "").unwrap();
        let file = Path::new("s2sim.rrd");
        let missing = root.join("no-venv");
        // Not on PATH, but in the venv: the venv's path.
        let path_var = std::env::join_paths([&other]).unwrap();
        let venv_rerun = venv.join("bin").join("rerun");
        assert_eq!(
            open_hint_in(file, Some(&path_var), &[missing.clone(), venv.clone()]),
            format!("open with `{} s2sim.rrd`", venv_rerun.display())
        );
        // On PATH: plain `rerun`.
        let path_var = std::env::join_paths([&other, &venv.join("bin")]).unwrap();
        assert_eq!(open_hint_in(file, Some(&path_var), std::slice::from_ref(&venv)), "open with `rerun s2sim.rrd`");
        // Nowhere: how to install it.
        let hint = open_hint_in(file, None, &[missing]);
        assert!(hint.contains("bash scripts/setup.sh") && hint.contains(".venv/bin/rerun"), "{hint}");
        std::fs::remove_dir_all(&root).unwrap();
    }
}

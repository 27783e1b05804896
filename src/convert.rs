//! `s2sim convert`: recorded logs (Argoverse 2, CommonRoad) and scenario files → native scenes, as JSON files or MCAP.
//!
//! * `s2sim convert av2 LOG_DIR... --out DIR` writes `DIR/TOKEN.json` per scene;
//! * `--format mcap` writes `DIR/LOG.mcap` per log instead; `--mcap FILE` writes every scene of the run into one
//!   MCAP file (layout: `docs/mcap.md`);
//! * `s2sim convert commonroad FILE.xml... --out DIR` likewise, dropping (and listing on stderr) the windows whose
//!   recorded ego footprint leaves the lanelet map's drivable area (`--keep-off-map-egos` keeps them);
//! * `s2sim convert openscene LOG.pkl... --sensor-blobs DIR --out DIR`: NAVSIM's OpenScene logs into training
//!   scenes with cameras (`scenarios::openscene`);
//! * `s2sim convert json FILE_OR_DIR... --mcap FILE` packs scenario files into one MCAP file, and
//!   `s2sim convert mcap FILE.mcap... --out DIR` unpacks MCAP logs into `TOKEN.json` files (byte-identical to what
//!   was packed).
//!
//! A source that fails (missing file, corrupt feather/XML/MCAP, empty or too short log) is reported with its path
//! and what is wrong; the others are still converted, and the exit status is 1.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::{Args, Subcommand, ValueEnum};

use scenarios::av2::{convert_log, Av2Options};
use scenarios::commonroad::{convert_file, CommonRoadOptions, EgoFootprint};
use scenarios::mcap_io::{read_scenes, write_scenes, SceneMessage};
use scenarios::realmap::{ConvertedLog, ConvertedScene};

use crate::inputs::{collect, Input};
use crate::report::write_atomic;

/// Output container.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum OutFormat {
    /// One `TOKEN.json` per scene.
    Json,
    /// One `LOG.mcap` per converted log.
    Mcap,
}

/// The promoted CommonRoad ego's footprint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Footprint {
    Recorded,
    Pacifica,
}

/// Where converted scenes go.
#[derive(Args, Debug, Clone)]
pub struct OutputArgs {
    /// Output folder (created if needed).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Output format inside `--out`.
    #[arg(long, value_enum, default_value_t = OutFormat::Json)]
    pub format: OutFormat,
    /// Write every scene of this run into this one MCAP file (instead of, or as well as, `--out`).
    #[arg(long)]
    pub mcap: Option<PathBuf>,
}

/// The sources `s2sim convert` reads.
#[derive(Subcommand, Debug, Clone)]
pub enum ConvertCommand {
    /// Argoverse 2 sensor logs (folders with annotations.feather, city_SE3_egovehicle.feather, map/).
    Av2 {
        #[arg(required = true)]
        logs: Vec<PathBuf>,
        #[command(flatten)]
        output: OutputArgs,
        /// Seconds between scene starts.
        #[arg(long, default_value_t = 1.0)]
        stride_s: f64,
        /// Agent frames at 10 Hz (51 frames) instead of 2 Hz (11 frames).
        #[arg(long)]
        agents_10hz: bool,
    },
    /// CommonRoad 2020a XML scenarios; each recorded car with enough track becomes the ego of its own scenes.
    Commonroad {
        #[arg(required = true)]
        files: Vec<PathBuf>,
        #[command(flatten)]
        output: OutputArgs,
        /// Minimum track length (s) for a recorded car to be promoted to ego (≥ 5.5).
        #[arg(long, default_value_t = 5.5)]
        min_track_s: f64,
        /// Seconds between scene starts of one promoted ego.
        #[arg(long, default_value_t = 1.0)]
        stride_s: f64,
        /// Agent frames at 2 Hz (11 frames, interpolated by the scorer as NAVSIM does) instead of the recorded 10 Hz.
        #[arg(long)]
        agents_2hz: bool,
        /// The promoted ego's footprint: the recorded car's own box, or NAVSIM's Pacifica centred on it (the golden
        /// corpus's recipe).
        #[arg(long, value_enum, default_value_t = Footprint::Recorded)]
        ego_footprint: Footprint,
        /// Also write windows whose recorded ego footprint leaves the lanelet map's drivable area during the current
        /// frame + 4 s (by default they are dropped and listed: the data-quality filter, the scorer's DAC test
        /// applied to the recording).
        #[arg(long)]
        keep_off_map_egos: bool,
    },
    /// Pack scenario JSON files (or folders) into MCAP (`--mcap FILE` or `--out DIR --format mcap`).
    Json {
        #[arg(required = true)]
        paths: Vec<PathBuf>,
        #[command(flatten)]
        output: OutputArgs,
    },
    /// NAVSIM metric caches (`run_metric_caching.py`'s folder) → native scenes: ego, observation boxes, drivable
    /// polygons, the cached PDM-Closed trajectory as the reference (`docs/navsim.md` says what a cache lacks).
    NavsimCache {
        /// The cache folder (`<log>/<type>/<token>/metric_cache.pkl`, `metadata/*.csv`).
        dir: PathBuf,
        #[command(flatten)]
        output: OutputArgs,
        /// Put this submission's trajectory in each scene as its candidate (default: the cached PDM-Closed
        /// trajectory at 0.5 s, named `pdm_closed_cached`).
        #[arg(long, value_name = "FILE")]
        submission: Option<PathBuf>,
    },
    /// NAVSIM's OpenScene logs (`navsim_logs/<split>/*.pkl`) → training scenes with the three front cameras of
    /// `sensor_blobs/<split>` (windows of 4 + 10 frames as navsim's SceneLoader cuts them; the map is a stand-in
    /// corridor along the recorded path, since the logs hold none: `scenarios/src/openscene.rs`).
    Openscene {
        /// Log pickles, or folders of them.
        #[arg(required = true)]
        logs: Vec<PathBuf>,
        #[command(flatten)]
        output: OutputArgs,
        /// The folder the frames' camera `data_path`s are relative to (`sensor_blobs/<split>`).
        #[arg(long, value_name = "DIR")]
        sensor_blobs: PathBuf,
        /// Frames between scene starts (navtrain and navtest: 1; all_scenes: 14).
        #[arg(long, default_value_t = 1)]
        frame_interval: usize,
    },
    /// Unpack MCAP scenario logs into JSON files (`--out DIR`).
    Mcap {
        #[arg(required = true)]
        files: Vec<PathBuf>,
        #[command(flatten)]
        output: OutputArgs,
    },
}

/// The `*.pkl` files of `paths` (folders recursively, sorted), and the paths that are not readable.
fn pickle_files(paths: &[PathBuf]) -> Vec<(PathBuf, Result<(), String>)> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut found: Vec<PathBuf> = walk_pickles(p);
            found.sort();
            if found.is_empty() {
                out.push((p.clone(), Err(format!("{}: folder holds no *.pkl log", p.display()))));
            }
            out.extend(found.into_iter().map(|f| (f, Ok(()))));
        } else {
            out.push((p.clone(), Ok(())));
        }
    }
    out
}

fn walk_pickles(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else { return Vec::new() };
    let mut out = Vec::new();
    for e in entries.flatten() {
        let p = e.path();
        match e.file_type() {
            Ok(t) if t.is_dir() => out.extend(walk_pickles(&p)),
            Ok(t) if t.is_file() && p.extension().is_some_and(|x| x == "pkl") => out.push(p),
            _ => {}
        }
    }
    out
}

fn stem(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "log".into())
}

fn stem_of_dir(p: &Path) -> String {
    p.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "log".into())
}

/// The shortest prefix length (at least `min` characters) of `name` that no other distinct name of `all` shares.
fn unique_prefix_len(name: &str, all: &[String], min: usize) -> usize {
    let chars: Vec<char> = name.chars().collect();
    let mut len = min;
    while len < chars.len() && all.iter().any(|o| o != name && o.chars().take(len).eq(chars[..len].iter().copied())) {
        len += 1;
    }
    len
}

fn json_scene(path: &Path) -> Result<ConvertedScene, String> {
    let bytes = sim::limits::read_file(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let s = sim::format::parse_scenario(&bytes).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(ConvertedScene { token: s.token, time_ns: 0, json: bytes })
}

fn mcap_log(path: &Path) -> Result<ConvertedLog, String> {
    let msgs = read_scenes(path).map_err(|e| e.to_string())?;
    let mut scenes = Vec::with_capacity(msgs.len());
    for (i, m) in msgs.into_iter().enumerate() {
        let raw = sim::format::parse_raw(&m.json).map_err(|e| format!("{}: message {i}: {e}", path.display()))?;
        let token = raw.token.or(raw.name).unwrap_or_else(|| format!("{}_{i}", stem(path)));
        scenes.push(ConvertedScene { token, time_ns: m.time_ns, json: m.json });
    }
    Ok(ConvertedLog { log_id: stem(path), scenes, dropped: Vec::new(), warnings: Vec::new() })
}

/// Runs `s2sim convert`; `Ok(false)` when some source failed (each failure was reported on stderr).
pub fn run_convert(cmd: ConvertCommand) -> anyhow::Result<bool> {
    let (output, results, source): (OutputArgs, Vec<(PathBuf, Result<ConvertedLog, String>)>, &str) = match cmd {
        ConvertCommand::Av2 { logs, output, stride_s, agents_10hz } => {
            let names: Vec<String> = logs.iter().map(|l| stem_of_dir(l)).collect();
            let r = logs
                .iter()
                .zip(&names)
                .map(|(l, name)| {
                    // Tokens use the log name's first 8 characters, more when another log of the run shares them.
                    let opts = Av2Options {
                        stride_s,
                        agents_10hz,
                        token_chars: unique_prefix_len(name, &names, 8),
                        ..Default::default()
                    };
                    (l.clone(), convert_log(l, &opts).map_err(|e| e.to_string()))
                })
                .collect();
            (output, r, "argoverse2")
        }
        ConvertCommand::Commonroad {
            files,
            output,
            min_track_s,
            stride_s,
            agents_2hz,
            ego_footprint,
            keep_off_map_egos,
        } => {
            let ego_footprint = match ego_footprint {
                Footprint::Recorded => EgoFootprint::Recorded,
                Footprint::Pacifica => EgoFootprint::Pacifica,
            };
            let opts =
                CommonRoadOptions { min_track_s, stride_s, agents_10hz: !agents_2hz, ego_footprint, keep_off_map_egos };
            let r = files.iter().map(|f| (f.clone(), convert_file(f, &opts).map_err(|e| e.to_string()))).collect();
            (output, r, "commonroad")
        }
        ConvertCommand::Json { paths, output } => {
            let mut scenes = Vec::new();
            let mut failed = Vec::new();
            for input in collect(&paths) {
                match input {
                    Input::File(p) if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("json")) => {
                        match json_scene(&p) {
                            Ok(s) => scenes.push(s),
                            Err(e) => failed.push((p, Err(e))),
                        }
                    }
                    Input::File(p) => {
                        failed.push((p.clone(), Err(format!("{}: not a JSON scenario file", p.display()))))
                    }
                    Input::Problem { path, error } => {
                        failed.push((path.clone(), Err(format!("{}: {error}", path.display()))))
                    }
                }
            }
            let name = paths.first().map(|p| stem(p)).unwrap_or_else(|| "scenes".into());
            let log = ConvertedLog { log_id: name.clone(), scenes, dropped: Vec::new(), warnings: Vec::new() };
            let mut r = vec![(PathBuf::from(&name), Ok(log))];
            r.extend(failed);
            (output, r, "json")
        }
        ConvertCommand::Mcap { files, output } => {
            let r = files.iter().map(|f| (f.clone(), mcap_log(f))).collect();
            (output, r, "mcap")
        }
        ConvertCommand::Openscene { logs, output, sensor_blobs, frame_interval } => {
            let opts = scenarios::openscene::OpenSceneOptions { sensor_blobs, frame_interval };
            let r = pickle_files(&logs)
                .into_iter()
                .map(|(p, found)| {
                    let log =
                        found.and_then(|()| scenarios::openscene::convert_log(&p, &opts).map_err(|e| e.to_string()));
                    (p, log)
                })
                .collect();
            (output, r, "openscene")
        }
        ConvertCommand::NavsimCache { dir, output, submission } => {
            (output, navsim_logs(&dir, submission.as_deref())?, "navsim")
        }
    };
    if output.out.is_none() && output.mcap.is_none() {
        bail!("give --out DIR and/or --mcap FILE");
    }
    let mut ok = true;
    let mut all: Vec<SceneMessage> = Vec::new();
    let mut total = 0usize;
    let mut dropped = 0usize;
    let mut written = std::collections::HashSet::new();
    let mut failed_writes = 0usize;
    if let Some(dir) = &output.out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    for (src, r) in &results {
        match r {
            Err(e) => {
                eprintln!("error: {e}");
                ok = false;
            }
            Ok(log) => {
                for w in &log.warnings {
                    eprintln!("warning: {w}");
                }
                total += log.scenes.len();
                if let Some(dir) = &output.out {
                    // Names from tokens stay inside DIR; a scene that cannot be written is reported and the rest go on.
                    let mut write = |token: &str, ext: &str, data: &dyn Fn(&Path) -> Result<(), String>| {
                        let result = sim::output::path_in(dir, token, ext).map_err(|e| e.to_string()).and_then(|p| {
                            if !written.insert(p.clone()) {
                                return Err(format!(
                                    "{}: another scene of this run was written there (token `{}`); not overwritten",
                                    p.display(),
                                    sim::limits::clip(token)
                                ));
                            }
                            data(&p)
                        });
                        if let Err(e) = result {
                            eprintln!("error: {}: {e}", src.display());
                            failed_writes += 1;
                        }
                    };
                    match output.format {
                        OutFormat::Json => {
                            for s in &log.scenes {
                                write(&s.token, ".json", &|p| {
                                    write_atomic(p, &s.json).map_err(|e| format!("writing {}: {e}", p.display()))
                                });
                            }
                        }
                        OutFormat::Mcap => {
                            write(&log.log_id, ".mcap", &|p| {
                                write_scenes(p, &messages(&log.scenes), source).map_err(|e| e.to_string())
                            });
                        }
                    }
                }
                all.extend(messages(&log.scenes));
                for d in &log.dropped {
                    eprintln!("dropped: {}: {}", d.token, d.reason);
                }
                dropped += log.dropped.len();
                if log.dropped.is_empty() {
                    eprintln!("{}: {} scenes", src.display(), log.scenes.len());
                } else {
                    eprintln!(
                        "{}: {} scenes, {} window{} dropped ({})",
                        src.display(),
                        log.scenes.len(),
                        log.dropped.len(),
                        if log.dropped.len() == 1 { "" } else { "s" },
                        if source == "openscene" { "see above" } else { "recorded ego off the map" }
                    );
                }
            }
        }
    }
    if let Some(p) = &output.mcap {
        write_scenes(p, &all, source).map_err(anyhow::Error::msg)?;
    }
    if failed_writes > 0 {
        eprintln!("{failed_writes} file{} not written (see above)", if failed_writes == 1 { "" } else { "s" });
        ok = false;
    }
    if dropped == 0 {
        eprintln!("{total} scenes written");
    } else if source == "openscene" {
        eprintln!(
            "{total} scenes written; {dropped} window{} dropped (listed above)",
            if dropped == 1 { "" } else { "s" }
        );
    } else {
        eprintln!(
            "{total} scenes written; {dropped} window{} dropped because the recorded ego footprint leaves the map's \
             drivable area within the window (--keep-off-map-egos keeps them)",
            if dropped == 1 { "" } else { "s" }
        );
    }
    Ok(ok)
}

/// Every token of a navsim cache folder as a scene (one log named after the folder), and one error per token
/// that cannot be converted.
fn navsim_logs(dir: &Path, submission: Option<&Path>) -> anyhow::Result<Vec<(PathBuf, Result<ConvertedLog, String>)>> {
    use scenarios::navsim::to_scene::{scene_json, SceneCandidate};
    let listing = scenarios::navsim::list_cache(dir).map_err(anyhow::Error::msg)?;
    let sub = submission.map(crate::submission::Submission::load).transpose().map_err(anyhow::Error::msg)?;
    let mut scenes = Vec::new();
    let mut out = Vec::new();
    for w in &listing.warnings {
        eprintln!("warning: {w}");
    }
    for e in &listing.entries {
        let r = (|| -> Result<ConvertedScene, String> {
            let file = e.file.as_ref().map_err(|m| m.clone())?;
            let cache = scenarios::navsim::read_metric_cache(file).map_err(|m| m.to_string())?;
            let cand = match &sub {
                Some(s) => {
                    let t = s.trajectories.get(&e.token).ok_or_else(|| {
                        format!("{}: the submission has no trajectory for {}", file.display(), e.token)
                    })?;
                    Some(SceneCandidate {
                        name: s.planner.clone(),
                        poses: t.poses.clone(),
                        interval_length_s: t.interval_length,
                        float32: t.float32,
                    })
                }
                None => None,
            };
            let json = scene_json(&e.token, &cache, cand.as_ref()).map_err(|m| format!("{}: {m}", file.display()))?;
            Ok(ConvertedScene { token: e.token.clone(), time_ns: cache.ego.time_us.max(0) as u64 * 1000, json })
        })();
        match r {
            Ok(s) => scenes.push(s),
            Err(m) => out.push((dir.join(&e.token), Err(m))),
        }
    }
    out.insert(
        0,
        (
            dir.to_path_buf(),
            Ok(ConvertedLog { log_id: stem_of_dir(dir), scenes, dropped: Vec::new(), warnings: Vec::new() }),
        ),
    );
    Ok(out)
}

fn messages(scenes: &[ConvertedScene]) -> Vec<SceneMessage> {
    scenes.iter().map(|s| SceneMessage { time_ns: s.time_ns, json: s.json.clone() }).collect()
}

#[cfg(test)]
mod tests {
    use super::unique_prefix_len;

    #[test]
    fn av2_token_prefixes_grow_only_where_logs_share_them() {
        let names: Vec<String> =
            ["7fab2350-aaaa", "7fab2350-abcd", "01bb304d-7bd8"].iter().map(|s| s.to_string()).collect();
        assert_eq!(unique_prefix_len(&names[0], &names, 8), 11);
        assert_eq!(unique_prefix_len(&names[1], &names, 8), 11);
        assert_eq!(unique_prefix_len(&names[2], &names, 8), 8);
        // The same log twice is not a conflict (it is one log).
        let same = vec!["7fab2350-aaaa".to_string(), "7fab2350-aaaa".to_string()];
        assert_eq!(unique_prefix_len(&same[0], &same, 8), 8);
    }
}

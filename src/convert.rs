//! `s2sim convert`: recorded logs (Argoverse 2, CommonRoad) and scenario files → native scenes, as JSON files or MCAP.
//!
//! * `s2sim convert av2 LOG_DIR... --out DIR` writes `DIR/TOKEN.json` per scene;
//! * `--format mcap` writes `DIR/LOG.mcap` per log instead; `--mcap FILE` writes every scene of the run into one
//!   MCAP file (layout: `docs/mcap.md`);
//! * `s2sim convert commonroad FILE.xml... --out DIR` likewise, dropping (and listing on stderr) the windows whose
//!   recorded ego footprint leaves the lanelet map's drivable area (`--keep-off-map-egos` keeps them);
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
    /// Unpack MCAP scenario logs into JSON files (`--out DIR`).
    Mcap {
        #[arg(required = true)]
        files: Vec<PathBuf>,
        #[command(flatten)]
        output: OutputArgs,
    },
}

fn stem(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "log".into())
}

fn json_scene(path: &Path) -> Result<ConvertedScene, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    let s = sim::format::parse_scenario(&bytes).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(ConvertedScene { token: s.token, time_ns: 0, json: bytes })
}

fn mcap_log(path: &Path) -> Result<ConvertedLog, String> {
    let msgs = read_scenes(path)?;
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
            let opts = Av2Options { stride_s, agents_10hz, ..Default::default() };
            let r = logs.iter().map(|l| (l.clone(), convert_log(l, &opts).map_err(|e| e.to_string()))).collect();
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
                    Input::File(p) if p.extension().is_some_and(|e| e == "json") => match json_scene(&p) {
                        Ok(s) => scenes.push(s),
                        Err(e) => failed.push((p, Err(e))),
                    },
                    Input::File(p) => failed.push((p.clone(), Err(format!("{}: not a JSON scenario file", p.display())))),
                    Input::Problem { path, error } => failed.push((path.clone(), Err(format!("{}: {error}", path.display())))),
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
    };
    if output.out.is_none() && output.mcap.is_none() {
        bail!("give --out DIR and/or --mcap FILE");
    }
    let mut ok = true;
    let mut all: Vec<SceneMessage> = Vec::new();
    let mut total = 0usize;
    let mut dropped = 0usize;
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
                    match output.format {
                        OutFormat::Json => {
                            for s in &log.scenes {
                                let p = dir.join(format!("{}.json", s.token));
                                write_atomic(&p, &s.json).with_context(|| format!("writing {}", p.display()))?;
                            }
                        }
                        OutFormat::Mcap => {
                            let p = dir.join(format!("{}.mcap", log.log_id));
                            write_scenes(&p, &messages(&log.scenes), source).map_err(anyhow::Error::msg)?;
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
                        "{}: {} scenes, {} window{} dropped (recorded ego off the map)",
                        src.display(),
                        log.scenes.len(),
                        log.dropped.len(),
                        if log.dropped.len() == 1 { "" } else { "s" }
                    );
                }
            }
        }
    }
    if let Some(p) = &output.mcap {
        write_scenes(p, &all, source).map_err(anyhow::Error::msg)?;
    }
    if dropped == 0 {
        eprintln!("{total} scenes written");
    } else {
        eprintln!(
            "{total} scenes written; {dropped} window{} dropped because the recorded ego footprint leaves the map's \
             drivable area within the window (--keep-off-map-egos keeps them)",
            if dropped == 1 { "" } else { "s" }
        );
    }
    Ok(ok)
}

fn messages(scenes: &[ConvertedScene]) -> Vec<SceneMessage> {
    scenes.iter().map(|s| SceneMessage { time_ns: s.time_ns, json: s.json.clone() }).collect()
}

//! Vocabulary scoring (`s2sim score PATH... --vocabulary FILE`): the same N proposals applied to every scene, with
//! every sub-metric per scene × proposal — the targets vocabulary-based planners (Hydra-MDP, GTRS) train on.
//!
//! Per scene: prepared once, its EP reference computed once (or taken from `--cache`), then the N proposals
//! simulated and scored on all worker threads (rows in proposal order, bit-identical for any thread count). EP is
//! normalised pairwise against the reference, as for any candidate. Output is streamed scene by scene: a CSV, or an
//! `.npz` whose per-metric arrays are spooled to temp files beside the output and assembled at the end, so memory
//! holds one scene's N rows at a time whatever the number of scenes.
//!
//! The vocabulary is a `.npy` array of shape (N, 8, 3) (`<f4` or `<f8`, C order: x, y, heading per pose in the ego
//! rear-axle frame at 0.5 … 4.0 s; float32 values are scored as float32, like a model's output), or JSON: an array
//! of N trajectories of 8 `[x, y, heading]`, or `{"interval_length": 0.5, "poses": [...]}`.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use scorer::{score_against_reference, score_simulated};
use sim::scenario::{Scenario, Trajectory};
use sim::Pose2;

use crate::error::EvalError;
use crate::evaluate::{cached_reference, scene_context, simulate_trajectories};
use crate::inputs::{load_all_cached, Images, Input, Known};
use crate::reference_cache::ReferenceCache;

/// The vocabulary's proposals.
#[derive(Clone, Debug, PartialEq)]
pub struct Vocabulary {
    pub proposals: Vec<Trajectory>,
}

/// The largest vocabulary read (proposals).
pub const MAX_PROPOSALS: usize = 1 << 20;

/// `return Err(EvalError::Input(format!(...)))`.
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err(EvalError::Input(format!($($arg)*)))
    };
}

fn check(proposals: &[Trajectory], path: &Path) -> Result<(), EvalError> {
    if proposals.is_empty() {
        bail!("{}: the vocabulary is empty", path.display());
    }
    for (i, t) in proposals.iter().enumerate() {
        planner::interface::check_trajectory(t)
            .map_err(|e| EvalError::input(format!("{}: proposal {i}: {e}", path.display())))?;
    }
    Ok(())
}

/// Parses a `.npy` header: (descr, fortran_order, shape) and the data offset.
fn npy_header(bytes: &[u8]) -> Result<(String, bool, Vec<usize>, usize), String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("not a .npy file (no \\x93NUMPY magic)".into());
    }
    let (len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        v => return Err(format!(".npy version {v} is not read")),
    };
    let header = bytes.get(start..start + len).ok_or("truncated .npy header")?;
    let header = std::str::from_utf8(header).map_err(|_| "the .npy header is not text")?;
    let field = |key: &str| -> Option<&str> {
        let at = header.find(&format!("'{key}'"))? + key.len() + 2;
        Some(header[at..].trim_start().strip_prefix(':')?.trim_start())
    };
    let descr = field("descr")
        .and_then(|s| s.strip_prefix('\''))
        .and_then(|s| s.split('\'').next())
        .ok_or("no descr in the .npy header")?;
    let fortran = field("fortran_order").ok_or("no fortran_order in the .npy header")?.starts_with("True");
    let shape_s = field("shape")
        .and_then(|s| s.strip_prefix('('))
        .and_then(|s| s.split(')').next())
        .ok_or("no shape in the .npy header")?;
    let shape = shape_s
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| format!("shape entry `{s}`")))
        .collect::<Result<Vec<_>, _>>()?;
    Ok((descr.to_string(), fortran, shape, start + len))
}

/// Reads a vocabulary file (`.npy` or JSON).
pub fn read_vocabulary(path: &Path) -> Result<Vocabulary, EvalError> {
    let bytes = sim::limits::read_file(path).map_err(|e| EvalError::input(format!("{}: {e}", path.display())))?;
    let proposals = if bytes.starts_with(b"\x93NUMPY") {
        let (descr, fortran, shape, offset) =
            npy_header(&bytes).map_err(|e| EvalError::input(format!("{}: {e}", path.display())))?;
        if fortran {
            bail!("{}: Fortran-ordered arrays are not read (save with np.ascontiguousarray)", path.display());
        }
        if shape.len() != 3 || shape[1] != 8 || shape[2] != 3 {
            bail!("{}: shape {shape:?}, expected (N, 8, 3)", path.display());
        }
        if shape[0] > MAX_PROPOSALS {
            bail!("{}: {} proposals, more than the {MAX_PROPOSALS} read", path.display(), shape[0]);
        }
        let size = match descr.as_str() {
            "<f4" => 4,
            "<f8" => 8,
            d => bail!("{}: dtype {d:?}, expected little-endian float32 (<f4) or float64 (<f8)", path.display()),
        };
        let data = &bytes[offset..];
        if data.len() != shape[0] * 24 * size {
            bail!("{}: {} data bytes for shape {shape:?} ({descr})", path.display(), data.len());
        }
        let value = |k: usize| -> f64 {
            let b = &data[k * size..(k + 1) * size];
            if size == 4 {
                f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64
            } else {
                f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])
            }
        };
        (0..shape[0])
            .map(|n| Trajectory {
                interval_length_s: 0.5,
                poses: (0..8)
                    .map(|p| {
                        let k = (n * 8 + p) * 3;
                        Pose2::new(value(k), value(k + 1), value(k + 2))
                    })
                    .collect(),
            })
            .collect::<Vec<_>>()
    } else {
        #[derive(serde::Deserialize)]
        #[serde(untagged)]
        enum Json {
            Bare(Vec<Vec<[f64; 3]>>),
            Full { interval_length: f64, poses: Vec<Vec<[f64; 3]>> },
        }
        let v: Json = serde_json::from_slice(&bytes).map_err(|e| {
            EvalError::input(format!(
                "{}: not a vocabulary (.npy (N, 8, 3) or JSON [[[x, y, h] x 8] x N]): {e}",
                path.display()
            ))
        })?;
        let (dt, poses) = match v {
            Json::Bare(p) => (0.5, p),
            Json::Full { interval_length, poses } => (interval_length, poses),
        };
        if poses.len() > MAX_PROPOSALS {
            bail!("{}: {} proposals, more than the {MAX_PROPOSALS} read", path.display(), poses.len());
        }
        poses
            .into_iter()
            .map(|p| Trajectory {
                interval_length_s: dt,
                poses: p.into_iter().map(|q| Pose2::new(q[0], q[1], q[2])).collect(),
            })
            .collect()
    };
    check(&proposals, path)?;
    Ok(Vocabulary { proposals })
}

/// The scores of one proposal (NaN everywhere when its scene could not be scored).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProposalScore {
    pub nc: f64,
    pub dac: f64,
    pub ddc: f64,
    pub ep: f64,
    pub ttc: f64,
    pub comfort: f64,
    pub pdms: f64,
    pub raw_progress_m: f64,
}

impl ProposalScore {
    pub const NAMES: [&'static str; 8] = ["nc", "dac", "ddc", "ep", "ttc", "comfort", "pdms", "raw_progress_m"];

    pub fn values(&self) -> [f64; 8] {
        [self.nc, self.dac, self.ddc, self.ep, self.ttc, self.comfort, self.pdms, self.raw_progress_m]
    }

    const INVALID: ProposalScore = ProposalScore {
        nc: f64::NAN,
        dac: f64::NAN,
        ddc: f64::NAN,
        ep: f64::NAN,
        ttc: f64::NAN,
        comfort: f64::NAN,
        pdms: f64::NAN,
        raw_progress_m: f64::NAN,
    };
}

/// A scene made ready for scoring proposals: prepared once, its EP reference computed once.
pub struct ScenePlan {
    pub prepared: sim::prepare::PreparedScene,
    /// The reference's raw progress · NC · DAC, what EP is normalised with.
    pub reference_weighted_progress_m: f64,
}

/// Prepares `scenario` and computes (or takes from `cache`) its EP reference.
pub fn plan_scene(scenario: &Scenario, cache: Option<&ReferenceCache>) -> Result<ScenePlan, EvalError> {
    plan_scene_keyed(scenario, cache, Known::default())
}

/// [`plan_scene`] given what the caches know of the scene ([`crate::inputs::Known`]).
pub fn plan_scene_keyed(
    scenario: &Scenario,
    cache: Option<&ReferenceCache>,
    known: Known,
) -> Result<ScenePlan, EvalError> {
    let prepared = crate::inputs::prepared_scene(scenario, known)?;
    let ctx = scene_context(scenario, &prepared)?;
    let reference = cached_reference(scenario, &prepared, &ctx, cache, known)?.weighted_progress_m;
    Ok(ScenePlan { prepared, reference_weighted_progress_m: reference })
}

/// Scores proposals against a planned scene, in parallel on the current rayon pool (results in proposal order).
pub fn score_planned(
    scenario: &Scenario,
    plan: &ScenePlan,
    proposals: &[Trajectory],
) -> Result<Vec<ProposalScore>, EvalError> {
    let ctx = scene_context(scenario, &plan.prepared)?;
    let reference = plan.reference_weighted_progress_m;
    // Four proposals a task, their rows written in place: the trackers' fits are solved side by side (each result
    // is its own either way, so the rows do not depend on the grouping or the thread count).
    let mut scores = vec![ProposalScore::INVALID; proposals.len()];
    scores.par_chunks_mut(4).zip(proposals.par_chunks(4)).for_each(|(rows, group)| {
        for (row, (_, rollout)) in rows.iter_mut().zip(simulate_trajectories(scenario, group)) {
            let m = score_simulated(&ctx, &rollout);
            let s = score_against_reference(reference, &m);
            *row = ProposalScore {
                nc: s.nc,
                dac: s.dac,
                ddc: s.ddc,
                ep: s.ep,
                ttc: s.ttc,
                comfort: s.comfort,
                pdms: s.pdms,
                raw_progress_m: m.raw_progress_m,
            };
        }
    });
    if let Some(i) = scores.iter().position(|s| s.values().iter().any(|v| !v.is_finite())) {
        return Err(EvalError::trajectory(format!(
            "proposal {i}: a score is not finite (the scene's numbers overflow the arithmetic)"
        )));
    }
    Ok(scores)
}

/// Scores every proposal against one scene ([`plan_scene`] then [`score_planned`]). `Err` when the scene cannot
/// be scored (no centerline, PDM-Closed impossible, a non-finite result).
pub fn score_proposals(
    scenario: &Scenario,
    proposals: &[Trajectory],
    cache: Option<&ReferenceCache>,
) -> Result<Vec<ProposalScore>, EvalError> {
    score_planned(scenario, &plan_scene(scenario, cache)?, proposals)
}

/// One scene's outcome.
pub struct SceneScores {
    pub token: String,
    pub result: Result<Vec<ProposalScore>, EvalError>,
}

/// Output format, from the file name: `.npz` or CSV.
fn is_npz(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("npz"))
}

/// A temp file beside the output, removed on drop.
struct Spool {
    path: PathBuf,
    file: std::io::BufWriter<std::fs::File>,
}

impl Spool {
    fn new(out: &Path, name: &str) -> std::io::Result<Spool> {
        let dir = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let stem = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let path = dir.join(format!(".{stem}.{name}.{}.spool.tmp", std::process::id()));
        let file = std::fs::OpenOptions::new().write(true).read(true).create_new(true).open(&path)?;
        Ok(Spool { path, file: std::io::BufWriter::new(file) })
    }
}

impl Drop for Spool {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

fn npy_bytes_header(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_s = if dims.len() == 1 { format!("({},)", dims[0]) } else { format!("({})", dims.join(", ")) };
    let mut h = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_s}, }}");
    // Pad so that the data starts at a multiple of 64 bytes, header ending with '\n' (format 1.0).
    let total = 10 + h.len() + 1;
    h.push_str(&" ".repeat((64 - total % 64) % 64));
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend((h.len() as u16).to_le_bytes());
    out.extend(h.as_bytes());
    out
}

/// Streams scene results to `out` (CSV or `.npz`); returns how many scenes were invalid.
pub fn write_scores(
    out: &Path,
    n_proposals: usize,
    scenes: impl Iterator<Item = SceneScores>,
) -> Result<usize, EvalError> {
    let mut invalid = 0;
    if !is_npz(out) {
        sim::output::write_atomic_with(out, |w| {
            writeln!(w, "token,proposal,valid,{},error", ProposalScore::NAMES.join(","))?;
            for s in scenes {
                // Escaped once per scene: every proposal row of the scene carries the same token.
                let token = crate::report::csv_field(&s.token);
                match &s.result {
                    Ok(rows) => {
                        for (i, r) in rows.iter().enumerate() {
                            let v: Vec<String> = r.values().iter().map(|x| x.to_string()).collect();
                            writeln!(w, "{token},{i},true,{},", v.join(","))?;
                        }
                    }
                    Err(e) => {
                        invalid += 1;
                        writeln!(w, "{token},*,false,{},{}", ",".repeat(7), crate::report::csv_field(&e.to_string()))?;
                    }
                }
            }
            Ok(())
        })
        .map_err(|e| EvalError::Output(format!("writing {}: {e}", out.display())))?;
        return Ok(invalid);
    }
    let mut spools: Vec<Spool> = ProposalScore::NAMES
        .iter()
        .map(|n| Spool::new(out, n))
        .collect::<std::io::Result<_>>()
        .map_err(|e| EvalError::Output(format!("creating spool files: {e}")))?;
    let mut tokens = Vec::new();
    let mut valid = Vec::new();
    let mut errors = Vec::new();
    for s in scenes {
        let rows = match &s.result {
            Ok(r) => r.clone(),
            Err(_) => vec![ProposalScore::INVALID; n_proposals],
        };
        for (k, sp) in spools.iter_mut().enumerate() {
            for r in &rows {
                sp.file
                    .write_all(&r.values()[k].to_le_bytes())
                    .map_err(|e| EvalError::Output(format!("writing a spool file: {e}")))?;
            }
        }
        valid.push(s.result.is_ok());
        if s.result.is_err() {
            invalid += 1;
        }
        errors.push(s.result.as_ref().err().map(|e| e.to_string()).unwrap_or_default());
        tokens.push(s.token);
    }
    for sp in &mut spools {
        sp.file.flush().map_err(|e| EvalError::Output(format!("writing a spool file: {e}")))?;
    }
    let n_scenes = tokens.len();
    let unicode = |v: &[String]| -> (String, Vec<u8>) {
        let width = v.iter().map(|s| s.chars().count()).max().unwrap_or(1).max(1);
        let mut b = Vec::with_capacity(v.len() * width * 4);
        for s in v {
            let mut n = 0;
            for c in s.chars() {
                b.extend((c as u32).to_le_bytes());
                n += 1;
            }
            b.extend(std::iter::repeat_n(0u8, (width - n) * 4));
        }
        (format!("<U{width}"), b)
    };
    sim::output::write_atomic_with(out, |w| {
        let mut z = zip::ZipWriter::new(&mut *w);
        let opts = zip::write::FileOptions::default()
            .compression_method(zip::CompressionMethod::Stored)
            .large_file(true)
            // A fixed time stamp (1980-01-01, zip's epoch): the bytes must not depend on when the file was written.
            .last_modified_time(zip::DateTime::default());
        let to_io = |e: zip::result::ZipError| std::io::Error::other(e.to_string());
        let (descr, bytes) = unicode(&tokens);
        z.start_file("tokens.npy", opts).map_err(to_io)?;
        z.write_all(&npy_bytes_header(&descr, &[n_scenes]))?;
        z.write_all(&bytes)?;
        z.start_file("valid.npy", opts).map_err(to_io)?;
        z.write_all(&npy_bytes_header("|b1", &[n_scenes]))?;
        z.write_all(&valid.iter().map(|&v| v as u8).collect::<Vec<_>>())?;
        let (descr, bytes) = unicode(&errors);
        z.start_file("errors.npy", opts).map_err(to_io)?;
        z.write_all(&npy_bytes_header(&descr, &[n_scenes]))?;
        z.write_all(&bytes)?;
        for (k, sp) in spools.iter_mut().enumerate() {
            z.start_file(format!("{}.npy", ProposalScore::NAMES[k]), opts).map_err(to_io)?;
            z.write_all(&npy_bytes_header("<f8", &[n_scenes, n_proposals]))?;
            let f = sp.file.get_mut();
            use std::io::Seek;
            f.seek(std::io::SeekFrom::Start(0))?;
            std::io::copy(&mut f.take(u64::MAX), &mut z)?;
        }
        z.finish().map_err(to_io)?;
        Ok(())
    })
    .map_err(|e| EvalError::Output(format!("writing {}: {e}", out.display())))?;
    Ok(invalid)
}

/// The scenes of `inputs` scored against the vocabulary, one at a time (proposals in parallel), as an iterator
/// (so the caller streams them out).
pub fn score_inputs<'a>(
    inputs: &'a [Input],
    vocabulary: &'a Vocabulary,
    cache: Option<&'a ReferenceCache>,
    on_done: &'a (dyn Fn() + Sync),
) -> impl Iterator<Item = SceneScores> + 'a {
    inputs.iter().flat_map(move |input| {
        let out: Vec<SceneScores> = match input {
            Input::Problem { path, error } => {
                vec![SceneScores {
                    token: crate::inputs::fallback_token(path),
                    result: Err(EvalError::input(error.clone()).in_file(path)),
                }]
            }
            Input::File(path) => match load_all_cached(path, Images::CheckHeaders, cache) {
                Err(e) => vec![SceneScores { token: crate::inputs::fallback_token(path), result: Err(e) }],
                Ok(scenes) => scenes
                    .iter()
                    .map(|l| {
                        let s = &l.scenario;
                        let result = plan_scene_keyed(s, cache, l.known())
                            .and_then(|plan| score_planned(s, &plan, &vocabulary.proposals));
                        SceneScores { token: s.token.clone(), result: result.map_err(|e| e.in_file(path)) }
                    })
                    .collect(),
            },
        };
        on_done();
        out
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_headers_round_trip() {
        let h = npy_bytes_header("<f8", &[3, 5]);
        assert_eq!(h.len() % 64, 0);
        let (descr, fortran, shape, offset) = npy_header(&h).unwrap();
        assert_eq!((descr.as_str(), fortran, shape, offset), ("<f8", false, vec![3, 5], h.len()));
        let h1 = npy_bytes_header("|b1", &[7]);
        assert_eq!(npy_header(&h1).unwrap().2, vec![7]);
        assert!(npy_header(b"\x93NUMPY\x01\x00\xff\x00{").is_err());
        assert!(npy_header(b"PK\x03\x04").is_err());
    }
}

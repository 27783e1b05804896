//! Finding and loading scenario files.

use std::path::{Path, PathBuf};

use sim::format::load_scenario;
use sim::Scenario;

/// One input: a scenario file, or a path that yields nothing usable (with the reason).
#[derive(Clone, Debug)]
pub enum Input {
    File(PathBuf),
    Problem { path: PathBuf, error: String },
}

/// Whether a file name is a scenario file: `*.json` except the golden corpus's `*.expected.json`, or an MCAP
/// scenario log `*.mcap`.
pub fn is_scenario_file(path: &Path) -> bool {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    (name.ends_with(".json") && !name.ends_with(".expected.json")) || is_mcap_file(path)
}

/// Whether a file is an MCAP scenario log (by extension).
pub fn is_mcap_file(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)?.filter_map(|e| e.ok()).map(|e| e.path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            walk(&p, out)?;
        } else if is_scenario_file(&p) {
            out.push(p);
        }
    }
    Ok(())
}

/// Expands files and folders (recursively, sorted) into inputs. Missing paths, unreadable or empty folders become
/// problems so the batch can report them and go on.
pub fn collect(paths: &[PathBuf]) -> Vec<Input> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut files = Vec::new();
            match walk(p, &mut files) {
                Err(e) => out.push(Input::Problem { path: p.clone(), error: format!("cannot read folder: {e}") }),
                Ok(()) if files.is_empty() => out.push(Input::Problem {
                    path: p.clone(),
                    error: "folder holds no scenario files (*.json, *.mcap)".into(),
                }),
                Ok(()) => out.extend(files.into_iter().map(Input::File)),
            }
        } else if p.exists() {
            out.push(Input::File(p.clone()));
        } else {
            out.push(Input::Problem { path: p.clone(), error: "no such file or folder".into() });
        }
    }
    out
}

/// Loads a scenario (and its camera images), with the file named in the error.
pub fn load(path: &Path) -> Result<Scenario, String> {
    let mut s = load_scenario(path).map_err(|e| format!("{}: {e}", path.display()))?;
    attach_camera_images(&mut s, path)?;
    Ok(s)
}

/// Reads the PNG images a scene's `cameras` name, relative to the folder of `scene_file` (the scene's JSON or
/// MCAP file). 8-bit or 16-bit RGB, RGBA, grey or grey-alpha; alpha is dropped. Errors name the file and field.
pub fn attach_camera_images(scenario: &mut Scenario, scene_file: &Path) -> Result<(), String> {
    let Some(cams) = scenario.cameras.as_mut() else { return Ok(()) };
    let base = scene_file.parent().unwrap_or(Path::new("."));
    for (i, cam) in cams.cameras.iter_mut().enumerate() {
        let path = base.join(&cam.image);
        let err = |m: String| format!("{}: cameras[{i}].image: {}: {m}", scene_file.display(), path.display());
        let file = std::fs::File::open(&path).map_err(|e| err(format!("cannot read: {e}")))?;
        let mut dec = png::Decoder::new(std::io::BufReader::new(file));
        dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
        let mut reader = dec.read_info().map_err(|e| err(format!("not a PNG image: {e}")))?;
        let mut buf = vec![0; reader.output_buffer_size().ok_or_else(|| err("image too large".into()))?];
        let info = reader.next_frame(&mut buf).map_err(|e| err(format!("corrupt PNG image: {e}")))?;
        let px = &buf[..info.buffer_size()];
        let channels = match info.color_type {
            png::ColorType::Rgb => 3,
            png::ColorType::Rgba => 4,
            png::ColorType::Grayscale => 1,
            png::ColorType::GrayscaleAlpha => 2,
            other => return Err(err(format!("unsupported colour type {other:?}"))),
        };
        let mut rgb = Vec::with_capacity(info.width as usize * info.height as usize * 3);
        for p in px.chunks_exact(channels) {
            if channels >= 3 {
                rgb.extend_from_slice(&p[..3]);
            } else {
                rgb.extend_from_slice(&[p[0], p[0], p[0]]);
            }
        }
        if info.width == 0 || info.height == 0 {
            return Err(err("empty image".into()));
        }
        cam.width = info.width;
        cam.height = info.height;
        cam.rgb = rgb;
    }
    Ok(())
}

/// Loads every scene of a file, in file order: one for a `*.json` file, all messages on `/s2sim/scene` for an
/// MCAP log (`docs/mcap.md`). Any unreadable file or invalid scene fails the whole file, with the file (and the
/// message index) named in the error.
pub fn load_all(path: &Path) -> Result<Vec<Scenario>, String> {
    if !is_mcap_file(path) {
        return load(path).map(|s| vec![s]);
    }
    let messages = scenarios::mcap_io::read_scenes(path)?;
    messages
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let mut s =
                sim::format::parse_scenario(&m.json).map_err(|e| format!("{}: message {i} on /s2sim/scene: {e}", path.display()))?;
            attach_camera_images(&mut s, path)?;
            Ok(s)
        })
        .collect()
}

/// The token used for rows of a file that could not be read: its stem.
pub fn fallback_token(path: &Path) -> String {
    path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| path.display().to_string())
}

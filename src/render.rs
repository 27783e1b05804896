//! `s2sim render`: the three front camera views a camera planner sees when a scene has no images, rendered from
//! the scene (planner::cameras::render) and written as one stitched PNG per scene.

use std::path::PathBuf;

use anyhow::Context;
use planner::cameras::{navsim_front_cameras, render_front_views, stitch, Image};
use planner::PlannerInput;

use crate::inputs::{collect, load_all, Input};

/// `s2sim render`.
#[derive(clap::Args, Debug, Clone)]
pub struct RenderArgs {
    /// Scenario files or folders.
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Output folder (one `<token>.png` per scene: front-left | front | front-right).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Width of each camera's image, px.
    #[arg(long, default_value_t = 512)]
    pub width: u32,
    /// Height, px.
    #[arg(long, default_value_t = 288)]
    pub height: u32,
}

/// Encodes an RGB image as PNG.
pub fn png_bytes(img: &Image) -> anyhow::Result<Vec<u8>> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, img.width, img.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().context("PNG header")?;
        w.write_image_data(&img.rgb).context("PNG data")?;
    }
    Ok(out)
}

/// Writes the rendered views of every scene; returns whether every input was read.
pub fn run_render(args: &RenderArgs) -> anyhow::Result<bool> {
    anyhow::ensure!(args.width > 0 && args.height > 0, "--width and --height must be ≥ 1");
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let cams = navsim_front_cameras(args.width, args.height);
    let mut ok = true;
    let mut n = 0;
    for input in collect(&args.paths) {
        let scenes = match input {
            Input::File(p) => match load_all(&p) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: {e}");
                    ok = false;
                    continue;
                }
            },
            Input::Problem { path, error } => {
                eprintln!("error: {}: {error}", path.display());
                ok = false;
                continue;
            }
        };
        for s in &scenes {
            let view = PlannerInput::agent_view(s);
            let img = stitch(&render_front_views(&view.ego().rear_axle, view.map(), view.agents(), &cams));
            let path = args.out.join(format!("{}.png", sanitize(&s.token)));
            crate::report::write_atomic(&path, &png_bytes(&img)?)
                .with_context(|| format!("writing {}", path.display()))?;
            n += 1;
        }
    }
    eprintln!("render: {n} scene(s) written to {}", args.out.display());
    Ok(ok)
}

fn sanitize(token: &str) -> String {
    token.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' { c } else { '_' }).collect()
}

//! What the model reads of a scene: the three front images stitched side by side with their calibrations, and
//! the ego features. Scenes whose [`PlannerInput`] carries real `cam_l0`, `cam_f0` and `cam_r0` images use them
//! (resized to the configured size, intrinsics scaled to match); otherwise the views are rendered from the scene
//! ([`crate::cameras::render`]) with NAVSIM-like calibrations.

use tch::{Kind, Tensor};

use crate::cameras::{navsim_front_cameras, render_front_views, stitch, CameraCalibration, Image, FRONT_CAMERA_NAMES};
use crate::interface::{PlanError, PlannerInput};

use super::config::ImageConfig;

/// DINOv3 LVD-1689M normalisation (RGB in [0, 1]).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// One scene, ready for batching.
#[derive(Clone, Debug)]
pub struct SceneInput {
    /// `height × 3·width`, cameras in [`FRONT_CAMERA_NAMES`] order.
    pub stitched: Image,
    pub calibrations: Vec<CameraCalibration>,
    pub ego: [f32; crate::ego_mlp::INPUT_DIM],
    /// Whether the views were rendered (no real images in the scene).
    pub rendered: bool,
}

/// The model input of one scene for `config`'s variant: [`scene_input`], or for the ego-state-only control
/// (no image branch) the ego features alone — no views are rendered or resized (an empty image, the NAVSIM-like
/// calibrations; `rendered` is false).
pub fn model_input(input: &PlannerInput, config: &super::config::S2PlannerConfig) -> Result<SceneInput, PlanError> {
    if config.variant().has_images() {
        return scene_input(input, &config.image);
    }
    let (w, h) = (config.image.width_px, config.image.height_px);
    Ok(SceneInput {
        stitched: Image { width: 0, height: 0, rgb: Vec::new() },
        calibrations: navsim_front_cameras(w, h).to_vec(),
        ego: crate::ego_mlp::features(input),
        rendered: false,
    })
}

/// The model input of one scene.
pub fn scene_input(input: &PlannerInput, image: &ImageConfig) -> Result<SceneInput, PlanError> {
    let (w, h) = (image.width_px, image.height_px);
    let ego = crate::ego_mlp::features(input);
    if let Some(cams) = input.cameras() {
        let mut views = Vec::new();
        let mut calibrations = Vec::new();
        for name in FRONT_CAMERA_NAMES {
            let cam = cams.cameras.iter().find(|c| c.name == name).ok_or_else(|| {
                let have: Vec<&str> = cams.cameras.iter().map(|c| c.name.as_str()).collect();
                PlanError::Other(format!(
                    "scene `{}` carries camera images but no `{name}` (it has: {})",
                    input.token(),
                    have.join(", ")
                ))
            })?;
            if cam.rgb.is_empty() {
                return Err(PlanError::Other(format!(
                    "scene `{}`: camera `{name}`'s image `{}` is not loaded (s2sim's scene loader reads it relative to the scene file)",
                    input.token(),
                    cam.image
                )));
            }
            if cam.rgb.len() != cam.width as usize * cam.height as usize * 3 || cam.width == 0 || cam.height == 0 {
                return Err(PlanError::Other(format!(
                    "scene `{}`: camera `{name}` has {} bytes for {} × {} RGB",
                    input.token(),
                    cam.rgb.len(),
                    cam.width,
                    cam.height
                )));
            }
            let full = Image { width: cam.width, height: cam.height, rgb: cam.rgb.clone() };
            views.push(full.resized(w, h));
            calibrations.push(
                CameraCalibration {
                    name: name.to_string(),
                    width_px: cam.width,
                    height_px: cam.height,
                    intrinsics: cam.intrinsics,
                    sensor2lidar_rotation: cam.sensor2lidar_rotation,
                    sensor2lidar_translation: cam.sensor2lidar_translation,
                }
                .resized(w, h),
            );
        }
        return Ok(SceneInput { stitched: stitch(&views), calibrations, ego, rendered: false });
    }
    let calibrations = navsim_front_cameras(w, h).to_vec();
    let views = render_front_views(&input.ego().rear_axle, input.map(), input.agents(), &calibrations);
    Ok(SceneInput { stitched: stitch(&views), calibrations, ego, rendered: true })
}

/// A batch of model inputs.
pub struct Batch {
    /// `[B, 3, H, 3W]`, normalised.
    pub images: Tensor,
    /// `[B, 20]`.
    pub ego: Tensor,
    /// `[B, 3, 3, 4]`.
    pub img_from_ego: Tensor,
    pub width_px: f64,
    pub height_px: f64,
}

impl Batch {
    /// The batch on `device` (shallow copies where the tensors are there already).
    pub fn on(&self, device: tch::Device) -> Batch {
        Batch {
            images: self.images.to_device(device),
            ego: self.ego.to_device(device),
            img_from_ego: self.img_from_ego.to_device(device),
            width_px: self.width_px,
            height_px: self.height_px,
        }
    }
}

/// Stacks scenes (all of one image size) into a batch.
pub fn batch_of(scenes: &[&SceneInput]) -> Batch {
    let b = scenes.len() as i64;
    let (h, w3) = (scenes[0].stitched.height as i64, scenes[0].stitched.width as i64);
    let px: Vec<u8> = scenes.iter().flat_map(|s| s.stitched.rgb.iter().copied()).collect();
    let mean = Tensor::from_slice(&IMAGENET_MEAN).view([1, 3, 1, 1]);
    let std = Tensor::from_slice(&IMAGENET_STD).view([1, 3, 1, 1]);
    let images =
        (Tensor::from_slice(&px).view([b, h, w3, 3]).permute([0, 3, 1, 2]).to_kind(Kind::Float) / 255.0 - mean) / std;
    let ego: Vec<f32> = scenes.iter().flat_map(|s| s.ego).collect();
    let mut p = Vec::with_capacity(scenes.len() * 36);
    for s in scenes {
        for c in &s.calibrations {
            for row in c.img_from_ego() {
                p.extend(row.iter().map(|&v| v as f32));
            }
        }
    }
    let cams = scenes[0].calibrations.len() as i64;
    Batch {
        images: images.contiguous(),
        ego: Tensor::from_slice(&ego).view([b, crate::ego_mlp::INPUT_DIM as i64]),
        img_from_ego: Tensor::from_slice(&p).view([b, cams, 3, 4]),
        width_px: scenes[0].calibrations[0].width_px as f64,
        height_px: scenes[0].calibrations[0].height_px as f64,
    }
}

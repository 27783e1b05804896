//! S²Planner (feature `torch`): the DINOv3 ViT against Hugging Face `transformers` (fixture made by
//! `scripts/make_vit_fixture.py`), official-layout checkpoint loading and its key report, camera-band projection,
//! the no-camera-hit case, gradients reaching every parameter, a short training run on rendered scenes whose loss
//! falls, and identical outputs after save/load.
#![cfg(feature = "torch")]

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use planner::cameras::navsim_front_cameras;
use planner::s2planner::config::{
    AdapterKind, BackboneConfig, BackboneKind, CrossAttentionKind, Precision, S2PlannerConfig, VariantConfig,
};
use planner::s2planner::input::{batch_of, scene_input, SceneInput};
use planner::s2planner::model::S2Planner;
use planner::s2planner::projection::{footprint_points, pillar_anchors, project, stitched_u};
use planner::s2planner::sca::{CameraFeatures, SpatialCrossAttention};
use planner::s2planner::train::{train, TrainOptions, TrainScene};
use planner::s2planner::vit::DinoV3Vit;
use planner::PlannerInput;
use tch::{nn, Kind, Tensor};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

struct TempDir(PathBuf);
impl TempDir {
    fn new(name: &str) -> TempDir {
        let d = std::env::temp_dir().join(format!("s2sim-s2planner-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TempDir(d)
    }
}
impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Held by every test of this file: libtorch's generator is process-wide, and tests that seed it and compare two
/// runs must not see another test draw in between.
fn torch_rng_lock() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// A small configuration for tests: 64 × 32 px per camera, a 3-block ViT, 4 modes, 2 refinement blocks.
fn test_config() -> S2PlannerConfig {
    let mut c = S2PlannerConfig::builtin("tiny").unwrap();
    c.name = "test".into();
    c.image.width_px = 64;
    c.image.height_px = 32;
    c.backbone = BackboneConfig { embed_dim: 32, depth: 3, heads: 2, ffn_dim: 64, taps: vec![0, 1, 2], ..c.backbone };
    c.adapter.conv_inplane = 4;
    c.decoder.d_model = 32;
    c.decoder.heads = 4;
    c.decoder.ffn_dim = 64;
    c.decoder.modes = 4;
    c.decoder.blocks = 2;
    c.validate().unwrap();
    c
}

fn fixture_backbone() -> BackboneConfig {
    BackboneConfig {
        embed_dim: 32,
        depth: 3,
        heads: 2,
        ffn_dim: 64,
        patch_size: 16,
        registers: 4,
        taps: vec![0, 1, 2],
        layer_norm_eps: 1e-5,
        rope_base: 100.0,
        layerscale_init: 1e-5,
        rope_rescale_train: None,
    }
}

fn read_io() -> HashMap<String, Tensor> {
    let t = planner::s2planner::checkpoint::read_safetensors(&fixtures().join("dinov3_tiny_io.safetensors")).unwrap();
    t.into_iter().map(|(k, v)| (k, Tensor::from_slice(&v.data).view(v.shape.as_slice()))).collect()
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f64 {
    assert_eq!(a.size(), b.size());
    (a - b).abs().max().double_value(&[])
}

#[test]
fn vit_forward_matches_transformers_dinov3_within_1e_4() {
    let _rng = torch_rng_lock();
    let io = read_io();
    for file in ["dinov3_tiny_hf.safetensors", "dinov3_tiny_official.safetensors"] {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let cfg = fixture_backbone();
        let vit = DinoV3Vit::new(&vs.root(), &cfg);
        let vars = vs.variables();
        let (layout, report) =
            planner::s2planner::checkpoint::load_backbone(&fixtures().join(file), &vars, 100.0, 16).unwrap();
        assert!(report.is_complete(), "{file}: {}", report.problems());
        assert_eq!(report.loaded.len(), 8 + 15 * 3, "{file} ({layout:?})");
        let out = tch::no_grad(|| vit.forward(&io["pixel_values"], false));
        // Tolerance 1e-4 (the figure): float32 in both, different kernels.
        let d = max_abs_diff(&out.last_hidden_state, &io["last_hidden_state"]);
        assert!(d < 1e-4, "{file}: last_hidden_state differs by {d}");
        for i in 0..3 {
            let d = max_abs_diff(&out.taps[i], &io[&format!("tap.{i}")]);
            assert!(d < 1e-4, "{file}: tap {i} differs by {d}");
        }
        // The check can fail: the output depends on the loaded weights.
        let fresh = DinoV3Vit::new(&nn::VarStore::new(tch::Device::Cpu).root(), &cfg);
        let other = tch::no_grad(|| fresh.forward(&io["pixel_values"], false));
        assert!(max_abs_diff(&other.last_hidden_state, &io["last_hidden_state"]) > 1e-2);
    }
}

#[test]
fn vit_rope_and_masked_key_bias_matter() {
    let _rng = torch_rng_lock();
    // The official fixture stores a non-zero key bias (0.7) that bias_mask must cancel: zero the mask's k third
    // back to one and the output must move away from transformers'.
    let io = read_io();
    let vs = nn::VarStore::new(tch::Device::Cpu);
    let vit = DinoV3Vit::new(&vs.root(), &fixture_backbone());
    let vars = vs.variables();
    planner::s2planner::checkpoint::load_backbone(
        &fixtures().join("dinov3_tiny_official.safetensors"),
        &vars,
        100.0,
        16,
    )
    .unwrap();
    let mask = vars["blocks.0.attn.qkv.bias_mask"].shallow_clone();
    let _ = tch::no_grad(|| mask.shallow_clone().fill_(1.0));
    let out = tch::no_grad(|| vit.forward(&io["pixel_values"], false));
    assert!(max_abs_diff(&out.last_hidden_state, &io["last_hidden_state"]) > 1e-3, "a key bias must change attention");
}

fn random_official_checkpoint(
    model: &S2Planner,
    path: &Path,
    drop: Option<&str>,
    extra: Option<&str>,
    misshape: Option<&str>,
) {
    let vars = model.backbone_vars();
    let mut names: Vec<&String> = vars.keys().collect();
    names.sort();
    let mut blobs: Vec<(String, safetensors::Dtype, Vec<usize>, Vec<u8>)> = Vec::new();
    for n in names {
        if Some(n.as_str()) == drop {
            continue;
        }
        let mut shape: Vec<usize> = vars[n].size().iter().map(|&d| d as usize).collect();
        if Some(n.as_str()) == misshape {
            shape[0] += 1;
        }
        let count: usize = shape.iter().product();
        if n == "rope_embed.periods" {
            // bf16, as the official checkpoints store it.
            let bytes = (0..count)
                .flat_map(|i| ((100f32.powf(i as f32 / count as f32).to_bits() >> 16) as u16).to_le_bytes())
                .collect();
            blobs.push((n.clone(), safetensors::Dtype::BF16, shape, bytes));
        } else {
            let bytes = (0..count).flat_map(|i| (((i * 7919) % 1000) as f32 * 1e-4).to_le_bytes()).collect();
            blobs.push((n.clone(), safetensors::Dtype::F32, shape, bytes));
        }
    }
    if let Some(e) = extra {
        blobs.push((e.to_string(), safetensors::Dtype::F32, vec![2], vec![0; 8]));
    }
    let views: Vec<(String, safetensors::tensor::TensorView)> = blobs
        .iter()
        .map(|(n, dt, s, b)| (n.clone(), safetensors::tensor::TensorView::new(*dt, s.clone(), b).unwrap()))
        .collect();
    safetensors::tensor::serialize_to_file(views, &None, path).unwrap();
}

#[test]
fn synthetic_official_vits16_checkpoint_loads_and_bad_keys_are_named() {
    let _rng = torch_rng_lock();
    let dir = TempDir::new("official");
    let mut model = S2Planner::new(S2PlannerConfig::builtin("s16").unwrap()).unwrap();
    assert_eq!(model.backbone_vars().len(), 188, "the official ViT-S/16 layout has 188 keys");
    let good = dir.0.join("vits16.safetensors");
    random_official_checkpoint(&model, &good, None, None, None);
    let (layout, report) = model.load_backbone(&good).unwrap();
    assert_eq!(format!("{layout:?}"), "Official");
    assert_eq!(report.loaded.len(), 188);
    let w = model.backbone_vars()["blocks.3.mlp.fc1.weight"].get(0).get(1).double_value(&[]);
    assert!((w - 7919.0 % 1000.0 * 1e-4).abs() < 1e-7, "weights copied ({w})");
    let p = model.backbone_vars()["rope_embed.periods"].get(15).double_value(&[]);
    let bf16 = f32::from_bits((100f32.powf(15.0 / 16.0).to_bits() >> 16) << 16) as f64;
    assert_eq!(p, bf16, "bf16 periods widened exactly");

    let bad = dir.0.join("bad.safetensors");
    random_official_checkpoint(
        &model,
        &bad,
        Some("blocks.7.ls2.gamma"),
        Some("head.weight"),
        Some("blocks.2.attn.proj.weight"),
    );
    let e = model.load_backbone(&bad).unwrap_err().to_string();
    assert!(e.contains("missing keys: blocks.7.ls2.gamma"), "{e}");
    assert!(e.contains("unexpected keys: head.weight"), "{e}");
    assert!(e.contains("mis-shaped key blocks.2.attn.proj.weight: expected [384, 384], file has [385, 384]"), "{e}");
    let e = S2Planner::new(test_config()).unwrap().load_backbone(&good).unwrap_err().to_string();
    assert!(e.contains("mis-shaped key"), "a ViT-S file does not fit a smaller backbone: {e}");
}

#[test]
fn projection_into_camera_bands() {
    let _rng = torch_rng_lock();
    let cams = navsim_front_cameras(512, 288);
    // Ahead: the front camera only, at its band's centre; in stitched coordinates the middle of the image.
    let ahead = [30.0, 0.0, 1.5];
    let uv = cams[1].project_normalized(ahead).expect("front camera sees it");
    assert!((uv[0] - 0.5).abs() < 0.02, "{uv:?}");
    assert!((stitched_u(1, uv[0], 3) - 0.5).abs() < 0.01);
    assert!(cams[0].project_normalized(ahead).is_none() && cams[2].project_normalized(ahead).is_none());
    // Front-left and front-right points land in their own bands' images.
    assert!(cams[0].project_normalized([10.0, 10.0, 1.0]).is_some());
    assert!(cams[2].project_normalized([10.0, -10.0, 1.0]).is_some());
    // Behind: invalid everywhere.
    for c in &cams {
        assert!(c.project_normalized([-20.0, 0.0, 1.5]).is_none());
    }
    // The tensor projection agrees with the f64 one.
    let pts = [[30.0f32, 0.0, 1.5], [10.0, 10.0, 1.0], [-20.0, 0.0, 1.5], [12.0, -3.0, 0.0]];
    let t = Tensor::from_slice(&pts.concat()).view([1, 1, 4, 3]);
    let p: Vec<f32> = cams.iter().flat_map(|c| c.img_from_ego().concat().into_iter().map(|v| v as f32)).collect();
    let (uv, valid) = project(&t, &Tensor::from_slice(&p).view([1, 3, 3, 4]), 512.0, 288.0);
    for (ci, c) in cams.iter().enumerate() {
        for (pi, q) in pts.iter().enumerate() {
            let want = c.project_normalized([q[0] as f64, q[1] as f64, q[2] as f64]);
            let v = valid.get(0).get(ci as i64).get(0).get(pi as i64).int64_value(&[]) != 0;
            assert_eq!(v, want.is_some(), "camera {ci} point {pi}");
            if let Some(w) = want {
                let u = uv.get(0).get(ci as i64).get(0).get(pi as i64).get(0).double_value(&[]);
                assert!((u - w[0]).abs() < 1e-4);
            }
        }
    }
}

#[test]
fn references_are_waypoint_and_footprint_corners_at_every_height() {
    let _rng = torch_rng_lock();
    let traj = Tensor::from_slice(&[10f32, 2.0, std::f32::consts::FRAC_PI_2]).view([1, 1, 1, 3]);
    let pts = footprint_points(&traj, 2.0, 1.0, 1.5);
    let v: Vec<f32> = Vec::try_from(pts.flatten(0, -1)).unwrap();
    // waypoint, then FL, FR, RR, RL about the centre (10, 3.5) facing +y.
    let want = [10.0, 2.0, 9.0, 5.5, 11.0, 5.5, 11.0, 1.5, 9.0, 1.5];
    for (a, b) in v.iter().zip(want) {
        assert!((a - b).abs() < 1e-5, "{v:?}");
    }
    let a = pillar_anchors(&pts, &[0.0, 1.0, 2.0]);
    assert_eq!(a.size(), vec![1, 1, 15, 3]);
    let z: Vec<f32> = Vec::try_from(a.select(3, 2).flatten(0, -1)).unwrap();
    assert_eq!(&z[..6], &[0.0, 1.0, 2.0, 0.0, 1.0, 2.0]);
}

#[test]
fn no_camera_hit_leaves_the_query_unchanged() {
    let _rng = torch_rng_lock();
    tch::manual_seed(0);
    let cfg = test_config();
    let vs = nn::VarStore::new(tch::Device::Cpu);
    let sca = SpatialCrossAttention::new(&vs.root(), &cfg.decoder, 3, CrossAttentionKind::Deformable);
    let cams = navsim_front_cameras(64, 32);
    let p: Vec<f32> = cams.iter().flat_map(|c| c.img_from_ego().concat().into_iter().map(|v| v as f32)).collect();
    let p = Tensor::from_slice(&p).view([1, 3, 3, 4]);
    let d = cfg.decoder.d_model as i64;
    let levels = [
        Tensor::randn([1, d, 4, 24], (Kind::Float, tch::Device::Cpu)),
        Tensor::randn([1, d, 2, 12], (Kind::Float, tch::Device::Cpu)),
        Tensor::randn([1, d, 1, 6], (Kind::Float, tch::Device::Cpu)),
    ];
    let feats = CameraFeatures { levels: &levels, img_from_ego: &p, width_px: 64.0, height_px: 32.0 };
    let (m, l) = (cfg.decoder.modes as i64, cfg.decoder.waypoints as i64);
    let q = Tensor::randn([1, m * l, d], (Kind::Float, tch::Device::Cpu));
    // Every waypoint far behind the car: no anchor is seen by any camera.
    let behind = Tensor::from_slice(&[-60f32, 0.0, 0.0]).view([1, 1, 1, 3]).expand([1, m, l, 3], false).contiguous();
    let (out, hit) = tch::no_grad(|| sca.forward(&q, &behind, &feats));
    assert_eq!(hit.sum(Kind::Float).double_value(&[]), 0.0);
    assert_eq!(max_abs_diff(&out, &q), 0.0, "no camera hit: the query passes unchanged");
    // Ahead: the front camera is hit and the query changes.
    let ahead = Tensor::from_slice(&[15f32, 0.0, 0.0]).view([1, 1, 1, 3]).expand([1, m, l, 3], false).contiguous();
    let (out, hit) = tch::no_grad(|| sca.forward(&q, &ahead, &feats));
    assert_eq!(hit.get(0).get(1).sum(Kind::Float).double_value(&[]), (m * l) as f64, "front camera hit by every query");
    assert!(max_abs_diff(&out, &q) > 1e-4);
}

/// `n` scenes over 4 logs (`planner::training_scenes`: curvature ±0.04, a 250 × 60 m road, a car parked at
/// y = 6 m), speeds, gaps and commands varied deterministically.
fn scenes(n: usize) -> Vec<sim::Scenario> {
    let cmds = ["left", "straight", "right"];
    (0..n)
        .map(|i| {
            let v = 3.0 + (i * 5 % 11) as f64;
            let gap = 12.0 + (i * 13 % 30) as f64;
            let mut a =
                planner::training_scenes::ArcScene::new(format!("s{i:03}"), format!("log{}", i % 4), v, cmds[i % 3]);
            a.curvature_per_m = 0.04;
            a.road_from_m = -50.0;
            a.road_half_width_m = 30.0;
            a.parked_car_m = Some([gap, 6.0]);
            a.scenario()
        })
        .collect()
}

fn prepared(cfg: &S2PlannerConfig, ss: &[sim::Scenario]) -> Vec<SceneInput> {
    ss.iter().map(|s| scene_input(&PlannerInput::agent_view(s), &cfg.image).unwrap()).collect()
}

#[test]
fn gradients_reach_every_parameter() {
    let _rng = torch_rng_lock();
    tch::manual_seed(1);
    let cfg = test_config();
    let model = S2Planner::new(cfg.clone()).unwrap();
    let ss = scenes(2);
    let inputs = prepared(&cfg, &ss);
    let refs: Vec<&SceneInput> = inputs.iter().collect();
    let batch = batch_of(&refs);
    let gt: Vec<f32> = ss.iter().flat_map(|s| planner::ego_mlp::sample_from(s).unwrap().target).collect();
    let gt = Tensor::from_slice(&gt).view([2, 8, 3]);
    let mut opt = tch::nn::OptimizerConfig::build(nn::AdamW::default(), model.var_store(), 1e-3).unwrap();
    // One step first: zero-initialised layers (deformable offsets and weights) block gradients to what feeds
    // them until they move, as in Deformable-DETR.
    for step in 0..2 {
        let o = model.forward(&batch, true).decoder;
        let l = planner::s2planner::loss::loss(&cfg.loss, &o.coarse, &o.stages, &o.scores, &gt);
        opt.zero_grad();
        l.total.backward();
        if step == 0 {
            opt.step();
        }
    }
    let mut dead = Vec::new();
    let vars = model.var_store().variables();
    let mut names: Vec<&String> = vars.keys().collect();
    names.sort();
    let mut trainable = 0;
    for n in names {
        let v = &vars[n];
        if !v.requires_grad() {
            continue;
        }
        trainable += 1;
        let g = v.grad();
        if !g.defined() || g.abs().sum(Kind::Float).double_value(&[]) == 0.0 {
            dead.push(n.clone());
        }
    }
    assert!(trainable > 100, "{trainable}");
    assert!(dead.is_empty(), "parameters without gradient: {dead:?}");
    // Buffers stay out of training.
    for b in ["backbone.mask_token", "backbone.rope_embed.periods", "backbone.blocks.0.attn.qkv.bias_mask"] {
        assert!(!vars[b].requires_grad(), "{b}");
    }
}

#[test]
fn short_training_on_rendered_scenes_lowers_the_loss_and_save_load_is_identical() {
    let _rng = torch_rng_lock();
    tch::manual_seed(2);
    tch::set_num_threads(1);
    let cfg = test_config();
    let mut model = S2Planner::new(cfg.clone()).unwrap();
    let ss = scenes(24);
    let inputs = prepared(&cfg, &ss);
    assert!(inputs.iter().all(|i| i.rendered));
    let samples: Vec<_> = ss.iter().map(|s| planner::ego_mlp::sample_from(s).unwrap()).collect();
    let split = planner::ego_mlp::split_by_log(&samples, 0, 0.3).unwrap();
    let data: Vec<TrainScene> =
        samples.into_iter().zip(inputs).map(|(sample, input)| TrainScene { sample, input }).collect();
    let opts = TrainOptions {
        epochs: 16,
        batch_size: 8,
        learning_rate: 3e-3,
        final_learning_rate: None,
        ..TrainOptions::from_config(&cfg.training, 0)
    };
    let mut logs = Vec::new();
    let history = train(&mut model, &data, &split, &opts, None, &mut |e| logs.push(e.clone())).unwrap();
    assert_eq!(history.len(), 16);
    let (first, last) = (history[0].train_loss, history[15].train_loss);
    assert!(
        last < 0.8 * first,
        "training loss {first} → {last}: {:?}",
        history.iter().map(|e| e.train_loss).collect::<Vec<_>>()
    );
    let t = model.meta().training.clone().unwrap();
    assert!(t.best_val_loss < t.initial_val_loss && t.rendered_views);

    // Save → load → identical plans (bit for bit) and identical variables.
    let dir = TempDir::new("saveload");
    let path = dir.0.join("m.safetensors");
    model.save(&path).unwrap();
    let back = S2Planner::load(&path).unwrap();
    assert_eq!(back.meta(), model.meta());
    let refs: Vec<&SceneInput> = data.iter().take(5).map(|d| &d.input).collect();
    let b = batch_of(&refs);
    assert_eq!(model.plan(&b), back.plan(&b));
    let (a, z) = (model.var_store().variables(), back.var_store().variables());
    assert_eq!(a.len(), z.len());
    for (k, v) in &a {
        assert_eq!(max_abs_diff(v, &z[k]), 0.0, "{k}");
    }
    // A damaged file is refused with the tensor named.
    let bad = dir.0.join("bad.safetensors");
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
    assert!(S2Planner::load(&bad).unwrap_err().to_string().contains("not a safetensors file"));
}

#[test]
fn planner_plans_a_scene_through_the_interface() {
    let _rng = torch_rng_lock();
    tch::manual_seed(3);
    let model = S2Planner::new(test_config()).unwrap();
    let p = planner::s2planner::S2PlannerPlanner::from_model(model);
    let ss = scenes(3);
    let refs: Vec<&sim::Scenario> = ss.iter().collect();
    let out = planner::plan_scenarios(&p, &refs, None);
    assert_eq!(out.len(), 3);
    for r in &out {
        let t = r.as_ref().unwrap();
        assert_eq!(t.poses.len(), 8);
    }
    // One scene alone plans the same as in a batch.
    let one = planner::plan_scenario(&p, &ss[1], None).unwrap();
    let a = &out[1].as_ref().unwrap().poses;
    for (x, y) in a.iter().zip(&one.poses) {
        assert!((x.x - y.x).abs() < 1e-4 && (x.y - y.y).abs() < 1e-4);
    }
}

#[test]
fn real_camera_images_replace_rendered_views() {
    let _rng = torch_rng_lock();
    let cfg = test_config();
    let mut s = scenes(1).remove(0);
    let full = navsim_front_cameras(192, 108);
    let colours = [[200u8, 0, 0], [0, 200, 0], [0, 0, 200]];
    let cams: Vec<planner::interface::Camera> = full
        .iter()
        .zip(colours)
        .map(|(c, rgb)| planner::interface::Camera {
            name: c.name.clone(),
            image: format!("{}.png", c.name),
            width: 192,
            height: 108,
            rgb: rgb.iter().copied().cycle().take(192 * 108 * 3).collect(),
            intrinsics: c.intrinsics,
            sensor2lidar_rotation: c.sensor2lidar_rotation,
            sensor2lidar_translation: c.sensor2lidar_translation,
            distortion: Vec::new(),
        })
        .collect();
    s.cameras = Some(planner::interface::CameraInputs { cameras: cams.clone() });
    let input = scene_input(&PlannerInput::agent_view(&s), &cfg.image).unwrap();
    assert!(!input.rendered);
    let w = cfg.image.width_px;
    for (band, rgb) in colours.iter().enumerate() {
        assert_eq!(&input.stitched.pixel(band as u32 * w + w / 2, 16), rgb, "band {band} holds camera {band}'s image");
    }
    // Calibrations follow the resize: 192 × 108 → 64 × 32 equals NAVSIM's cameras built for 64 × 32.
    for (got, want) in input.calibrations.iter().zip(navsim_front_cameras(64, 32)) {
        for i in 0..3 {
            for j in 0..3 {
                assert!((got.intrinsics[i][j] - want.intrinsics[i][j]).abs() < 1e-9);
            }
        }
    }
    // Without them the views are rendered, and differ.
    let mut plain = s.clone();
    plain.cameras = None;
    let rendered = scene_input(&PlannerInput::agent_view(&plain), &cfg.image).unwrap();
    assert!(rendered.rendered && rendered.stitched != input.stitched);
    // A missing front-right camera and an unloaded image are errors that say so.
    let mut two = s.clone();
    two.cameras.as_mut().unwrap().cameras.pop();
    let e = scene_input(&PlannerInput::agent_view(&two), &cfg.image).unwrap_err().to_string();
    assert!(e.contains("no `cam_r0`"), "{e}");
    let mut unloaded = s.clone();
    unloaded.cameras.as_mut().unwrap().cameras[1].rgb.clear();
    let e = scene_input(&PlannerInput::agent_view(&unloaded), &cfg.image).unwrap_err().to_string();
    assert!(e.contains("`cam_f0`'s image `cam_f0.png` is not loaded"), "{e}");
}

#[test]
fn polynomial_learning_rate_decay() {
    let _rng = torch_rng_lock();
    use planner::s2planner::train::learning_rate_at;
    let mut o = TrainOptions {
        learning_rate: 1e-4,
        final_learning_rate: None,
        decay_power: 1.0,
        ..TrainOptions::from_config(&test_config().training, 0)
    };
    assert_eq!(learning_rate_at(&o, 50, 100), 1e-4);
    o.final_learning_rate = Some(1e-5);
    assert!((learning_rate_at(&o, 0, 100) - 1e-4).abs() < 1e-18);
    assert!((learning_rate_at(&o, 50, 100) - 5.5e-5).abs() < 1e-15);
    assert!((learning_rate_at(&o, 100, 100) - 1e-5).abs() < 1e-18);
    o.decay_power = 2.0;
    assert!((learning_rate_at(&o, 50, 100) - (9e-5 * 0.25 + 1e-5)).abs() < 1e-15);
}

/// Trainable parameters whose name starts with `prefix`.
fn params_under(m: &S2Planner, pred: impl Fn(&str) -> bool) -> usize {
    m.var_store().variables().iter().filter(|(k, v)| v.requires_grad() && pred(k)).map(|(_, v)| v.numel()).sum()
}

/// Each switch of the paper's ablations and the ego-state-only control builds, trains (one epoch of one optimiser
/// step) and has exactly the parameters it should: the ego-only control is the decoder without SCA, the ResNet
/// torchvision's ResNet-34 without its classifier, the adapter-free levels one 1 × 1 projection + batch norm per
/// level, dense cross-attention four projections where deformable attention had its sampling layers.
#[test]
fn each_variant_builds_trains_one_step_and_has_the_expected_parameters() {
    let _rng = torch_rng_lock();
    tch::set_num_threads(1);
    let base = test_config();
    let with = |f: &dyn Fn(&mut VariantConfig)| {
        let mut c = base.clone();
        let mut v = c.variant();
        f(&mut v);
        c.variant = Some(v);
        c.validate().unwrap();
        c
    };
    let ss = scenes(8);
    let samples: Vec<_> = ss.iter().map(|s| planner::ego_mlp::sample_from(s).unwrap()).collect();
    let split = planner::ego_mlp::split_by_log(&samples, 0, 0.3).unwrap();
    let build = |c: &S2PlannerConfig| {
        tch::manual_seed(7);
        let mut m = S2Planner::new(c.clone()).unwrap();
        let data: Vec<TrainScene> =
            samples.iter().cloned().zip(prepared(c, &ss)).map(|(sample, input)| TrainScene { sample, input }).collect();
        let before = m.var_store().variables()["decoder.traj_tokens"].copy();
        let opts = TrainOptions { epochs: 1, batch_size: 8, ..TrainOptions::from_config(&c.training, 0) };
        let h = train(&mut m, &data, &split, &opts, None, &mut |_| {}).unwrap();
        assert!(h[0].train_loss.is_finite() && h[0].val_loss.is_finite(), "{}: {h:?}", c.name);
        let after = &m.var_store().variables()["decoder.traj_tokens"];
        assert!(max_abs_diff(&before, after) > 0.0, "{}: one step changed nothing", c.name);
        m
    };
    let paper = build(&base);
    assert_eq!(base.variant(), VariantConfig::paper());
    let part = |m: &S2Planner, name: &str| m.parameters_by_part().into_iter().find(|p| p.0 == name).map_or(0, |p| p.1);
    let d = base.decoder.d_model;
    let sca = |m: &S2Planner| {
        params_under(m, |k| k.starts_with("decoder.") && (k.contains(".sca.") || k.contains(".norm2.")))
    };

    let ego = build(&with(&|v| v.backbone = BackboneKind::None));
    assert_eq!((part(&ego, "backbone"), part(&ego, "adapter"), sca(&ego)), (0, 0, 0));
    assert_eq!(part(&ego, "decoder"), part(&paper, "decoder") - sca(&paper));
    assert!(ego.backbone().is_none() && paper.backbone().is_some());

    let resnet = build(&with(&|v| v.backbone = BackboneKind::Resnet34));
    assert_eq!(part(&resnet, "backbone"), 21_797_672 - 513_000, "torchvision resnet34 without fc");
    let dv = base.backbone.embed_dim;
    assert_eq!(part(&resnet, "adapter"), part(&paper, "adapter") + (128 + 256 + 512 - 3 * dv) * d);

    let projection = build(&with(&|v| v.adapter = AdapterKind::Projection));
    assert_eq!(part(&projection, "adapter"), 3 * (dv * d + 2 * d));
    assert_eq!(part(&projection, "backbone"), part(&paper, "backbone"));

    let dense = build(&with(&|v| v.cross_attention = CrossAttentionKind::Dense));
    let blocks = base.decoder.blocks;
    assert_eq!(sca(&dense), blocks * (5 * (d * d + d) + 2 * d), "dense q, k, v, o + output projection + LN");
    assert_eq!(part(&dense, "decoder") - sca(&dense), part(&paper, "decoder") - sca(&paper));

    // The ablation chain of the paper's table: A0 ResNet without STA and deformable attention.
    let a0 = build(&with(&|v| {
        v.backbone = BackboneKind::Resnet34;
        v.adapter = AdapterKind::Projection;
        v.cross_attention = CrossAttentionKind::Dense;
    }));
    assert_eq!(part(&a0, "adapter"), (128 + 256 + 512) * d + 3 * 2 * d);
    assert_eq!(S2PlannerConfig::builtin("tiny+resnet34+no-sta+dense").unwrap().variant(), a0.config().variant());

    // The constant-velocity prior: same parameters; untrained plans start on the constant-velocity line with it,
    // at the ego without it.
    tch::manual_seed(7);
    let cv = S2Planner::new(with(&|v| v.constant_velocity_prior = true)).unwrap();
    tch::manual_seed(7);
    let no_cv = S2Planner::new(base.clone()).unwrap();
    assert_eq!(cv.num_parameters(), no_cv.num_parameters());
    let inputs = prepared(&base, &ss[..2]);
    let b = batch_of(&inputs.iter().collect::<Vec<_>>());
    for (i, s) in ss[..2].iter().enumerate() {
        let v = s.ego.vx_mps;
        let (x_cv, x_no) = (cv.plan(&b)[i][21], no_cv.plan(&b)[i][21]);
        assert!((x_cv as f64 - 4.0 * v).abs() < 1.0 && x_no.abs() < 1.0, "v {v}: {x_cv} / {x_no}");
    }
}

/// Every trainable variable's gradient after one loss backward pass (`None`: no gradient reached it).
fn gradients_of_one_step(
    model: &S2Planner,
    batch: &planner::s2planner::input::Batch,
    gt: &Tensor,
    checkpoint: bool,
    precision: Precision,
) -> (f64, Vec<(String, Option<Tensor>)>) {
    let vars = model.var_store().variables();
    for v in vars.values() {
        let mut g = v.grad();
        if g.defined() {
            let _ = g.zero_();
        }
    }
    let (o, replay) = if checkpoint {
        model.forward_checkpointed(batch, true, precision)
    } else {
        (model.forward_in(batch, true, precision), None)
    };
    let cfg = model.config();
    let l = planner::s2planner::loss::loss(&cfg.loss, &o.decoder.coarse, &o.decoder.stages, &o.decoder.scores, gt);
    l.total.backward();
    if let Some(r) = replay {
        r.backward(model.backbone().unwrap());
    }
    let mut names: Vec<&String> = vars.keys().filter(|k| vars[*k].requires_grad()).collect();
    names.sort();
    let grads = names
        .into_iter()
        .map(|n| {
            let g = vars[n].grad();
            (n.clone(), g.defined().then(|| g.copy()))
        })
        .collect();
    (l.total.double_value(&[]), grads)
}

/// Gradient checkpointing of the ViT blocks gives bit for bit the gradients of the plain backward pass, for every
/// parameter (blocks after the last tap, which reach no loss, get none either way), and draws from libtorch's
/// generator exactly what the plain pass draws (RoPE's random rescale is on here).
#[test]
fn vit_block_checkpointing_gives_the_plain_gradients() {
    let _rng = torch_rng_lock();
    tch::set_num_threads(1);
    let mut cfg = test_config();
    cfg.backbone.depth = 4; // taps 0, 1, 2: block 3 feeds nothing
    cfg.backbone.rope_rescale_train = Some(2.0);
    cfg.validate().unwrap();
    tch::manual_seed(11);
    let model = S2Planner::new(cfg.clone()).unwrap();
    let ss = scenes(3);
    let inputs = prepared(&cfg, &ss);
    let refs: Vec<&SceneInput> = inputs.iter().collect();
    let batch = batch_of(&refs);
    let gt: Vec<f32> = ss.iter().flat_map(|s| planner::ego_mlp::sample_from(s).unwrap().target).collect();
    let gt = Tensor::from_slice(&gt).view([3, 8, 3]);
    // One AdamW step first, so that the zero-initialised deformable layers pass gradients on.
    let mut opt = tch::nn::OptimizerConfig::build(nn::AdamW::default(), model.var_store(), 1e-3).unwrap();
    let _ = gradients_of_one_step(&model, &batch, &gt, false, Precision::Fp32);
    opt.step();
    for precision in [Precision::Fp32, Precision::Bf16] {
        tch::manual_seed(5);
        let (plain_loss, plain) = gradients_of_one_step(&model, &batch, &gt, false, precision);
        let plain_next = Tensor::rand([4], (Kind::Float, tch::Device::Cpu));
        tch::manual_seed(5);
        let (ckpt_loss, ckpt) = gradients_of_one_step(&model, &batch, &gt, true, precision);
        let ckpt_next = Tensor::rand([4], (Kind::Float, tch::Device::Cpu));
        assert_eq!(plain_loss.to_bits(), ckpt_loss.to_bits(), "{precision:?}: loss");
        assert!(plain_next.equal(&ckpt_next), "{precision:?}: the replay drew from the generator");
        let mut compared = 0;
        for ((name, a), (_, b)) in plain.iter().zip(&ckpt) {
            match (a, b) {
                (Some(a), Some(b)) => {
                    assert!(a.equal(b), "{precision:?}: {name}: max |Δ| {}", max_abs_diff(a, b));
                    compared += 1;
                }
                (None, None) => {}
                _ => {
                    panic!("{precision:?}: {name}: a gradient on one side only ({:?}, {:?})", a.is_some(), b.is_some())
                }
            }
        }
        let backbone_grads = plain.iter().filter(|(n, g)| n.starts_with("backbone.") && g.is_some()).count();
        assert!(
            compared > 100 && backbone_grads > 20,
            "{compared} gradients compared, {backbone_grads} in the backbone"
        );
        let unreached = plain.iter().filter(|(n, g)| n.starts_with("backbone.blocks.3.") && g.is_none()).count();
        assert!(unreached > 0, "block 3 feeds no tap");
    }
    // Through `train`: the same weights after two epochs with and without checkpointing.
    let samples: Vec<_> = ss.iter().chain(&scenes(8)[3..]).map(|s| planner::ego_mlp::sample_from(s).unwrap()).collect();
    let all: Vec<sim::Scenario> = ss.iter().cloned().chain(scenes(8)[3..].iter().cloned()).collect();
    let split = planner::ego_mlp::split_by_log(&samples, 0, 0.3).unwrap();
    let weights = |checkpoint: bool| {
        tch::manual_seed(3);
        let mut m = S2Planner::new(cfg.clone()).unwrap();
        let data: Vec<TrainScene> = samples
            .iter()
            .cloned()
            .zip(prepared(&cfg, &all))
            .map(|(sample, input)| TrainScene { sample, input })
            .collect();
        let opts = TrainOptions {
            epochs: 2,
            batch_size: 3,
            checkpoint_vit_blocks: checkpoint,
            ..TrainOptions::from_config(&cfg.training, 0)
        };
        train(&mut m, &data, &split, &opts, None, &mut |_| {}).unwrap();
        m.var_store().variables()
    };
    let (a, b) = (weights(false), weights(true));
    for (k, v) in &a {
        assert!(v.equal(&b[k]), "{k}: max |Δ| {}", max_abs_diff(v, &b[k]));
    }
}

/// `bf16` runs the ViT's products in bfloat16: its maps differ from float32 by bfloat16's rounding (more than
/// nothing, less than 5 % of their spread), the loss stays within 2 %, the gradients are finite and point the same
/// way (cosine > 0.98 over the backbone), and the weights a training step leaves are still float32.
#[test]
fn bf16_vit_products_stay_close_to_fp32_and_leave_float32_weights() {
    let _rng = torch_rng_lock();
    tch::set_num_threads(1);
    let cfg = test_config();
    tch::manual_seed(12);
    let model = S2Planner::new(cfg.clone()).unwrap();
    let ss = scenes(4);
    let inputs = prepared(&cfg, &ss);
    let refs: Vec<&SceneInput> = inputs.iter().collect();
    let batch = batch_of(&refs);
    let vit = model.backbone().unwrap();
    let (f32_taps, bf16_taps) = tch::no_grad(|| {
        (
            vit.forward_in(&batch.images, false, Precision::Fp32).taps,
            vit.forward_in(&batch.images, false, Precision::Bf16).taps,
        )
    });
    for (a, b) in f32_taps.iter().zip(&bf16_taps) {
        assert_eq!(b.kind(), Kind::Float);
        let spread = a.std(false).double_value(&[]);
        let d = max_abs_diff(a, b);
        assert!(d > 0.0 && d < 0.05 * spread, "max |Δ| {d}, spread {spread}");
    }
    let gt: Vec<f32> = ss.iter().flat_map(|s| planner::ego_mlp::sample_from(s).unwrap().target).collect();
    let gt = Tensor::from_slice(&gt).view([4, 8, 3]);
    let mut opt = tch::nn::OptimizerConfig::build(nn::AdamW::default(), model.var_store(), 1e-3).unwrap();
    let _ = gradients_of_one_step(&model, &batch, &gt, false, Precision::Fp32);
    opt.step();
    let (l32, g32) = gradients_of_one_step(&model, &batch, &gt, false, Precision::Fp32);
    let (l16, g16) = gradients_of_one_step(&model, &batch, &gt, false, Precision::Bf16);
    assert!((l16 - l32).abs() < 0.02 * l32.abs(), "loss {l32} (fp32) vs {l16} (bf16)");
    let flat = |g: &[(String, Option<Tensor>)]| {
        let parts: Vec<Tensor> = g
            .iter()
            .filter(|(n, _)| n.starts_with("backbone."))
            .filter_map(|(_, t)| t.as_ref().map(|t| t.flatten(0, -1)))
            .collect();
        Tensor::cat(&parts, 0)
    };
    let (a, b) = (flat(&g32), flat(&g16));
    assert!(b.isfinite().all().int64_value(&[]) == 1, "bf16 gradients not finite");
    let cos = (&a * &b).sum(Kind::Double).double_value(&[]) / (a.norm().double_value(&[]) * b.norm().double_value(&[]));
    assert!(cos > 0.98, "cosine of the backbone gradients {cos}");
    // A training run in bf16: float32 weights, finite losses, moved.
    let samples: Vec<_> = ss.iter().map(|s| planner::ego_mlp::sample_from(s).unwrap()).collect();
    let split = planner::ego_mlp::split_by_log(&samples, 0, 0.3).unwrap();
    let mut m = S2Planner::new(cfg.clone()).unwrap();
    let before = m.var_store().variables()["backbone.blocks.0.attn.qkv.weight"].copy();
    let data: Vec<TrainScene> =
        samples.iter().cloned().zip(inputs).map(|(sample, input)| TrainScene { sample, input }).collect();
    let opts = TrainOptions {
        epochs: 2,
        batch_size: 2,
        precision: Precision::Bf16,
        ..TrainOptions::from_config(&cfg.training, 0)
    };
    let h = train(&mut m, &data, &split, &opts, None, &mut |_| {}).unwrap();
    assert!(h.iter().all(|e| e.train_loss.is_finite() && e.val_loss.is_finite()), "{h:?}");
    let vars = m.var_store().variables();
    assert!(vars.values().all(|v| v.kind() == Kind::Float), "a weight left float32");
    assert!(max_abs_diff(&before, &vars["backbone.blocks.0.attn.qkv.weight"]) > 0.0);
}

/// Checkpointing and bf16 concern the ViT: a configuration without one says so, naming the field.
#[test]
fn vit_training_options_need_the_vit() {
    let _rng = torch_rng_lock();
    for (backbone, field) in [(BackboneKind::Resnet34, "checkpoint_vit_blocks"), (BackboneKind::None, "precision")] {
        let mut c = test_config();
        let mut v = c.variant();
        v.backbone = backbone;
        c.variant = Some(v);
        c.validate().unwrap();
        if field == "precision" {
            c.training.precision = Precision::Bf16;
        } else {
            c.training.checkpoint_vit_blocks = true;
        }
        let e = c.validate().unwrap_err();
        assert_eq!(e.field, format!("training.{field}"), "{e}");
    }
}

/// The replay on the backbone alone, with a loss on every tap and on the final state (the last block is a tap
/// here, so the last hidden state reaches the loss twice): the same parameter gradients as the plain pass.
#[test]
fn vit_replay_sums_both_uses_of_the_last_state() {
    let _rng = torch_rng_lock();
    tch::set_num_threads(1);
    let cfg = test_config().backbone;
    assert_eq!(cfg.taps.last(), Some(&(cfg.depth - 1)));
    tch::manual_seed(21);
    let vs = nn::VarStore::new(tch::Device::Cpu);
    let vit = DinoV3Vit::new(&vs.root(), &cfg);
    let images = Tensor::randn([2, 3, 32, 64], (Kind::Float, tch::Device::Cpu));
    let loss_of = |o: &planner::s2planner::vit::VitOutput| {
        let taps: Vec<Tensor> =
            o.taps.iter().enumerate().map(|(i, t)| t.square().sum(Kind::Float) * (i + 1) as f64).collect();
        Tensor::stack(&taps, 0).sum(Kind::Float) + o.last_hidden_state.pow_tensor_scalar(3).sum(Kind::Float)
    };
    let grads = |checkpoint: bool| {
        for v in vs.trainable_variables() {
            let mut g = v.grad();
            if g.defined() {
                let _ = g.zero_();
            }
        }
        if checkpoint {
            let (o, replay) = vit.forward_checkpointed(&images, true, Precision::Fp32);
            loss_of(&o).backward();
            replay.backward(&vit);
        } else {
            loss_of(&vit.forward(&images, true)).backward();
        }
        let mut named: Vec<(String, Tensor)> = vs.variables().into_iter().filter(|(_, v)| v.requires_grad()).collect();
        named.sort_by(|a, b| a.0.cmp(&b.0));
        named.into_iter().map(|(n, v)| (n, v.grad().copy())).collect::<Vec<_>>()
    };
    let (plain, ckpt) = (grads(false), grads(true));
    for ((name, a), (_, b)) in plain.iter().zip(&ckpt) {
        assert!(a.defined() && b.defined(), "{name}");
        assert!(
            max_abs_diff(a, b) <= 1e-6 * (1.0 + a.abs().max().double_value(&[])),
            "{name}: max |Δ| {}",
            max_abs_diff(a, b)
        );
    }
}

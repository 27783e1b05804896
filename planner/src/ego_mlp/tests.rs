//! Tests of the learned planner (feature `torch`).

use super::train::stack;
use super::*;

/// A scene of `crate::training_scenes` (curvature ±0.03, road 300 × 200 m) heading `heading` at `v` m/s.
pub(crate) fn scene(token: &str, log: &str, v: f64, heading: f64, cmd: &str) -> Scenario {
    let mut a = crate::training_scenes::ArcScene::new(token, log, v, cmd);
    a.heading_rad = heading;
    a.scenario()
}

/// `n` scenes over 4 logs, speeds and commands varied deterministically.
pub(crate) fn samples(n: usize) -> Vec<Sample> {
    let cmds = ["left", "straight", "right"];
    (0..n)
        .map(|i| {
            let v = 2.0 + (i * 7 % 13) as f64;
            let s = scene(&format!("s{i:03}"), &format!("log{}", i % 4), v, 0.1 * (i % 5) as f64, cmds[i % 3]);
            sample_from(&s).unwrap()
        })
        .collect()
}

fn small_opts(epochs: usize) -> TrainOptions {
    TrainOptions {
        epochs,
        seed: 7,
        val_fraction: 0.25,
        hidden_dim: 32,
        hidden_layers: 2,
        batch_size: 16,
        ..Default::default()
    }
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("s2sim-ego-mlp-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn features_are_in_the_ego_frame() {
    // The world heading does not matter: history, velocity and command are ego-frame / body-frame quantities.
    let a = features(&PlannerInput::agent_view(&scene("a", "l", 8.0, 0.0, "left")));
    let b = features(&PlannerInput::agent_view(&scene("b", "l", 8.0, 1.3, "left")));
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() < 1e-4, "{a:?} vs {b:?}");
    }
    assert_eq!(a[0], -12.0); // oldest history pose: 1.5 s back at 8 m/s
    assert_eq!(a[12], 8.0);
    assert_eq!(&a[16..], &[1.0, 0.0, 0.0, 0.0]);
    assert_eq!(input_feature_names().len(), INPUT_DIM);
}

#[test]
fn split_is_log_disjoint_and_deterministic() {
    let s = samples(40);
    let a = split_by_log(&s, 3, 0.25).unwrap();
    assert_eq!(a, split_by_log(&s, 3, 0.25).unwrap());
    assert!(a.train_logs.iter().all(|l| !a.val_logs.contains(l)));
    assert_eq!(a.train_tokens.len() + a.val_tokens.len(), 40);
    for smp in &s {
        assert_eq!(a.val_logs.contains(&smp.log), a.val_tokens.contains(&smp.token));
    }
    assert!(!a.val_logs.is_empty() && !a.train_logs.is_empty());
    // Some seed picks other validation logs.
    assert!((0..20).any(|seed| split_by_log(&s, seed, 0.25).unwrap().val_logs != a.val_logs));
    let one_log: Vec<Sample> = s.iter().filter(|x| x.log == "log0").cloned().collect();
    let e = split_by_log(&one_log, 0, 0.2).unwrap_err().to_string();
    assert!(e.contains("at least 2 logs"), "{e}");
}

#[test]
fn training_lowers_the_validation_loss_and_keeps_the_best_epoch() {
    let _rng = crate::torch_rng_lock();
    let s = samples(60);
    let split = split_by_log(&s, 7, 0.25).unwrap();
    let mut seen = 0;
    let t = train(&s, &split, &small_opts(60), &mut |_| seen += 1).unwrap();
    assert_eq!(seen, 60);
    let info = t.model.meta().training.clone().unwrap();
    let best = t.history.iter().map(|h| h.val_loss).fold(f64::INFINITY, f64::min);
    assert_eq!(info.best_val_loss, best);
    assert!(info.best_val_loss < 0.25 * info.initial_val_loss, "{} → {}", info.initial_val_loss, info.best_val_loss);
    assert!(t.history[info.best_epoch - 1].best);
    // The model returned is the best epoch's.
    let val: Vec<&Sample> = s.iter().filter(|x| split.val_tokens.contains(&x.token)).collect();
    let (xv, yv) = stack(&val);
    assert!((l1_loss(&t.model, &xv, &yv) - best).abs() < 1e-9);
    // Same seed, same result.
    let t2 = train(&s, &split, &small_opts(60), &mut |_| {}).unwrap();
    assert_eq!(t2.model.meta().training.clone().unwrap().best_val_loss, best);
}

#[test]
fn save_and_load_give_identical_outputs() {
    let _rng = crate::torch_rng_lock();
    let s = samples(24);
    let split = split_by_log(&s, 1, 0.25).unwrap();
    let t = train(&s, &split, &small_opts(5), &mut |_| {}).unwrap();
    let path = tmp("roundtrip").join("m.safetensors");
    t.model.save(&path).unwrap();
    let loaded = EgoMlp::load(&path).unwrap();
    assert_eq!(loaded.meta(), t.model.meta());
    assert_eq!(loaded.num_parameters(), t.model.num_parameters());
    let rows: Vec<[f32; INPUT_DIM]> = s.iter().map(|x| x.features).collect();
    let (a, b) = (t.model.predict(&rows), loaded.predict(&rows));
    assert_eq!(a, b, "bit-identical outputs after save/load");
    // Through the planner interface too, single and batched.
    let planner = EgoMlpPlanner::load(&path).unwrap();
    let sc = scene("x", "l", 6.0, 0.4, "right");
    let one = crate::plan_scenario(&planner, &sc, None).unwrap();
    let batch = crate::plan_scenarios(&planner, &[&sc, &sc], None);
    // (A batched forward may use other BLAS kernels than batch 1: equal up to float32 rounding.)
    for (a, b) in batch[0].as_ref().unwrap().poses.iter().zip(&one.poses) {
        assert!(
            (a.x - b.x).abs() < 1e-4 && (a.y - b.y).abs() < 1e-4 && (a.heading - b.heading).abs() < 1e-5,
            "{a:?} vs {b:?}"
        );
    }
    assert_eq!(batch[0], batch[1]);
    assert_eq!(crate::plan_scenario(&planner, &sc, None).unwrap(), one, "batch 1 is deterministic");
    assert_eq!(one.poses.len(), 8);
    // Saving the loaded model again gives the same bytes.
    let path2 = path.with_file_name("m2.safetensors");
    loaded.save(&path2).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), std::fs::read(&path2).unwrap());
}

fn raw_parts(model: &EgoMlp) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let m = model.meta();
    let vars = model.vs.variables();
    expected_tensors(m.input_dim, m.hidden_dim, m.hidden_layers, m.output_dim)
        .into_iter()
        .map(|(n, shape)| {
            let t = vars[&n].detach().contiguous();
            let mut d = vec![0f32; t.numel()];
            t.copy_data(&mut d, t.numel());
            (n, shape, d)
        })
        .collect()
}

#[test]
fn missing_or_mismatched_checkpoints_are_clear_errors() {
    let _rng = crate::torch_rng_lock();
    let dir = tmp("errors");
    let s = samples(16);
    let split = split_by_log(&s, 1, 0.25).unwrap();
    let model = train(&s, &split, &small_opts(1), &mut |_| {}).unwrap().model;
    let err = |p: &Path| EgoMlp::load(p).unwrap_err().to_string();

    let missing = dir.join("nope.safetensors");
    let e = err(&missing);
    assert!(e.contains("nope.safetensors") && e.contains("cannot read"), "{e}");

    let junk = dir.join("junk.safetensors");
    std::fs::write(&junk, b"not a checkpoint at all").unwrap();
    assert!(err(&junk).contains("not a safetensors file"), "{}", err(&junk));

    // A safetensors file without our metadata.
    let bare = dir.join("bare.safetensors");
    let data = [0f32; 4];
    let bytes: Vec<u8> = data.iter().flat_map(|x| x.to_le_bytes()).collect();
    let v = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![4], &bytes).unwrap();
    safetensors::tensor::serialize_to_file(vec![("w", v)], &None, &bare).unwrap();
    assert!(err(&bare).contains("no `s2sim` metadata"), "{}", err(&bare));

    let parts = raw_parts(&model);
    // Wrong input dims in the metadata.
    let mut meta = model.meta().clone();
    meta.input_dim = 19;
    let p = dir.join("dims.safetensors");
    write_checkpoint(&p, &meta, &parts).unwrap();
    let e = err(&p);
    assert!(e.contains("input_dim is 19, this build expects 20"), "{e}");

    // Metadata says 64 hidden units, tensors have 32.
    let mut meta = model.meta().clone();
    meta.hidden_dim = 64;
    write_checkpoint(&p, &meta, &parts).unwrap();
    let e = err(&p);
    assert!(e.contains("tensor `fc0.weight` has shape [32, 20]") && e.contains("expected [64, 20]"), "{e}");

    // A tensor missing.
    let fewer: Vec<_> = parts.iter().filter(|(n, _, _)| n != "fc2.bias").cloned().collect();
    write_checkpoint(&p, model.meta(), &fewer).unwrap();
    let e = err(&p);
    assert!(e.contains("missing tensor `fc2.bias`") && e.contains("fc0.weight"), "{e}");

    // An extra tensor.
    let mut more = parts.clone();
    more.push(("fc9.weight".into(), vec![2], vec![0.0, 1.0]));
    write_checkpoint(&p, model.meta(), &more).unwrap();
    assert!(err(&p).contains("unexpected tensor(s) fc9.weight"), "{}", err(&p));

    // Another format.
    let mut meta = model.meta().clone();
    meta.format = "s2sim-ego-mlp/0".into();
    write_checkpoint(&p, &meta, &parts).unwrap();
    assert!(err(&p).contains("format is s2sim-ego-mlp/0"), "{}", err(&p));

    // The untouched parts load, and the metadata names the planner that wrote it.
    write_checkpoint(&p, model.meta(), &parts).unwrap();
    assert_eq!(EgoMlp::load(&p).unwrap().meta().planner.as_deref(), Some(NAME));

    // A checkpoint written before the `planner` field existed still loads.
    let mut meta = model.meta().clone();
    meta.planner = None;
    write_checkpoint(&p, &meta, &parts).unwrap();
    let json = safetensors_metadata(&p);
    assert!(!json.contains("\"planner\""), "{json}");
    assert_eq!(EgoMlp::load(&p).unwrap().meta().planner, None);
}

/// The `s2sim` metadata JSON of a safetensors file.
fn safetensors_metadata(path: &Path) -> String {
    let bytes = std::fs::read(path).unwrap();
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    header.metadata().as_ref().unwrap()[META_KEY].clone()
}

#[test]
fn a_checkpoint_of_the_other_learned_planner_is_refused_by_name() {
    let _rng = crate::torch_rng_lock();
    let dir = tmp("other-planner");
    // An s2planner checkpoint's metadata (with and without the `planner` field, which older files lack): ego-mlp
    // says who wrote it instead of serde's first missing field.
    let bytes: Vec<u8> = [0f32; 4].iter().flat_map(|x| x.to_le_bytes()).collect();
    for meta in [
        r#"{"format": "s2sim-s2planner/1", "planner": "s2planner", "version": "0.1.0", "config": {}}"#,
        r#"{"format": "s2sim-s2planner/1", "version": "0.1.0", "config": {}}"#,
    ] {
        let p = dir.join("s2p.safetensors");
        let v = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![4], &bytes).unwrap();
        let info = Some(HashMap::from([(META_KEY.to_string(), meta.to_string())]));
        safetensors::tensor::serialize_to_file(vec![("w", v)], &info, &p).unwrap();
        let e = EgoMlp::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("this checkpoint was written by s2planner, not ego-mlp") && e.contains("--planner s2planner"),
            "{e}"
        );
        assert!(!e.contains("missing field"), "{e}");
    }
    // And the other way round: s2planner given an ego-mlp checkpoint.
    let s = samples(16);
    let split = split_by_log(&s, 1, 0.25).unwrap();
    let model = train(&s, &split, &small_opts(1), &mut |_| {}).unwrap().model;
    let p = dir.join("ego.safetensors");
    model.save(&p).unwrap();
    let e = crate::s2planner::S2Planner::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("this checkpoint was written by ego-mlp, not s2planner") && e.contains("--planner ego-mlp"),
        "{e}"
    );
}

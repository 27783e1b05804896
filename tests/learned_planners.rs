//! The learned planners end to end through the CLI. `ego-mlp`: `s2sim train` on a small folder (log-disjoint
//! split written out, validation loss falls, deterministic for a seed), `score --planner ego-mlp --checkpoint`,
//! `compute-report`, and the run errors for a missing checkpoint. `s2planner`: `train --planner s2planner` with a
//! configuration file (deterministic for a seed), `score --planner s2planner`, `compute-report`, and planning every
//! converted real scene of `../shared/data`. Needs `--features torch` (after `bash scripts/setup.sh && source
//! scripts/env.sh`); without it, `train` must say how to get it.

use std::path::{Path, PathBuf};

#[allow(dead_code)]
use crate::common::{self, TempDir};
use std::process::{Command, Output};

fn s2sim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_s2sim")).args(args).output().expect("run s2sim")
}

#[cfg(not(feature = "torch"))]
#[test]
fn without_the_torch_feature_train_says_how_to_get_it() {
    let dir = TempDir::new("nofeature");
    let out_path = dir.path().join("m.safetensors");
    let out = s2sim(&["train", "--scenes", dir.path().to_str().unwrap(), "--out", out_path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("built without the `torch` feature") && stderr.contains("scripts/setup.sh"), "{stderr}");
    let out = s2sim(&["compute-report", "--planner", "ego-mlp"]);
    assert_eq!(out.status.code(), Some(2));
}

/// `n` scenes of `planner::training_scenes` (a wide straight road, 4 logs; the expert follows an arc whose
/// curvature depends on the command, at the current speed), written as `sNNN.json`.
#[cfg(feature = "torch")]
fn write_scenes(dir: &Path, n: usize) {
    let cmds = ["left", "straight", "right"];
    for i in 0..n {
        let v = 2.0 + (i * 7 % 13) as f64;
        let a = planner::training_scenes::ArcScene::new(format!("s{i:03}"), format!("log{}", i % 4), v, cmds[i % 3]);
        std::fs::write(dir.join(format!("s{i:03}.json")), a.json().to_string()).unwrap();
    }
}

#[cfg(feature = "torch")]
#[test]
fn train_then_score_and_report_through_the_cli() {
    let dir = TempDir::new("train");
    let scenes = dir.path().join("scenes");
    std::fs::create_dir_all(&scenes).unwrap();
    write_scenes(&scenes, 48);
    let ckpt = dir.path().join("m.safetensors");
    let (sc, ck) = (scenes.to_str().unwrap(), ckpt.to_str().unwrap());
    let train = |out: &str| {
        s2sim(&[
            "train",
            "--scenes",
            sc,
            "--out",
            out,
            "--epochs",
            "60",
            "--seed",
            "3",
            "--val-fraction",
            "0.25",
            "--hidden-dim",
            "32",
            "--hidden-layers",
            "2",
        ])
    };
    let out = train(ck);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(stderr.contains("(kept)"), "{stderr}");

    // The split: log-disjoint, every scene on one side, written next to the checkpoint.
    let split: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("m.split.json")).unwrap()).unwrap();
    assert_eq!(split["key"], "log_id");
    let logs =
        |k: &str| split[k].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect::<Vec<_>>();
    let (tl, vl) = (logs("train_logs"), logs("val_logs"));
    assert!(!tl.is_empty() && !vl.is_empty() && tl.iter().all(|l| !vl.contains(l)), "{split}");
    assert_eq!(logs("train_tokens").len() + logs("val_tokens").len(), 48);
    for t in logs("val_tokens") {
        let i: usize = t[1..].parse().unwrap();
        assert!(vl.contains(&format!("log{}", i % 4)), "{t} is in a validation log");
    }

    // The validation loss falls: the best epoch is far below the first.
    let hist = std::fs::read_to_string(dir.path().join("m.history.csv")).unwrap();
    let val: Vec<f64> = hist.lines().skip(1).map(|l| l.split(',').nth(2).unwrap().parse().unwrap()).collect();
    assert_eq!(val.len(), 60);
    let best = val.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(best < 0.5 * val[0], "validation L1 {} → best {best}", val[0]);

    // Same seed, same checkpoint (libtorch on 1 thread).
    let again = dir.path().join("again.safetensors");
    assert_eq!(train(again.to_str().unwrap()).status.code(), Some(0));
    assert_eq!(std::fs::read(&ckpt).unwrap(), std::fs::read(&again).unwrap(), "training is deterministic for a seed");

    // Scoring the planner: one valid row per scene, named ego-mlp.
    let out = s2sim(&["score", sc, "--planner", "ego-mlp", "--checkpoint", ck]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(stdout.lines().skip(1).filter(|l| l.contains(",ego-mlp,true,")).count(), 48, "{stdout}");

    // The compute report.
    let out = s2sim(&[
        "compute-report",
        sc,
        "--planner",
        "ego-mlp",
        "--checkpoint",
        ck,
        "--iterations",
        "50",
        "--batch",
        "16",
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let report = String::from_utf8_lossy(&out.stdout);
    for want in ["| parameters | ", "batch-1 latency", "batch-1 throughput", "batch-16 throughput", "peak memory"] {
        assert!(report.contains(want), "{want} missing in\n{report}");
    }
    // 20 → 32 → 32 → 24.
    assert!(report.contains(&format!("| parameters | {} ", 20 * 32 + 32 + 32 * 32 + 32 + 32 * 24 + 24)), "{report}");

    // Run errors: no checkpoint, a missing one, a checkpoint for a planner that takes none.
    for (args, want) in [
        (vec!["score", sc, "--planner", "ego-mlp"], "planner `ego-mlp` needs a checkpoint: pass --checkpoint FILE"),
        (
            vec!["score", sc, "--planner", "ego-mlp", "--checkpoint", "/nonexistent/m.safetensors"],
            "checkpoint /nonexistent/m.safetensors: cannot read",
        ),
        (
            vec!["score", sc, "--planner", "constant-velocity", "--checkpoint", ck],
            "planner `constant-velocity` takes no checkpoint",
        ),
        (
            vec![
                "score",
                sc,
                "--planner",
                "ego-mlp",
                "--checkpoint",
                dir.path().join("m.split.json").to_str().unwrap(),
            ],
            "not a safetensors file",
        ),
    ] {
        let out = s2sim(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(want), "{args:?}: {stderr}");
    }
}

/// A small S²Planner configuration (64 × 32 px per camera, a 3-block ViT) as a file.
#[cfg(feature = "torch")]
fn small_s2planner_config(dir: &Path) -> PathBuf {
    let mut c: serde_json::Value =
        serde_json::from_str(include_str!("../planner/configs/s2planner_tiny.json")).unwrap();
    c["name"] = "small".into();
    c["image"] = serde_json::json!({"width_px": 64, "height_px": 32});
    c["backbone"]["embed_dim"] = 32.into();
    c["backbone"]["depth"] = 3.into();
    c["backbone"]["ffn_dim"] = 64.into();
    c["backbone"]["taps"] = serde_json::json!([0, 1, 2]);
    c["adapter"]["conv_inplane"] = 4.into();
    c["decoder"]["d_model"] = 32.into();
    c["decoder"]["ffn_dim"] = 64.into();
    c["decoder"]["modes"] = 4.into();
    c["training"]["batch_size"] = 8.into();
    let path = dir.join("small.json");
    std::fs::write(&path, c.to_string()).unwrap();
    path
}

/// `s2sim split` puts whole places on one side; `train --split` never reads the test side; `compare --side test`
/// reports on it.
#[cfg(feature = "torch")]
#[test]
fn split_by_place_keeps_test_scenes_out_of_training() {
    let dir = TempDir::new("split");
    let scenes = dir.path().join("scenes");
    std::fs::create_dir_all(&scenes).unwrap();
    write_scenes(&scenes, 24);
    let sc = scenes.to_str().unwrap();
    let split = dir.path().join("split.json");
    let out = s2sim(&["split", sc, "--out", split.to_str().unwrap(), "--seed", "1"]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&split).unwrap()).unwrap();
    let tokens = |side: &str| -> Vec<String> {
        v[side].as_array().unwrap().iter().map(|t| t.as_str().unwrap().to_string()).collect()
    };
    let (train, val, test) = (tokens("train_tokens"), tokens("val_tokens"), tokens("test_tokens"));
    assert_eq!(train.len() + val.len() + test.len(), 24);
    assert!(!train.is_empty() && !val.is_empty() && !test.is_empty());
    // The 4 logs are 4 places: each side holds whole logs (scene i is in log i % 4).
    let log = |t: &String| t[1..].parse::<usize>().unwrap() % 4;
    for (a, b) in [(&train, &val), (&train, &test), (&val, &test)] {
        assert!(a.iter().all(|x| b.iter().all(|y| log(x) != log(y))), "{a:?} / {b:?}");
    }

    let ckpt = dir.path().join("m.safetensors");
    let ck = ckpt.to_str().unwrap();
    let out = s2sim(&["train", "--scenes", sc, "--split", split.to_str().unwrap(), "--out", ck, "--epochs", "3"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(stderr.contains(&format!("left out {} test scenes", test.len())), "{stderr}");
    let used: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("m.split.json")).unwrap()).unwrap();
    for side in ["train_tokens", "val_tokens"] {
        for t in used[side].as_array().unwrap() {
            assert!(!test.iter().any(|x| x == t.as_str().unwrap()), "test scene {t} used for {side}");
        }
    }
    let cv = dir.path().join("cv.csv");
    let mlp = dir.path().join("mlp.csv");
    let _ = s2sim(&["score", sc, "--planner", "constant-velocity", "--out", cv.to_str().unwrap()]);
    let _ = s2sim(&["score", sc, "--planner", "ego-mlp", "--checkpoint", ck, "--out", mlp.to_str().unwrap()]);
    let out = s2sim(&[
        "compare",
        cv.to_str().unwrap(),
        mlp.to_str().unwrap(),
        "--split",
        split.to_str().unwrap(),
        "--side",
        "test",
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        stdout.starts_with(&format!("{} scenes paired", test.len())) && stdout.contains("test side of"),
        "{stdout}"
    );

    // A bad split file is a run error naming it.
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"schema\": \"s2sim-split/2\"}").unwrap();
    let out = s2sim(&["train", "--scenes", sc, "--split", bad.to_str().unwrap(), "--out", ck]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_ne!(out.status.code(), Some(0));
    assert!(stderr.contains("bad.json") && stderr.contains("missing field"), "{stderr}");
}

/// `train --stream` (views prepared per batch by the loader thread) trains exactly the weights of the run that holds
/// every scene's views, and its peak memory does not grow with the dataset: from 100 to 1,000 scenes the peak
/// (VmHWM; one libtorch and one rayon thread, one malloc arena) rises by less than 32 MiB. Holding the tiny
/// configuration's views (3 × 128 × 64 RGB, 72 KiB a scene) instead adds ≈ 67 MiB over the same range (measured:
/// 390 → 457 MiB).
///
/// The measured runs fix glibc's mmap threshold (`MALLOC_MMAP_THRESHOLD_`, 128 KiB, its default start), so that
/// every large tensor is its own mapping, returned when freed. Left dynamic, glibc raises the threshold after the
/// first large free and keeps later tensors in the heap, whose fragmentation grows with the number of optimiser
/// steps rather than with the data: 100 scenes × 10 epochs peaked at 471–491 MiB, the same as 1,000 scenes × 1
/// epoch (487–506 MiB), against 464 MiB for 100 × 1, and that spread (up to +88 MiB under CI load) is what made
/// this test fail by chance. With the threshold fixed: 388.9 MiB (100 scenes), 390.8 MiB (1,000), 390.2 MiB
/// (1,000, with a second training run beside it).
#[cfg(feature = "torch")]
#[test]
fn s2planner_streaming_loader_gives_the_same_weights_in_flat_memory() {
    let dir = TempDir::new("s2planner-stream");
    let run = |n: usize, stream: bool| -> (Vec<u8>, f64) {
        let scenes = dir.path().join(format!("scenes{n}"));
        if !scenes.exists() {
            std::fs::create_dir_all(&scenes).unwrap();
            write_scenes(&scenes, n);
        }
        let out = dir.path().join(format!("m{n}-{stream}.safetensors"));
        let (sc, o) = (scenes.to_str().unwrap(), out.to_str().unwrap());
        let mut a = vec!["train", "--planner", "s2planner", "--config", "tiny", "--scenes", sc, "--out", o];
        a.extend(["--epochs", "1", "--threads", "1"]);
        if stream {
            a.push("--stream");
        }
        let r = Command::new(env!("CARGO_BIN_EXE_s2sim"))
            .args(&a)
            .env("RAYON_NUM_THREADS", "1")
            .env("MALLOC_ARENA_MAX", "1")
            .env("MALLOC_MMAP_THRESHOLD_", "131072")
            .output()
            .expect("run s2sim");
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(0), "{stderr}");
        let peak_mib: f64 = stderr
            .split("peak memory ")
            .nth(1)
            .and_then(|r| r.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no peak memory in {stderr}"));
        (std::fs::read(&out).unwrap(), peak_mib)
    };
    let (held, _) = run(100, false);
    let (streamed, small_mib) = run(100, true);
    assert!(held == streamed, "streamed weights differ from held ones");
    let large_mib = run(1000, true).1;
    assert!(
        large_mib - small_mib < 32.0,
        "peak memory grew from {small_mib:.1} MiB (100 scenes) to {large_mib:.1} MiB (1,000 scenes)"
    );
}

/// A run killed (SIGKILL) after its first epochs and continued with `--resume` ends with exactly the weights of
/// an uninterrupted run; every epoch leaves a loadable checkpoint; a resume state is only accepted for its own run.
#[cfg(feature = "torch")]
#[test]
fn s2planner_resume_after_a_kill_gives_the_uninterrupted_weights() {
    let dir = TempDir::new("s2planner-resume");
    let scenes = dir.path().join("scenes");
    std::fs::create_dir_all(&scenes).unwrap();
    write_scenes(&scenes, 16);
    let cfg = small_s2planner_config(dir.path());
    let (sc, cf) = (scenes.to_str().unwrap(), cfg.to_str().unwrap());
    const EPOCHS: usize = 8;
    let args = |out: &Path, seed: &str, resume: bool| {
        let mut a: Vec<String> = ["train", "--planner", "s2planner", "--config", cf, "--scenes", sc, "--out"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        a.extend([out.to_str().unwrap().to_string(), "--epochs".into(), EPOCHS.to_string(), "--seed".into()]);
        a.push(seed.into());
        if resume {
            a.push("--resume".into());
        }
        a
    };
    let whole = dir.path().join("whole.safetensors");
    let out = Command::new(env!("CARGO_BIN_EXE_s2sim")).args(args(&whole, "2", false)).output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    for e in 1..=EPOCHS {
        let p = dir.path().join(format!("whole.epochs/epoch-{e:03}.safetensors"));
        assert!(p.exists(), "{}", p.display());
    }
    let last_epoch = dir.path().join(format!("whole.epochs/epoch-{EPOCHS:03}.safetensors"));
    let scored = s2sim(&["score", sc, "--planner", "s2planner", "--checkpoint", last_epoch.to_str().unwrap()]);
    assert_eq!(scored.status.code(), Some(0), "an epoch checkpoint is a checkpoint");

    // Killed once the first epoch's state is on disk.
    let cut = dir.path().join("cut.safetensors");
    let state = dir.path().join("cut.epochs/resume.safetensors");
    let mut child = Command::new(env!("CARGO_BIN_EXE_s2sim"))
        .args(args(&cut, "2", false))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while !state.exists() {
        assert!(started.elapsed().as_secs() < 600, "no resume state after 10 minutes");
        assert!(child.try_wait().unwrap().is_none(), "the run ended before it could be killed");
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!cut.exists(), "the killed run wrote no final checkpoint");

    // Another run's state is refused, naming what differs.
    let other = s2sim(&args(&cut, "3", true).iter().map(|s| s.as_str()).collect::<Vec<_>>());
    let stderr = String::from_utf8_lossy(&other.stderr);
    assert_ne!(other.status.code(), Some(0), "{stderr}");
    assert!(stderr.contains("belongs to another run") && stderr.contains("training options"), "{stderr}");
    let none =
        s2sim(&args(&dir.path().join("never.safetensors"), "2", true).iter().map(|s| s.as_str()).collect::<Vec<_>>());
    assert!(
        String::from_utf8_lossy(&none.stderr).contains("does not exist"),
        "{}",
        String::from_utf8_lossy(&none.stderr)
    );

    let resumed = s2sim(&args(&cut, "2", true).iter().map(|s| s.as_str()).collect::<Vec<_>>());
    let stderr = String::from_utf8_lossy(&resumed.stderr);
    assert_eq!(resumed.status.code(), Some(0), "{stderr}");
    let k: usize = stderr
        .split("resumed after epoch ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{stderr}"));
    assert!((1..EPOCHS).contains(&k), "resumed after epoch {k}");
    assert_eq!(std::fs::read(&whole).unwrap(), std::fs::read(&cut).unwrap(), "resumed run ≠ uninterrupted run");
    assert_eq!(
        std::fs::read_to_string(dir.path().join("whole.history.csv")).unwrap(),
        std::fs::read_to_string(dir.path().join("cut.history.csv")).unwrap()
    );
}

#[cfg(feature = "torch")]
#[test]
fn s2planner_train_score_and_report_through_the_cli() {
    let dir = TempDir::new("s2planner");
    let scenes = dir.path().join("scenes");
    std::fs::create_dir_all(&scenes).unwrap();
    write_scenes(&scenes, 16);
    let cfg = small_s2planner_config(dir.path());
    let (sc, cf) = (scenes.to_str().unwrap(), cfg.to_str().unwrap());
    let ckpt = dir.path().join("s2p.safetensors");
    let train = |out: &Path| {
        s2sim(&[
            "train",
            "--planner",
            "s2planner",
            "--config",
            cf,
            "--scenes",
            sc,
            "--out",
            out.to_str().unwrap(),
            "--epochs",
            "3",
            "--seed",
            "1",
        ])
    };
    let out = train(&ckpt);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(stderr.contains("16 with rendered views") && stderr.contains("(kept)"), "{stderr}");
    let hist = std::fs::read_to_string(dir.path().join("s2p.history.csv")).unwrap();
    assert_eq!(hist.lines().next(), Some("epoch,train_loss,val_loss,val_pred_l1,best"));
    assert_eq!(hist.lines().count(), 4);
    assert!(dir.path().join("s2p.split.json").exists());
    // Same seed, same checkpoint (libtorch on 1 thread).
    let again = dir.path().join("again.safetensors");
    assert_eq!(train(&again).status.code(), Some(0));
    assert_eq!(std::fs::read(&ckpt).unwrap(), std::fs::read(&again).unwrap(), "training is deterministic for a seed");

    // Scoring: one valid row per scene, named s2planner.
    let ck = ckpt.to_str().unwrap();
    let out = s2sim(&["score", sc, "--planner", "s2planner", "--checkpoint", ck]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(stdout.lines().skip(1).filter(|l| l.contains(",s2planner,true,")).count(), 16, "{stdout}");
    // Bit-identical rows for any --threads.
    for t in ["1", "2"] {
        let again = s2sim(&["score", sc, "--planner", "s2planner", "--checkpoint", ck, "--threads", t]);
        assert_eq!(again.stdout, out.stdout, "--threads {t}");
    }
    // Given to the other learned planner, the checkpoint is refused by the name of the planner that wrote it.
    let out = s2sim(&["score", sc, "--planner", "ego-mlp", "--checkpoint", ck]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("this checkpoint was written by s2planner, not ego-mlp; use it with `--planner s2planner`"),
        "{stderr}"
    );

    // The compute report, with a checkpoint and from a configuration alone.
    for args in [
        vec!["compute-report", sc, "--planner", "s2planner", "--checkpoint", ck, "--iterations", "3"],
        vec!["compute-report", "--planner", "s2planner", "--config", cf, "--iterations", "3"],
    ] {
        let out = s2sim(&args);
        assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
        let report = String::from_utf8_lossy(&out.stdout);
        for want in [
            "| parameters (trainable) | ",
            "GFLOPs per scene",
            "batch-1 latency, end to end",
            "of which: forward",
            "peak memory",
            "configuration `small`",
        ] {
            assert!(report.contains(want), "{want} missing in\n{report}");
        }
    }

    // A scene with real camera images (PNG files beside it) is planned from them; a missing image is an error row
    // naming the file and the field, and the batch goes on.
    let cams_dir = dir.path().join("with_cameras");
    std::fs::create_dir_all(&cams_dir).unwrap();
    let scene: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(scenes.join("s000.json")).unwrap()).unwrap();
    let calib = planner::cameras::navsim_front_cameras(192, 108);
    let mut cams = Vec::new();
    for (k, c) in calib.iter().enumerate() {
        let png = cams_dir.join(format!("{}.png", c.name));
        let mut bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut bytes, 192, 108);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().unwrap();
            let px: Vec<u8> = (0..192 * 108).flat_map(|i| [(i % 251) as u8, (80 * k) as u8, 40]).collect();
            w.write_image_data(&px).unwrap();
        }
        std::fs::write(&png, bytes).unwrap();
        cams.push(serde_json::json!({"name": c.name, "image": format!("{}.png", c.name), "intrinsics": c.intrinsics,
            "sensor2lidar_rotation": c.sensor2lidar_rotation, "sensor2lidar_translation": c.sensor2lidar_translation}));
    }
    let mut good = scene.clone();
    good["token"] = "real_images".into();
    good["cameras"] = serde_json::Value::Array(cams.clone());
    std::fs::write(cams_dir.join("real_images.json"), good.to_string()).unwrap();
    let mut bad = good.clone();
    bad["token"] = "missing_image".into();
    bad["cameras"][1]["image"] = "nope.png".into();
    std::fs::write(cams_dir.join("missing_image.json"), bad.to_string()).unwrap();
    let out = s2sim(&["score", cams_dir.to_str().unwrap(), "--planner", "s2planner", "--checkpoint", ck]);
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.lines().any(|l| l.starts_with("real_images,s2planner,true,")), "{stdout}");
    assert!(stdout.contains("cameras[1].image") && stdout.contains("nope.png"), "{stdout}");

    // Run errors.
    for (args, want) in [
        (vec!["score", sc, "--planner", "s2planner"], "planner `s2planner` needs a checkpoint"),
        (
            vec![
                "score",
                sc,
                "--planner",
                "s2planner",
                "--checkpoint",
                dir.path().join("s2p.split.json").to_str().unwrap(),
            ],
            "not a safetensors file",
        ),
        (
            vec![
                "train",
                "--planner",
                "s2planner",
                "--config",
                "/nonexistent/c.json",
                "--scenes",
                sc,
                "--out",
                "/tmp/x.safetensors",
            ],
            "neither a built-in configuration",
        ),
        (
            vec!["train", "--planner", "nope", "--scenes", sc, "--out", "/tmp/x.safetensors"],
            "trainable planners are ego-mlp and s2planner",
        ),
    ] {
        let out = s2sim(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(want), "{args:?}: {stderr}");
    }
    // A configuration with a bad field names it.
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, std::fs::read_to_string(&cfg).unwrap().replace("\"modes\":4", "\"modes\":0")).unwrap();
    let out = s2sim(&[
        "train",
        "--planner",
        "s2planner",
        "--config",
        bad.to_str().unwrap(),
        "--scenes",
        sc,
        "--out",
        "/tmp/x.safetensors",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("config field `decoder.modes`"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The acceptance figure: S²Planner plans for every converted real scene of `../shared/data` (a one-epoch model
/// of the small configuration; README's table has the scores of a trained one).
#[cfg(feature = "torch")]
#[test]
fn s2planner_plans_every_converted_real_scene() {
    let Some(data) = common::shared_dir("data") else { return };
    let dir = TempDir::new("s2planner-real");
    let conv = |args: &[&str]| {
        let out = s2sim(args);
        assert_eq!(out.status.code(), Some(0), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    };
    let mut av2: Vec<String> = std::fs::read_dir(data.join("av2"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir())
        .map(|p| p.to_str().unwrap().to_string())
        .collect();
    av2.sort();
    let mut cr: Vec<String> = std::fs::read_dir(data.join("commonroad"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "xml"))
        .map(|p| p.to_str().unwrap().to_string())
        .collect();
    cr.sort();
    let out_av2 = dir.path().join("scenes/av2");
    let out_cr = dir.path().join("scenes/cr");
    let mut a: Vec<&str> = vec!["convert", "av2"];
    a.extend(av2.iter().map(|s| s.as_str()));
    a.extend(["--out", out_av2.to_str().unwrap()]);
    conv(&a);
    let mut c: Vec<&str> = vec!["convert", "commonroad"];
    c.extend(cr.iter().map(|s| s.as_str()));
    c.extend(["--out", out_cr.to_str().unwrap()]);
    // Recordings without a car tracked for 5.5 s give no scene (exit 1, each named); every other one converts.
    let out = s2sim(&c);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.lines().filter(|l| l.starts_with("error: ")).all(|l| l.contains("no scene: no recorded car has")),
        "{stderr}"
    );
    assert!(out.status.code().is_some_and(|c| c <= 1), "{stderr}");
    let scenes = dir.path().join("scenes");
    let n = walk(&scenes);
    assert!(n > 300, "{n} converted scenes");
    let cfg = small_s2planner_config(dir.path());
    let ckpt = dir.path().join("s2p.safetensors");
    conv(&[
        "train",
        "--planner",
        "s2planner",
        "--config",
        cfg.to_str().unwrap(),
        "--scenes",
        scenes.to_str().unwrap(),
        "--out",
        ckpt.to_str().unwrap(),
        "--epochs",
        "1",
    ]);
    let out =
        s2sim(&["score", scenes.to_str().unwrap(), "--planner", "s2planner", "--checkpoint", ckpt.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let rows = stdout.lines().skip(1).filter(|l| l.contains(",s2planner,")).count();
    let valid = stdout.lines().skip(1).filter(|l| l.contains(",s2planner,true,")).count();
    assert_eq!((rows, valid), (n, n), "every scene planned and scored");
}

#[cfg(feature = "torch")]
fn walk(dir: &Path) -> usize {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(&p)
            } else {
                usize::from(p.extension().is_some_and(|x| x == "json"))
            }
        })
        .sum()
}

/// The JPEG path gives the same model input as the PNG path for the same pixels: a scene with JPEG camera images
/// and a copy whose PNG images hold the pixels the JPEGs decode to give identical stitched views and tensors.
#[cfg(feature = "torch")]
#[test]
fn jpeg_and_png_camera_images_with_the_same_pixels_give_the_same_tensors() {
    use planner::s2planner::input::{batch_of, scene_input};
    use planner::PlannerInput;
    let dir = TempDir::new("jpeg");
    let scene = planner::training_scenes::ArcScene::new("cams", "log0", 7.0, "left").json();
    let calib = planner::cameras::navsim_front_cameras(160, 90);
    let with_images = |ext: &str| {
        let mut s = scene.clone();
        s["cameras"] = serde_json::Value::Array(
            calib
                .iter()
                .map(|c| {
                    serde_json::json!({"name": c.name, "image": format!("{}.{ext}", c.name), "intrinsics": c.intrinsics,
                    "sensor2lidar_rotation": c.sensor2lidar_rotation,
                    "sensor2lidar_translation": c.sensor2lidar_translation})
                })
                .collect(),
        );
        s
    };
    for (k, c) in calib.iter().enumerate() {
        let px: Vec<u8> =
            (0..160 * 90).flat_map(|i| [(i % 160 * 3 / 2) as u8, ((i / 160) * 2 + 40 * k) as u8, 90]).collect();
        let mut bytes = Vec::new();
        jpeg_encoder::Encoder::new(&mut bytes, 85).encode(&px, 160, 90, jpeg_encoder::ColorType::Rgb).unwrap();
        std::fs::write(dir.path().join(format!("{}.jpg", c.name)), bytes).unwrap();
    }
    let jpg_scene = dir.path().join("jpg.json");
    std::fs::write(&jpg_scene, with_images("jpg").to_string()).unwrap();
    let from_jpeg = s2sim::inputs::load(&jpg_scene).unwrap();
    // The decoded pixels, written losslessly as PNG.
    let cams = from_jpeg.cameras.as_ref().unwrap();
    for cam in &cams.cameras {
        assert_eq!((cam.width, cam.height), (160, 90));
        let mut bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut bytes, cam.width, cam.height);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            enc.write_header().unwrap().write_image_data(&cam.rgb).unwrap();
        }
        std::fs::write(dir.path().join(format!("{}.png", cam.name)), bytes).unwrap();
    }
    let png_scene = dir.path().join("png.json");
    std::fs::write(&png_scene, with_images("png").to_string()).unwrap();
    let from_png = s2sim::inputs::load(&png_scene).unwrap();
    let cfg = planner::s2planner::S2PlannerConfig::builtin("tiny").unwrap();
    let a = scene_input(&PlannerInput::agent_view(&from_jpeg), &cfg.image).unwrap();
    let b = scene_input(&PlannerInput::agent_view(&from_png), &cfg.image).unwrap();
    assert!(!a.rendered && !b.rendered);
    assert_eq!(a.stitched, b.stitched);
    let (ba, bb) = (batch_of(&[&a]), batch_of(&[&b]));
    assert!(ba.images.equal(&bb.images), "image tensors differ");
    // A JPEG that is cut short is an error naming the file and the field.
    let first = dir.path().join(format!("{}.jpg", calib[0].name));
    let bytes = std::fs::read(&first).unwrap();
    std::fs::write(&first, &bytes[..bytes.len() / 2]).unwrap();
    let e = s2sim::inputs::load(&jpg_scene).unwrap_err().to_string();
    assert!(e.contains("cameras[0].image") && e.contains("JPEG"), "{e}");
}

/// `--device`: an unknown or unavailable device is a run error (exit 2) that names it, before any scene or
/// checkpoint is read; another planner than s2planner asked for a GPU says it runs on the CPU; `--device cpu`
/// trains the same weights as the default.
#[cfg(feature = "torch")]
#[test]
fn devices_that_cannot_be_used_are_clear_run_errors() {
    let dir = TempDir::new("device");
    let scenes = dir.path().join("scenes");
    std::fs::create_dir_all(&scenes).unwrap();
    write_scenes(&scenes, 8);
    let sc = scenes.to_str().unwrap();
    // The tests' libtorch is the CPU-only one scripts/setup.sh installs.
    let gpu_missing = !planner::ego_mlp::tch::Cuda::is_available() && !planner::ego_mlp::tch::utils::has_cudart();
    let mut cases = vec![
        (
            vec!["train", "--planner", "s2planner", "--device", "tpu", "--scenes", sc, "--out", "/tmp/x.st"],
            "--device \"tpu\": expected cpu, cuda or cuda:N",
        ),
        (
            vec!["score", sc, "--planner", "s2planner", "--device", "cuda:x", "--checkpoint", "/nonexistent.st"],
            "expected cpu, cuda or cuda:N",
        ),
        (vec!["score", sc, "--planner", "pdm-closed", "--device", "cuda"], "runs on the CPU"),
        (vec!["train", "--device", "cuda", "--scenes", sc, "--out", "/tmp/x.st"], "ego-mlp trains on the CPU"),
    ];
    if gpu_missing {
        cases.push((
            vec!["train", "--planner", "s2planner", "--device", "cuda", "--scenes", sc, "--out", "/tmp/x.st"],
            "--device cuda: this build's libtorch has no CUDA backend",
        ));
        cases.push((
            vec!["compute-report", "--planner", "s2planner", "--device", "cuda:1", "--iterations", "1"],
            "--device cuda:1: this build's libtorch has no CUDA backend",
        ));
    }
    for (args, want) in cases {
        let out = s2sim(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(want), "{args:?}: want {want:?} in {stderr}");
    }
    // `--device cpu` is the default: bit-identical checkpoints.
    let mut written = Vec::new();
    for (name, device) in [("default", None), ("cpu", Some("cpu"))] {
        let out_path = dir.path().join(format!("{name}.safetensors"));
        let mut args = vec!["train", "--planner", "s2planner", "--config", "tiny", "--scenes", sc, "--epochs", "1"];
        args.extend(["--seed", "3", "--out", out_path.to_str().unwrap()]);
        if let Some(d) = device {
            args.extend(["--device", d]);
        }
        let out = s2sim(&args);
        assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
        written.push(std::fs::read(&out_path).unwrap());
    }
    assert!(written[0] == written[1], "--device cpu changed the weights");
}

//! `s2sim convert openscene` on the shipped OpenScene fixture (tests/fixtures/openscene, written by
//! scripts/make_openscene_fixture.py in the layout of NAVSIM's `navsim_logs/` and `sensor_blobs/`): the windows navsim
//! cuts, three cameras per scene with their JPEGs and calibrations, the expert, the objects in the world frame; a
//! missing image drops its scene naming the field; a pickle that names anything outside the allow list is refused.

use std::path::{Path, PathBuf};

use crate::common::{s2sim, TempDir};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/openscene")
}

/// A copy of the fixture's `sensor_blobs/mini` under `dir/blobs`, for tests that damage images.
fn copy_blobs(dir: &Path) -> PathBuf {
    let blobs = dir.join("blobs");
    for cam in ["CAM_L0", "CAM_F0", "CAM_R0"] {
        let to = blobs.join("fixture_log").join(cam);
        std::fs::create_dir_all(&to).unwrap();
        for e in std::fs::read_dir(fixture().join("sensor_blobs/mini/fixture_log").join(cam)).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
    blobs
}

fn convert(logs: &Path, blobs: &Path, out: &Path) -> (Option<i32>, String) {
    let o = s2sim(&[
        "convert",
        "openscene",
        logs.to_str().unwrap(),
        "--sensor-blobs",
        blobs.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
}

#[test]
fn the_openscene_fixture_loads_into_scenes_with_three_cameras() {
    let dir = TempDir::new("openscene");
    let out = dir.path().join("scenes");
    let f = fixture();
    let (code, stderr) = convert(&f.join("navsim_logs/mini"), &f.join("sensor_blobs/mini"), &out);
    assert_eq!(code, Some(0), "{stderr}");
    // 17 frames: windows start at 0..=3 (current frames 3..=6); frame 4 has no roadblock ids.
    assert!(stderr.contains("3 scenes written; 1 window dropped"), "{stderr}");
    assert!(stderr.contains("dropped: a0045eed5eed5eed: no roadblock_ids at the current frame"), "{stderr}");
    let mut tokens = Vec::new();
    for t in ["a0035eed5eed5eed", "a0055eed5eed5eed", "a0065eed5eed5eed"] {
        let path = out.join(format!("{t}.json"));
        let s = s2sim::inputs::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        tokens.push(s.token.clone());
        assert_eq!(s.log_id.as_deref(), Some("fixture_log"));
        let cams = s.cameras.as_ref().expect("cameras");
        let names: Vec<&str> = cams.cameras.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["cam_l0", "cam_f0", "cam_r0"]);
        for c in &cams.cameras {
            assert_eq!((c.width, c.height, c.rgb.len()), (64, 36, 64 * 36 * 3), "{}", c.name);
            assert_eq!(c.intrinsics[0][0], 51.5);
            assert_eq!(c.distortion.len(), 5);
        }
        // The front camera looks forward: its optical axis (third column) is the lidar's x.
        let r = cams.cameras[1].sensor2lidar_rotation;
        assert!((r[0][2] - 1.0).abs() < 1e-12 && r[1][2].abs() < 1e-12, "{r:?}");
        // Expert: 8 poses at 0.5 s on the 200 m left curve at 8 m/s (4 m per step, turning left).
        let expert = s.candidates.iter().find(|c| c.name == "expert").expect("expert");
        let poses = &expert.trajectory.poses;
        assert_eq!(poses.len(), 8);
        let first = &poses[0];
        assert!((first.x.hypot(first.y) - 4.0).abs() < 0.01 && first.y > 0.0, "{first:?}");
        assert!((poses[7].heading - 32.0 / 200.0).abs() < 1e-9, "{:?}", poses[7]);
        assert_eq!(s.driving_command, Some(sim::scenario::DrivingCommand::Straight));
        // The vehicle 20 m ahead in the ego frame is 20 m ahead in the world.
        let car = s.agents.frames[0].iter().find(|b| &*b.id == "track_car").expect("car");
        let e = &s.ego.rear_axle;
        let (dx, dy) = (car.x - e.x, car.y - e.y);
        let ahead = dx * e.heading.cos() + dy * e.heading.sin();
        assert!((ahead - 20.0).abs() < 1e-9, "{ahead}");
        assert!((car.vx.hypot(car.vy) - 8.0).abs() < 1e-9);
        assert!(
            s.agents.frames.iter().all(|f| f.iter().any(|b| &*b.id == "track_ped")),
            "every frame has the pedestrian"
        );
    }
    assert_eq!(tokens.len(), 3);

    // The scenes score (a stand-in corridor map) and plan from their own images.
    let o = s2sim(&["score", out.to_str().unwrap(), "--planner", "constant-velocity"]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    #[cfg(feature = "torch")]
    {
        let s = s2sim::inputs::load(&out.join("a0035eed5eed5eed.json")).unwrap();
        let cfg = planner::s2planner::S2PlannerConfig::builtin("tiny").unwrap();
        let input = planner::s2planner::input::scene_input(&planner::PlannerInput::agent_view(&s), &cfg.image).unwrap();
        assert!(!input.rendered, "the fixture's JPEGs are used, not rendered views");
    }
}

#[test]
fn a_missing_openscene_image_drops_its_scene_and_a_hostile_pickle_is_refused() {
    let dir = TempDir::new("openscene-bad");
    let f = fixture();
    let blobs = copy_blobs(dir.path());
    std::fs::remove_file(blobs.join("fixture_log/CAM_F0/a0055eed5eed5eed.jpg")).unwrap();
    let out = dir.path().join("scenes");
    let (code, stderr) = convert(&f.join("navsim_logs/mini/fixture_log.pkl"), &blobs, &out);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stderr.contains("2 scenes written; 2 windows dropped"), "{stderr}");
    assert!(stderr.contains("a0055eed5eed5eed: frames[5].cams.CAM_F0.data_path:"), "{stderr}");
    assert!(!out.join("a0055eed5eed5eed.json").exists());

    // `os.system("true")` as a log: refused by name, nothing run.
    let evil = dir.path().join("evil.pkl");
    std::fs::write(&evil, b"\x80\x02cos\nsystem\nq\x00X\x04\x00\x00\x00trueq\x01\x85q\x02Rq\x03.").unwrap();
    let (code, stderr) = convert(&evil, &blobs, &dir.path().join("evil"));
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("evil.pkl") && stderr.contains("os.system"), "{stderr}");
    // A log that is not a list of frames names what it found.
    let dict = dir.path().join("dict.pkl");
    std::fs::write(&dict, b"\x80\x02}q\x00.").unwrap();
    let (code, stderr) = convert(&dict, &blobs, &dir.path().join("dict"));
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("dict.pkl") && stderr.contains("list of frame dicts"), "{stderr}");
}

/// Passes that need the scenes but not their pixels (`split`, ego-mlp training, a streamed S²Planner training's
/// first scan) read only each image's header: a JPEG cut short past its header passes there and fails where it
/// is decoded; a missing image fails both, naming the scene's field.
#[test]
fn passes_without_pixels_read_image_headers_only() {
    let dir = TempDir::new("openscene-headers");
    let f = fixture();
    let blobs = copy_blobs(dir.path());
    let out = dir.path().join("scenes");
    let (code, stderr) = convert(&f.join("navsim_logs/mini/fixture_log.pkl"), &blobs, &out);
    assert_eq!(code, Some(0), "{stderr}");
    let scene = out.join("a0035eed5eed5eed.json");
    let s = s2sim::inputs::load_with(&scene, s2sim::inputs::Images::CheckHeaders).unwrap();
    let cams = s.cameras.expect("cameras");
    assert!(cams.cameras.iter().all(|c| c.rgb.is_empty()), "headers only: no pixels");
    let jpeg = blobs.join("fixture_log/CAM_F0/a0035eed5eed5eed.jpg");
    assert_eq!(out.join(&cams.cameras[1].image), jpeg);
    let bytes = std::fs::read(&jpeg).unwrap();
    std::fs::write(&jpeg, &bytes[..bytes.len() * 3 / 4]).unwrap();
    let e = s2sim::inputs::load(&scene).unwrap_err().to_string();
    assert!(e.contains("cameras[1].image") && e.contains("corrupt JPEG"), "{e}");
    s2sim::inputs::load_with(&scene, s2sim::inputs::Images::CheckHeaders).unwrap();

    // Scoring the scenes' own candidates needs no pixels either: every row is valid.
    let o = s2sim(&["score", out.to_str().unwrap(), "--format", "csv"]);
    let rows = String::from_utf8_lossy(&o.stdout).into_owned();
    assert_eq!(o.status.code(), Some(0), "{rows}{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(rows.lines().filter(|l| l.contains("eed5eed")).count(), 3, "{rows}");

    // `split` reads all 3 scenes (and then says one place is too few for a three-way split).
    let split = |what: &str| {
        let o = s2sim(&["split", out.to_str().unwrap(), "--out", dir.path().join("split.json").to_str().unwrap()]);
        let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(2), "{what}: {stderr}");
        stderr
    };
    let stderr = split("cut image");
    assert!(stderr.contains("got 1 (3 scenes)") && !stderr.contains("JPEG"), "{stderr}");
    std::fs::remove_file(&jpeg).unwrap();
    let o = s2sim(&["score", out.to_str().unwrap(), "--format", "csv"]);
    let rows = String::from_utf8_lossy(&o.stdout).into_owned();
    assert_ne!(o.status.code(), Some(0), "{rows}");
    assert!(rows.contains("cameras[1].image"), "a missing image is an invalid row naming the field: {rows}");
    let stderr = split("missing image");
    assert!(
        stderr.contains("a0035eed5eed5eed.json: cameras[1].image") && stderr.contains("got 1 (2 scenes)"),
        "{stderr}"
    );
}

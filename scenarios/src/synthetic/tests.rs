use std::collections::BTreeSet;

use serde_json::Value;
use sim::format::parse_scenario;

use super::*;

/// Structural equality with numbers equal within 1e-6 (absolute, or relative for large ones): transcendental
/// functions may differ in the last ulp between platforms' libm.
fn same(a: &Value, b: &Value, path: &str) -> Result<(), String> {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            if (x - y).abs() <= 1e-6 * x.abs().max(1.0) {
                Ok(())
            } else {
                Err(format!("{path}: {x} != {y}"))
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            if x.len() != y.len() {
                return Err(format!("{path}: {} elements != {}", x.len(), y.len()));
            }
            x.iter().zip(y).enumerate().try_for_each(|(i, (p, q))| same(p, q, &format!("{path}[{i}]")))
        }
        (Value::Object(x), Value::Object(y)) => {
            let kx: BTreeSet<_> = x.keys().collect();
            let ky: BTreeSet<_> = y.keys().collect();
            if kx != ky {
                return Err(format!("{path}: keys {kx:?} != {ky:?}"));
            }
            x.iter().try_for_each(|(k, v)| same(v, &y[k], &format!("{path}.{k}")))
        }
        _ if a == b => Ok(()),
        _ => Err(format!("{path}: {a} != {b}")),
    }
}

#[test]
fn checked_in_scenes_match_the_generator() {
    let dir = shipped_scenes_dir();
    let regen = "regenerate with `cargo run -p scenarios --bin generate -- --out scenarios/scenes`";
    let scenes = generate(&Options::default());
    let want: BTreeSet<String> = scenes.iter().map(|s| s.file_name.clone()).collect();
    let have: BTreeSet<String> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}; {regen}", dir.display()))
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().into_string().ok())
        .filter(|n| n.ends_with(".json"))
        .collect();
    assert_eq!(have, want, "the scene files in {} differ from the generator's; {regen}", dir.display());
    for scene in &scenes {
        let path = dir.join(&scene.file_name);
        let text = std::fs::read_to_string(&path).unwrap();
        let on_disk: Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        if let Err(e) = same(&on_disk, &scene.to_value(), "") {
            panic!("{} differs from the generator at {e}; {regen}", path.display());
        }
    }
}

#[test]
fn every_scene_validates_in_both_reference_modes() {
    for reference in [ReferenceMode::PdmClosed, ReferenceMode::Poses] {
        for scene in generate(&Options { seed: DEFAULT_SEED, reference }) {
            let text = scene.to_json();
            let s = parse_scenario(text.as_bytes()).unwrap_or_else(|e| panic!("{}: {e}", scene.file_name));
            assert_eq!(format!("{}.json", s.token), scene.file_name);
            assert!((3..=5).contains(&s.candidates.len()), "{}", scene.file_name);
            assert!(s.candidates.iter().any(|c| c.name == "lane_follow"), "{}", scene.file_name);
            assert!(s.candidates.iter().all(|c| c.trajectory.poses.len() == 8));
            assert_eq!(s.ego_history.len(), 4);
            assert!(s.log_id.is_some() && s.driving_command.is_some());
            assert!(s.agents.frames.len() == 11 || s.agents.frames.len() == 51);
            match (reference, &s.reference) {
                (ReferenceMode::PdmClosed, sim::scenario::Reference::PdmClosed) => {}
                (ReferenceMode::Poses, sim::scenario::Reference::Poses(t)) => {
                    let lf = s.candidates.iter().find(|c| c.name == "lane_follow").unwrap();
                    assert_eq!(t, &lf.trajectory);
                }
                (m, r) => panic!("{}: {m:?} gave {r:?}", scene.file_name),
            }
        }
    }
}

#[test]
fn generation_is_deterministic_and_the_seed_only_moves_the_world() {
    let a: Vec<String> = generate(&Options::default()).iter().map(|s| s.to_json()).collect();
    let b: Vec<String> = generate(&Options::default()).iter().map(|s| s.to_json()).collect();
    assert_eq!(a, b);
    let other = generate(&Options { seed: 7, ..Options::default() });
    for (x, y) in generate(&Options::default()).iter().zip(&other) {
        assert_eq!(x.file_name, y.file_name);
        assert_ne!(x.scenario.ego.x, y.scenario.ego.x, "{}", x.file_name);
        // Candidates are in the ego frame: identical up to rounding.
        let cx = serde_json::to_value(&x.scenario.candidates).unwrap();
        let cy = serde_json::to_value(&y.scenario.candidates).unwrap();
        same(&cx, &cy, "candidates").unwrap_or_else(|e| panic!("{}: {e}", x.file_name));
    }
}

#[test]
fn maps_are_realistic() {
    for scene in generate(&Options::default()) {
        let name = &scene.file_name;
        let map = &scene.scenario.map;
        let roadblocks = map.roadblocks.as_ref().unwrap();
        let route = map.route_roadblock_ids.as_ref().unwrap();
        for rb in roadblocks {
            for lane in &rb.lanes {
                let c = &lane.centerline;
                for p in c.windows(2) {
                    let d = ((p[1][0] - p[0][0]).powi(2) + (p[1][1] - p[0][1]).powi(2)).sqrt();
                    assert!(d > 0.3 && d <= 2.0, "{name}: {} centerline spacing {d}", lane.id);
                }
                // Lane polygon = left boundary + reversed right boundary: first and last vertices are the two ends'
                // boundary points, one lane width apart.
                let (a, b) = (lane.polygon[0], *lane.polygon.last().unwrap());
                let width = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
                assert!((3.2..=3.8).contains(&width), "{name}: {} width {width}", lane.id);
            }
        }
        // At least 100 m of route ahead of the ego (along the route's first lanes).
        let ego = [scene.scenario.ego.x, scene.scenario.ego.y];
        let line: Vec<[f64; 2]> = route
            .iter()
            .flat_map(|id| roadblocks.iter().find(|r| &r.id == id).unwrap().lanes[0].centerline.clone())
            .collect();
        let nearest = (0..line.len())
            .min_by(|&i, &j| {
                let d = |k: usize| (line[k][0] - ego[0]).powi(2) + (line[k][1] - ego[1]).powi(2);
                d(i).total_cmp(&d(j))
            })
            .unwrap();
        let ahead: f64 = line[nearest..]
            .windows(2)
            .map(|p| ((p[1][0] - p[0][0]).powi(2) + (p[1][1] - p[0][1]).powi(2)).sqrt())
            .sum();
        assert!(ahead >= 100.0, "{name}: only {ahead:.1} m of route ahead");
    }
}

#[test]
fn splitmix_is_the_reference_sequence() {
    // First outputs of splitmix64 seeded with 1234567 (Vigna's reference implementation).
    let mut r = SplitMix64::new(1234567);
    assert_eq!(r.next_u64(), 6457827717110365317);
    assert_eq!(r.next_u64(), 3203168211198807973);
}

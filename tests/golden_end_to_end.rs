//! The golden corpus as given (`reference.mode = pdm_closed`): our PDM-Closed is the EP reference, end to end.
//! NC, DAC, DDC, TTC, C exact; EP and PDMS within 1e-6; the reference's own NC, DAC and raw progress too.

use crate::common;

use common::{f, golden_cases, read_json};
use s2sim::evaluate::evaluate_scene;
use sim::format::load_scenario;

const SCORE_TOL: f64 = 1e-6;

#[test]
fn golden_cases_end_to_end_with_pdm_closed() {
    let Some((dir, names)) = golden_cases() else { return };
    let mut failures = Vec::new();
    for name in &names {
        let exp = read_json(&dir.join(format!("{name}.expected.json")));
        let scenario = load_scenario(&dir.join(format!("{name}.json"))).unwrap_or_else(|e| panic!("{name}: {e}"));
        let ev = match evaluate_scene(&scenario) {
            Ok(ev) => ev,
            Err(e) => {
                failures.push(format!("{name}: {e}"));
                continue;
            }
        };
        let s = &ev.candidates[0].score;
        let m = &exp["metrics"];
        for (label, ours, key) in [
            ("nc", s.nc, "nc"),
            ("dac", s.dac, "dac"),
            ("ddc", s.ddc, "ddc"),
            ("ttc", s.ttc, "ttc"),
            ("c", s.comfort, "c"),
        ] {
            if ours != f(&m[key]) {
                failures.push(format!("{name}: {label} = {ours}, expected {}", f(&m[key])));
            }
        }
        for (label, ours, key) in [("ep", s.ep, "ep"), ("pdms", s.pdms, "pdms")] {
            if (ours - f(&m[key])).abs() > SCORE_TOL {
                failures.push(format!("{name}: {label} = {ours}, expected {}", f(&m[key])));
            }
        }
        let r = &exp["reference"];
        let (_, rm) = ev.reference_rollout().expect("PDM-Closed rollout");
        if rm.nc != f(&r["nc"])
            || rm.dac != f(&r["dac"])
            || (rm.raw_progress_m - f(&r["raw_progress_m"])).abs() > SCORE_TOL
        {
            failures.push(format!(
                "{name}: reference nc {} dac {} progress {} vs expected {} {} {}",
                rm.nc,
                rm.dac,
                rm.raw_progress_m,
                f(&r["nc"]),
                f(&r["dac"]),
                f(&r["raw_progress_m"])
            ));
        }
    }
    assert!(failures.is_empty(), "{} mismatches:\n{}", failures.len(), failures.join("\n"));
}

/// Rotates every world-frame quantity of a scene file about its ego position: map points (and the headings of
/// `[x, y, heading]` points), the ego pose, agent poses and velocities. Ego-frame values (the ego's velocity and
/// acceleration, the candidates' poses) stay.
fn rotated_scene(scene: &serde_json::Value, angle_rad: f64) -> serde_json::Value {
    use serde_json::Value;
    let (s, c) = angle_rad.sin_cos();
    let (ox, oy) = (f(&scene["ego"]["x"]), f(&scene["ego"]["y"]));
    let turn = |x: f64, y: f64| (ox + c * (x - ox) - s * (y - oy), oy + s * (x - ox) + c * (y - oy));
    fn map_points(v: &mut Value, turn: &dyn Fn(f64, f64) -> (f64, f64), angle_rad: f64) {
        match v {
            Value::Array(items) if (2..=3).contains(&items.len()) && items.iter().all(Value::is_number) => {
                let (x, y) = turn(f(&items[0]), f(&items[1]));
                items[0] = x.into();
                items[1] = y.into();
                if items.len() == 3 {
                    items[2] = (f(&items[2]) + angle_rad).into();
                }
            }
            Value::Array(items) => items.iter_mut().for_each(|e| map_points(e, turn, angle_rad)),
            Value::Object(fields) => fields.values_mut().for_each(|e| map_points(e, turn, angle_rad)),
            _ => {}
        }
    }
    let mut out = scene.clone();
    map_points(&mut out["map"], &turn, angle_rad);
    out["ego"]["heading"] = (f(&scene["ego"]["heading"]) + angle_rad).into();
    for frame in out["agents"]["frames"].as_array_mut().expect("frames") {
        for a in frame.as_array_mut().expect("a frame") {
            let (x, y) = turn(f(&a["x"]), f(&a["y"]));
            a["x"] = x.into();
            a["y"] = y.into();
            a["heading"] = (f(&a["heading"]) + angle_rad).into();
            if a.get("vx").is_some() {
                let (vx, vy) = (f(&a["vx"]), f(&a["vy"]));
                a["vx"] = (c * vx - s * vy).into();
                a["vy"] = (s * vx + c * vy).into();
            }
        }
    }
    out
}

/// The golden cases with objects dead ahead of or behind the ego (rear-ended, following a lead vehicle, dense
/// traffic), each turned to 24 orientations: NC, DAC and TTC of the candidate and of the PDM-Closed reference are
/// the same at every orientation. On such geometry the angle test's dot product is ±1 up to its last bit; read
/// with its rounding (NaN past ±1) on simulated steps, 7 of these scenes changed NC or TTC with the orientation,
/// the candidate or the reference, some to a collision with no TTC infraction: a combination the original never
/// gives where its NC and TTC come from the same test (`scorer/src/util/relative_angle.rs`).
#[test]
fn knife_edge_scenes_score_the_same_at_every_orientation() {
    let Some((dir, names)) = golden_cases() else { return };
    let prefixes = ["rear_end_by_other", "lead_vehicle", "dense_traffic", "ttc_close_pass", "static_object", "cut_in"];
    let names: Vec<&String> = names.iter().filter(|n| prefixes.iter().any(|p| n.starts_with(p))).collect();
    assert!(names.len() >= 20, "{} knife-edge candidates in the corpus", names.len());
    let mut failures = Vec::new();
    for name in names {
        let scene = read_json(&dir.join(format!("{name}.json")));
        let mut seen: Vec<(f64, [f64; 6])> = Vec::new();
        for i in 0..24 {
            let angle = -3.0 + i as f64 * 0.2609;
            let bytes = serde_json::to_vec(&rotated_scene(&scene, angle)).expect("serialises");
            let scenario = sim::format::parse_scenario(&bytes).unwrap_or_else(|e| panic!("{name} turned {angle}: {e}"));
            let ev = evaluate_scene(&scenario).unwrap_or_else(|e| panic!("{name} turned {angle}: {e}"));
            let m = &ev.candidates[0].metrics;
            let (_, r) = ev.reference_rollout().expect("PDM-Closed reference rolled out");
            seen.push((angle, [m.nc, m.dac, m.ttc, r.nc, r.dac, r.ttc]));
        }
        if let Some((angle, other)) = seen.iter().find(|(_, v)| *v != seen[0].1) {
            failures.push(format!(
                "{name}: [nc, dac, ttc, ref nc, ref dac, ref ttc] {:?} at {}, {other:?} at {angle}",
                seen[0].1, seen[0].0
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

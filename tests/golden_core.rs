//! The golden corpus in progress mode (issue: core evaluator): every case's candidate scored with the reference's
//! raw progress supplied as `X = reference.raw_progress_m · reference.nc · reference.dac`.
//!
//! Tolerances: NC, DAC, DDC, TTC, C exact; EP and PDMS within 1e-6 (the corpus README says ~1e-9 is reachable);
//! simulated and interpolated states within 1e-6 at all 41 steps; centerline within 1e-9; map tokens and route
//! lanes equal.

use crate::common;

use common::{f, golden_cases, read_json};
use s2sim::evaluate::evaluate_scene;
use sim::format::parse_raw;
use sim::format::RawReference;

const STATE_TOL: f64 = 1e-6;
const SCORE_TOL: f64 = 1e-6;

#[test]
fn golden_cases_progress_mode() {
    let Some((dir, names)) = golden_cases() else { return };
    assert!(names.len() >= 100, "expected the golden corpus, found {} cases", names.len());
    let mut failures = Vec::new();
    for name in &names {
        let exp = read_json(&dir.join(format!("{name}.expected.json")));
        let mut raw = parse_raw(&std::fs::read(dir.join(format!("{name}.json"))).unwrap()).expect("parses");
        let r = &exp["reference"];
        raw.reference = RawReference::Progress { raw_progress_m: f(&r["raw_progress_m"]) * f(&r["nc"]) * f(&r["dac"]) };
        let scenario = raw.into_scenario().unwrap_or_else(|e| panic!("{name}: {e}"));
        let ev = match evaluate_scene(&scenario) {
            Ok(ev) => ev,
            Err(e) => {
                failures.push(format!("{name}: evaluation failed: {e}"));
                continue;
            }
        };
        let mut fail = |what: String| failures.push(format!("{name}: {what}"));
        let dump = &exp["dump"];

        // Scene preparation.
        let map = &scenario.map;
        let lanes: Vec<String> = ev.prepared.route_lanes.iter().map(|l| map.lane(*l).id.clone()).collect();
        let exp_lanes: Vec<String> =
            dump["route_lane_ids"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect();
        if lanes != exp_lanes {
            fail(format!("route lanes {lanes:?} != {exp_lanes:?}"));
        }
        let tokens: Vec<(String, String)> =
            ev.prepared.drivable_map.entries.iter().map(|e| (e.token.clone(), e.layer.as_str().to_string())).collect();
        let exp_tokens: Vec<(String, String)> = dump["drivable_map_tokens"]
            .as_array()
            .unwrap()
            .iter()
            .zip(dump["drivable_map_types"].as_array().unwrap())
            .map(|(t, ty)| (t.as_str().unwrap().to_string(), ty.as_str().unwrap().to_string()))
            .collect();
        if tokens != exp_tokens {
            fail(format!("drivable map {} entries != {} expected", tokens.len(), exp_tokens.len()));
        }
        let cl = &ev.prepared.centerline.as_ref().expect("centerline").discrete;
        let exp_cl = dump["centerline_discrete"].as_array().unwrap();
        if cl.len() != exp_cl.len() {
            fail(format!("centerline has {} points, expected {}", cl.len(), exp_cl.len()));
        } else {
            for (p, e) in cl.iter().zip(exp_cl) {
                let d = (p.x - f(&e[0])).abs().max((p.y - f(&e[1])).abs()).max((p.heading - f(&e[2])).abs());
                if d > 1e-9 {
                    fail(format!("centerline point off by {d}"));
                    break;
                }
            }
        }

        // Simulation of the candidate.
        let cand = &ev.candidates[0];
        for (label, ours, key) in [
            ("target", &cand.reference_states, "target_states"),
            ("simulated", &cand.simulated_states, "simulated_states"),
        ] {
            let exp_states = dump[key][1].as_array().unwrap();
            assert_eq!(ours.len(), 41);
            let mut worst = (0.0_f64, 0, 0);
            for (t, (row, erow)) in ours.iter().zip(exp_states).enumerate() {
                for (k, v) in row.iter().enumerate() {
                    let ev = f(&erow[k]);
                    let mut d = (v - ev).abs();
                    if k == 2 {
                        d = d.min((d - 2.0 * std::f64::consts::PI).abs());
                    }
                    if d > worst.0 {
                        worst = (d, t, k);
                    }
                }
            }
            if worst.0 > STATE_TOL {
                fail(format!("{label} state off by {:.3e} at step {} column {}", worst.0, worst.1, worst.2));
            }
        }
        // Ego areas; `multiple_lanes` is computed on demand (NC and TTC read it at contacts), here at every step.
        let areas = dump["ego_areas"][1].as_array().unwrap();
        let multiple_lanes = scorer::ego_area::MultipleLanes::new(&ev.prepared.drivable_map, None);
        for (t, (a, e)) in cand.metrics.ego_areas.iter().zip(areas).enumerate() {
            let e: Vec<bool> =
                e.as_array().unwrap().iter().map(|v| v.as_f64() == Some(1.0) || v.as_bool() == Some(true)).collect();
            let lanes = multiple_lanes.at(&cand.metrics.boxes[t]);
            if [lanes, a.non_drivable_area, a.oncoming_traffic] != [e[0], e[1], e[2]] {
                fail(format!("ego areas differ at step {t}: ours {a:?}, multiple lanes {lanes}, expected {e:?}"));
                break;
            }
        }
        // The drivable-area grid (a scene's rollouts after the first GRID_AFTER_ROLLOUTS go through it) gives the
        // same flags on this real map, for the candidate's boxes and the reference's when it is simulated.
        let dm = &ev.prepared.drivable_map;
        let grid = sim::area_grid::AreaGrid::build(dm).expect("a golden map gets a grid");
        let lanes_through_grid = scorer::ego_area::MultipleLanes::new(dm, Some(&grid));
        let reference_boxes = ev.reference_rollout().map(|(_, m)| &m.boxes[..]).unwrap_or_default();
        for boxes in [&cand.metrics.boxes[..], reference_boxes] {
            let on_route = &ev.prepared.on_route;
            let exact = scorer::ego_area::ego_areas(boxes, dm, None, on_route);
            if scorer::ego_area::ego_areas(boxes, dm, Some(&grid), on_route) != exact {
                fail("ego areas through the grid differ from the exact tests".into());
            }
            if boxes.iter().any(|b| lanes_through_grid.at(b) != multiple_lanes.at(b)) {
                fail("multiple lanes through the grid differ from the exact tests".into());
            }
        }

        // Metrics.
        let m = &exp["metrics"];
        let s = &cand.score;
        for (label, ours, key) in [
            ("nc", s.nc, "nc"),
            ("dac", s.dac, "dac"),
            ("ddc", s.ddc, "ddc"),
            ("ttc", s.ttc, "ttc"),
            ("c", s.comfort, "c"),
        ] {
            if ours != f(&m[key]) {
                fail(format!("{label} = {ours}, expected {}", f(&m[key])));
            }
        }
        for (label, ours, key) in [("ep", s.ep, "ep"), ("pdms", s.pdms, "pdms")] {
            if (ours - f(&m[key])).abs() > SCORE_TOL {
                fail(format!("{label} = {ours}, expected {}", f(&m[key])));
            }
        }
        let c = &exp["candidate"];
        if (cand.metrics.raw_progress_m - f(&c["raw_progress_m"])).abs() > SCORE_TOL {
            fail(format!("raw progress {} != {}", cand.metrics.raw_progress_m, f(&c["raw_progress_m"])));
        }
        let coll_t = cand.metrics.collision.first_at_fault_step.map(|t| t as f64 * 0.1);
        let exp_coll = c["collision_time_s"].as_f64();
        if coll_t.is_some() != exp_coll.is_some() || coll_t.zip(exp_coll).is_some_and(|(a, b)| (a - b).abs() > 1e-9) {
            fail(format!("collision time {coll_t:?} != {exp_coll:?}"));
        }
        let ttc_t = cand.metrics.ttc_detail.first_violation_step.map(|t| t as f64 * 0.1);
        let exp_ttc = c["ttc_infraction_time_s"].as_f64();
        if ttc_t.is_some() != exp_ttc.is_some() || ttc_t.zip(exp_ttc).is_some_and(|(a, b)| (a - b).abs() > 1e-9) {
            fail(format!("ttc time {ttc_t:?} != {exp_ttc:?}"));
        }
    }
    if !failures.is_empty() {
        panic!("{} golden mismatches:\n{}", failures.len(), failures.join("\n"));
    }
    eprintln!("golden progress mode: {} cases match", names.len());
}

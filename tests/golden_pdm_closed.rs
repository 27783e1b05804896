//! The golden corpus against our PDM-Closed (issue: PDM-Closed in metric caching): for every case, the output
//! trajectory (`dump.pdm_closed_trajectory_10hz`, 51 states), the selected proposal, the 15 internal proposals'
//! metrics (`pdm_closed_internal`) and, where present, their simulated states.
//!
//! Tolerances: trajectory 1e-6 m / 1e-6 rad; NC, DAC, DDC, TTC, C exact; EP, score and raw progress within 1e-6;
//! internal states within 1e-6.

use crate::common;

use common::{f, golden_cases, read_json};
use sim::format::parse_raw;
use sim::prepare::prepare;

const POSE_TOL: f64 = 1e-6;
const SCORE_TOL: f64 = 1e-6;
const STATE_TOL: f64 = 1e-6;
/// Score gap below which two proposals count as tied (see the selection check).
const TIE_TOL: f64 = 1e-12;

fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).abs();
    d.min((d - 2.0 * std::f64::consts::PI).abs())
}

#[test]
fn golden_pdm_closed() {
    let Some((dir, names)) = golden_cases() else { return };
    assert!(names.len() >= 100, "expected the golden corpus, found {} cases", names.len());
    let only = std::env::var("GOLDEN_ONLY").ok();
    let mut failures: Vec<String> = Vec::new();
    let mut failed_cases = 0usize;
    let mut checked = 0usize;
    let mut ties = 0usize;
    for name in &names {
        if only.as_deref().is_some_and(|o| !name.contains(o)) {
            continue;
        }
        checked += 1;
        let exp = read_json(&dir.join(format!("{name}.expected.json")));
        let raw = parse_raw(&std::fs::read(dir.join(format!("{name}.json"))).unwrap()).expect("parses");
        let scenario = raw.into_scenario().unwrap_or_else(|e| panic!("{name}: {e}"));
        let mut case: Vec<String> = Vec::new();
        let prepared = match prepare(&scenario) {
            Ok(p) => p,
            Err(e) => {
                failures.push(format!("{name}: prepare failed: {e}"));
                failed_cases += 1;
                continue;
            }
        };
        let out = match planner::pdm_closed(&scenario, &prepared) {
            Ok(o) => o,
            Err(e) => {
                failures.push(format!("{name}: PDM-Closed failed: {e}"));
                failed_cases += 1;
                continue;
            }
        };
        let internal = &exp["pdm_closed_internal"];

        // Selected proposal. A different index is accepted only as a noise-level tie: the reference's pick and ours
        // score within TIE_TOL of each other in our run (np.argmax on values that differ by ~1e-14 between the two
        // implementations, e.g. two proposals stopped at the same red light); the trajectory check below still
        // applies to the proposal we picked.
        let exp_sel = internal["selected_index"].as_u64().unwrap() as usize;
        if out.selected_index != exp_sel {
            let gap = (out.proposals[out.selected_index].score - out.proposals[exp_sel].score).abs();
            if gap > TIE_TOL {
                let ours: Vec<String> = out.proposals.iter().map(|p| format!("{:.4}", p.score)).collect();
                case.push(format!("selected {} != {exp_sel} (our scores {})", out.selected_index, ours.join(" ")));
            } else {
                eprintln!(
                    "{name}: selected {} vs reference {exp_sel}: tie within {gap:.1e} (accepted)",
                    out.selected_index
                );
                ties += 1;
            }
        }

        // Trajectory.
        let exp_traj = exp["dump"]["pdm_closed_trajectory_10hz"].as_array().unwrap();
        assert_eq!(out.trajectory_10hz.len(), 51);
        let mut worst = (0.0_f64, 0usize, "");
        for (t, (p, e)) in out.trajectory_10hz.iter().zip(exp_traj).enumerate() {
            let dxy = (p.x - f(&e[0])).abs().max((p.y - f(&e[1])).abs());
            let dh = angle_diff(p.heading, f(&e[2]));
            if dxy > worst.0 {
                worst = (dxy, t, "xy");
            }
            if dh > worst.0 {
                worst = (dh, t, "heading");
            }
        }
        if worst.0 > POSE_TOL {
            case.push(format!("trajectory off by {:.3e} ({}) at step {}", worst.0, worst.2, worst.1));
        }

        // Reference states (41) of the trajectory against the dump's target_states[0].
        let refs = planner::reference_states_41(&scenario, &out);
        let exp_refs = exp["dump"]["target_states"][0].as_array().unwrap();
        let mut worst_ref = (0.0_f64, 0usize, 0usize);
        for (t, (row, erow)) in refs.iter().zip(exp_refs).enumerate() {
            for (k, v) in row.iter().enumerate() {
                let d = if k == 2 { angle_diff(*v, f(&erow[k])) } else { (v - f(&erow[k])).abs() };
                if d > worst_ref.0 {
                    worst_ref = (d, t, k);
                }
            }
        }
        if worst_ref.0 > POSE_TOL {
            case.push(format!(
                "reference state off by {:.3e} at step {} column {}",
                worst_ref.0, worst_ref.1, worst_ref.2
            ));
        }

        // Internal proposals.
        for (p, prop) in out.proposals.iter().enumerate() {
            for (label, ours, key) in [
                ("nc", prop.nc, "nc"),
                ("dac", prop.dac, "dac"),
                ("ddc", prop.ddc, "ddc"),
                ("ttc", prop.ttc, "ttc"),
                ("c", prop.c, "c"),
            ] {
                let e = f(&internal[key][p]);
                if ours != e {
                    case.push(format!("proposal {p}: {label} = {ours}, expected {e}"));
                }
            }
            for (label, ours, key) in [
                ("ep", prop.ep, "ep"),
                ("score", prop.score, "score"),
                ("raw_progress_m", prop.raw_progress_m, "raw_progress_m"),
            ] {
                let e = f(&internal[key][p]);
                if !((ours - e).abs() <= SCORE_TOL) {
                    case.push(format!("proposal {p}: {label} = {ours}, expected {e}"));
                }
            }
            for (label, ours, key) in [
                ("collision_time_s", prop.collision_time_s, "collision_time_s"),
                ("ttc_infraction_time_s", prop.ttc_infraction_time_s, "ttc_infraction_time_s"),
            ] {
                let e = internal[key][p].as_f64();
                let same = match (ours, e) {
                    (None, None) => true,
                    (Some(a), Some(b)) => (a - b).abs() < 1e-9,
                    _ => false,
                };
                if !same {
                    case.push(format!("proposal {p}: {label} = {ours:?}, expected {e:?}"));
                }
            }
            if let Some(states) = internal.get("states").and_then(|s| s.as_array()) {
                let exp_states = states[p].as_array().unwrap();
                let mut w = (0.0_f64, 0usize, 0usize);
                for (t, (row, erow)) in prop.states.iter().zip(exp_states).enumerate() {
                    for (k, v) in row.iter().enumerate() {
                        let d = if k == 2 { angle_diff(*v, f(&erow[k])) } else { (v - f(&erow[k])).abs() };
                        if !(d <= w.0) {
                            w = (d, t, k);
                        }
                    }
                }
                if w.0 > STATE_TOL || w.0.is_nan() {
                    case.push(format!("proposal {p}: state off by {:.3e} at step {} column {}", w.0, w.1, w.2));
                }
            }
        }
        if !case.is_empty() {
            failed_cases += 1;
            eprintln!("{name}: {} mismatches", case.len());
            failures.extend(case.into_iter().map(|c| format!("{name}: {c}")));
        }
    }
    if !failures.is_empty() {
        panic!(
            "{failed_cases} of {checked} golden cases mismatch ({} mismatches):\n{}",
            failures.len(),
            failures.join("\n")
        );
    }
    eprintln!("golden PDM-Closed: {checked} cases match ({ties} selections decided by a noise-level tie)");
}

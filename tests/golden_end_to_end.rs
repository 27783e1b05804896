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

//! Acceptance on real recorded data (`../shared/data`): convert both shared datasets with the CLI's defaults and
//! score the recorded `expert` (reference = PDM-Closed). Skips loudly without `../shared`
//! (`S2SIM_REQUIRE_SHARED=1` fails instead).
//!
//! Measured with the defaults: AV2 20/20 scenes NC = DAC = 1; CommonRoad 293/313
//! (all 20 failures are recorded NGSIM cars at a lanelet edge or tracked into a stopped queue; see
//! `docs/real_data.md`), 313/333 = 94.0 % overall. The floors below guard that figure.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn convert(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_s2sim")).arg("convert").args(args).output().expect("runs s2sim");
    assert!(out.status.success(), "s2sim convert {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
}

fn share(rows: &[s2sim::evaluate::Row]) -> (usize, usize, Vec<String>) {
    let mut ok = 0;
    let mut bad = Vec::new();
    for r in rows {
        assert_eq!(r.candidate, "expert");
        let s = r.result.as_ref().unwrap_or_else(|e| panic!("{}: invalid row: {e}", r.token));
        if s.nc == 1.0 && s.dac == 1.0 {
            ok += 1;
        } else {
            bad.push(format!("{} (NC {}, DAC {})", r.token, s.nc, s.dac));
        }
    }
    (ok, rows.len(), bad)
}

fn dirs(dir: &Path, want_dir: bool, ext: &str) -> Vec<String> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| if want_dir { p.is_dir() } else { p.extension().is_some_and(|e| e == ext) })
        .collect();
    v.sort();
    v.into_iter().map(|p| p.to_string_lossy().into_owned()).collect()
}

#[test]
fn recorded_experts_are_collision_free_and_on_the_road() {
    let Some(data) = common::shared_dir("data") else { return };
    let tmp = std::env::temp_dir().join(format!("s2sim-it-real-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let (av2_out, cr_out) = (tmp.join("av2"), tmp.join("commonroad"));

    let logs = dirs(&data.join("av2"), true, "");
    assert_eq!(logs.len(), 2, "{logs:?}");
    let mut args: Vec<&str> = logs.iter().map(String::as_str).collect();
    let out = av2_out.to_string_lossy().into_owned();
    args.extend(["--out", &out, "--format", "mcap"]);
    convert(&[&["av2"], &args[..]].concat());

    let files = dirs(&data.join("commonroad"), false, "xml");
    assert_eq!(files.len(), 5, "{files:?}");
    let mut args: Vec<&str> = files.iter().map(String::as_str).collect();
    let out = cr_out.to_string_lossy().into_owned();
    args.extend(["--out", &out]);
    convert(&[&["commonroad"], &args[..]].concat());

    let av2 = s2sim::run::score_paths(&[av2_out], 0).unwrap();
    let cr = s2sim::run::score_paths(&[cr_out], 0).unwrap();
    let (a_ok, a_n, a_bad) = share(&av2);
    let (c_ok, c_n, c_bad) = share(&cr);
    let all = (a_ok + c_ok) as f64 / (a_n + c_n) as f64;
    eprintln!(
        "real data: AV2 {a_ok}/{a_n}, CommonRoad {c_ok}/{c_n}, all {}/{} = {:.1} % with NC = DAC = 1\nfailures: {:?}",
        a_ok + c_ok,
        a_n + c_n,
        100.0 * all,
        [a_bad.clone(), c_bad.clone()].concat()
    );
    assert_eq!(a_n, 20, "2 logs × 10 windows at the default 1 s stride");
    assert!(a_ok as f64 / a_n as f64 >= 0.95, "AV2 below 95 %: {a_bad:?}");
    assert!(c_n >= 300, "{c_n} CommonRoad scenes");
    assert!(c_ok as f64 / c_n as f64 >= 0.93, "CommonRoad below its measured 93.6 %: {c_bad:?}");
    assert!(all >= 0.935, "overall {all}");
    std::fs::remove_dir_all(&tmp).ok();
}

//! Acceptance on real recorded data (`../shared/data`): convert both shared datasets with the CLI's defaults and
//! score the recorded `expert` (reference = PDM-Closed). Skips loudly without `../shared`
//! (`S2SIM_REQUIRE_SHARED=1` fails instead).
//!
//! Measured with the defaults: AV2 20/20 scenes NC = DAC = 1; CommonRoad 291/297 after the converter's
//! data-quality filter dropped the 16 windows whose recorded ego footprint leaves the lanelet map; 311/317 =
//! 98.1 % overall. Without the filter (`--keep-off-map-egos`, the old behaviour) CommonRoad is 293/313 and the
//! total 313/333 = 94.0 %, below the 95 % aim: the overall assertion fails without the filter. The remaining six
//! failures are explained in `docs/real_data.md`.

use crate::common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Runs `s2sim convert ARGS`, which must succeed; returns its stderr.
fn convert(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_s2sim")).arg("convert").args(args).output().expect("runs s2sim");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "s2sim convert {args:?} failed:\n{stderr}");
    stderr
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

/// The tokens of the stderr lines starting with `prefix` (`dropped: TOKEN: …`, `warning: kept TOKEN (…`).
fn tokens_after(stderr: &str, prefix: &str) -> BTreeSet<String> {
    stderr
        .lines()
        .filter_map(|l| l.strip_prefix(prefix))
        .map(|rest| rest.split([':', ' ']).next().unwrap().to_string())
        .collect()
}

/// The windows whose recorded 10 Hz ego footprint (current frame + 4 s) has a corner off every roadblock /
/// intersection polygon of the 100 m drivable map (the converter's filter, the scorer's DAC test).
const OFF_MAP: [&str; 16] = [
    "cr_Lanker-2_1_o284_t015",
    "cr_Lanker-2_1_o284_t025",
    "cr_Lanker-2_1_o284_t035",
    "cr_Lanker-2_3_o2134_t015",
    "cr_Lanker-2_3_o2166_t035",
    "cr_US101-4_1_o389_t015",
    "cr_US101-5_1_o449_t015",
    "cr_US101-5_1_o449_t025",
    "cr_US101-5_1_o449_t035",
    "cr_US101-5_1_o457_t055",
    "cr_US101-5_1_o462_t055",
    "cr_US101-5_1_o507_t015",
    "cr_US101-5_1_o507_t025",
    "cr_US101-5_1_o507_t035",
    "cr_US101-5_1_o507_t045",
    "cr_US101-5_1_o507_t055",
];

/// The 13 windows found (before the filter existed) with the recorded box over the lanelet edge at one of the
/// expert's 0.5 s poses: a coarser, independent measurement that the filter must catch.
const OFF_MAP_AT_EXPERT_POSES: [&str; 13] = [
    "cr_Lanker-2_1_o284_t015",
    "cr_Lanker-2_1_o284_t025",
    "cr_Lanker-2_1_o284_t035",
    "cr_Lanker-2_3_o2166_t035",
    "cr_US101-4_1_o389_t015",
    "cr_US101-5_1_o449_t035",
    "cr_US101-5_1_o457_t055",
    "cr_US101-5_1_o462_t055",
    "cr_US101-5_1_o507_t015",
    "cr_US101-5_1_o507_t025",
    "cr_US101-5_1_o507_t035",
    "cr_US101-5_1_o507_t045",
    "cr_US101-5_1_o507_t055",
];

/// The CommonRoad recordings the exact figures of `recorded_experts_are_collision_free_and_on_the_road` come from.
const ORIGINAL_FIVE: [&str; 5] = [
    "USA_Lanker-2_1_T-1.xml",
    "USA_Lanker-2_3_T-1.xml",
    "USA_Peach-2_1_T-1.xml",
    "USA_US101-4_1_T-1.xml",
    "USA_US101-5_1_T-1.xml",
];

/// Every CommonRoad recording of `../shared/data` (34 today, ~1 800 scenes) converts with the defaults and the
/// recorded experts meet the 95 % aim (measured: 1 753 / 1 785 = 98.2 % with NC = DAC = 1, 93 windows dropped by
/// the off-map filter, no invalid row).
#[test]
fn every_commonroad_recording_converts_and_scores() {
    let Some(data) = common::shared_dir("data") else { return };
    let tmp = common::TempDir::new("real-all");
    let files = dirs(&data.join("commonroad"), false, "xml");
    assert!(files.len() >= 5, "{files:?}");
    let files: Vec<&str> = files.iter().map(String::as_str).collect();
    let out = tmp.0.join("cr").to_string_lossy().into_owned();
    // Some recordings hold no car tracked for 5.5 s (Peach-3_*): those sources fail with "no scene" (exit 1), the
    // others convert.
    let run = common::s2sim(&[&["convert", "commonroad"], &files[..], &["--out", &out]].concat());
    let stderr = String::from_utf8_lossy(&run.stderr);
    let errors: Vec<&str> = stderr.lines().filter(|l| l.starts_with("error: ")).collect();
    assert!(errors.iter().all(|l| l.contains("no scene: no recorded car has")), "{stderr}");
    assert_eq!(run.status.code(), Some(if errors.is_empty() { 0 } else { 1 }), "{stderr}");
    let rows = s2sim::run::score_paths(&[PathBuf::from(&out)], 0).unwrap();
    let (ok, n, bad) = share(&rows);
    eprintln!("all CommonRoad recordings: {ok}/{n} = {:.1} % with NC = DAC = 1", 100.0 * ok as f64 / n as f64);
    assert!(n > 0);
    assert!(ok as f64 / n as f64 >= 0.95, "{ok}/{n} below the 95 % aim: {bad:?}");
}

#[test]
fn recorded_experts_are_collision_free_and_on_the_road() {
    let Some(data) = common::shared_dir("data") else { return };
    let tmp = std::env::temp_dir().join(format!("s2sim-it-real-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let (av2_out, cr_out, cr_all_out) = (tmp.join("av2"), tmp.join("commonroad"), tmp.join("commonroad-all"));

    let logs = dirs(&data.join("av2"), true, "");
    assert_eq!(logs.len(), 2, "{logs:?}");
    let mut args: Vec<&str> = logs.iter().map(String::as_str).collect();
    let out = av2_out.to_string_lossy().into_owned();
    args.extend(["--out", &out, "--format", "mcap"]);
    let av2_err = convert(&[&["av2"], &args[..]].concat());
    assert!(!av2_err.contains("dropped"), "the AV2 converter has no filter:\n{av2_err}");

    // The exact figures below were measured on the five recordings the corpus first held; `../shared/data` now
    // holds 34 (all of them: `every_commonroad_recording_converts_and_scores`).
    let files: Vec<String> =
        ORIGINAL_FIVE.iter().map(|f| data.join("commonroad").join(f).to_string_lossy().into_owned()).collect();
    assert!(files.iter().all(|f| Path::new(f).is_file()), "{files:?}");
    let files: Vec<&str> = files.iter().map(String::as_str).collect();
    let out = cr_out.to_string_lossy().into_owned();
    let cr_err = convert(&[&["commonroad"], &files[..], &["--out", &out]].concat());
    let out = cr_all_out.to_string_lossy().into_owned();
    let cr_all_err = convert(&[&["commonroad"], &files[..], &["--out", &out, "--keep-off-map-egos"]].concat());

    // The filter drops exactly the off-map windows, says so in the summary, and the flag keeps them (named).
    let want: BTreeSet<String> = OFF_MAP.iter().map(|s| s.to_string()).collect();
    assert_eq!(tokens_after(&cr_err, "dropped: "), want, "{cr_err}");
    assert!(cr_err.contains("297 scenes written; 16 windows dropped"), "{cr_err}");
    assert_eq!(tokens_after(&cr_all_err, "warning: kept "), want, "{cr_all_err}");
    assert!(!cr_all_err.contains("dropped") && cr_all_err.contains("313 scenes written"), "{cr_all_err}");
    assert!(OFF_MAP_AT_EXPERT_POSES.iter().all(|t| want.contains(*t)));
    let written = |d: &Path| -> BTreeSet<String> {
        dirs(d, false, "json")
            .iter()
            .map(|p| Path::new(p).file_stem().unwrap().to_string_lossy().into_owned())
            .collect()
    };
    let (kept, all) = (written(&cr_out), written(&cr_all_out));
    assert_eq!(all.len(), 313);
    assert_eq!(all.difference(&kept).cloned().collect::<BTreeSet<_>>(), want);
    assert!(kept.is_subset(&all));

    let av2 = s2sim::run::score_paths(&[av2_out], 0).unwrap();
    let cr = s2sim::run::score_paths(&[cr_out], 0).unwrap();
    let cr_all = s2sim::run::score_paths(&[cr_all_out], 0).unwrap();
    let (a_ok, a_n, a_bad) = share(&av2);
    let (c_ok, c_n, c_bad) = share(&cr);
    let (k_ok, k_n, k_bad) = share(&cr_all);
    let all = (a_ok + c_ok) as f64 / (a_n + c_n) as f64;
    let unfiltered = (a_ok + k_ok) as f64 / (a_n + k_n) as f64;
    eprintln!(
        "real data: AV2 {a_ok}/{a_n}, CommonRoad {c_ok}/{c_n}, all {}/{} = {:.1} % with NC = DAC = 1\nfailures: {:?}\n\
         without the filter: CommonRoad {k_ok}/{k_n}, all {}/{} = {:.1} %",
        a_ok + c_ok,
        a_n + c_n,
        100.0 * all,
        [a_bad.clone(), c_bad.clone()].concat(),
        a_ok + k_ok,
        a_n + k_n,
        100.0 * unfiltered,
    );
    assert_eq!(a_n, 20, "2 logs × 10 windows at the default 1 s stride");
    assert!(a_ok as f64 / a_n as f64 >= 0.95, "AV2 below 95 %: {a_bad:?}");
    assert_eq!(c_n, 297);
    assert!(all >= 0.95, "overall {all} below the 95 % aim: {c_bad:?}");
    assert!(c_ok >= 291, "CommonRoad below its measured 291/297: {c_bad:?}");
    // The filter looks at the recording only, so the windows it keeps score as they did without it.
    let kept_bad: Vec<&String> = k_bad.iter().filter(|b| !want.contains(b.split(' ').next().unwrap())).collect();
    assert_eq!(kept_bad, c_bad.iter().collect::<Vec<_>>());
    // The old behaviour: every window, 293/313 CommonRoad, 94.0 % overall.
    assert_eq!(k_n, 313);
    assert!(k_ok >= 293, "CommonRoad without the filter below its measured 293/313: {k_bad:?}");
    std::fs::remove_dir_all(&tmp).ok();
}

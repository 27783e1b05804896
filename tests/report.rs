//! `s2sim report`: the page for the golden corpus and for two planners on converted real scenes, opened in headless
//! Chromium (installed by `scripts/setup.sh` from Debian's packages; without it the test skips loudly, and
//! `S2SIM_REQUIRE_BROWSER=1`, set by `.ci/run`, makes that a failure): the summary tables' numbers equal the CSVs'
//! average rows, every plot has drawn elements, a screenshot is taken; bad CSVs are clear errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::common::{self, s2sim, TempDir};

/// Headless Chromium, or `None` after a loud skip.
fn chromium() -> Option<PathBuf> {
    for c in ["/usr/bin/chromium", "/usr/bin/chromium-browser"] {
        if Path::new(c).exists() {
            return Some(PathBuf::from(c));
        }
    }
    assert!(
        std::env::var("S2SIM_REQUIRE_BROWSER").as_deref() != Ok("1"),
        "S2SIM_REQUIRE_BROWSER=1 but no chromium (bash scripts/setup.sh installs Debian's package)"
    );
    eprintln!("\n\n!!!!! SKIPPED: no chromium; the report's browser checks did not run (bash scripts/setup.sh installs it) !!!!!\n");
    None
}

fn browser(chromium: &Path, profile: &Path, extra: &[&str], page: &Path) -> Output {
    let mut c = Command::new(chromium);
    c.args(["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run"])
        .args(["--disable-background-networking", "--disable-component-update", "--disable-sync", "--hide-scrollbars"])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(extra)
        .arg(format!("file://{}", page.display()));
    c.output().expect("chromium runs")
}

/// The page as the browser has it: its DOM after loading.
fn rendered(chromium: &Path, tmp: &Path, page: &Path) -> String {
    let out = browser(chromium, &tmp.join("profile"), &["--dump-dom"], page);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// The `average` row of an `s2sim score` CSV, metrics in NC, DAC, DDC, EP, TTC, C, PDMS order.
fn average(csv_path: &Path) -> [f64; 7] {
    let mut r = csv::Reader::from_path(csv_path).unwrap();
    let h = r.headers().unwrap().clone();
    let cols: Vec<usize> =
        s2sim::compare::METRICS.iter().map(|(m, _)| h.iter().position(|x| x == *m).unwrap()).collect();
    let rec = r.records().map(|x| x.unwrap()).find(|x| x.get(0) == Some("average")).unwrap();
    let mut a = [0.0; 7];
    for (k, &c) in cols.iter().enumerate() {
        a[k] = rec.get(c).unwrap().parse().unwrap();
    }
    a
}

/// Checks the page's summary table of `run` against the CSV and that every plot drew something.
fn check_page(dom: &str, runs: &[(&str, &Path)]) {
    for (name, csv_path) in runs {
        let start = dom
            .find(&format!("<table class=\"summary\" data-run=\"{name}\">"))
            .unwrap_or_else(|| panic!("no summary table for {name}"));
        let table = &dom[start..start + dom[start..].find("</table>").unwrap()];
        let avg = average(csv_path);
        for (k, v) in avg.iter().enumerate() {
            let cell = format!("<td class=\"m{k}\">{}</td>", s2sim::html_report::fmt4(*v));
            assert!(table.contains(&cell), "{name}: summary lacks {cell}: {table}");
        }
    }
    let svgs: Vec<&str> = dom.split("<svg").skip(1).collect();
    assert!(!svgs.is_empty(), "no plots");
    for (i, s) in svgs.iter().enumerate() {
        let body = &s[..s.find("</svg>").unwrap()];
        let drawn =
            ["<rect", "<circle", "<polyline", "<line", "<path"].iter().map(|t| body.matches(t).count()).sum::<usize>();
        // The background, the mesh and at least one data mark.
        assert!(drawn >= 3, "plot {i} has {drawn} drawn elements");
    }
}

#[test]
fn report_of_the_golden_corpus_and_of_two_planners_on_real_scenes_renders_in_chromium() {
    let Some(golden) = common::shared_dir("golden/navsim-v1.1") else { return };
    let Some(data) = common::shared_dir("data/av2") else { return };
    let Some(chromium) = chromium() else { return };
    let tmp = TempDir::new("pages");
    let g_csv = tmp.0.join("golden.csv");
    let out = s2sim(&["score", golden.to_str().unwrap(), "--out", g_csv.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let page = tmp.0.join("golden.html");
    let out = s2sim(&["report", g_csv.to_str().unwrap(), "--names", "golden", "--out", page.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    check_page(&rendered(&chromium, &tmp.0, &page), &[("golden", &g_csv)]);

    // Two planners on converted Argoverse 2 scenes, paired.
    let scenes = tmp.0.join("av2");
    let mut logs: Vec<String> = std::fs::read_dir(&data)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir())
        .map(|p| p.display().to_string())
        .collect();
    logs.sort();
    let mut args = vec!["convert", "av2"];
    args.extend(logs.iter().map(|s| s.as_str()));
    args.extend(["--out", scenes.to_str().unwrap()]);
    let out = s2sim(&args);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let (cv, pdm) = (tmp.0.join("cv.csv"), tmp.0.join("pdm.csv"));
    for (planner, csv_path) in [("constant-velocity", &cv), ("pdm-closed", &pdm)] {
        let out =
            s2sim(&["score", scenes.to_str().unwrap(), "--planner", planner, "--out", csv_path.to_str().unwrap()]);
        assert!(out.status.code().is_some_and(|c| c <= 1), "{}", String::from_utf8_lossy(&out.stderr));
    }
    let page = tmp.0.join("real.html");
    let out = s2sim(&[
        "report",
        cv.to_str().unwrap(),
        pdm.to_str().unwrap(),
        "--names",
        "CV",
        "PDM-Closed",
        "--scenes",
        scenes.to_str().unwrap(),
        "--out",
        page.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let dom = rendered(&chromium, &tmp.0, &page);
    check_page(&dom, &[("CV", &cv), ("PDM-Closed", &pdm)]);
    assert!(
        dom.contains("PDM-Closed vs CV (paired by scene)") && dom.contains("95 % interval"),
        "no paired comparison"
    );
    assert!(
        dom.contains("s2sim view ") && dom.contains(&scenes.display().to_string()),
        "worst scenes name their files"
    );
    let shot = tmp.0.join("real.png");
    let out = browser(
        &chromium,
        &tmp.0.join("profile"),
        &[&format!("--screenshot={}", shot.display()), "--window-size=1280,1500"],
        &page,
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let png = std::fs::read(&shot).unwrap();
    assert!(png.starts_with(b"\x89PNG") && png.len() > 20_000, "screenshot of {} bytes", png.len());
}

#[test]
fn csvs_that_are_not_runs_are_clear_errors() {
    let tmp = TempDir::new("bad");
    let other = tmp.0.join("other.csv");
    std::fs::write(&other, "a,b,c\n1,2,3\n").unwrap();
    let empty = tmp.0.join("empty.csv");
    std::fs::write(&empty, "token,candidate,valid,no_at_fault_collisions,drivable_area_compliance,driving_direction_compliance,ego_progress,time_to_collision,comfort,score,error\n").unwrap();
    let garbage = tmp.0.join("garbage.csv");
    std::fs::write(&garbage, "token,candidate,valid,no_at_fault_collisions,drivable_area_compliance,driving_direction_compliance,ego_progress,time_to_collision,comfort,score,error\nt,c,true,x,1,1,1,1,1,1,\n").unwrap();
    let page = tmp.0.join("r.html");
    for (f, needle) in [(&other, "not a run s2sim reads"), (&empty, "has no rows"), (&garbage, "is not a number")] {
        let out = s2sim(&["report", f.to_str().unwrap(), "--out", page.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains(needle) && err.contains(&f.display().to_string()), "{err}");
    }
    assert!(!page.exists(), "nothing is written for a bad run");
    // navsim's own result CSV, with pandas' index column, is a run.
    let navsim = tmp.0.join("navsim.csv");
    std::fs::write(
        &navsim,
        ",token,valid,no_at_fault_collisions,drivable_area_compliance,ego_progress,time_to_collision_within_bound,comfort,driving_direction_compliance,score\n\
         0,a,True,1.0,1.0,0.5,1.0,1.0,1.0,0.7916666666666666\n1,b,False,,,,,,,\n2,average,False,1.0,1.0,0.5,1.0,1.0,1.0,0.7916666666666666\n",
    )
    .unwrap();
    let out = s2sim(&["report", navsim.to_str().unwrap(), "--out", page.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(html.contains("<td class=\"valid\">1/2</td>") && html.contains("<td class=\"m6\">0.7917</td>"), "{html}");
}

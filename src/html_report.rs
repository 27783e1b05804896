//! `s2sim report`: scoring runs (CSV) → one self-contained HTML page with plots.
//!
//! Reads the CSVs `s2sim score` writes, navsim's own result CSV (with or without pandas' index column) and the
//! episodes CSV of `s2sim stress --out`. The page has, per run, the summary table (the run's `average` row and
//! valid/total), a PDMS histogram, the sub-metric failure rates (NC < 1, DAC 0, DDC < 1, TTC 0, C 0) and EP quantiles
//! as bar charts, and the worst scenes (a table sortable by clicking a header, each with its failing metrics and the
//! command that opens it in Rerun); for the first two score runs, `s2sim compare`'s paired statistics and a scatter
//! of scene-level PDMS; for stress runs, PDMS per environment and density. Plots are SVG drawn by `plotters`, inline;
//! no network, no script needed to read the page (a few lines of inline script only sort tables).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use plotters::prelude::*;

use crate::compare::{paired, METRICS};

/// `s2sim report`.
#[derive(clap::Args, Debug, Clone)]
pub struct ReportArgs {
    /// Runs: CSVs written by `s2sim score` (csv or navsim-csv), navsim's result CSV, or `s2sim stress --out`.
    #[arg(required = true)]
    pub runs: Vec<PathBuf>,
    /// The HTML file to write (atomically).
    #[arg(long)]
    pub out: PathBuf,
    /// A name per run (default: the file stems).
    #[arg(long, num_args = 1..)]
    pub names: Vec<String>,
    /// A Rerun recording of the runs (`score --rerun`), named on the page with the command that opens it.
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
    /// The folder of the scored scenes, so the worst scenes' `s2sim view` commands name their files.
    #[arg(long, value_name = "DIR")]
    pub scenes: Option<PathBuf>,
    /// How many worst scenes to list per run.
    #[arg(long, default_value_t = 25)]
    pub worst: usize,
}

/// One scene row of a score run: metrics in [`METRICS`] order (NC, DAC, DDC, EP, TTC, C, PDMS).
#[derive(Clone, Debug)]
pub struct SceneRow {
    pub token: String,
    pub candidate: String,
    pub metrics: Option<[f64; 7]>,
    pub error: String,
}

/// One episode row of a stress run.
#[derive(Clone, Debug)]
pub struct EpisodeRow {
    pub env: String,
    pub density: String,
    pub pdms: Option<f64>,
    pub nc: Option<f64>,
}

/// A run read from its CSV.
#[derive(Clone, Debug)]
pub enum Run {
    Score { name: String, rows: Vec<SceneRow>, average: Option<[f64; 7]>, navsim: bool },
    Stress { name: String, rows: Vec<EpisodeRow> },
}

impl Run {
    pub fn name(&self) -> &str {
        match self {
            Run::Score { name, .. } | Run::Stress { name, .. } => name,
        }
    }
}

/// navsim's result columns for the [`METRICS`] order.
const NAVSIM_METRICS: [&str; 7] = [
    "no_at_fault_collisions",
    "drivable_area_compliance",
    "driving_direction_compliance",
    "ego_progress",
    "time_to_collision_within_bound",
    "comfort",
    "score",
];

fn truthy(s: &str) -> bool {
    matches!(s, "true" | "True" | "1")
}

/// Reads one run; an unknown CSV or an empty run is an error naming the file.
pub fn read_run(path: &Path, name: &str) -> anyhow::Result<Run> {
    let mut reader = csv::ReaderBuilder::new()
        .flexible(true)
        .from_path(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let headers: Vec<String> = reader
        .headers()
        .with_context(|| format!("{}: no CSV header", path.display()))?
        .iter()
        .map(|s| s.to_string())
        .collect();
    let col = |n: &str| headers.iter().position(|h| h == n);
    let records: Vec<csv::StringRecord> = reader
        .records()
        .enumerate()
        .map(|(i, r)| r.with_context(|| format!("{}: row {}", path.display(), i + 2)))
        .collect::<anyhow::Result<_>>()?;
    let num = |rec: &csv::StringRecord, c: usize, what: &str, line: usize| -> anyhow::Result<Option<f64>> {
        let s = rec.get(c).unwrap_or("").trim();
        if s.is_empty() {
            return Ok(None);
        }
        let v: f64 = s
            .parse()
            .with_context(|| format!("{}: row {line}, column `{what}`: `{s}` is not a number", path.display()))?;
        anyhow::ensure!(v.is_finite(), "{}: row {line}, column `{what}`: not finite", path.display());
        Ok(Some(v))
    };
    if let (Some(env), Some(density), Some(pdms), Some(nc)) = (col("env"), col("density"), col("pdms"), col("nc")) {
        let mut rows = Vec::new();
        for (i, r) in records.iter().enumerate() {
            rows.push(EpisodeRow {
                env: r.get(env).unwrap_or("").to_string(),
                density: r.get(density).unwrap_or("").to_string(),
                pdms: num(r, pdms, "pdms", i + 2)?,
                nc: num(r, nc, "nc", i + 2)?,
            });
        }
        anyhow::ensure!(!rows.is_empty(), "{}: the stress run has no episodes", path.display());
        return Ok(Run::Stress { name: name.to_string(), rows });
    }
    let (token, valid) = match (col("token"), col("valid")) {
        (Some(t), Some(v)) => (t, v),
        _ => bail!(
            "{}: not a run s2sim reads: expected the columns of `s2sim score` (token, candidate, valid, …), navsim's \
             result CSV (token, valid, …, time_to_collision_within_bound, …) or `s2sim stress` (env, density, …, pdms)",
            path.display()
        ),
    };
    let navsim = col("time_to_collision_within_bound").is_some();
    let metric_names: Vec<&str> = if navsim { NAVSIM_METRICS.to_vec() } else { METRICS.iter().map(|m| m.0).collect() };
    let cols: Vec<usize> = metric_names
        .iter()
        .map(|m| col(m).with_context(|| format!("{}: no column `{m}`", path.display())))
        .collect::<anyhow::Result<_>>()?;
    let (cand, err) = (col("candidate"), col("error"));
    let mut rows = Vec::new();
    let mut average = None;
    for (i, r) in records.iter().enumerate() {
        let line = i + 2;
        let mut m = [0.0; 7];
        let mut complete = true;
        for (k, &c) in cols.iter().enumerate() {
            match num(r, c, metric_names[k], line)? {
                Some(v) => m[k] = v,
                None => complete = false,
            }
        }
        let t = r.get(token).unwrap_or("").to_string();
        if t == "average" {
            average = complete.then_some(m);
            continue;
        }
        let ok = truthy(r.get(valid).unwrap_or("")) && complete;
        rows.push(SceneRow {
            token: t,
            candidate: cand.and_then(|c| r.get(c)).unwrap_or("").to_string(),
            metrics: ok.then_some(m),
            error: err.and_then(|c| r.get(c)).unwrap_or("").to_string(),
        });
    }
    anyhow::ensure!(!rows.is_empty(), "{}: the run has no rows", path.display());
    Ok(Run::Score { name: name.to_string(), rows, average, navsim })
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// Four decimals, as the page's tables show numbers.
pub fn fmt4(v: f64) -> String {
    format!("{v:.4}")
}

type Svg = anyhow::Result<String>;

fn plot_err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("drawing a plot: {e:?}")
}

/// A bar chart of labelled values in [0, y_max].
fn bar_chart(title: &str, bars: &[(String, f64)], y_max: f64, color: RGBColor) -> Svg {
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (520, 280)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let n = bars.len().max(1) as i32;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(45)
            .build_cartesian_2d((0..n).into_segmented(), 0.0..y_max)
            .map_err(plot_err)?;
        let labels: Vec<String> = bars.iter().map(|b| b.0.clone()).collect();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n as usize + 1)
            .x_label_formatter(&|x| match x {
                SegmentValue::CenterOf(i) => labels.get(*i as usize).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .draw()
            .map_err(plot_err)?;
        chart
            .draw_series(
                Histogram::vertical(&chart)
                    .margin(12)
                    .style(color.filled())
                    .data(bars.iter().enumerate().map(|(i, (_, v))| (i as i32, v.max(y_max * 0.002)))),
            )
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    Ok(buf)
}

/// A histogram of values in [0, 1], 10 bins (1.0 in the last).
fn histogram(title: &str, values: &[f64], color: RGBColor) -> Svg {
    let mut counts = [0usize; 10];
    for v in values {
        counts[((v * 10.0).floor() as usize).min(9)] += 1;
    }
    let y_max = (*counts.iter().max().unwrap_or(&1)).max(1) as f64 * 1.1;
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (520, 280)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(45)
            .build_cartesian_2d(0.0..1.0, 0.0..y_max)
            .map_err(plot_err)?;
        chart.configure_mesh().x_desc("PDMS").y_desc("scenes").draw().map_err(plot_err)?;
        chart
            .draw_series(counts.iter().enumerate().map(|(i, &c)| {
                Rectangle::new(
                    [(i as f64 / 10.0 + 0.005, 0.0), ((i + 1) as f64 / 10.0 - 0.005, c as f64)],
                    color.filled(),
                )
            }))
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    Ok(buf)
}

/// Scene-level PDMS of two runs against each other.
fn scatter(title: &str, points: &[(f64, f64)], x_name: &str, y_name: &str) -> Svg {
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (420, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(-0.02..1.02, -0.02..1.02)
            .map_err(plot_err)?;
        chart.configure_mesh().x_desc(x_name).y_desc(y_name).draw().map_err(plot_err)?;
        chart.draw_series(LineSeries::new([(0.0, 0.0), (1.0, 1.0)], BLACK.mix(0.3))).map_err(plot_err)?;
        chart
            .draw_series(points.iter().map(|&(x, y)| Circle::new((x, y), 3, BLUE.mix(0.5).filled())))
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    Ok(buf)
}

fn quantile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn failing(m: &[f64; 7]) -> String {
    let mut f = Vec::new();
    if m[0] < 1.0 {
        f.push(format!("NC {}", m[0]));
    }
    if m[1] < 1.0 {
        f.push("DAC 0".to_string());
    }
    if m[4] < 1.0 {
        f.push("TTC 0".to_string());
    }
    if m[5] < 1.0 {
        f.push("C 0".to_string());
    }
    if m[3] < 0.5 {
        f.push(format!("EP {:.2}", m[3]));
    }
    if f.is_empty() {
        "—".into()
    } else {
        f.join(", ")
    }
}

fn score_section(
    out: &mut String,
    name: &str,
    rows: &[SceneRow],
    average: Option<[f64; 7]>,
    args: &ReportArgs,
    idx: usize,
) -> anyhow::Result<()> {
    let valid: Vec<&[f64; 7]> = rows.iter().filter_map(|r| r.metrics.as_ref()).collect();
    let avg = average.or_else(|| {
        (!valid.is_empty()).then(|| {
            let mut a = [0.0; 7];
            for m in &valid {
                for k in 0..7 {
                    a[k] += m[k] / valid.len() as f64;
                }
            }
            a
        })
    });
    let _ = writeln!(out, "<section id=\"run{idx}\"><h2>{}</h2>", esc(name));
    let _ = writeln!(out, "<table class=\"summary\" data-run=\"{}\"><tr><th>valid</th>", esc(name));
    for (_, label) in METRICS {
        let _ = write!(out, "<th>{label}</th>");
    }
    let _ = write!(out, "</tr><tr><td class=\"valid\">{}/{}</td>", valid.len(), rows.len());
    for k in 0..7 {
        let v = avg.map(|a| fmt4(a[k])).unwrap_or_else(|| "n/a".into());
        let _ = write!(out, "<td class=\"m{k}\">{v}</td>");
    }
    let _ = writeln!(out, "</tr></table>");
    if valid.is_empty() {
        let _ = writeln!(out, "<p>No valid rows: nothing to plot.</p></section>");
        return Ok(());
    }
    let pdms: Vec<f64> = valid.iter().map(|m| m[6]).collect();
    let n = valid.len() as f64;
    let rate = |f: &dyn Fn(&[f64; 7]) -> bool| valid.iter().filter(|m| f(m)).count() as f64 / n;
    let fails = vec![
        ("NC<1".to_string(), rate(&|m| m[0] < 1.0)),
        ("DAC 0".to_string(), rate(&|m| m[1] < 1.0)),
        ("DDC<1".to_string(), rate(&|m| m[2] < 1.0)),
        ("TTC 0".to_string(), rate(&|m| m[4] < 1.0)),
        ("C 0".to_string(), rate(&|m| m[5] < 1.0)),
    ];
    let mut ep: Vec<f64> = valid.iter().map(|m| m[3]).collect();
    ep.sort_by(f64::total_cmp);
    let qs: Vec<(String, f64)> =
        [0.1, 0.25, 0.5, 0.75, 0.9].iter().map(|&p| (format!("p{}", (p * 100.0) as u32), quantile(&ep, p))).collect();
    let _ = writeln!(out, "<div class=\"plots\">");
    let _ = writeln!(
        out,
        "<figure class=\"plot\">{}</figure>",
        histogram(&format!("PDMS — {name}"), &pdms, RGBColor(31, 119, 180))?
    );
    let _ = writeln!(
        out,
        "<figure class=\"plot\">{}</figure>",
        bar_chart("failure rate (share of valid rows)", &fails, 1.0, RGBColor(214, 39, 40))?
    );
    let _ = writeln!(
        out,
        "<figure class=\"plot\">{}</figure>",
        bar_chart("EP quantiles", &qs, 1.0, RGBColor(44, 160, 44))?
    );
    let _ = writeln!(out, "</div>");
    let _ = writeln!(out, "<table class=\"rates\"><tr>");
    for (l, v) in fails.iter().chain(qs.iter()) {
        let _ = write!(out, "<th>{l}</th><td>{}</td>", fmt4(*v));
    }
    let _ = writeln!(out, "</tr></table>");
    // Worst scenes (invalid rows first, then lowest PDMS).
    let mut order: Vec<&SceneRow> = rows.iter().collect();
    order.sort_by(|a, b| {
        let ka = a.metrics.map(|m| m[6]).unwrap_or(-1.0);
        let kb = b.metrics.map(|m| m[6]).unwrap_or(-1.0);
        ka.total_cmp(&kb).then_with(|| a.token.cmp(&b.token))
    });
    let _ = writeln!(out, "<h3>Worst scenes</h3><table class=\"worst sortable\"><thead><tr><th>token</th><th>candidate</th><th>PDMS</th><th>EP</th><th>failing</th><th>open in Rerun</th></tr></thead><tbody>");
    for r in order.iter().take(args.worst) {
        let scene = match &args.scenes {
            Some(d) => d.join(format!("{}.json", r.token)).display().to_string(),
            None => format!("SCENES/{}.json", r.token),
        };
        let cmd = format!("s2sim view {scene} --out {}.rrd && rerun {}.rrd", r.token, r.token);
        let (pdms, ep, why) = match &r.metrics {
            Some(m) => (fmt4(m[6]), fmt4(m[3]), failing(m)),
            None => ("invalid".into(), String::new(), r.error.chars().take(200).collect()),
        };
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td>{}</td><td>{pdms}</td><td>{ep}</td><td>{}</td><td><code>{}</code></td></tr>",
            esc(&r.token),
            esc(&r.candidate),
            esc(&why),
            esc(&cmd)
        );
    }
    let _ = writeln!(out, "</tbody></table></section>");
    Ok(())
}

fn compare_section(out: &mut String, a: (&str, &[SceneRow]), b: (&str, &[SceneRow])) -> anyhow::Result<()> {
    let map = |rows: &[SceneRow]| -> BTreeMap<String, [f64; 7]> {
        rows.iter().filter_map(|r| r.metrics.map(|m| (r.token.clone(), m))).collect()
    };
    let (ma, mb) = (map(a.1), map(b.1));
    let tokens: Vec<&String> = ma.keys().filter(|t| mb.contains_key(*t)).collect();
    let _ = writeln!(out, "<section id=\"compare\"><h2>{} vs {} (paired by scene)</h2>", esc(b.0), esc(a.0));
    if tokens.is_empty() {
        let _ = writeln!(out, "<p>No scene is valid in both runs.</p></section>");
        return Ok(());
    }
    let _ = writeln!(
        out,
        "<p>{} scenes valid in both runs. Mean difference ({} − {}) with a seeded bootstrap 95 % interval (10 000 resamples, as <code>s2sim compare</code>).</p>",
        tokens.len(),
        esc(b.0),
        esc(a.0)
    );
    let _ = writeln!(out, "<table class=\"compare\"><tr><th>metric</th><th>{}</th><th>{}</th><th>Δ mean</th><th>95 % interval</th><th>better</th><th>worse</th><th>tied</th></tr>", esc(a.0), esc(b.0));
    for (k, (_, label)) in METRICS.iter().enumerate() {
        let base: Vec<f64> = tokens.iter().map(|t| ma[*t][k]).collect();
        let new: Vec<f64> = tokens.iter().map(|t| mb[*t][k]).collect();
        let p = paired(&base, &new, 10_000, 0);
        let _ = writeln!(
            out,
            "<tr><td>{label}</td><td>{}</td><td>{}</td><td>{:+.4}</td><td>{:+.4} … {:+.4}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            fmt4(p.base_mean),
            fmt4(p.new_mean),
            p.mean_diff,
            p.ci_low,
            p.ci_high,
            p.better,
            p.worse,
            p.tied
        );
    }
    let _ = writeln!(out, "</table>");
    let pts: Vec<(f64, f64)> = tokens.iter().map(|t| (ma[*t][6], mb[*t][6])).collect();
    let _ = writeln!(out, "<figure class=\"plot\">{}</figure></section>", scatter("scene PDMS", &pts, a.0, b.0)?);
    Ok(())
}

fn stress_section(out: &mut String, name: &str, rows: &[EpisodeRow], idx: usize) -> anyhow::Result<()> {
    let mut cells: BTreeMap<(String, String), (Vec<f64>, Vec<f64>, usize)> = BTreeMap::new();
    for r in rows {
        let c = cells.entry((r.env.clone(), r.density.clone())).or_default();
        c.2 += 1;
        if let (Some(p), Some(nc)) = (r.pdms, r.nc) {
            c.0.push(p);
            c.1.push(nc);
        }
    }
    let mean = |v: &[f64]| if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 };
    let _ = writeln!(out, "<section id=\"run{idx}\"><h2>{} (reactive stress runs)</h2>", esc(name));
    let _ = writeln!(out, "<table class=\"stress\"><tr><th>env</th><th>density</th><th>episodes (valid/total)</th><th>NC</th><th>PDMS</th></tr>");
    let mut bars = Vec::new();
    for ((env, d), (p, nc, total)) in &cells {
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td>{}</td><td>{}/{total}</td><td>{}</td><td>{}</td></tr>",
            esc(env),
            esc(d),
            p.len(),
            fmt4(mean(nc)),
            fmt4(mean(p))
        );
        bars.push((format!("{env} {d}"), if p.is_empty() { 0.0 } else { mean(p) }));
    }
    let _ = writeln!(
        out,
        "</table><figure class=\"plot\">{}</figure></section>",
        bar_chart("PDMS per environment and density", &bars, 1.0, RGBColor(148, 103, 189))?
    );
    Ok(())
}

/// The whole page.
pub fn render_report(runs: &[Run], args: &ReportArgs) -> anyhow::Result<String> {
    let mut out = String::new();
    out.push_str(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>s2sim report</title><style>\n",
    );
    out.push_str("body{font-family:sans-serif;margin:1.5em;color:#222}table{border-collapse:collapse;margin:.6em 0}");
    out.push_str("td,th{border:1px solid #ccc;padding:3px 8px;font-size:13px}th{background:#f3f3f3;cursor:default}");
    out.push_str(".sortable th{cursor:pointer}.plots{display:flex;flex-wrap:wrap;gap:8px}figure.plot{margin:0}code{font-size:12px}");
    out.push_str("\n</style></head><body>\n<h1>s2sim report</h1>\n<p>");
    for r in runs {
        let _ = write!(
            out,
            "<a href=\"#run{}\">{}</a> ",
            runs.iter().position(|x| std::ptr::eq(x, r)).unwrap_or(0),
            esc(r.name())
        );
    }
    out.push_str("</p>\n");
    if let Some(rrd) = &args.rerun {
        let _ = writeln!(
            out,
            "<p>Rerun recording of these runs: <code>rerun {}</code></p>",
            esc(&rrd.display().to_string())
        );
    }
    let scores: Vec<(&str, &[SceneRow])> = runs
        .iter()
        .filter_map(|r| match r {
            Run::Score { name, rows, .. } => Some((name.as_str(), rows.as_slice())),
            _ => None,
        })
        .collect();
    if scores.len() >= 2 {
        compare_section(&mut out, scores[0], scores[1])?;
    }
    for (i, r) in runs.iter().enumerate() {
        match r {
            Run::Score { name, rows, average, navsim } => {
                let label = if *navsim { format!("{name} (navsim result CSV)") } else { name.clone() };
                score_section(&mut out, &label, rows, *average, args, i)?
            }
            Run::Stress { name, rows } => stress_section(&mut out, name, rows, i)?,
        }
    }
    out.push_str("<script>\n// Click a header of a sortable table to sort by that column (numbers numerically).\n");
    out.push_str("document.querySelectorAll('table.sortable th').forEach((th,i)=>th.addEventListener('click',()=>{");
    out.push_str("const tb=th.closest('table').tBodies[0];const rows=[...tb.rows];const asc=th.dataset.asc!=='1';th.dataset.asc=asc?'1':'0';");
    out.push_str("rows.sort((a,b)=>{const x=a.cells[i].textContent,y=b.cells[i].textContent;const nx=parseFloat(x),ny=parseFloat(y);");
    out.push_str("const c=(!isNaN(nx)&&!isNaN(ny))?nx-ny:x.localeCompare(y);return asc?c:-c;});rows.forEach(r=>tb.appendChild(r));}));\n");
    out.push_str("</script>\n</body></html>\n");
    Ok(out)
}

/// Runs `s2sim report`.
pub fn run_report(args: &ReportArgs) -> anyhow::Result<bool> {
    if !args.names.is_empty() && args.names.len() != args.runs.len() {
        bail!("--names gives {} names for {} runs", args.names.len(), args.runs.len());
    }
    let runs: Vec<Run> = args
        .runs
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let name = args
                .names
                .get(i)
                .cloned()
                .unwrap_or_else(|| p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default());
            read_run(p, &name)
        })
        .collect::<anyhow::Result<_>>()?;
    let html = render_report(&runs, args)?;
    crate::report::write_atomic(&args.out, html.as_bytes())
        .with_context(|| format!("writing {}", args.out.display()))?;
    eprintln!("report: {} run(s) → {}", runs.len(), args.out.display());
    Ok(true)
}

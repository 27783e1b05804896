//! Output of a scoring run: rows as CSV or JSON plus a summary, written atomically (temp file, then rename).

use std::io::Write;
use std::path::Path;

use serde::Serialize;

use crate::evaluate::Row;

/// The CSV header (one row per scenario and candidate).
pub const CSV_COLUMNS: [&str; 11] = [
    "token",
    "candidate",
    "valid",
    "no_at_fault_collisions",
    "drivable_area_compliance",
    "driving_direction_compliance",
    "ego_progress",
    "time_to_collision",
    "comfort",
    "score",
    "error",
];

/// Output formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    Csv,
    Json,
}

/// Mean of each metric over valid rows, and counts.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub rows: usize,
    pub valid: usize,
    pub invalid: usize,
    pub no_at_fault_collisions: Option<f64>,
    pub drivable_area_compliance: Option<f64>,
    pub driving_direction_compliance: Option<f64>,
    pub ego_progress: Option<f64>,
    pub time_to_collision: Option<f64>,
    pub comfort: Option<f64>,
    /// Mean PDMS over valid rows (NAVSIM's dataset score).
    pub score: Option<f64>,
}

impl Summary {
    pub fn of(rows: &[Row]) -> Summary {
        let valid: Vec<_> = rows.iter().filter_map(|r| r.result.as_ref().ok()).collect();
        let mean = |f: &dyn Fn(&scorer::PdmScore) -> f64| -> Option<f64> {
            if valid.is_empty() {
                None
            } else {
                Some(valid.iter().map(|s| f(s)).sum::<f64>() / valid.len() as f64)
            }
        };
        Summary {
            rows: rows.len(),
            valid: valid.len(),
            invalid: rows.len() - valid.len(),
            no_at_fault_collisions: mean(&|s| s.nc),
            drivable_area_compliance: mean(&|s| s.dac),
            driving_direction_compliance: mean(&|s| s.ddc),
            ego_progress: mean(&|s| s.ep),
            time_to_collision: mean(&|s| s.ttc),
            comfort: mean(&|s| s.comfort),
            score: mean(&|s| s.pdms),
        }
    }
}

#[derive(Serialize)]
struct JsonRow<'a> {
    token: &'a str,
    candidate: &'a str,
    valid: bool,
    no_at_fault_collisions: Option<f64>,
    drivable_area_compliance: Option<f64>,
    driving_direction_compliance: Option<f64>,
    ego_progress: Option<f64>,
    time_to_collision: Option<f64>,
    comfort: Option<f64>,
    score: Option<f64>,
    error: Option<&'a str>,
}

fn json_row(r: &Row) -> JsonRow<'_> {
    let s = r.result.as_ref().ok();
    JsonRow {
        token: &r.token,
        candidate: &r.candidate,
        valid: s.is_some(),
        no_at_fault_collisions: s.map(|s| s.nc),
        drivable_area_compliance: s.map(|s| s.dac),
        driving_direction_compliance: s.map(|s| s.ddc),
        ego_progress: s.map(|s| s.ep),
        time_to_collision: s.map(|s| s.ttc),
        comfort: s.map(|s| s.comfort),
        score: s.map(|s| s.pdms),
        error: r.result.as_ref().err().map(|e| e.as_str()),
    }
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn opt(v: Option<f64>) -> String {
    v.map(|x| x.to_string()).unwrap_or_default()
}

/// Renders rows and summary. CSV ends with an `average` row (NAVSIM's convention: means over valid rows; its
/// `valid` column holds `valid/total`).
pub fn render(rows: &[Row], format: Format) -> String {
    let summary = Summary::of(rows);
    match format {
        Format::Csv => {
            let mut out = CSV_COLUMNS.join(",");
            out.push('\n');
            for r in rows {
                let j = json_row(r);
                let fields = [
                    csv_field(j.token),
                    csv_field(j.candidate),
                    j.valid.to_string(),
                    opt(j.no_at_fault_collisions),
                    opt(j.drivable_area_compliance),
                    opt(j.driving_direction_compliance),
                    opt(j.ego_progress),
                    opt(j.time_to_collision),
                    opt(j.comfort),
                    opt(j.score),
                    csv_field(j.error.unwrap_or("")),
                ];
                out.push_str(&fields.join(","));
                out.push('\n');
            }
            let s = &summary;
            let fields = [
                "average".to_string(),
                String::new(),
                format!("{}/{}", s.valid, s.rows),
                opt(s.no_at_fault_collisions),
                opt(s.drivable_area_compliance),
                opt(s.driving_direction_compliance),
                opt(s.ego_progress),
                opt(s.time_to_collision),
                opt(s.comfort),
                opt(s.score),
                String::new(),
            ];
            out.push_str(&fields.join(","));
            out.push('\n');
            out
        }
        Format::Json => {
            #[derive(Serialize)]
            struct Doc<'a> {
                rows: Vec<JsonRow<'a>>,
                summary: &'a Summary,
            }
            let doc = Doc { rows: rows.iter().map(json_row).collect(), summary: &summary };
            // Serialising plain structs of strings, bools and finite floats cannot fail.
            let mut s = serde_json::to_string_pretty(&doc).unwrap_or_default();
            s.push('\n');
            s
        }
    }
}

/// Writes `contents` to `path` atomically: a temp file beside it, flushed and synced, then renamed over it.
pub fn write_atomic(path: &Path, contents: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(contents)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

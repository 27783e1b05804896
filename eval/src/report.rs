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
    /// navsim's result CSV columns (`crate::navsim_csv`).
    NavsimCsv,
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
    error: Option<String>,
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
        error: r.result.as_ref().err().map(|e| e.to_string()),
    }
}

/// One CSV field as the `csv` crate writes it (RFC 4180): quoted, quotes doubled, when it holds a comma, quote or
/// line break; as is otherwise.
pub fn csv_field(s: &str) -> String {
    if s.is_empty() {
        return String::new();
    }
    // A buffer the size of the quoted field, not the default 8 KiB: this runs once per cell.
    let mut w = csv::WriterBuilder::new()
        .buffer_capacity(2 * s.len() + 3)
        .quote_style(csv::QuoteStyle::Necessary)
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    // Writing into a Vec cannot fail (its io::Write never errors), and the bytes are `s`'s UTF-8 plus ASCII quotes
    // and the record's `\n` terminator, which is cut off (a one-field record: the field is the rest).
    w.write_record([s]).expect("writing into a Vec");
    let mut bytes = w.into_inner().expect("flushing into a Vec");
    bytes.pop();
    String::from_utf8(bytes).expect("UTF-8 in, UTF-8 out")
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
                    csv_field(j.error.as_deref().unwrap_or("")),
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
        Format::NavsimCsv => crate::navsim_csv::render_navsim_csv(rows),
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

/// Writes `contents` to `path` atomically ([`sim::output::write_atomic`]): a temp file beside it with a name unique
/// to the process, thread and call, flushed and synced, then renamed over it; anything but a regular file (a
/// device, FIFO, folder or symbolic link) is refused, and the temp file is removed on error.
pub fn write_atomic(path: &Path, contents: &[u8]) -> std::io::Result<()> {
    sim::output::write_atomic(path, contents)
}

/// Checks before a run that `--out` can be written at its end ([`sim::output::check_writable`]).
pub fn check_writable(path: &Path) -> std::io::Result<()> {
    sim::output::check_writable(path)
}

static STDOUT_CLOSED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Run first thing in `main`: notes whether the caller started us with stdout closed, so that [`write_stdout`]
/// fails instead of losing the rows. Rust's runtime reopens a closed fd 0–2 on `/dev/null` read-write before
/// `main` (so no file can take its number); a `/dev/null` stdout opened read-write is taken for that (Linux, from
/// `/proc/self/fd*`; a shell's `>/dev/null` opens it write-only). Elsewhere nothing is detected.
pub fn guard_std_fds() {
    let target = std::fs::read_link("/proc/self/fd/1").ok();
    let flags = std::fs::read_to_string("/proc/self/fdinfo/1").ok().and_then(|info| {
        info.lines().find_map(|l| l.strip_prefix("flags:").and_then(|v| u32::from_str_radix(v.trim(), 8).ok()))
    });
    let reopened = target.as_deref() == Some(Path::new("/dev/null")) && flags.is_some_and(|f| f & 0o3 == 0o2);
    STDOUT_CLOSED.store(reopened, std::sync::atomic::Ordering::Relaxed);
}

/// Writes rows to stdout, failing (instead of silently succeeding, as Rust's stdout does) when stdout is closed.
pub fn write_stdout(contents: &[u8]) -> std::io::Result<()> {
    if STDOUT_CLOSED.load(std::sync::atomic::Ordering::Relaxed) {
        return Err(std::io::Error::new(std::io::ErrorKind::BrokenPipe, "stdout is closed"));
    }
    let mut out = std::io::stdout().lock();
    out.flush()?;
    #[cfg(unix)]
    {
        use std::os::fd::AsFd;
        // A duplicate of fd 1 fails with EBADF when it is closed; writes through it report EPIPE and the like.
        let fd = out.as_fd().try_clone_to_owned()?;
        let mut f = std::fs::File::from(fd);
        f.write_all(contents)?;
        return f.flush();
    }
    #[allow(unreachable_code)]
    {
        out.write_all(contents)?;
        out.flush()
    }
}

/// Writes a line to stderr, ignoring failure: a closed or broken stderr must not turn a finished run into a panic.
pub fn note(line: &str) {
    let _ = writeln!(std::io::stderr(), "{line}");
}

/// Makes a panic from printing to a broken stderr (`eprintln!` deep in a library, stderr a closed pipe) end the
/// process with status 2 and no message, instead of the panic's 101.
pub fn quiet_broken_stderr() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let msg = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if msg.starts_with("failed printing to stderr") {
            std::process::exit(2);
        }
        default(info);
    }));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_fields_are_quoted_only_when_needed() {
        for (raw, want) in [
            ("", ""),
            ("plain", "plain"),
            ("a,b", "\"a,b\""),
            ("say \"hi\"", "\"say \"\"hi\"\"\""),
            ("two\nlines", "\"two\nlines\""),
            ("cr\r", "\"cr\r\""),
            (" spaced ", " spaced "),
            ("ünïcode `x`", "ünïcode `x`"),
        ] {
            assert_eq!(csv_field(raw), want, "{raw:?}");
            let line = format!("{want},end\n");
            let mut r = csv::ReaderBuilder::new().has_headers(false).from_reader(line.as_bytes());
            let rec = r.records().next().expect("a record").expect("parses");
            assert_eq!(&rec[0], raw);
        }
    }
}

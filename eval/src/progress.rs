//! Progress of a batch on stderr: indicatif's bar on a terminal; plain-text lines every few seconds otherwise (a
//! run whose stderr goes to a file or a pipe), so a logged run shows progress too. Rates have one decimal.
//!
//! The plain-text interval is 5 s, or `S2SIM_PROGRESS_EVERY_S` seconds when set (0: a line per finished input).

use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressState, ProgressStyle};

/// Default seconds between plain-text progress lines.
pub const DEFAULT_EVERY_S: f64 = 5.0;

/// A batch's progress: call [`Progress::inc`] once per finished input (from any thread), then
/// [`Progress::finish`].
pub struct Progress {
    bar: ProgressBar,
    plain: Option<Plain>,
}

struct Plain {
    what: String,
    unit: String,
    len: u64,
    start: Instant,
    every: Duration,
    /// Inputs done, when the last line was printed (`None`: none yet) and the message. One lock, taken once per
    /// input, so the lines come out in order.
    state: Mutex<(u64, Option<Instant>, String)>,
}

impl Progress {
    /// Progress over `len` inputs counted in `unit` (e.g. "files"), labelled `what` (e.g. "scoring"): a bar when
    /// stderr is a terminal, plain-text lines otherwise.
    pub fn new(len: usize, what: &str, unit: &str) -> Result<Progress, indicatif::style::TemplateError> {
        if std::io::stderr().is_terminal() {
            Ok(Progress { bar: bar(len, what, unit)?, plain: None })
        } else {
            let every = std::env::var("S2SIM_PROGRESS_EVERY_S")
                .ok()
                .and_then(|v| v.trim().parse::<f64>().ok())
                .filter(|s| s.is_finite() && *s >= 0.0)
                .unwrap_or(DEFAULT_EVERY_S);
            Ok(Progress {
                bar: ProgressBar::hidden(),
                plain: Some(Plain::new(len, what, unit, Duration::from_secs_f64(every))),
            })
        }
    }

    /// A message shown after the counts (e.g. the losses of the last epoch), from the next line or redraw on.
    pub fn set_message(&self, message: String) {
        match &self.plain {
            Some(p) => p.state.lock().unwrap_or_else(|e| e.into_inner()).2 = message,
            None => self.bar.set_message(message),
        }
    }

    /// One more input done.
    pub fn inc(&self) {
        self.bar.inc(1);
        if let Some(p) = &self.plain {
            p.inc();
        }
    }

    /// Clears the bar; in plain-text mode prints a last line when any line was printed before (a run shorter than
    /// the interval stays quiet).
    pub fn finish(&self) {
        self.bar.finish_and_clear();
        if let Some(p) = &self.plain {
            p.finish();
        }
    }
}

/// The terminal bar, its rate with one decimal.
fn bar(len: usize, what: &str, unit: &str) -> Result<ProgressBar, indicatif::style::TemplateError> {
    let bar = ProgressBar::new(len as u64);
    let style = ProgressStyle::with_template(&format!(
        "{{spinner}} {what} [{{bar:40}}] {{pos}}/{{len}} {unit} ({{rate}}, eta {{eta}}) {{msg}}"
    ))?
    .with_key("rate", |s: &ProgressState, w: &mut dyn std::fmt::Write| {
        let _ = write!(w, "{}/s", rate_text(s.per_sec()));
    })
    .progress_chars("=> ");
    bar.set_style(style);
    Ok(bar)
}

/// A rate with at most one decimal.
pub fn rate_text(per_sec: f64) -> String {
    if per_sec.is_finite() {
        format!("{per_sec:.1}")
    } else {
        "-".into()
    }
}

/// One plain-text progress line, e.g. `scoring: 120/317 files, 24.3 files/s, eta 8 s, 5 s elapsed`, then
/// ` · MESSAGE` when there is one.
pub fn plain_line(what: &str, unit: &str, done: u64, len: u64, elapsed: Duration, message: &str) -> String {
    let secs = elapsed.as_secs_f64();
    let rate = if secs > 0.0 { done as f64 / secs } else { f64::NAN };
    let eta = if done >= len {
        "done".to_string()
    } else if rate > 0.0 {
        format!("eta {:.0} s", (len - done) as f64 / rate)
    } else {
        "eta -".to_string()
    };
    let message = if message.is_empty() { String::new() } else { format!(" · {message}") };
    format!("{what}: {done}/{len} {unit}, {} {unit}/s, {eta}, {secs:.0} s elapsed{message}", rate_text(rate))
}

impl Plain {
    fn new(len: usize, what: &str, unit: &str, every: Duration) -> Plain {
        Plain {
            what: what.into(),
            unit: unit.into(),
            len: len as u64,
            start: Instant::now(),
            every,
            state: Mutex::new((0, None, String::new())),
        }
    }

    fn inc(&self) {
        // A worker that panicked while printing leaves the counts intact: keep using them.
        let mut state = self.state.lock().unwrap_or_else(|e| e.into_inner());
        state.0 += 1;
        let now = Instant::now();
        if self.every.is_zero() || now.duration_since(state.1.unwrap_or(self.start)) >= self.every {
            state.1 = Some(now);
            eprintln!(
                "{}",
                plain_line(&self.what, &self.unit, state.0, self.len, now.duration_since(self.start), &state.2)
            );
        }
    }

    fn finish(&self) {
        let state = self.state.lock().unwrap_or_else(|e| e.into_inner());
        // With a zero interval every input already printed its line, the last one included.
        if state.1.is_some() && !self.every.is_zero() {
            eprintln!("{}", plain_line(&self.what, &self.unit, state.0, self.len, self.start.elapsed(), &state.2));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_and_rates_have_at_most_one_decimal() {
        assert_eq!(rate_text(24.345678), "24.3");
        assert_eq!(rate_text(f64::INFINITY), "-");
        assert_eq!(
            plain_line("scoring", "files", 120, 317, Duration::from_secs(5), ""),
            "scoring: 120/317 files, 24.0 files/s, eta 8 s, 5 s elapsed"
        );
        assert_eq!(
            plain_line("training", "epochs", 3, 3, Duration::from_millis(1500), "val L1 0.9"),
            "training: 3/3 epochs, 2.0 epochs/s, done, 2 s elapsed · val L1 0.9"
        );
    }
}

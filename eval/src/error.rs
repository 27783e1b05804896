//! Why a scene, a row or a proposal could not be scored.
//!
//! One error type for the library's API: each variant is the stage that failed, and its `Display` is the text
//! of the invalid row (the CLI's CSV `error` column, the Python `ValueError`), so rows read as before while a
//! caller can branch on the stage.

use std::path::Path;

/// Why an input, a scene or a candidate could not be scored; `Display` is the invalid row's message.
///
/// # Examples
///
/// ```
/// use s2sim_eval::EvalError;
/// let e = EvalError::planner("pdm-closed", "no centerline").in_file(std::path::Path::new("d/a.json"));
/// assert_eq!(e.to_string(), "d/a.json: planner `pdm-closed`: no centerline");
/// assert!(matches!(e.stage(), EvalError::Planner { .. }));
/// ```
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EvalError {
    /// An input that cannot be found, read, parsed or validated (the message names the file and field).
    #[error("{0}")]
    Input(String),
    /// A scene that cannot be prepared, or whose EP reference cannot be computed.
    #[error("{0}")]
    Scene(String),
    /// A planner that failed on the scene.
    #[error("planner `{planner}`: {message}")]
    Planner { planner: String, message: String },
    /// A submission that cannot be read, or holds no usable trajectory for the scene.
    #[error("{0}")]
    Submission(String),
    /// A proposal or candidate trajectory that cannot be scored (not finite, wrong shape).
    #[error("{0}")]
    Trajectory(String),
    /// An option value that cannot be used (the message names the option).
    #[error("{0}")]
    Usage(String),
    /// A file the run writes (a reference-cache entry) that could not be written.
    #[error("{0}")]
    Output(String),
    /// A score that is not finite: the scene's numbers overflow the arithmetic.
    #[error("{metric} is {value}: the scene's numbers overflow the arithmetic (check its coordinates)")]
    NonFinite { metric: &'static str, value: f64 },
    /// A row's message read back from an earlier output (its stage is not recorded there).
    #[error("{0}")]
    Reported(String),
    /// Any of the above, in the file it came from.
    #[error("{path}: {inner}")]
    InFile { path: String, inner: Box<EvalError> },
}

impl EvalError {
    pub fn input(message: impl Into<String>) -> Self {
        EvalError::Input(message.into())
    }

    pub fn scene(message: impl Into<String>) -> Self {
        EvalError::Scene(message.into())
    }

    pub fn planner(planner: impl Into<String>, message: impl Into<String>) -> Self {
        EvalError::Planner { planner: planner.into(), message: message.into() }
    }

    pub fn submission(message: impl Into<String>) -> Self {
        EvalError::Submission(message.into())
    }

    pub fn trajectory(message: impl Into<String>) -> Self {
        EvalError::Trajectory(message.into())
    }

    /// The error in `path`, unless its message already names that file.
    pub fn in_file(self, path: &Path) -> Self {
        let shown = path.display().to_string();
        if self.to_string().contains(&shown) {
            self
        } else {
            EvalError::InFile { path: shown, inner: Box::new(self) }
        }
    }

    /// The stage that failed, below any [`EvalError::InFile`].
    pub fn stage(&self) -> &EvalError {
        match self {
            EvalError::InFile { inner, .. } => inner.stage(),
            other => other,
        }
    }

    /// The same error with every quoted value cut short (sim::limits::clip_quoted), so an invalid row stays small.
    pub fn clipped(self) -> Self {
        let clip = |s: String| sim::limits::clip_quoted(&s);
        match self {
            EvalError::Input(m) => EvalError::Input(clip(m)),
            EvalError::Scene(m) => EvalError::Scene(clip(m)),
            EvalError::Planner { planner, message } => EvalError::Planner { planner, message: clip(message) },
            EvalError::Submission(m) => EvalError::Submission(clip(m)),
            EvalError::Trajectory(m) => EvalError::Trajectory(clip(m)),
            EvalError::Output(m) => EvalError::Output(clip(m)),
            EvalError::Usage(m) => EvalError::Usage(clip(m)),
            EvalError::Reported(m) => EvalError::Reported(clip(m)),
            e @ EvalError::NonFinite { .. } => e,
            EvalError::InFile { path, inner } => EvalError::InFile { path, inner: Box::new(inner.clipped()) },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn in_file_names_the_file_once() {
        let e = EvalError::scene("map: no lane").in_file(Path::new("a/b.json"));
        assert_eq!(e.to_string(), "a/b.json: map: no lane");
        assert_eq!(e.clone().in_file(Path::new("a/b.json")), e);
        assert_eq!(e.stage(), &EvalError::scene("map: no lane"));
    }

    #[test]
    fn non_finite_names_the_metric() {
        let e = EvalError::NonFinite { metric: "ego_progress", value: f64::NAN };
        assert_eq!(
            e.to_string(),
            "ego_progress is NaN: the scene's numbers overflow the arithmetic (check its coordinates)"
        );
    }

    #[test]
    fn clipping_keeps_the_stage() {
        let long = format!("token: `{}` is not a token", "x".repeat(10_000));
        let e = EvalError::input(long.clone()).clipped();
        assert!(matches!(e, EvalError::Input(_)));
        assert!(e.to_string().len() < long.len());
    }
}

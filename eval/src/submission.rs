//! Submission files (`s2sim-submission/1`, `docs/submission.md`): one planner's trajectories keyed by scene token,
//! like NAVSIM's submission pickle, so that planners written in any language can be scored by `s2sim score
//! --submission FILE`.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::EvalError;
use sim::scenario::Trajectory;
use sim::Pose2;

/// Schema id of submission files.
pub const SUBMISSION_SCHEMA: &str = "s2sim-submission/1";

/// One trajectory: poses `[x, y, heading]` in the ego rear-axle frame at t = 0, every `interval_length` s from
/// t = `interval_length` (8 at 0.5 s).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SubmittedTrajectory {
    pub interval_length: f64,
    pub poses: Vec<[f64; 3]>,
    /// Round the poses to IEEE float32 before scoring (as a model emitting float32 arrays would).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub float32: bool,
}

impl SubmittedTrajectory {
    pub fn from_trajectory(t: &Trajectory) -> Self {
        SubmittedTrajectory {
            interval_length: t.interval_length_s,
            poses: t.poses.iter().map(|p| [p.x, p.y, p.heading]).collect(),
            float32: false,
        }
    }

    /// The trajectory to score, checked as a planner's output is (finite, spanning 4 s).
    pub fn to_trajectory(&self) -> Result<Trajectory, EvalError> {
        let round = |v: f64| if self.float32 { v as f32 as f64 } else { v };
        let t = Trajectory {
            interval_length_s: self.interval_length,
            poses: self.poses.iter().map(|p| Pose2::new(round(p[0]), round(p[1]), round(p[2]))).collect(),
        };
        planner::interface::check_trajectory(&t).map_err(|e| EvalError::trajectory(e.to_string()))?;
        Ok(t)
    }
}

/// A submission file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Submission {
    /// Always [`SUBMISSION_SCHEMA`].
    pub schema: String,
    /// The planner's name: rows scored from this file carry it as their candidate.
    pub planner: String,
    /// Scene token → trajectory.
    pub trajectories: BTreeMap<String, SubmittedTrajectory>,
    /// Scene token → why the planner produced no trajectory for it (optional; written by `s2sim plan`).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub failures: BTreeMap<String, String>,
    /// Token → why its entry of a navsim submission pickle cannot be used (a bad array): that row's error.
    #[serde(skip)]
    pub unusable: BTreeMap<String, String>,
}

impl Submission {
    pub fn new(planner: impl Into<String>) -> Self {
        Submission {
            schema: SUBMISSION_SCHEMA.into(),
            planner: planner.into(),
            trajectories: BTreeMap::new(),
            failures: BTreeMap::new(),
            unusable: BTreeMap::new(),
        }
    }

    /// Parses and checks a submission (schema, non-empty planner name). Trajectories are checked when used, so
    /// that one bad entry only invalidates its scene's row.
    pub fn parse(bytes: &[u8]) -> Result<Submission, EvalError> {
        Self::parse_text(bytes).map_err(EvalError::submission)
    }

    fn parse_text(bytes: &[u8]) -> Result<Submission, String> {
        if scenarios::navsim::submission::looks_like_pickle(bytes) {
            let s = scenarios::navsim::parse_submission(bytes)
                .map_err(|e| format!("not a navsim submission pickle: {e}"))?;
            return Ok(Self::from_navsim(s));
        }
        let s: Submission = serde_json::from_slice(bytes).map_err(|e| format!("not a submission file: {e}"))?;
        if s.schema != SUBMISSION_SCHEMA {
            return Err(format!("schema: unknown schema `{}` (expected `{SUBMISSION_SCHEMA}`)", s.schema));
        }
        if s.planner.is_empty() {
            return Err("planner: is empty".into());
        }
        Ok(s)
    }

    /// A navsim submission pickle's trajectories (its `team_name` names the rows' candidate). A token listed in
    /// several `predictions` dicts keeps the last, as navsim's merge of the dicts does.
    pub fn from_navsim(n: scenarios::navsim::NavsimSubmission) -> Submission {
        let name = if n.team_name.is_empty() { "submission".to_string() } else { n.team_name.clone() };
        let mut s = Submission::new(name);
        for (token, t) in n.predictions {
            s.trajectories.remove(&token);
            s.unusable.remove(&token);
            match t {
                Ok(t) => {
                    s.trajectories.insert(
                        token,
                        SubmittedTrajectory {
                            interval_length: t.interval_length_s,
                            poses: t.poses,
                            float32: t.float32,
                        },
                    );
                }
                Err(e) => {
                    s.unusable.insert(token, e);
                }
            }
        }
        s
    }

    /// Reads a submission file.
    pub fn load(path: &Path) -> Result<Submission, EvalError> {
        let bytes = sim::limits::read_file(path).map_err(|e| EvalError::input(format!("{}: {e}", path.display())))?;
        Self::parse(&bytes).map_err(|e| e.in_file(path))
    }

    /// The file's bytes: JSON with one line per token (sorted), numbers written so they read back bit for bit.
    pub fn to_json(&self) -> Vec<u8> {
        let mut out = String::from("{\n");
        out.push_str(&format!(
            "  \"schema\": {},\n  \"planner\": {},\n  \"trajectories\": {{",
            j(&self.schema),
            j(&self.planner)
        ));
        let mut first = true;
        for (token, t) in &self.trajectories {
            out.push_str(if first { "\n    " } else { ",\n    " });
            out.push_str(&format!("{}: {}", j(token), j(t)));
            first = false;
        }
        out.push_str(if first { "}" } else { "\n  }" });
        if !self.failures.is_empty() {
            out.push_str(",\n  \"failures\": {");
            let mut first = true;
            for (token, why) in &self.failures {
                out.push_str(if first { "\n    " } else { ",\n    " });
                out.push_str(&format!("{}: {}", j(token), j(why)));
                first = false;
            }
            out.push_str("\n  }");
        }
        out.push_str("\n}\n");
        out.into_bytes()
    }

    /// The trajectory for `token`, or why there is none (the row error).
    pub fn trajectory_for(&self, token: &str) -> Result<Trajectory, EvalError> {
        if let Some(e) = self.unusable.get(token) {
            return Err(EvalError::submission(format!("submission: {e}")));
        }
        match self.trajectories.get(token) {
            Some(t) => {
                t.to_trajectory().map_err(|e| EvalError::submission(format!("submission: trajectories.{token}: {e}")))
            }
            None => match self.failures.get(token) {
                Some(msg) => Err(EvalError::planner(&self.planner, msg)),
                None => Err(EvalError::submission(format!(
                    "submission: no trajectory for scene `{token}` (the submission does not hold this token)"
                ))),
            },
        }
    }
}

/// Compact JSON of a value (strings escaped, floats in their shortest round-trip form).
fn j<T: Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).expect("a submission value serialises")
}

//! Which planner wrote a checkpoint (feature `torch`): the `planner` field of its `s2sim` metadata, or, for
//! checkpoints written before that field existed, the planner its `format` names (`s2sim-ego-mlp/…`,
//! `s2sim-s2planner/…`). Loaders ask this before reading the metadata as their own, so a checkpoint of the other
//! planner is refused by name instead of by the first field serde misses.

/// The fields every planner's checkpoint metadata shares (unknown fields are ignored).
#[derive(serde::Deserialize)]
struct Probe {
    #[serde(default)]
    planner: Option<String>,
    #[serde(default)]
    format: Option<String>,
}

/// The planner that wrote a checkpoint whose `s2sim` metadata is `json`, when the metadata says (or its format
/// implies) one; `None` for metadata that is not a JSON object or names none.
pub fn written_by(json: &str) -> Option<String> {
    let probe: Probe = serde_json::from_str(json).ok()?;
    probe.planner.or_else(|| match probe.format?.split('/').next()? {
        "s2sim-ego-mlp" => Some(crate::ego_mlp::NAME.into()),
        "s2sim-s2planner" => Some(crate::s2planner::NAME.into()),
        _ => None,
    })
}

/// The error text (after `checkpoint PATH: `) when `expected` is asked to load a checkpoint `written_by` another
/// planner.
pub fn wrong_planner_message(written_by: &str, expected: &str) -> String {
    format!("this checkpoint was written by {written_by}, not {expected}; use it with `--planner {written_by}`")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_field_wins_and_old_checkpoints_are_known_by_their_format() {
        assert_eq!(
            written_by(r#"{"planner": "s2planner", "format": "s2sim-ego-mlp/1"}"#).as_deref(),
            Some("s2planner")
        );
        assert_eq!(written_by(r#"{"format": "s2sim-ego-mlp/1", "input_dim": 20}"#).as_deref(), Some("ego-mlp"));
        assert_eq!(written_by(r#"{"format": "s2sim-s2planner/1"}"#).as_deref(), Some("s2planner"));
        assert_eq!(written_by(r#"{"format": "something-else/1"}"#), None);
        assert_eq!(written_by("not json"), None);
        assert_eq!(
            wrong_planner_message("s2planner", "ego-mlp"),
            "this checkpoint was written by s2planner, not ego-mlp; use it with `--planner s2planner`"
        );
    }
}

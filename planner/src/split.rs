//! A three-way train / validation / test split of scenes, disjoint by place (`s2sim split`), for the protocol the
//! S²Planner paper asks for: select on validation, report on test only.
//!
//! # Scheme
//!
//! Every scene belongs to one **place** ([`place_of`]): the recorded map a CommonRoad recording was made on (its
//! benchmark id without the `_<configuration>_T-<n>` suffix: `USA_US101-4_1_T-1` and `USA_US101-4_2_T-1` share
//! the place `USA_US101-4`), otherwise its log (`log_id`; an Argoverse 2 log is one place), otherwise the scene
//! itself. The places, in name order, are shuffled with [`SplitMix64`] from the seed. In that order each place
//! goes to **test** while that brings the test scene count closer to `test_fraction` of all scenes (the first
//! always goes), then, of the rest, to **validation** by the same rule with `val_fraction`; the others train.
//! The last place of the order is kept for training and the last but one is never test, so all three sides
//! hold a place (three places or more).
//! The split depends on the scene set and the seed only.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};
use sim::rng::SplitMix64;

/// `schema` of a split file.
pub const SPLIT_SCHEMA: &str = "s2sim-split/2";

/// The place of a scene from its log id and token (see the module documentation).
///
/// # Examples
/// ```
/// use planner::split::place_of;
/// assert_eq!(place_of(Some("USA_US101-4_1_T-1"), "t"), "USA_US101-4");
/// assert_eq!(place_of(Some("DEU_Flensburg-1_12_T-3"), "t"), "DEU_Flensburg-1");
/// assert_eq!(place_of(Some("7fab2350-7eaf-3b7e-a39d-6937a4c1bede"), "t"), "7fab2350-7eaf-3b7e-a39d-6937a4c1bede");
/// assert_eq!(place_of(None, "tok"), "token:tok");
/// ```
pub fn place_of(log_id: Option<&str>, token: &str) -> String {
    let Some(log) = log_id else {
        return format!("token:{token}");
    };
    // <COUNTRY>_<Map-Id>_<configuration>_T-<n>
    let parts: Vec<&str> = log.split('_').collect();
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if parts.len() == 4 && digits(parts[2]) && parts[3].strip_prefix("T-").is_some_and(digits) {
        format!("{}_{}", parts[0], parts[1])
    } else {
        log.to_string()
    }
}

/// One scene as the split sees it.
#[derive(Clone, Debug)]
pub struct SceneKey {
    pub token: String,
    pub log_id: Option<String>,
}

/// A split file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlaceSplit {
    /// [`SPLIT_SCHEMA`].
    pub schema: String,
    /// What the sides are disjoint on: `place`.
    pub key: String,
    pub seed: u64,
    pub val_fraction: f64,
    pub test_fraction: f64,
    /// Every place with its logs.
    pub places: BTreeMap<String, Vec<String>>,
    pub train_places: Vec<String>,
    pub val_places: Vec<String>,
    pub test_places: Vec<String>,
    pub train_tokens: Vec<String>,
    pub val_tokens: Vec<String>,
    pub test_tokens: Vec<String>,
}

/// Why no split was made or read.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SplitError {
    #[error("{field} must be in (0, 1) and val + test < 1, got {value}")]
    Fraction { field: &'static str, value: f64 },
    #[error("a place-disjoint three-way split needs scenes from at least 3 places, got {places} ({scenes} scenes)")]
    TooFewPlaces { places: usize, scenes: usize },
    #[error("scene token `{0}` appears more than once")]
    DuplicateToken(String),
    #[error("split file: {0}")]
    Bad(String),
}

/// Splits `scenes` by place (see the module documentation).
pub fn split_by_place(
    scenes: &[SceneKey],
    seed: u64,
    val_fraction: f64,
    test_fraction: f64,
) -> Result<PlaceSplit, SplitError> {
    for (field, value) in [("--val-fraction", val_fraction), ("--test-fraction", test_fraction)] {
        if !(value > 0.0 && value < 1.0) {
            return Err(SplitError::Fraction { field, value });
        }
    }
    if val_fraction + test_fraction >= 1.0 {
        return Err(SplitError::Fraction {
            field: "--val-fraction + --test-fraction",
            value: val_fraction + test_fraction,
        });
    }
    let mut seen = BTreeSet::new();
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    let mut places: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut place_of_scene = Vec::with_capacity(scenes.len());
    for s in scenes {
        if !seen.insert(s.token.as_str()) {
            return Err(SplitError::DuplicateToken(s.token.clone()));
        }
        let p = place_of(s.log_id.as_deref(), &s.token);
        *counts.entry(p.clone()).or_default() += 1;
        places.entry(p.clone()).or_default().insert(s.log_id.clone().unwrap_or_else(|| format!("token:{}", s.token)));
        place_of_scene.push(p);
    }
    if counts.len() < 3 {
        return Err(SplitError::TooFewPlaces { places: counts.len(), scenes: scenes.len() });
    }
    let mut order: Vec<&String> = counts.keys().collect();
    SplitMix64::new(seed).shuffle(&mut order);
    let n = scenes.len() as f64;
    let pool = &order[..order.len() - 1];
    fn take<'a>(
        from: &[&'a String],
        taken: &BTreeSet<&'a String>,
        counts: &BTreeMap<String, usize>,
        want: f64,
    ) -> BTreeSet<&'a String> {
        let mut side: BTreeSet<&String> = BTreeSet::new();
        let mut count = 0usize;
        for p in from.iter().filter(|p| !taken.contains(*p)) {
            let with = (count + counts[*p]) as f64;
            if side.is_empty() || (with - want).abs() < (count as f64 - want).abs() {
                side.insert(p);
                count += counts[*p];
            }
        }
        side
    }
    // Test never takes the pool's last place, so validation always finds one.
    let test = take(&pool[..pool.len() - 1], &BTreeSet::new(), &counts, test_fraction * n);
    let val = take(pool, &test, &counts, val_fraction * n);
    let mut split = PlaceSplit {
        schema: SPLIT_SCHEMA.into(),
        key: "place".into(),
        seed,
        val_fraction,
        test_fraction,
        places: places.into_iter().map(|(k, v)| (k, v.into_iter().collect())).collect(),
        train_places: Vec::new(),
        val_places: val.iter().map(|p| p.to_string()).collect(),
        test_places: test.iter().map(|p| p.to_string()).collect(),
        train_tokens: Vec::new(),
        val_tokens: Vec::new(),
        test_tokens: Vec::new(),
    };
    split.train_places =
        counts.keys().filter(|p| !val.contains(p) && !test.contains(p)).map(|p| p.to_string()).collect();
    for (s, p) in scenes.iter().zip(&place_of_scene) {
        let side = if test.contains(p) {
            &mut split.test_tokens
        } else if val.contains(p) {
            &mut split.val_tokens
        } else {
            &mut split.train_tokens
        };
        side.push(s.token.clone());
    }
    for side in [&mut split.train_tokens, &mut split.val_tokens, &mut split.test_tokens] {
        side.sort();
    }
    Ok(split)
}

impl PlaceSplit {
    /// Parses and checks a split file's text (schema, sides disjoint and non-empty).
    pub fn from_json(text: &str) -> Result<Self, SplitError> {
        let s: PlaceSplit = serde_json::from_str(text).map_err(|e| SplitError::Bad(e.to_string()))?;
        if s.schema != SPLIT_SCHEMA {
            return Err(SplitError::Bad(format!("schema is `{}`, expected `{SPLIT_SCHEMA}`", s.schema)));
        }
        let mut seen = BTreeSet::new();
        for (side, tokens) in [("train", &s.train_tokens), ("val", &s.val_tokens), ("test", &s.test_tokens)] {
            if tokens.is_empty() {
                return Err(SplitError::Bad(format!("`{side}_tokens` is empty")));
            }
            for t in tokens {
                if !seen.insert(t) {
                    return Err(SplitError::Bad(format!("token `{t}` is on two sides (or twice on one)")));
                }
            }
        }
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenes() -> Vec<SceneKey> {
        let mut v = Vec::new();
        for (log, n) in [
            ("USA_Lanker-2_1_T-1", 30),
            ("USA_Lanker-2_3_T-1", 30),
            ("USA_Peach-3_1_T-1", 20),
            ("USA_Peach-3_2_T-1", 20),
            ("USA_US101-4_1_T-1", 25),
            ("USA_US101-5_1_T-1", 25),
            ("av2-log-a", 15),
            ("av2-log-b", 15),
        ] {
            for i in 0..n {
                v.push(SceneKey { token: format!("{log}-{i}"), log_id: Some(log.into()) });
            }
        }
        v
    }

    #[test]
    fn places_stay_whole_and_sides_are_disjoint() {
        for seed in 0..20 {
            let s = split_by_place(&scenes(), seed, 0.2, 0.2).unwrap();
            let side_of = |p: &str| {
                [(&s.train_places, 0), (&s.val_places, 1), (&s.test_places, 2)]
                    .iter()
                    .filter(|(v, _)| v.iter().any(|x| x == p))
                    .map(|x| x.1)
                    .collect::<Vec<_>>()
            };
            for p in s.places.keys() {
                assert_eq!(side_of(p).len(), 1, "seed {seed}: {p}");
            }
            assert_eq!(s.places["USA_Lanker-2"], vec!["USA_Lanker-2_1_T-1", "USA_Lanker-2_3_T-1"]);
            let n = s.train_tokens.len() + s.val_tokens.len() + s.test_tokens.len();
            assert_eq!(n, 180);
            assert!(!s.train_tokens.is_empty() && !s.val_tokens.is_empty() && !s.test_tokens.is_empty());
            // Every token of a place on its place's side.
            for t in &s.test_tokens {
                let log = t.rsplit_once('-').unwrap().0;
                assert!(s.test_places.contains(&place_of(Some(log), t)), "{t}");
            }
            let back = PlaceSplit::from_json(&serde_json::to_string(&s).unwrap()).unwrap();
            assert_eq!(back, s);
        }
        assert_eq!(split_by_place(&scenes(), 3, 0.2, 0.2), split_by_place(&scenes(), 3, 0.2, 0.2));
        assert_ne!(split_by_place(&scenes(), 3, 0.2, 0.2), split_by_place(&scenes(), 4, 0.2, 0.2));
    }

    #[test]
    fn bad_requests_are_errors() {
        let two: Vec<SceneKey> = scenes()
            .into_iter()
            .filter(|s| s.log_id.as_deref().unwrap().contains("Lanker") || s.log_id.as_deref() == Some("av2-log-a"))
            .collect();
        assert!(matches!(split_by_place(&two, 0, 0.2, 0.2), Err(SplitError::TooFewPlaces { places: 2, .. })));
        assert!(matches!(split_by_place(&scenes(), 0, 0.6, 0.5), Err(SplitError::Fraction { .. })));
        assert!(matches!(split_by_place(&scenes(), 0, 0.0, 0.2), Err(SplitError::Fraction { .. })));
        let mut dup = scenes();
        dup.push(dup[0].clone());
        assert!(matches!(split_by_place(&dup, 0, 0.2, 0.2), Err(SplitError::DuplicateToken(_))));
        let mut s = split_by_place(&scenes(), 0, 0.2, 0.2).unwrap();
        s.val_tokens.push(s.test_tokens[0].clone());
        assert!(PlaceSplit::from_json(&serde_json::to_string(&s).unwrap())
            .unwrap_err()
            .to_string()
            .contains("two sides"));
    }
}

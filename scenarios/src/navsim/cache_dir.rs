//! The layout of a navsim metric cache folder: `DIR/<log>/<scenario_type>/<token>/metric_cache.pkl` and
//! `DIR/metadata/*.csv` (a header, then one path per line).
//!
//! # Scheme
//!
//! The metadata paths are those of the machine that wrote the cache. Each is resolved under `DIR` by its last four
//! components (`<log>/<type>/<token>/metric_cache.pkl`); when that file is not there, by a walk of `DIR` for
//! `<token>/metric_cache.pkl` (the token is the second-to-last component, as navsim's loader takes it). Tokens keep
//! the metadata's order (CSV files sorted by name). Without metadata, every `metric_cache.pkl` under `DIR` is
//! listed in path order. The walk does not follow symbolic links and stops at a fixed depth.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The file name navsim gives each cache.
pub const CACHE_FILE: &str = "metric_cache.pkl";
/// Deepest folder level walked below `DIR`.
const MAX_DEPTH: usize = 8;
/// Largest metadata CSV read, bytes.
const MAX_METADATA_BYTES: u64 = 256 << 20;

/// One token of a cache folder: where its file is, or why it cannot be found.
#[derive(Clone, Debug, PartialEq)]
pub struct CacheEntry {
    pub token: String,
    pub file: Result<PathBuf, String>,
}

/// A listed cache folder.
#[derive(Clone, Debug, Default)]
pub struct CacheListing {
    pub entries: Vec<CacheEntry>,
    /// Things worth telling the user (no metadata, duplicate tokens, unreadable metadata).
    pub warnings: Vec<String>,
}

fn walk(dir: &Path, depth: usize, out: &mut Vec<PathBuf>, warnings: &mut Vec<String>) {
    let rd = match std::fs::read_dir(dir) {
        Ok(rd) => rd,
        Err(e) => {
            warnings.push(format!("{}: cannot read folder: {e}", dir.display()));
            return;
        }
    };
    let mut entries: Vec<(PathBuf, std::fs::FileType)> =
        rd.filter_map(|e| e.ok()).filter_map(|e| e.file_type().ok().map(|t| (e.path(), t))).collect();
    entries.sort_by(|a, b| a.0.cmp(&b.0));
    for (p, t) in entries {
        if t.is_dir() && depth < MAX_DEPTH {
            walk(&p, depth + 1, out, warnings);
        } else if t.is_file() && p.file_name().is_some_and(|n| n == CACHE_FILE) {
            out.push(p);
        }
    }
}

fn token_of(file: &Path) -> Option<String> {
    file.parent()?.file_name().map(|n| n.to_string_lossy().into_owned())
}

/// Lists the tokens of a cache folder in the metadata's order.
pub fn list_cache(dir: &Path) -> Result<CacheListing, String> {
    if !dir.is_dir() {
        return Err(format!("{}: no such folder (the navsim metric cache)", dir.display()));
    }
    let mut listing = CacheListing::default();
    let meta_dir = dir.join("metadata");
    let mut csvs: Vec<PathBuf> = match std::fs::read_dir(&meta_dir) {
        Ok(rd) => rd
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.is_file() && p.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv")))
            .collect(),
        Err(_) => Vec::new(),
    };
    csvs.sort();
    let mut walked: Option<HashMap<String, PathBuf>> = None;
    let walk_index = |listing: &mut CacheListing| -> HashMap<String, PathBuf> {
        let mut files = Vec::new();
        walk(dir, 0, &mut files, &mut listing.warnings);
        let mut m = HashMap::new();
        for f in files {
            if let Some(t) = token_of(&f) {
                m.entry(t).or_insert(f);
            }
        }
        m
    };
    if csvs.is_empty() {
        listing
            .warnings
            .push(format!("{}: no metadata/*.csv; scoring every {CACHE_FILE} found, in path order", dir.display()));
        let mut files = Vec::new();
        walk(dir, 0, &mut files, &mut listing.warnings);
        for f in files {
            if let Some(token) = token_of(&f) {
                listing.entries.push(CacheEntry { token, file: Ok(f) });
            }
        }
        return Ok(listing);
    }
    let mut seen = std::collections::HashSet::new();
    for csv in &csvs {
        let text = match super::metric_cache::read_bounded(csv, MAX_METADATA_BYTES) {
            Ok(b) => String::from_utf8_lossy(&b).into_owned(),
            Err(e) => {
                listing.warnings.push(e.to_string());
                continue;
            }
        };
        for (n, line) in text.lines().enumerate().skip(1) {
            let line = line.trim().trim_matches('"');
            if line.is_empty() {
                continue;
            }
            let parts: Vec<&str> = line.split(['/', '\\']).filter(|s| !s.is_empty()).collect();
            if parts.len() < 2 || parts.contains(&"..") {
                listing.entries.push(CacheEntry {
                    token: line.to_string(),
                    file: Err(format!("{} line {}: {line:?} is not a cache path", csv.display(), n + 1)),
                });
                continue;
            }
            let token = parts[parts.len() - 2].to_string();
            if !seen.insert(token.clone()) {
                listing.warnings.push(format!(
                    "{} line {}: token {token} listed again (scored once)",
                    csv.display(),
                    n + 1
                ));
                continue;
            }
            let tail: PathBuf = parts[parts.len().saturating_sub(4)..].iter().collect();
            let direct = dir.join(&tail);
            let file = if direct.is_file() {
                Ok(direct)
            } else {
                let index = walked.get_or_insert_with(|| walk_index(&mut listing));
                index.get(&token).cloned().ok_or_else(|| {
                    format!(
                        "{} line {}: {line} exists neither as {} nor as any {token}/{CACHE_FILE} under {}",
                        csv.display(),
                        n + 1,
                        direct.display(),
                        dir.display()
                    )
                })
            };
            listing.entries.push(CacheEntry { token, file });
        }
    }
    Ok(listing)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metadata_paths_of_another_machine_resolve_by_their_tail_or_by_a_walk() {
        let dir = std::env::temp_dir().join(format!("s2sim-cache-dir-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        for rel in ["log_a/unknown/t1", "moved/elsewhere/t2"] {
            std::fs::create_dir_all(dir.join(rel)).unwrap();
            std::fs::write(dir.join(rel).join(CACHE_FILE), b"x").unwrap();
        }
        std::fs::create_dir_all(dir.join("metadata")).unwrap();
        std::fs::write(
            dir.join("metadata/m_node_0.csv"),
            "file_name\n/other/machine/cache/log_a/unknown/t1/metric_cache.pkl\n/x/log_b/unknown/t2/metric_cache.pkl\n/x/log_b/unknown/t3/metric_cache.pkl\n/x/log_a/unknown/t1/metric_cache.pkl\n",
        )
        .unwrap();
        let l = list_cache(&dir).unwrap();
        let tokens: Vec<&str> = l.entries.iter().map(|e| e.token.as_str()).collect();
        assert_eq!(tokens, ["t1", "t2", "t3"]);
        assert_eq!(l.entries[0].file, Ok(dir.join("log_a/unknown/t1").join(CACHE_FILE)));
        assert_eq!(l.entries[1].file, Ok(dir.join("moved/elsewhere/t2").join(CACHE_FILE)));
        assert!(l.entries[2].file.as_ref().unwrap_err().contains("t3/metric_cache.pkl"));
        assert!(l.warnings.iter().any(|w| w.contains("listed again")));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

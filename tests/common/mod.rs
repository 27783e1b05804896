//! Shared helpers of the integration tests: where `../shared` is, and the loud skip.
#![allow(dead_code)]

use std::path::PathBuf;

pub mod rrd;

/// `../shared/golden/navsim-v1.1` beside the clone, or `None` (after a loud message) when it is missing.
/// With `S2SIM_REQUIRE_SHARED=1` (set by `.ci/run`) a missing folder fails the test instead.
pub fn shared_dir(sub: &str) -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join("shared").join(sub);
    if dir.is_dir() {
        return Some(dir);
    }
    if std::env::var("S2SIM_REQUIRE_SHARED").as_deref() == Ok("1") {
        panic!("S2SIM_REQUIRE_SHARED=1 but {} is missing", dir.display());
    }
    eprintln!("\n\n!!!!! SKIPPED: {} is missing; this test needs ../shared (set S2SIM_REQUIRE_SHARED=1 to fail instead) !!!!!\n", dir.display());
    None
}

/// All golden case names (input files without `.expected`), sorted.
pub fn golden_cases() -> Option<(PathBuf, Vec<String>)> {
    let dir = shared_dir("golden/navsim-v1.1")?;
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .expect("readable golden folder")
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().into_string().ok())
        .filter(|n| n.ends_with(".json") && !n.ends_with(".expected.json"))
        .map(|n| n.trim_end_matches(".json").to_string())
        .collect();
    names.sort();
    Some((dir, names))
}

pub fn read_json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).expect("readable")).expect("valid JSON")
}

pub fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::INFINITY)
}

/// A temporary folder under `std::env::temp_dir()`, unique to this process and call, removed on drop (with the
/// permissions a test took away given back first, so that it can be removed).
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(name: &str) -> TempDir {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static N: AtomicUsize = AtomicUsize::new(0);
        let dir = std::env::temp_dir().join(format!(
            "s2sim-test-{}-{}-{name}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp folder");
        TempDir(dir)
    }

    pub fn path(&self) -> &std::path::Path {
        &self.0
    }

    /// Writes `name` inside the folder and returns its path.
    pub fn write(&self, name: &str, contents: impl AsRef<[u8]>) -> PathBuf {
        let p = self.0.join(name);
        std::fs::write(&p, contents).expect("writable temp file");
        p
    }
}

/// Gives every folder and file below `dir` (symbolic links not followed) its owner's permissions back.
fn restore_permissions(dir: &std::path::Path) {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let _ = std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o755));
        if let Ok(rd) = std::fs::read_dir(dir) {
            for e in rd.flatten() {
                match e.file_type() {
                    Ok(t) if t.is_dir() => restore_permissions(&e.path()),
                    Ok(t) if t.is_file() => {
                        let _ = std::fs::set_permissions(e.path(), std::fs::Permissions::from_mode(0o644));
                    }
                    _ => {}
                }
            }
        }
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        restore_permissions(&self.0);
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs this build's `s2sim` binary.
pub fn s2sim(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_s2sim")).args(args).output().expect("s2sim runs")
}

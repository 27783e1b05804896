//! The Python package (`python/`, installed into `.venv` by `scripts/setup.sh` with maturin): its pytest suite
//! (`python/tests`) runs here against this build's CLI, so the README's test command runs it. Without `.venv` or
//! without the package the test skips loudly; `S2SIM_REQUIRE_PYTHON=1` (set by `.ci/run`) makes that a failure.

use std::path::PathBuf;
use std::process::Command;

#[test]
fn python_package_reproduces_the_cli() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let python = root.join(".venv/bin/python");
    let importable = python.exists()
        && Command::new(&python).args(["-c", "import s2sim, pytest"]).output().is_ok_and(|o| o.status.success());
    if !importable {
        assert!(
            std::env::var("S2SIM_REQUIRE_PYTHON").as_deref() != Ok("1"),
            "S2SIM_REQUIRE_PYTHON=1 but .venv has no `s2sim` package or pytest (bash scripts/setup.sh installs them)"
        );
        eprintln!("\n\n!!!!! SKIPPED: .venv lacks the s2sim Python package; run bash scripts/setup.sh !!!!!\n");
        return;
    }
    let out = Command::new(&python)
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider"])
        .arg(root.join("python/tests"))
        .env("S2SIM_BIN", env!("CARGO_BIN_EXE_s2sim"))
        .env("S2SIM_SHARED", root.join("..").join("shared"))
        .output()
        .expect("pytest runs");
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "pytest failed:\n{text}");
    if std::env::var("S2SIM_REQUIRE_SHARED").as_deref() == Ok("1") {
        assert!(!text.contains("skipped"), "with S2SIM_REQUIRE_SHARED=1 no Python test may skip:\n{text}");
    }
}

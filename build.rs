//! With `--features torch`: bake an rpath to `$LIBTORCH/lib` into the binaries and tests, so they run without
//! `LD_LIBRARY_PATH` (torch-sys adds none). Without the feature this does nothing.
fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    if std::env::var_os("CARGO_FEATURE_TORCH").is_some() {
        if let Ok(dir) = std::env::var("LIBTORCH") {
            println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}/lib");
        }
    }
    // With `--features reactive`: a RUNPATH to libpython's folder (pyenv's is not on the loader path).
    #[cfg(feature = "reactive")]
    pyo3_build_config::add_libpython_rpath_link_args();
}

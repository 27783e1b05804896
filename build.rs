//! With `--features torch`: bake an rpath to `$LIBTORCH/lib` into the binaries and tests, so they run without
//! `LD_LIBRARY_PATH` (torch-sys adds none), and with a CUDA libtorch keep libtorch_cuda.so linked. Without the
//! feature this does nothing.
fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    if std::env::var_os("CARGO_FEATURE_TORCH").is_some() {
        if let Ok(dir) = std::env::var("LIBTORCH") {
            println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}/lib");
            // Rebuilt when the libtorch in that folder is replaced (a CPU one by a CUDA one or back).
            println!("cargo:rerun-if-changed={dir}/build-version");
            // A CUDA libtorch (`scripts/setup_libtorch.sh --cuda`) registers its CUDA backend from the static
            // initialisers of libtorch_cuda.so, of which no symbol is referenced: the linker's --as-needed would
            // drop it and CUDA would never be available. (The comma form: one argument for the linker driver.)
            if std::path::Path::new(&dir).join("lib/libtorch_cuda.so").exists() {
                println!("cargo:rustc-link-arg=-Wl,--no-as-needed,-ltorch_cuda,--as-needed");
            }
        }
    }
    // With `--features reactive`: a RUNPATH to libpython's folder (pyenv's is not on the loader path).
    #[cfg(feature = "reactive")]
    pyo3_build_config::add_libpython_rpath_link_args();
}

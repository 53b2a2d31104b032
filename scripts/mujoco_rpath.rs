// Shared by the build scripts of the crates that link MuJoCo (`include!`d, not a module):
// checks that scripts/setup.sh has run and bakes an rpath to the library into every
// binary and test executable, so nothing needs LD_LIBRARY_PATH at run time.
fn mujoco_rpath() {
    let dir = std::env::var("MUJOCO_DYNAMIC_LINK_DIR")
        .expect("MUJOCO_DYNAMIC_LINK_DIR is set by .cargo/config.toml; build from the workspace");
    let lib = std::path::Path::new(&dir).join("libmujoco.so");
    println!("cargo::rerun-if-changed={}", lib.display());
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if !lib.exists() {
        panic!(
            "\n\nMuJoCo 3.17.0 is not installed: {} is missing.\nRun `scripts/setup.sh` once (it takes the library from the mujoco==3.17.0 wheel on PyPI).\n\n",
            lib.display()
        );
    }
    println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
}

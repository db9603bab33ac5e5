// Points the binaries at MuJoCo's shared library in .deps/ (an rpath), and says how to get it if missing.
use std::path::PathBuf;

fn main() {
    let root = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let lib = std::env::var("MUJOCO_DYNAMIC_LINK_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|_| root.join(".deps/mujoco/lib"));
    if !lib.join("libmujoco.so").exists() {
        panic!(
            "\n\nMuJoCo 3.17.0 is missing: {} has no libmujoco.so.\nRun `make deps` (it fetches the library from the PyPI wheel mujoco==3.17.0 into .deps/).\n",
            lib.display()
        );
    }
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    println!("cargo:rerun-if-changed=build.rs");
    // The tool version and git commit go into every manifest.
    let commit = std::process::Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=CASSETTE_GIT_COMMIT={commit}");
}

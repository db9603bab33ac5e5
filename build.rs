// Points the binaries and tests at MuJoCo's shared library in .deps/ (an rpath), and says how to
// get it if missing. The packages that link MuJoCo share this script (their `build` key).
use std::path::PathBuf;

fn main() {
    let package = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let root = package.ancestors().find(|d| d.join("Makefile").is_file()).unwrap_or(&package).to_path_buf();
    let lib =
        std::env::var("MUJOCO_DYNAMIC_LINK_DIR").map(PathBuf::from).unwrap_or_else(|_| root.join(".deps/mujoco/lib"));
    if !lib.join("libmujoco.so").exists() {
        panic!(
            "\n\nMuJoCo 3.17.0 is missing: {} has no libmujoco.so.\nRun `make deps` (it fetches the library from the PyPI wheel mujoco==3.17.0 into .deps/).\n",
            lib.display()
        );
    }
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    println!("cargo:rerun-if-changed={}", root.join("build.rs").display());
}

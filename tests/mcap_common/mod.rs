//! Shared by the MCAP tests: where the real files and the Python peers are, and JSON comparison.
#![allow(dead_code)]
use std::path::{Path, PathBuf};
use std::process::Command;

use cassette::mcap::encode::{Header, Imu, JointState, Odometry};

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// ../shared/testdata/rosbag2 (or $CASSETTE_TESTDATA/rosbag2).
pub fn rosbag2_dir() -> PathBuf {
    std::env::var_os("CASSETTE_TESTDATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("../shared/testdata"))
        .join("rosbag2")
}

pub fn mcap_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "mcap") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The mcap crate's own test files, where cargo unpacked the version this workspace builds
/// (found through `cargo metadata`, so a new version or another CARGO_HOME is still found).
pub fn mcap_crate_data() -> PathBuf {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    // This machine's platform only: offline, cargo cannot resolve the others' dependencies
    // (an Android-only crate is never downloaded on Linux).
    let rustc = std::env::var_os("RUSTC").unwrap_or_else(|| "rustc".into());
    let version = Command::new(rustc).arg("-vV").output().expect("rustc -vV runs");
    let version = String::from_utf8_lossy(&version.stdout).into_owned();
    let host = version.lines().find_map(|l| l.strip_prefix("host: ")).expect("rustc -vV names the host").trim();
    let out = Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--offline", "--filter-platform", host, "--manifest-path"])
        .arg(repo().join("Cargo.toml"))
        .output()
        .expect("cargo metadata runs");
    assert!(out.status.success(), "cargo metadata failed: {}", String::from_utf8_lossy(&out.stderr));
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON");
    let manifest = meta["packages"]
        .as_array()
        .and_then(|ps| ps.iter().find(|p| p["name"] == "mcap"))
        .and_then(|p| p["manifest_path"].as_str())
        .expect("the mcap crate is a dependency of the workspace");
    let data = Path::new(manifest).parent().unwrap().join("tests/data");
    assert!(data.join("compressed.mcap").is_file(), "the mcap crate's test files are missing from {}", data.display());
    data
}

pub fn python() -> PathBuf {
    repo().join(".deps/venv/bin/python")
}

/// Runs a script under tests/py with the venv's Python; returns stdout.
pub fn run_py(script: &str, args: &[&Path]) -> String {
    let py = python();
    assert!(py.exists(), "the Python venv is missing at {} (run `make deps`)", py.display());
    let out = Command::new(&py).arg(repo().join("tests/py").join(script)).args(args).output().unwrap();
    assert!(out.status.success(), "{script} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// Structural equality with numbers compared as f64 (Python widens float32 the same way).
pub fn json_eq(a: &serde_json::Value, b: &serde_json::Value, at: &str) -> Result<(), String> {
    use serde_json::Value as J;
    match (a, b) {
        (J::Number(x), J::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            if x == y { Ok(()) } else { Err(format!("{at}: {x} != {y}")) }
        }
        (J::Bool(x), J::Number(y)) | (J::Number(y), J::Bool(x)) => {
            if (*x as u8 as f64) == y.as_f64().unwrap() {
                Ok(())
            } else {
                Err(format!("{at}: {x} != {y}"))
            }
        }
        (J::Array(x), J::Array(y)) => {
            if x.len() != y.len() {
                return Err(format!("{at}: {} elements != {}", x.len(), y.len()));
            }
            x.iter().zip(y).enumerate().try_for_each(|(i, (x, y))| json_eq(x, y, &format!("{at}[{i}]")))
        }
        (J::Object(x), J::Object(y)) => {
            if x.len() != y.len() {
                return Err(format!(
                    "{at}: fields {:?} != {:?}",
                    x.keys().collect::<Vec<_>>(),
                    y.keys().collect::<Vec<_>>()
                ));
            }
            x.iter().try_for_each(|(k, v)| match y.get(k) {
                Some(w) => json_eq(v, w, &format!("{at}.{k}")),
                None => Err(format!("{at}: no field {k}")),
            })
        }
        _ if a == b => Ok(()),
        _ => Err(format!("{at}: {a} != {b}")),
    }
}

// Messages of a synthetic robot log, step i (shared by the round trip tests and the decode bench).

pub fn ns(i: u64) -> u64 {
    1_700_000_000_000_000_000 + i * 500_000
}

pub fn imu(i: u64) -> Imu {
    let x = i as f64;
    Imu {
        header: Header::new(ns(i), "imu"),
        orientation: [0.1, -0.2, 0.3 + x * 1e-3, 0.9],
        orientation_covariance: std::array::from_fn(|k| k as f64 * 0.5),
        angular_velocity: [x, -x, 0.25],
        angular_velocity_covariance: [1e-6; 9],
        linear_acceleration: [0.0, 0.1, 9.81 + x * 1e-4],
        linear_acceleration_covariance: [2e-4; 9],
    }
}

pub fn joints(i: u64) -> JointState {
    let x = i as f64;
    JointState {
        header: Header::new(ns(i), ""),
        name: (0..14).map(|k| format!("joint_{k}")).collect(),
        position: (0..14).map(|k| x * 0.01 + k as f64).collect(),
        velocity: (0..14).map(|k| -(k as f64) * x).collect(),
        effort: (0..10).map(|k| k as f64 * 1.5).collect(),
    }
}

pub fn odom(i: u64) -> Odometry {
    let x = i as f64;
    Odometry {
        header: Header::new(ns(i), "world"),
        child_frame_id: "pelvis".into(),
        position: [x * 0.002, 0.0, 1.0],
        orientation: [0.0, 0.0, 0.0, 1.0],
        pose_covariance: std::array::from_fn(|k| k as f64),
        linear: [0.5, 0.0, -0.01],
        angular: [0.0, 0.0, x * 1e-3],
        twist_covariance: std::array::from_fn(|k| -(k as f64)),
    }
}

//! `cassette assets`: check verifies the pinned hashes; fetch either verifies what it downloads or,
//! offline, fails with a message that says what to do.
use common::*;
use std::process::Command;

mod common;

#[test]
fn check_passes_on_the_shared_assets_and_fails_on_an_empty_dir() {
    let o = cassette(&["assets", "check", "--json"]);
    assert!(o.status.success(), "{}", stdout(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["ok"], true);
    let empty = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_cassette"))
        .args(["--assets", empty.path().to_str().unwrap(), "assets", "check"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(stdout(&o).contains("missing") && stdout(&o).contains("agility_cassie/scene.xml"), "{}", stdout(&o));
}

#[test]
fn fetch_verifies_or_fails_clearly_offline() {
    let empty = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_cassette"))
        .args(["--assets", empty.path().to_str().unwrap(), "assets", "fetch"])
        .output()
        .unwrap();
    if o.status.success() {
        // With network access every pinned file arrives and verifies.
        let c = Command::new(env!("CARGO_BIN_EXE_cassette"))
            .args(["--assets", empty.path().to_str().unwrap(), "assets", "check"])
            .output()
            .unwrap();
        assert!(c.status.success(), "{}", stdout(&c));
    } else {
        let e = stderr(&o);
        assert!(e.contains("could not download") && e.contains("--assets"), "{e}");
        let leftovers: Vec<_> =
            walk(empty.path()).into_iter().filter(|p| p.to_string_lossy().ends_with(".tmp")).collect();
        assert!(leftovers.is_empty(), "no partial downloads left behind: {leftovers:?}");
    }
}

fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() { out.extend(walk(&p)) } else { out.push(p) }
    }
    out
}

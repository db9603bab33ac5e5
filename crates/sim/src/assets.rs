//! The asset directory: the Menagerie Cassie model and the public expert policies.
//! They are third-party files, never committed; cassette reads them from a directory chosen by
//! `--assets DIR`, else `$CASSETTE_ASSETS`, else `../shared/assets` when it exists, else
//! `~/.cache/cassette/assets`, and can fetch them from their upstream repositories.
use cassette_data::error::{Error, IoContext, Result};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One pinned upstream file: where it goes in the asset directory and where it comes from.
#[derive(Debug, Clone, Copy)]
pub struct AssetFile {
    pub path: &'static str,
    pub repo: &'static str,
    /// A commit, or a branch where the provenance record names none (the sha256 still pins it).
    /// Gymnasium's files come from its "Update to v1.4.0" commit; they are byte-identical to the
    /// gymnasium==1.4.0 wheel's.
    pub rev: &'static str,
    pub upstream: &'static str,
    pub sha256: &'static str,
}

pub const FILES: &[AssetFile] = &[
    AssetFile {
        path: "agility_cassie/LICENSE",
        repo: "google-deepmind/mujoco_menagerie",
        rev: "1b93125c79bb95e4e55a1d6471adb2cd92c71feb",
        upstream: "agility_cassie/LICENSE",
        sha256: "66a031b71b6164c91683ccf2929faef82b3df5e51844322807fd7dc5cf238c38",
    },
    AssetFile {
        path: "agility_cassie/assets/achilles-rod.obj",
        repo: "google-deepmind/mujoco_menagerie",
        rev: "1b93125c79bb95e4e55a1d6471adb2cd92c71feb",
        upstream: "agility_cassie/assets/achilles-rod.obj",
        sha256: "8bbf95148db0a3b0df1ca9014f7ef2aa800a2947d44601a56c50632da4df39bb",
    },
    AssetFile {
        path: "agility_cassie/assets/cassie-texture.png",
        repo: "google-deepmind/mujoco_menagerie",
        rev: "1b93125c79bb95e4e55a1d6471adb2cd92c71feb",
        upstream: "agility_cassie/assets/cassie-texture.png",
        sha256: "2a4f2c50ff2891fb4408d41fbb1c168a88d1f0b5dd30e2afd2fa6e7ba3565e73",
    },
    AssetFile {
        path: "agility_cassie/assets/foot-crank.obj",
        repo: "google-deepmind/mujoco_menagerie",
        rev: "1b93125c79bb95e4e55a1d6471adb2cd92c71feb",
        upstream: "agility_cassie/assets/foot-crank.obj",
        sha256: "21588e4ea034c26e7eb69df2824cb5007dfa6d36cebbed4df9fea8ea56d0a03f",
    },
    AssetFile {
        path: "agility_cassie/assets/foot.obj",
        repo: "google-deepmind/mujoco_menagerie",
        rev: "1b93125c79bb95e4e55a1d6471adb2cd92c71feb",
        upstream: "agility_cassie/assets/foot.obj",
        sha256: "a8df9e6ff35de70a94fa9942cb76729b0e6d6ab7c7f2273ceac092f812b8a010",
    },
    AssetFile {
        path: "agility_cassie/assets/heel-spring.obj",
        repo: "google-deepmind/mujoco_menagerie",
        rev: "1b93125c79bb95e4e55a1d6471adb2cd92c71feb",
        upstream: "agility_cassie/assets/heel-spring.obj",
        sha256: "d9d30ee356544d9ace1cb57e84d0971c6a82f6d441607a9f053c7ab649e51e85",
    },
    AssetFile {
        path: "agility_cassie/assets/hip-pitch.obj",
        repo: "google-deepmind/mujoco_menagerie",
        rev: "1b93125c79bb95e4e55a1d6471adb2cd92c71feb",
        upstream: "agility_cassie/assets/hip-pitch.obj",
        sha256: "19bec989a3f966843708496e0670b64d44e3b3811ced179444d5e5e3f7d06f21",
    },
    AssetFile {
        path: "agility_cassie/assets/hip-roll.obj",
        repo: "google-deepmind/mujoco_menagerie",
        rev: "1b93125c79bb95e4e55a1d6471adb2cd92c71feb",
        upstream: "agility_cassie/assets/hip-roll.obj",
        sha256: "d1d33d949bdae781cf15406cdec8ebc7318729d2410ce87030ae986cd9c8011c",
    },
    AssetFile {
        path: "agility_cassie/assets/hip-yaw.obj",
        repo: "google-deepmind/mujoco_menagerie",
        rev: "1b93125c79bb95e4e55a1d6471adb2cd92c71feb",
        upstream: "agility_cassie/assets/hip-yaw.obj",
        sha256: "cd8f0fb370f8f5cf271e96438a00b1d4aed81bf31b075295ca299e0ad7ae1d2f",
    },
    AssetFile {
        path: "agility_cassie/assets/knee-spring.obj",
        repo: "google-deepmind/mujoco_menagerie",
        rev: "1b93125c79bb95e4e55a1d6471adb2cd92c71feb",
        upstream: "agility_cassie/assets/knee-spring.obj",
        sha256: "918d42bfc6991982a9de9c41748bb1cdb4c153a4f354b8f4a2bc527f72e6af55",
    },
    AssetFile {
        path: "agility_cassie/assets/knee.obj",
        repo: "google-deepmind/mujoco_menagerie",
        rev: "1b93125c79bb95e4e55a1d6471adb2cd92c71feb",
        upstream: "agility_cassie/assets/knee.obj",
        sha256: "286d950322265b0e79e70d2e59df735d45272990dfd91138b3672f890cdda707",
    },
    AssetFile {
        path: "agility_cassie/assets/pelvis.obj",
        repo: "google-deepmind/mujoco_menagerie",
        rev: "1b93125c79bb95e4e55a1d6471adb2cd92c71feb",
        upstream: "agility_cassie/assets/pelvis.obj",
        sha256: "ddb1dac51a06931562482f13d87c8906f4c682175b2f435350e5c40cf8fab8ab",
    },
    AssetFile {
        path: "agility_cassie/assets/plantar-rod.obj",
        repo: "google-deepmind/mujoco_menagerie",
        rev: "1b93125c79bb95e4e55a1d6471adb2cd92c71feb",
        upstream: "agility_cassie/assets/plantar-rod.obj",
        sha256: "c2d5c15c1c1232ab15554fcdfd8e0d8f4682f83f6f42789db4748fab1b3c70af",
    },
    AssetFile {
        path: "agility_cassie/assets/shin.obj",
        repo: "google-deepmind/mujoco_menagerie",
        rev: "1b93125c79bb95e4e55a1d6471adb2cd92c71feb",
        upstream: "agility_cassie/assets/shin.obj",
        sha256: "b896cab8f5606b16ceec2ae949a5aafb4514e3eba545981241746ccf430de27f",
    },
    AssetFile {
        path: "agility_cassie/assets/tarsus.obj",
        repo: "google-deepmind/mujoco_menagerie",
        rev: "1b93125c79bb95e4e55a1d6471adb2cd92c71feb",
        upstream: "agility_cassie/assets/tarsus.obj",
        sha256: "97fdde6c725cdee595dd6dc4bc224b27b62a190c8ba5def2fdecb37f113d6cf9",
    },
    AssetFile {
        path: "agility_cassie/cassie.xml",
        repo: "google-deepmind/mujoco_menagerie",
        rev: "1b428b08bb26ca6024e7b21e8ff21a59f847eb87",
        upstream: "agility_cassie/cassie.xml",
        sha256: "4d0972b8cf498cb670774c15a475157689af173249f428f1ea5c55c29cd7b89e",
    },
    AssetFile {
        path: "agility_cassie/scene.xml",
        repo: "google-deepmind/mujoco_menagerie",
        rev: "2665e9bc0f476e5f505ff929d758ed36f8618fa8",
        upstream: "agility_cassie/scene.xml",
        sha256: "d73d217988be043612c494895e64511eb6f9c704ad02975e0cc115aa473d0173",
    },
    AssetFile {
        path: "gymnasium/LICENSE",
        repo: "Farama-Foundation/Gymnasium",
        rev: "95a790e199c1ea7befa2fca03ac9fc42001c908d",
        upstream: "LICENSE",
        sha256: "7dacaa9772e856aee6943b32ef663d3634d91d72ec7bbc74d136943673f91e18",
    },
    AssetFile {
        path: "gymnasium/half_cheetah.xml",
        repo: "Farama-Foundation/Gymnasium",
        rev: "95a790e199c1ea7befa2fca03ac9fc42001c908d",
        upstream: "gymnasium/envs/mujoco/assets/half_cheetah.xml",
        sha256: "11797a5d69e8ac955e89ca6fdd3a0087f1c990094fda401ac51420de1b6c5494",
    },
    AssetFile {
        path: "gymnasium/hopper.xml",
        repo: "Farama-Foundation/Gymnasium",
        rev: "95a790e199c1ea7befa2fca03ac9fc42001c908d",
        upstream: "gymnasium/envs/mujoco/assets/hopper.xml",
        sha256: "3ce93a055ffdcd83c0c701d2400768e40d2cbb9532f3c4ae33377c27f8b39f9e",
    },
    AssetFile {
        path: "gymnasium/walker2d.xml",
        repo: "Farama-Foundation/Gymnasium",
        rev: "95a790e199c1ea7befa2fca03ac9fc42001c908d",
        upstream: "gymnasium/envs/mujoco/assets/walker2d.xml",
        sha256: "ac13373c7ac9003a5311c4704b314ed11149b3dd7600bbc02770487300f9ad2d",
    },
    AssetFile {
        path: "gymnasium/walker2d_v5.xml",
        repo: "Farama-Foundation/Gymnasium",
        rev: "95a790e199c1ea7befa2fca03ac9fc42001c908d",
        upstream: "gymnasium/envs/mujoco/assets/walker2d_v5.xml",
        sha256: "6bed53a6cc3ca73c4fe8ac3486d3b4228927264a6454f4ef16d3eed3c58bc09d",
    },
    AssetFile {
        path: "policies/apex/5k_retrain.actor.pt",
        repo: "osudrl/apex",
        rev: "bf7e5f7a657fbdf296cf5ece439fe0ea06a6842c",
        upstream: "trained_models/5k_retrain/actor.pt",
        sha256: "a779090a564fff84d7d2706b602de4125ad29ee4c87748647cdd2527d25e301b",
    },
    AssetFile {
        path: "policies/apex/LICENSE",
        repo: "osudrl/apex",
        rev: "bf7e5f7a657fbdf296cf5ece439fe0ea06a6842c",
        upstream: "LICENSE",
        sha256: "25f95f184eac6f7e19f57df3350d7030f56f0886c0f63d458e5885c718d87a46",
    },
    AssetFile {
        path: "policies/apex/nodelta_neutral_StateEst_symmetry_speed0-3_freq1-2.actor.pt",
        repo: "osudrl/apex",
        rev: "bf7e5f7a657fbdf296cf5ece439fe0ea06a6842c",
        upstream: "trained_models/nodelta_neutral_StateEst_symmetry_speed0-3_freq1-2/actor.pt",
        sha256: "65be0ad611e37419e4fb1e9ef4c5de87052cda033c5d35a8bb707019275fbb22",
    },
    AssetFile {
        path: "policies/roadrunner/LICENSE",
        repo: "osudrl/roadrunner",
        rev: "main",
        upstream: "LICENSE",
        sha256: "0496039d415e65b1dffd0a4ee152d46188e1426ddef52f51be79c9ec10dc36b2",
    },
    AssetFile {
        path: "policies/roadrunner/LocomotionClockEnv-11-06-18-08.actor.pt",
        repo: "osudrl/roadrunner",
        rev: "main",
        upstream: "pretrained_models/LocomotionClockEnv/cassie-LocomotionClockEnv/11-06-18-08/actor.pt",
        sha256: "e9b21a4a86f5ff246aecc163af86dbe450d24931dc10ec778dc9128582f224ef",
    },
    AssetFile {
        path: "policies/roadrunner/LocomotionEnv-10-27-17-03.actor.pt",
        repo: "osudrl/roadrunner",
        rev: "main",
        upstream: "pretrained_models/LocomotionEnv/cassie-LocomotionEnv/10-27-17-03/actor.pt",
        sha256: "252c09864331bdd571f4d63506adfc6b96fc5e049550bb8d43cb4f940d1e99dd",
    },
];

pub const MODEL_DIR: &str = "agility_cassie";
pub const APEX_POLICY: &str = "policies/apex/nodelta_neutral_StateEst_symmetry_speed0-3_freq1-2.actor.pt";

/// Picks the asset directory by the documented precedence.
pub fn resolve_dir(flag: Option<&Path>) -> PathBuf {
    if let Some(dir) = flag {
        return dir.to_path_buf();
    }
    if let Some(dir) = std::env::var_os("CASSETTE_ASSETS") {
        return PathBuf::from(dir);
    }
    let shared = Path::new("../shared/assets");
    if shared.is_dir() {
        return shared.to_path_buf();
    }
    let home = std::env::var_os("HOME").map(PathBuf::from).unwrap_or_else(|| PathBuf::from("."));
    home.join(".cache/cassette/assets")
}

/// The sha256 of a file as lowercase hex, read in 1 MiB blocks (logs and datasets run to gigabytes).
pub fn sha256_file(path: &Path) -> Result<String> {
    let mut f = std::fs::File::open(path).at(path)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = std::io::Read::read(&mut f, &mut buf).at(path)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(format!("{:x}", h.finalize()))
}

/// Returns the path of a file inside the asset directory, or a clear error saying how to get it.
pub fn require(dir: &Path, rel: &str) -> Result<PathBuf> {
    let p = dir.join(rel);
    if p.is_file() { Ok(p) } else { Err(Error::MissingAsset { name: rel.to_string(), dir: dir.to_path_buf() }) }
}

/// [`require`], and the file's sha256 must be the one pinned in [`FILES`] for `rel`.
pub fn require_pinned(dir: &Path, rel: &str) -> Result<PathBuf> {
    let p = require(dir, rel)?;
    let want =
        FILES.iter().find(|f| f.path == rel).map(|f| f.sha256).expect("require_pinned is called with a pinned path");
    let got = sha256_file(&p)?;
    if got != want {
        return Err(Error::AssetHash { name: rel.to_string(), path: p, got, want: want.to_string() });
    }
    Ok(p)
}

/// The sha256 of each named file (relative to `dir`), for manifests.
pub fn hashes(dir: &Path, files: &[&Path]) -> Result<BTreeMap<String, String>> {
    let mut out = BTreeMap::new();
    for f in files {
        let rel = f.strip_prefix(dir).unwrap_or(f).to_string_lossy().to_string();
        out.insert(rel, sha256_file(f)?);
    }
    Ok(out)
}

/// The result of checking one pinned file.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CheckRow {
    pub path: String,
    pub status: &'static str,
    pub sha256: Option<String>,
}

/// Verifies every pinned file: present and matching its sha256.
pub fn check(dir: &Path) -> Vec<CheckRow> {
    FILES
        .iter()
        .map(|f| {
            let p = dir.join(f.path);
            if !p.is_file() {
                return CheckRow { path: f.path.into(), status: "missing", sha256: None };
            }
            match sha256_file(&p) {
                Ok(h) if h == f.sha256 => CheckRow { path: f.path.into(), status: "ok", sha256: Some(h) },
                Ok(h) => CheckRow { path: f.path.into(), status: "hash mismatch", sha256: Some(h) },
                Err(_) => CheckRow { path: f.path.into(), status: "unreadable", sha256: None },
            }
        })
        .collect()
}

/// Downloads the pinned files that are missing or wrong into `dir`, checking each sha256 before
/// moving it into place. Needs network access and `curl`.
pub fn fetch(dir: &Path) -> Result<Vec<String>> {
    let mut fetched = Vec::new();
    for f in FILES {
        let dest = dir.join(f.path);
        if dest.is_file() && sha256_file(&dest)? == f.sha256 {
            continue;
        }
        let url = format!("https://raw.githubusercontent.com/{}/{}/{}", f.repo, f.rev, f.upstream);
        let parent = dest.parent().expect("asset paths have a folder");
        std::fs::create_dir_all(parent).at(parent)?;
        // Downloaded under a temporary name and moved into place only once its sha256 checks out.
        cassette_data::output::write_with(&dest, |tmp| {
            let status = std::process::Command::new("curl")
                .args([
                    "--fail",
                    "--silent",
                    "--show-error",
                    "--location",
                    "--connect-timeout",
                    "10",
                    "--max-time",
                    "120",
                    "-o",
                ])
                .arg(tmp)
                .arg(&url)
                .status()
                .map_err(|e| Error::Download { url: url.clone(), reason: format!("cannot run curl: {e}") })?;
            if !status.success() {
                return Err(Error::Download {
                    url: url.clone(),
                    reason: "curl failed; is there network access?".into(),
                });
            }
            let got = sha256_file(tmp)?;
            if got != f.sha256 {
                return Err(Error::AssetHash { name: f.path.into(), path: dest.clone(), got, want: f.sha256.into() });
            }
            Ok(())
        })?;
        fetched.push(f.path.to_string());
    }
    Ok(fetched)
}

/// The asset directory unit tests read: $CASSETTE_ASSETS, else ../shared/assets beside the repo.
#[cfg(test)]
pub(crate) fn test_dir() -> std::path::PathBuf {
    std::env::var_os("CASSETTE_ASSETS")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/assets").into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_flags_missing_and_wrong_files() {
        let dir = tempfile::tempdir().unwrap();
        let rows = check(dir.path());
        assert!(rows.iter().all(|r| r.status == "missing"));
        let p = dir.path().join(FILES[0].path);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(&p, b"not the file").unwrap();
        assert_eq!(check(dir.path())[0].status, "hash mismatch");
        let err = require(dir.path(), APEX_POLICY).unwrap_err();
        assert!(matches!(&err, Error::MissingAsset { name, .. } if name == APEX_POLICY), "{err}");
    }
}

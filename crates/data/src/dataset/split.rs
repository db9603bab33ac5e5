//! `split`: divide a dataset into two (train / held-out) by whole episodes, chosen by a seeded
//! shuffle so the same seed always gives the same split. Episodes keep their ids; each output's
//! manifest names the input as its parent. Both outputs are written under temporary names and renamed
//! only when both are complete.
use std::path::{Path, PathBuf};

use serde::Serialize;
use sha2::{Digest, Sha256};

use super::manifest::{MANIFEST_FILE, ManifestMeta, Parent};
use super::reader::Dataset;
use super::writer::DatasetWriter;
use crate::error::{Arg, Error, IoContext, Result};
use crate::output::WriteMode;
use crate::output::{Kind, Staged};
use crate::rng::Rng;

/// What a split keeps together.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum By {
    Episodes,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SplitPart {
    pub out: PathBuf,
    pub episodes: u64,
    pub transitions: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SplitSummary {
    pub train_share: f64,
    pub seed: u64,
    pub a: SplitPart,
    pub b: SplitPart,
}

/// The ids that go to `a`: `round(share * n)` of them, picked by a seeded Fisher-Yates shuffle.
pub fn choose(ids: &[u64], train_share: f64, seed: u64) -> Vec<u64> {
    let mut v = ids.to_vec();
    v.sort_unstable();
    let mut rng = Rng::new(seed);
    for i in (1..v.len()).rev() {
        v.swap(i, rng.below(i + 1));
    }
    v.truncate((train_share * ids.len() as f64).round() as usize);
    v.sort_unstable();
    v
}

/// Splits the dataset in `dir` into `out_a` (share `train_share` of the episodes) and `out_b` (the rest).
pub fn split(
    dir: &Path,
    train_share: f64,
    by: By,
    seed: u64,
    out_a: &Path,
    out_b: &Path,
    mode: WriteMode,
) -> Result<SplitSummary> {
    let By::Episodes = by;
    if !(0.0..=1.0).contains(&train_share) {
        return Err(Error::argument(
            Some(dir),
            Arg::TrainShare,
            format!("is {train_share}; give a share between 0 and 1, e.g. 0.9"),
        ));
    }
    if out_a == out_b {
        return Err(Error::argument(Some(out_a), Arg::Outputs, "name the same folder twice; give two folders"));
    }
    let force = match mode {
        WriteMode::New => false,
        WriteMode::Force => true,
        WriteMode::Resume => {
            return Err(Error::NoResume { path: out_a.to_path_buf(), what: "split" });
        }
    };
    let ds = Dataset::open(dir)?;
    let m = &ds.manifest;
    let ids: Vec<u64> = m.episodes.iter().map(|e| e.episode_id).collect();
    let to_a: std::collections::BTreeSet<u64> = choose(&ids, train_share, seed).into_iter().collect();
    let (sa, sb) = (Staged::begin(out_a, force, Kind::Dataset)?, Staged::begin(out_b, force, Kind::Dataset)?);
    let wa = DatasetWriter::create(sa.tmp(), m.spec.clone(), WriteMode::New)?;
    let wb = DatasetWriter::create(sb.tmp(), m.spec.clone(), WriteMode::New)?;
    for ep in ds.episodes() {
        let ep = ep?;
        if to_a.contains(&ep.episode_id) {
            wa.write_episode(&ep)?
        } else {
            wb.write_episode(&ep)?
        };
    }
    let manifest_path = dir.join(MANIFEST_FILE);
    let sha = hex(&Sha256::digest(std::fs::read(&manifest_path).at(&manifest_path)?));
    let parent = Parent {
        name: m.name.clone(),
        path: dir.display().to_string(),
        manifest_sha256: sha,
        episodes: m.counts.episodes,
        transitions: m.counts.transitions,
    };
    let finish = |w: DatasetWriter, stage: &Staged, part: &str| -> Result<SplitPart> {
        let meta = ManifestMeta {
            name: format!("{}-{part}", m.name),
            recipe: m.recipe.clone(),
            recipe_text: m.recipe_text.clone(),
            seeds: m.seeds.clone(),
            assets: m.assets.clone(),
            extra: serde_json::json!({ "split": { "by": by, "train_share": train_share, "seed": seed, "part": part } }),
        };
        let mut out = w.finish(meta)?;
        out.parents = vec![parent.clone()];
        out.write(stage.tmp())?;
        Ok(SplitPart {
            out: stage.out().to_path_buf(),
            episodes: out.counts.episodes,
            transitions: out.counts.transitions,
        })
    };
    let (a, b) = (finish(wa, &sa, "train")?, finish(wb, &sb, "heldout")?);
    sa.commit()?;
    sb.commit()?;
    Ok(SplitSummary { train_share, seed, a, b })
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::synthetic::{synthetic_episode, synthetic_spec};

    fn build(dir: &Path, n: u64) {
        let spec = synthetic_spec(4, 2, false);
        let w = DatasetWriter::create(dir, spec.clone(), WriteMode::New).unwrap();
        for id in 0..n {
            w.write_episode(&synthetic_episode(&spec, id, 5 + id as usize % 3)).unwrap();
        }
        w.finish(ManifestMeta { name: "src".into(), ..Default::default() }).unwrap();
    }

    #[test]
    fn splits_by_episode_deterministically_with_parents() {
        let tmp = tempfile::tempdir().unwrap();
        let src = tmp.path().join("src");
        build(&src, 20);
        let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
        let s = split(&src, 0.9, By::Episodes, 7, &a, &b, WriteMode::New).unwrap();
        assert_eq!((s.a.episodes, s.b.episodes), (18, 2));
        let da = Dataset::open(&a).unwrap();
        let db = Dataset::open(&b).unwrap();
        let mut ids: Vec<u64> =
            da.manifest.episodes.iter().chain(&db.manifest.episodes).map(|e| e.episode_id).collect();
        ids.sort();
        assert_eq!(ids, (0..20).collect::<Vec<_>>());
        assert_eq!(da.manifest.parents[0].name, "src");
        assert_eq!(da.manifest.parents[0].manifest_sha256.len(), 64);
        assert!(crate::dataset::inspect(&a).unwrap().is_ok());
        let held: Vec<u64> = db.manifest.episodes.iter().map(|e| e.episode_id).collect();
        // Same seed, same split; existing outputs need force.
        let err = split(&src, 0.9, By::Episodes, 7, &a, &b, WriteMode::New).unwrap_err();
        assert!(matches!(err, Error::OutputExists { .. }), "{err}");
        split(&src, 0.9, By::Episodes, 7, &a, &b, WriteMode::Force).unwrap();
        let again: Vec<u64> = Dataset::open(&b).unwrap().manifest.episodes.iter().map(|e| e.episode_id).collect();
        assert_eq!(held, again);
        assert_ne!(choose(&(0..20).collect::<Vec<_>>(), 0.5, 1), choose(&(0..20).collect::<Vec<_>>(), 0.5, 2));
        assert!(
            split(&src, 1.5, By::Episodes, 7, &a, &b, WriteMode::Force)
                .unwrap_err()
                .to_string()
                .contains("between 0 and 1")
        );
    }
}

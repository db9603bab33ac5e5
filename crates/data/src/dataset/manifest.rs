//! `manifest.json`: what a dataset is (spec, counts, stats) and where it came from (recipe, seeds,
//! assets, tool version, parents). Written last and atomically, so a dataset with a manifest is complete.
use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::schema::SCHEMA_VERSION;
use super::stats::Stats;
use crate::error::{Error, IoContext, Result};
use crate::record::DatasetSpec;

pub const MANIFEST_FILE: &str = "manifest.json";
/// The folder of a dataset's Parquet parts, beside the manifest.
pub const DATA_DIR: &str = "data";

/// What the caller of `DatasetWriter::finish` knows and the data does not.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ManifestMeta {
    pub name: String,
    /// The recipe as parsed (JSON) and as the user wrote it.
    pub recipe: serde_json::Value,
    pub recipe_text: String,
    pub seeds: serde_json::Value,
    /// Asset file name -> sha256 (hex).
    pub assets: BTreeMap<String, String>,
    pub extra: serde_json::Value,
}

/// Totals over the whole dataset.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Counts {
    pub episodes: u64,
    pub transitions: u64,
    /// Episodes ending in a true termination / in a time limit.
    pub terminals: u64,
    pub timeouts: u64,
    /// Rows with `perturbed` set.
    pub perturbed: u64,
    /// Bytes of all part files.
    pub bytes: u64,
}

/// One episode and the part file (relative to the dataset directory) that holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeEntry {
    pub episode_id: u64,
    pub part: String,
    pub rows: u64,
    pub terminal: bool,
    pub timeout: bool,
}

/// A dataset this one was derived from (merge, split, convert).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Parent {
    pub name: String,
    /// Where the parent was read from, as given.
    pub path: String,
    /// sha256 of the parent's manifest.json, which pins its content.
    pub manifest_sha256: String,
    pub episodes: u64,
    pub transitions: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub schema_version: u32,
    pub name: String,
    /// UTC, ISO 8601 (`2025-01-31T12:00:00Z`).
    pub created: String,
    pub cassette_version: String,
    pub git_commit: String,
    pub spec: DatasetSpec,
    pub counts: Counts,
    pub stats: Stats,
    pub episodes: Vec<EpisodeEntry>,
    pub recipe: serde_json::Value,
    pub recipe_text: String,
    pub seeds: serde_json::Value,
    pub assets: BTreeMap<String, String>,
    pub parents: Vec<Parent>,
    pub extra: serde_json::Value,
}

impl Manifest {
    pub fn path(dir: &Path) -> PathBuf {
        dir.join(MANIFEST_FILE)
    }

    /// Reads `dir/manifest.json`. A manifest of another schema version is rejected before its
    /// fields are parsed, so the message says which version this build reads.
    pub fn read(dir: &Path) -> Result<Manifest> {
        let path = Self::path(dir);
        let text = fs::read_to_string(&path).at(&path)?;
        Self::parse(&text, &path)
    }

    /// Parses manifest text; `path` names the file in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Manifest> {
        let value: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| Error::invalid(path, "manifest", format!("is not valid JSON: {e}")))?;
        match value.get("schema_version").and_then(serde_json::Value::as_u64) {
            Some(v) if v == SCHEMA_VERSION as u64 => {}
            got => {
                let got = got.map_or_else(|| "missing".to_string(), |v| v.to_string());
                return Err(Error::invalid(
                    path,
                    "schema_version",
                    format!(
                        "is {got}, but this build of cassette ({}) reads schema_version {SCHEMA_VERSION}; \
                         use a cassette build that matches the dataset, or re-create the dataset",
                        crate::VERSION
                    ),
                ));
            }
        }
        let m: Manifest = serde_json::from_value(value).map_err(|e| Error::invalid(path, "manifest", e.to_string()))?;
        m.check(path)?;
        Ok(m)
    }

    /// What a manifest must hold for its readers to trust it: each episode once, and part files
    /// inside the dataset's own `data/` folder (a manifest naming `../..` or an absolute path
    /// would make readers take another dataset's files for this one's).
    fn check(&self, path: &Path) -> Result<()> {
        let mut seen = std::collections::BTreeSet::new();
        for (i, e) in self.episodes.iter().enumerate() {
            if !seen.insert(e.episode_id) {
                return Err(Error::invalid(
                    path,
                    format!("episodes[{i}]"),
                    format!("lists episode {} a second time; a dataset holds each episode once", e.episode_id),
                ));
            }
            let p = Path::new(&e.part);
            let inside = p.starts_with(DATA_DIR)
                && p.components().count() == 2
                && p.components().all(|c| matches!(c, std::path::Component::Normal(_)));
            if !inside {
                return Err(Error::invalid(
                    path,
                    format!("episodes[{i}].part"),
                    format!("{:?} is not a file in the dataset's data/ folder", e.part),
                ));
            }
        }
        if !(self.spec.control_hz > 0.0 && self.spec.control_hz.is_finite()) {
            return Err(Error::invalid(
                path,
                "spec.control_hz",
                format!("is {}; must be a positive rate", self.spec.control_hz),
            ));
        }
        Ok(())
    }

    /// Writes `dir/manifest.json` (pretty JSON) through a temp file and a rename.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let path = Self::path(dir);
        let mut text =
            serde_json::to_string_pretty(self).map_err(|e| Error::invalid(&path, "manifest", e.to_string()))?;
        text.push('\n');
        crate::output::write_file(&path, text.as_bytes())
    }
}

/// The current UTC time as `YYYY-MM-DDTHH:MM:SSZ`.
pub fn utc_now_iso() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs() as i64);
    utc_iso(secs)
}

/// Seconds since the Unix epoch to ISO 8601 UTC (proleptic Gregorian; days-to-civil conversion).
fn utc_iso(secs: i64) -> String {
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iso_dates() {
        assert_eq!(utc_iso(0), "1970-01-01T00:00:00Z");
        assert_eq!(utc_iso(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(utc_iso(1_735_689_599), "2024-12-31T23:59:59Z");
    }

    #[test]
    fn unknown_schema_version_is_rejected_naming_file_and_version() {
        let dir = tempfile::tempdir().unwrap();
        fs::write(dir.path().join(MANIFEST_FILE), r#"{"schema_version": 7, "name": "x"}"#).unwrap();
        let msg = Manifest::read(dir.path()).unwrap_err().to_string();
        assert!(msg.contains("manifest.json"), "{msg}");
        assert!(msg.contains("is 7") && msg.contains("reads schema_version 1"), "{msg}");
        fs::write(dir.path().join(MANIFEST_FILE), r#"{"name": "x"}"#).unwrap();
        let msg = Manifest::read(dir.path()).unwrap_err().to_string();
        assert!(msg.contains("is missing"), "{msg}");
    }
}

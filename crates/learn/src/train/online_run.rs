//! The folder a `cassette train --online` run writes, as its readers see it (a recipe's `policy`
//! and `replay` behaviours): the checkpoint list of `online.json` and the replay buffer inside
//! `resume.safetensors`. `train::online_files` writes them.
use std::path::Path;

use safetensors::SafeTensors;
use serde::{Deserialize, Serialize};

use cassette_data::error::{Error, IoContext, Result};

pub const REPORT_FILE: &str = "online.json";
pub const RESUME_FILE: &str = "resume.safetensors";
pub const CHECKPOINTS_DIR: &str = "checkpoints";
pub const POLICY_FILE: &str = "policy.safetensors";
/// `__metadata__.format` of the resume file.
pub const RESUME_FORMAT: &str = "cassette-online-run-v1";
/// The replay buffer's tensors in the resume file: obs, act (in [-1, 1]), next_obs, reward, not_done.
pub const BUFFER_COLUMNS: [&str; 5] =
    ["buffer.obs", "buffer.act", "buffer.next_obs", "buffer.reward", "buffer.not_done"];

/// One saved actor of the run.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CheckpointEntry {
    pub step: u64,
    pub mean_return: f64,
    pub normalised: Option<f64>,
    /// Transitions in the replay buffer when it was saved (those its predecessors collected).
    pub buffer_len: usize,
    /// Relative to the run folder.
    pub file: String,
}

/// The checkpoints `online.json` lists, in order.
pub fn checkpoints(dir: &Path) -> Result<Vec<CheckpointEntry>> {
    #[derive(Deserialize)]
    struct Listed {
        checkpoints: Vec<CheckpointEntry>,
    }
    let path = dir.join(REPORT_FILE);
    let text = std::fs::read_to_string(&path).at(&path)?;
    let listed: Listed =
        serde_json::from_str(&text).map_err(|e| Error::invalid(&path, "checkpoints", e.to_string()))?;
    Ok(listed.checkpoints)
}

/// Refuses a run that has not finished (still training, or stopped): its last checkpoint is not
/// its final policy, and D4RL's medium is picked against the final evaluation.
pub fn require_finished(dir: &Path) -> Result<()> {
    let (path, report) = report_value(dir, "finished")?;
    if report["finished"].as_bool() == Some(true) {
        return Ok(());
    }
    let (done, planned) = (report["summary"]["steps"].as_u64(), report["config"]["steps"].as_u64());
    let at = match (done, planned) {
        (Some(d), Some(p)) => format!("at step {d} of {p}"),
        _ => "before its end".to_string(),
    };
    Err(Error::invalid(
        &path,
        "finished",
        format!(
            "is not true: the run is {at}, still training or stopped; resume it to its end before its checkpoints are picked"
        ),
    ))
}

/// The run's exploration noise (`config.expl_noise` of `online.json`; σ in the actions' [-1, 1]
/// units, which are Gym-MuJoCo's own).
pub fn exploration_noise(dir: &Path) -> Result<f64> {
    let (path, report) = report_value(dir, "config")?;
    report["config"]["expl_noise"]
        .as_f64()
        .ok_or_else(|| Error::invalid(&path, "config.expl_noise", "is missing or not a number"))
}

/// `online.json` as JSON, with its path; a file that does not parse is an error naming `field`,
/// the part its reader wanted.
fn report_value(dir: &Path, field: &str) -> Result<(std::path::PathBuf, serde_json::Value)> {
    let path = dir.join(REPORT_FILE);
    let text = std::fs::read_to_string(&path).at(&path)?;
    let report = serde_json::from_str(&text).map_err(|e| Error::invalid(&path, field, e.to_string()))?;
    Ok((path, report))
}

/// The resume file's metadata value `key` (checked to be a resume file first).
pub fn metadata(path: &Path, st_bytes: &[u8], key: &str) -> Result<String> {
    let (_, meta) =
        SafeTensors::read_metadata(st_bytes).map_err(|e| Error::invalid(path, "safetensors", e.to_string()))?;
    let info = meta.metadata().clone().unwrap_or_default();
    let get = |k: &str| info.get(k).cloned().ok_or_else(|| Error::missing(path, format!("__metadata__.{k}"), ""));
    let format = get("format")?;
    if format != RESUME_FORMAT {
        return Err(Error::invalid(
            path,
            "__metadata__.format",
            format!("is {format:?}, not {RESUME_FORMAT:?} (not a saved online run)"),
        ));
    }
    get(key)
}

/// A 1-D f32 tensor of a safetensors file.
pub fn floats(path: &Path, st: &SafeTensors, name: &str) -> Result<Vec<f32>> {
    let t = st.tensor(name).map_err(|e| Error::invalid(path, name, e.to_string()))?;
    Ok(t.data().chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect())
}

/// The replay buffer's columns (`BUFFER_COLUMNS`) of a resume file read as `st`.
pub fn buffer_columns(path: &Path, st: &SafeTensors) -> Result<[Vec<f32>; 5]> {
    let col = |i: usize| floats(path, st, BUFFER_COLUMNS[i]);
    Ok([col(0)?, col(1)?, col(2)?, col(3)?, col(4)?])
}

/// The environment id and the replay buffer's columns saved in a resume file.
pub fn replay_buffer(path: &Path) -> Result<(String, [Vec<f32>; 5])> {
    let bytes = std::fs::read(path).at(path)?;
    let env = metadata(path, &bytes, "env")?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| Error::invalid(path, "safetensors", e.to_string()))?;
    Ok((env, buffer_columns(path, &st)?))
}

//! Compiled models, kept: compiling agility_cassie's XML (mesh inertia and convex hulls of its 13
//! meshes) takes about 0.4 s, which every process and every simulator paid, twice per `collect`
//! unit. The compiled model in MuJoCo's own binary format (MJB, an exact copy of mjModel) is kept
//! in memory for the process and on disk for the next one, under the sha256 of every file of the
//! model's folder and the MuJoCo version, so a changed file or library never meets an old copy.
//!
//! The disk copy lives in `$CASSETTE_CACHE/models` (default `~/.cache/cassette/models`;
//! `CASSETTE_CACHE=off` keeps it in memory only). A cache that cannot be written, or a copy that
//! does not load, only costs the compile.
use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use mujoco_rs::prelude::*;
use sha2::{Digest, Sha256};

use cassette_data::error::{Error, IoContext, Result};

type Memory = Mutex<Option<HashMap<String, Vec<u8>>>>;
static IN_MEMORY: Memory = Mutex::new(None);

/// The model of `xml` (a file whose folder holds everything it includes), compiled once per
/// content.
pub fn load(xml: &Path) -> Result<MjModel> {
    load_with(xml, &IN_MEMORY, disk_dir())
}

fn load_with(xml: &Path, memory: &Memory, disk: Option<PathBuf>) -> Result<MjModel> {
    let folder = xml.parent().unwrap_or(Path::new("."));
    let key = content_key(xml, folder)?;
    if let Some(bytes) = memory.lock().expect("model cache lock").as_ref().and_then(|m| m.get(&key).cloned()) {
        return from_mjb(xml, &bytes);
    }
    let on_disk = disk.map(|d| d.join(format!("{key}.mjb")));
    let cached =
        on_disk.as_ref().and_then(|p| fs::read(p).ok()).and_then(|b| MjModel::from_buffer(&b).ok().map(|m| (m, b)));
    let (model, bytes) = match cached {
        Some(hit) => hit,
        None => {
            let model = MjModel::from_xml(xml).map_err(|e| Error::invalid(xml, "model", e.to_string()))?;
            let mut bytes = vec![0u8; model.size()];
            model.save_to_buffer(&mut bytes).map_err(|e| Error::invalid(xml, "model", e.to_string()))?;
            if let Some(p) = &on_disk {
                // Best effort: a read-only home only means the next process compiles too.
                let _ = p
                    .parent()
                    .map(fs::create_dir_all)
                    .transpose()
                    .ok()
                    .and_then(|_| cassette_data::output::write_file(p, &bytes).ok());
            }
            (model, bytes)
        }
    };
    memory.lock().expect("model cache lock").get_or_insert_with(HashMap::new).insert(key, bytes);
    Ok(model)
}

fn from_mjb(xml: &Path, bytes: &[u8]) -> Result<MjModel> {
    MjModel::from_buffer(bytes).map_err(|e| Error::invalid(xml, "compiled model", e.to_string()))
}

/// sha256 over the MuJoCo version, the XML's name and every file under its folder (path and bytes).
fn content_key(xml: &Path, folder: &Path) -> Result<String> {
    let mut files = Vec::new();
    collect_files(folder, &mut files)?;
    files.sort();
    let mut h = Sha256::new();
    h.update(unsafe { mujoco_rs::mujoco_c::mj_version() }.to_le_bytes());
    h.update(xml.file_name().map(|n| n.as_encoded_bytes()).unwrap_or_default());
    for f in files {
        h.update(f.strip_prefix(folder).unwrap_or(&f).as_os_str().as_encoded_bytes());
        h.update([0]);
        h.update(fs::read(&f).at(&f)?);
    }
    Ok(format!("{:x}", h.finalize()))
}

fn collect_files(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    for entry in fs::read_dir(dir).at(dir)? {
        let path = entry.at(dir)?.path();
        if path.is_dir() {
            collect_files(&path, out)?;
        } else {
            out.push(path);
        }
    }
    Ok(())
}

fn disk_dir() -> Option<PathBuf> {
    match std::env::var_os("CASSETTE_CACHE") {
        Some(v) if v == "off" => None,
        Some(v) if !v.is_empty() => Some(PathBuf::from(v).join("models")),
        _ => std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/cassette/models")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The kept copy is the same model: the same state after the same steps, bit for bit.
    #[test]
    fn a_kept_model_simulates_exactly_as_the_compiled_one() {
        let scene = crate::assets::test_dir().join(crate::assets::MODEL_DIR).join("scene.xml");
        let fresh = MjModel::from_xml(&scene).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let disk = || Some(dir.path().join("models"));
        let memory = Memory::new(None);
        let first = load_with(&scene, &memory, disk()).unwrap();
        assert_eq!(fs::read_dir(dir.path().join("models")).unwrap().count(), 1, "written to disk");
        let from_disk = load_with(&scene, &Memory::new(None), disk()).unwrap();
        let from_memory = load_with(&scene, &memory, None).unwrap();
        let run = |m: MjModel| {
            let mut d = MjData::new(Box::new(m));
            for k in 0..2000 {
                d.ctrl_mut().iter_mut().enumerate().for_each(|(i, c)| *c = ((k + i) as f64 * 0.01).sin() * 5.0);
                d.step();
            }
            d.qpos().iter().chain(d.qvel()).map(|x| x.to_bits()).collect::<Vec<_>>()
        };
        let want = run(fresh);
        for m in [first, from_disk, from_memory] {
            assert_eq!(run(m), want);
        }
    }
}

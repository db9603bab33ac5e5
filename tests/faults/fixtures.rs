//! Bad inputs, built by cassette's own writers (datasets, MCAP logs) or by the HDF5 library the
//! importers read, each a valid file with one thing broken.
use std::path::{Path, PathBuf};

use cassette::dataset::synthetic::{synthetic_episode, synthetic_spec};
use cassette::dataset::{DatasetWriter, ManifestMeta, WriteMode};
use cassette::mcap::writer::{Compression, LogWriterOptions};

use super::run::ROOT;

/// A dataset of `episodes` synthetic episodes (obs 6, act 2) written by cassette.
pub fn dataset(dir: &Path, episodes: u64) -> PathBuf {
    let spec = synthetic_spec(6, 2, false);
    let w = DatasetWriter::create(dir, spec.clone(), WriteMode::New).unwrap();
    for id in 0..episodes {
        w.write_episode(&synthetic_episode(&spec, id, 20 + id as usize)).unwrap();
    }
    w.finish(ManifestMeta { name: "faults".into(), ..Default::default() }).unwrap();
    dir.to_path_buf()
}

/// Edits a dataset's manifest as JSON.
pub fn edit_manifest(dir: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let p = dir.join("manifest.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

/// One key of a D4RL file: its values (f32) and shape; `Group` makes it a group instead.
pub enum Key {
    Array(Vec<usize>),
    Scalar,
    Group,
    /// A chunked dataset declared this big, with nothing written (HDF5 reads zeros).
    Declared(Vec<usize>),
}

/// A D4RL file of `rows` transitions (obs 3, act 2, an episode end every 10 rows) with the keys
/// in `over` replaced.
pub fn d4rl(path: &Path, rows: usize, over: &[(&str, Key)]) -> PathBuf {
    let f = hdf5::File::create(path).unwrap();
    let base = [
        ("observations", Key::Array(vec![rows, 3])),
        ("actions", Key::Array(vec![rows, 2])),
        ("rewards", Key::Array(vec![rows])),
        ("terminals", Key::Array(vec![rows])),
        ("timeouts", Key::Array(vec![rows])),
    ];
    for (name, key) in &base {
        let key = over.iter().find(|(n, _)| n == name).map(|(_, k)| k).unwrap_or(key);
        put(&f, name, key);
    }
    for (name, key) in over {
        if !base.iter().any(|(n, _)| n == name) {
            put(&f, name, key);
        }
    }
    path.to_path_buf()
}

fn put(g: &hdf5::Group, name: &str, key: &Key) {
    match key {
        Key::Group => drop(g.create_group(name).unwrap()),
        Key::Scalar => g.new_dataset::<f32>().create(name).unwrap().write_scalar(&1.0f32).unwrap(),
        Key::Declared(shape) => {
            let chunk: Vec<usize> = shape.iter().map(|&d| d.clamp(1, 1024)).collect();
            drop(g.new_dataset::<f32>().chunk(chunk).shape(shape.clone()).create(name).unwrap());
        }
        Key::Array(shape) => {
            let n: usize = shape.iter().product();
            // Flags: an episode end every 10 rows, as timeouts; never set on terminals.
            let vals: Vec<f32> = match name {
                "timeouts" => (0..n).map(|i| if i % 10 == 9 { 1.0 } else { 0.0 }).collect(),
                "terminals" => vec![0.0; n],
                _ => (0..n).map(|i| (i as f32 * 0.1).sin()).collect(),
            };
            g.new_dataset::<f32>().shape(shape.clone()).create(name).unwrap().write_raw(&vals).unwrap();
        }
    }
}

/// A Minari HDF5 dataset folder with `episodes` episodes of 5 steps, `over` applied to episode_0.
pub fn minari(dir: &Path, episodes: usize, over: &[(&str, Key)]) -> PathBuf {
    let data = dir.join("data");
    std::fs::create_dir_all(&data).unwrap();
    let f = hdf5::File::create(data.join("main_data.hdf5")).unwrap();
    for e in 0..episodes {
        let g = f.create_group(&format!("episode_{e}")).unwrap();
        let t = 5;
        let base = [
            ("observations", Key::Array(vec![t + 1, 3])),
            ("actions", Key::Array(vec![t, 2])),
            ("rewards", Key::Array(vec![t])),
            ("terminations", Key::Array(vec![t])),
            ("truncations", Key::Array(vec![t])),
        ];
        for (name, key) in &base {
            let key = if e == 0 { over.iter().find(|(n, _)| n == name).map(|(_, k)| k).unwrap_or(key) } else { key };
            put(&g, name, key);
        }
    }
    std::fs::write(data.join("metadata.json"), r#"{"data_format": "hdf5"}"#).unwrap();
    dir.to_path_buf()
}

/// `collectors/speed-only.toml` with each `from` replaced by its `to` (each must apply once).
pub fn recipe(dir: &Path, name: &str, edits: &[(&str, &str)]) -> PathBuf {
    edited("collectors/speed-only.toml", dir, name, edits)
}

/// `converters/cassie-ros2.toml` with edits, as `recipe`.
pub fn converter(dir: &Path, name: &str, edits: &[(&str, &str)]) -> PathBuf {
    edited("converters/cassie-ros2.toml", dir, name, edits)
}

fn edited(shipped: &str, dir: &Path, name: &str, edits: &[(&str, &str)]) -> PathBuf {
    let mut text = std::fs::read_to_string(format!("{ROOT}/{shipped}")).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "{shipped} has no {from:?}");
        text = text.replacen(from, to, 1);
    }
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// A valid MCAP log written by cassette (one topic, small uncompressed chunks, a summary).
pub fn mcap(path: &Path) -> PathBuf {
    mcap_with(path, Compression::None)
}

pub fn mcap_with(path: &Path, compression: Compression) -> PathBuf {
    let mut w = LogWriterOptions::new().compression(compression).chunk_size(1024).create(path).unwrap();
    let mut cdr = vec![0u8, 1, 0, 0];
    cdr.extend([0u8; 96]);
    for i in 0..200u64 {
        w.write("/imu", "sensor_msgs/msg/Imu", 1_000_000 * i, &cdr).unwrap();
    }
    w.finish().unwrap();
    path.to_path_buf()
}

/// Byte offset of the first chunk record of an MCAP file (after the magic, record by record).
pub fn first_chunk(bytes: &[u8]) -> usize {
    let mut i = 8;
    while bytes[i] != 0x06 {
        i += 9 + u64::from_le_bytes(bytes[i + 1..i + 9].try_into().unwrap()) as usize;
    }
    i
}

//! The D4RL and Minari importers on HDF5 files generated from the fuzz input: any key present or
//! absent, as a dataset or a group, of rank 0 to 3, small dims, any of five element types,
//! contiguous or chunked and deflated, with or without cassette's metadata. Opening and reading
//! every episode (D4RL) or importing into a dataset (Minari) must return errors, never panic.
//! D4RL files are built and read in memory (HDF5's core driver, no backing file); Minari folders
//! are one reused scratch folder, on tmpfs when the machine has /dev/shm.
#![no_main]
use std::path::{Path, PathBuf};

use cassette_data::dataset::{DatasetSpec, Dim};
use cassette_data::interop::{self, Format, ImportOptions, d4rl::D4rlReader};
use hdf5::types::VarLenUnicode;
use libfuzzer_sys::fuzz_target;

/// Fuzz bytes read in order; zeros once they run out.
struct Gen<'a>(&'a [u8]);

impl Gen<'_> {
    fn byte(&mut self) -> u8 {
        let Some((&b, rest)) = self.0.split_first() else { return 0 };
        self.0 = rest;
        b
    }
    fn bit(&mut self) -> bool {
        self.byte() & 1 == 1
    }
    fn f32(&mut self) -> f32 {
        f32::from_le_bytes([self.byte(), self.byte(), self.byte(), self.byte()])
    }
}

/// Writes `name` into `g`: most often a dataset, sometimes a group, in a generated shape and type.
fn put(fz: &mut Gen, g: &hdf5::Group, name: &str, usual: &[usize]) -> hdf5::Result<()> {
    let how = fz.byte();
    if how % 16 == 15 {
        return g.create_group(name).map(drop);
    }
    // Half the time the usual shape (so deeper code runs), else a generated one.
    let dims: Vec<usize> =
        if how & 0x10 == 0 { usual.to_vec() } else { (0..fz.byte() % 4).map(|_| usize::from(fz.byte() % 6)).collect() };
    let n: usize = dims.iter().product();
    let chunked = how & 0x20 != 0 && !dims.is_empty();
    macro_rules! write {
        ($t:ty, $v:expr) => {{
            let vals: Vec<$t> = (0..n).map(|_| $v).collect();
            let b = g.new_dataset::<$t>();
            let ds = if dims.is_empty() {
                b.create(name)?
            } else if chunked {
                let chunk: Vec<usize> = dims.iter().map(|&d| d.max(1)).collect();
                b.chunk(chunk).deflate(1).shape(dims.clone()).create(name)?
            } else {
                b.shape(dims.clone()).create(name)?
            };
            if dims.is_empty() {
                ds.write_scalar(&vals.first().copied().unwrap_or_default())
            } else {
                ds.write_raw(&vals)
            }
        }};
    }
    match (how >> 6) % 4 {
        0 => write!(f32, fz.f32()),
        1 => write!(f64, f64::from(fz.f32())),
        2 => write!(u8, fz.byte()),
        _ => write!(bool, fz.bit()),
    }
}

fn put_str(g: &hdf5::Group, name: &str, value: &str) -> hdf5::Result<()> {
    let v: VarLenUnicode = value.parse().unwrap_or_default();
    g.new_dataset::<VarLenUnicode>().create(name)?.write_scalar(&v)
}

/// A cassette spec for `od` observations and `ad` actions, or text that is not one.
fn spec_json(fz: &mut Gen, od: usize, ad: usize) -> String {
    match fz.byte() % 4 {
        0 => "{not json".into(),
        1 => "{}".into(),
        k => {
            let spec = DatasetSpec {
                observation_layout: "fuzz".into(),
                observations: (0..od + usize::from(k == 3)).map(|i| Dim::new(format!("o{i}"), "")).collect(),
                actions: (0..ad).map(|i| Dim::new(format!("a{i}"), "")).collect(),
                reward_terms: vec!["r".into(); usize::from(fz.byte() % 3)],
                qpos_dim: fz.bit().then_some(usize::from(fz.byte() % 4)),
                qvel_dim: None,
                control_hz: f64::from(fz.f32()),
                sim_hz: None,
                infos: Vec::new(),
            };
            serde_json::to_string(&spec).unwrap_or_default()
        }
    }
}

fn infos(fz: &mut Gen, g: &hdf5::Group, rows: usize) -> hdf5::Result<()> {
    if !fz.bit() {
        return Ok(());
    }
    let i = g.create_group("infos")?;
    for (key, width) in
        [("episode_id", 0), ("time", 0), ("command_speed", 0), ("perturbed", 0), ("source", 0), ("qpos", 3)]
    {
        if fz.bit() {
            put(fz, &i, key, &if width == 0 { vec![rows] } else { vec![rows, width] })?;
        }
    }
    if fz.bit() {
        let t = i.create_group("reward_terms")?;
        put(fz, &t, "r", &[rows])?;
    }
    Ok(())
}

fn metadata(fz: &mut Gen, g: &hdf5::Group, od: usize, ad: usize) -> hdf5::Result<()> {
    if !fz.bit() {
        return Ok(());
    }
    let m = g.create_group("metadata")?;
    put_str(&m, "cassette_schema_version", ["1", "2", " 1 ", "x"][usize::from(fz.byte() % 4)])?;
    if fz.bit() {
        put_str(&m, "cassette_spec", &spec_json(fz, od, ad))?;
    }
    if fz.bit() {
        m.new_dataset::<f64>().create("control_hz")?.write_scalar(&f64::from(fz.f32()))?;
    }
    Ok(())
}

/// A D4RL file in memory only: HDF5's core driver without a backing store.
fn d4rl(fz: &mut Gen, name: &Path) -> hdf5::Result<hdf5::File> {
    let f = hdf5::File::with_options().with_fapl(|p| p.core_filebacked(false)).create(name)?;
    fill_d4rl(fz, &f)?;
    Ok(f)
}

fn fill_d4rl(fz: &mut Gen, f: &hdf5::File) -> hdf5::Result<()> {
    let (rows, od, ad) = (usize::from(fz.byte() % 8), usize::from(fz.byte() % 4) + 1, usize::from(fz.byte() % 3) + 1);
    for (key, usual) in [
        ("observations", vec![rows, od]),
        ("actions", vec![rows, ad]),
        ("rewards", vec![rows]),
        ("terminals", vec![rows]),
        ("timeouts", vec![rows]),
        ("next_observations", vec![rows, od]),
    ] {
        if fz.byte() % 8 != 0 {
            put(fz, f, key, &usual)?;
        }
    }
    infos(fz, f, rows)?;
    metadata(fz, f, od, ad)
}

fn minari(fz: &mut Gen, dir: &Path) -> hdf5::Result<()> {
    let data = dir.join("data");
    std::fs::create_dir_all(&data).expect("scratch dir");
    let f = hdf5::File::create(data.join("main_data.hdf5"))?;
    let (od, ad) = (usize::from(fz.byte() % 4) + 1, usize::from(fz.byte() % 3) + 1);
    for e in 0..usize::from(fz.byte() % 3) + 1 {
        let name = if fz.byte() % 16 == 0 { format!("episode_x{e}") } else { format!("episode_{e}") };
        let g = f.create_group(&name)?;
        let t = usize::from(fz.byte() % 6);
        for (key, usual) in [
            ("observations", vec![t + 1, od]),
            ("actions", vec![t, ad]),
            ("rewards", vec![t]),
            ("terminations", vec![t]),
            ("truncations", vec![t]),
        ] {
            if fz.byte() % 8 != 0 {
                put(fz, &g, key, &usual)?;
            }
        }
        infos(fz, &g, t)?;
    }
    let meta = match fz.byte() % 5 {
        0 => None,
        1 => Some("[1, 2".to_string()),
        2 => Some(format!(r#"{{"data_format": "hdf5", "observation_space": "{{\"shape\": [{}]}}"}}"#, fz.byte() % 5)),
        3 => Some(
            serde_json::json!({ "cassette_schema_version": 1, "cassette_spec": spec_json(fz, od, ad) }).to_string(),
        ),
        _ => Some(r#"{"data_format": "zarr"}"#.to_string()),
    };
    if let Some(m) = meta {
        std::fs::write(data.join("metadata.json"), m).expect("scratch file");
    }
    Ok(())
}

fn scratch(name: &str) -> PathBuf {
    let shm = Path::new("/dev/shm");
    let dir = if shm.is_dir() { shm.to_path_buf() } else { std::env::temp_dir() };
    dir.join(format!("cassette-fuzz-{}-{name}", std::process::id()))
}

fuzz_target!(|data: &[u8]| {
    let mut fz = Gen(data);
    let opts = ImportOptions { max_episode_steps: usize::from(fz.byte() % 4) + 1, ..ImportOptions::new() };
    if fz.bit() {
        let name = scratch("d4rl.hdf5");
        if let Ok(file) = d4rl(&mut fz, &name) {
            if let Ok(r) = D4rlReader::from_file(file, &name, &opts) {
                for ep in r.episodes() {
                    let _ = ep;
                }
            }
        }
    } else {
        let (dir, out) = (scratch("minari"), scratch("minari-out"));
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::remove_dir_all(&out);
        if minari(&mut fz, &dir).is_ok() {
            let _ = interop::import(&dir, Format::Minari, &out, &opts);
        }
    }
});

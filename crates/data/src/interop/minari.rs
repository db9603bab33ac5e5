//! Minari 0.5 datasets (the maintained successor of D4RL's format): export to the HDF5 storage;
//! import from HDF5, or from the Arrow / Parquet storage (`minari_columnar`).
//!
//! `out` is the dataset folder, the one that holds `data/`: put it at
//! `$MINARI_DATASETS_PATH/<namespace>/<name>-vN` and `minari.load_dataset("<namespace>/<name>-vN")` finds it.
//! `data/main_data.hdf5` has one group `episode_{i}` per episode (i = 0.. in order; cassette's id is the
//! group attribute `cassette_episode_id` and `infos/episode_id`) with observations (T+1, obs) f32 — the
//! T observations then the last next observation — actions (T, act) f32, rewards (T,) f64,
//! terminations and truncations (T,) bool, and infos/*. `data/metadata.json` holds the Box spaces as
//! JSON strings, totals, reference scores, and cassette's spec.
use std::fs;
use std::path::{Path, PathBuf};

use hdf5::File;
use serde_json::{Value, json};

use super::hdf5_io;
use super::infos;
use super::minari_columnar::RawEpisode;
use super::{EpisodeEnds, ExportOptions, ExportSummary, Format, ImportOptions, ImportSummary, META_SPEC, META_VERSION};
use crate::dataset::{Dataset, DatasetWriter, SCHEMA_VERSION, WriteMode};
use crate::error::{Error, IoContext, Result};
use crate::output::write_file;
use crate::output::{Kind, Staged};
use crate::record::DatasetSpec;

pub const MINARI_VERSION: &str = "0.5.3";
const MAIN_FILE: &str = "main_data.hdf5";
const METADATA_FILE: &str = "metadata.json";

/// A Box space as Minari serialises it. Infinite bounds are written as JSON's `Infinity`, which
/// Python's json reads (serde_json cannot represent it, so the string is built by hand).
fn box_space(low: &[f64], high: &[f64]) -> String {
    let num = |x: f64| {
        if x == f64::INFINITY {
            "Infinity".to_string()
        } else if x == f64::NEG_INFINITY {
            "-Infinity".to_string()
        } else {
            format!("{:?}", x as f32 as f64)
        }
    };
    let list = |v: &[f64]| v.iter().map(|&x| num(x)).collect::<Vec<_>>().join(", ");
    format!(
        r#"{{"type": "Box", "dtype": "float32", "shape": [{}], "low": [{}], "high": [{}]}}"#,
        low.len(),
        list(low),
        list(high)
    )
}

/// Default dataset id: `cassette/<name>-v0`, with characters Minari's id pattern rejects replaced.
fn default_id(name: &str) -> String {
    let clean: String = name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '_' { c } else { '_' }).collect();
    format!("cassette/{}-v0", if clean.is_empty() { "dataset".into() } else { clean })
}

pub fn export(dataset_dir: &Path, out: &Path, opts: &ExportOptions) -> Result<ExportSummary> {
    let ds = Dataset::open(dataset_dir)?;
    let spec = &ds.manifest.spec;
    let stage = Staged::begin(out, opts.force, Kind::MinariExport)?;
    let data = stage.tmp().join("data");
    fs::create_dir_all(&data).at(&data)?;
    let main = data.join(MAIN_FILE);
    let (mut episodes, mut steps) = (0u64, 0u64);
    let (mut ret_min, mut ret_max) = (f64::INFINITY, f64::NEG_INFINITY);
    {
        let file = File::create(&main).map_err(|e| Error::hdf5(&main, e))?;
        let h5e = |e| Error::hdf5(&main, e);
        let (od, z) = (spec.obs_dim(), opts.gzip_level);
        for ep in ds.episodes() {
            let ep = ep?;
            let t = ep.len();
            let g = file.create_group(&format!("episode_{episodes}")).map_err(h5e)?;
            let mut obs = ep.observations.clone();
            obs.extend_from_slice(&ep.next_observations[(t - 1) * od..]);
            hdf5_io::write_array(&g, "observations", &obs, Some(od), z, &main)?;
            hdf5_io::write_array(&g, "actions", &ep.actions, Some(spec.act_dim()), z, &main)?;
            let rewards: Vec<f64> = ep.rewards.iter().map(|&r| f64::from(r)).collect();
            hdf5_io::write_array(&g, "rewards", &rewards, None, z, &main)?;
            hdf5_io::write_array(&g, "terminations", &ep.terminals, None, z, &main)?;
            hdf5_io::write_array(&g, "truncations", &ep.timeouts, None, z, &main)?;
            let infos_g = g.create_group("infos").map_err(h5e)?;
            infos::write_episode_infos(&infos_g, spec, &ep, z, &main)?;
            let attr =
                |name: &str, v: i64| g.new_attr::<i64>().create(name).and_then(|a| a.write_scalar(&v)).map_err(h5e);
            attr("id", episodes as i64)?;
            attr("total_steps", t as i64)?;
            attr("cassette_episode_id", ep.episode_id as i64)?;
            let r = super::episode_return(&ep);
            (ret_min, ret_max) = (ret_min.min(r), ret_max.max(r));
            episodes += 1;
            steps += t as u64;
        }
        file.flush().map_err(h5e)?;
    }
    let id = opts.dataset_id.clone().unwrap_or_else(|| default_id(&ds.manifest.name));
    let stats = &ds.manifest.stats;
    let od = spec.obs_dim();
    let metadata = json!({
        "dataset_id": id,
        "minari_version": MINARI_VERSION,
        "data_format": "hdf5",
        "observation_space": box_space(&vec![f64::NEG_INFINITY; od], &vec![f64::INFINITY; od]),
        "action_space": box_space(&stats.actions.min, &stats.actions.max),
        "total_episodes": episodes,
        "total_steps": steps,
        "dataset_size": (super::disk_bytes(&main) as f64 / 1e6 * 100.0).round() / 100.0,
        "ref_min_score": opts.ref_min_score.unwrap_or(if ret_min.is_finite() { ret_min } else { 0.0 }),
        "ref_max_score": opts.ref_max_score.unwrap_or(if ret_max.is_finite() { ret_max } else { 0.0 }),
        "author": ["cassette"],
        "algorithm_name": ds.manifest.name,
        "code_permalink": "",
        "requirements": [],
        META_VERSION: SCHEMA_VERSION,
        META_SPEC: serde_json::to_string(spec).map_err(|e| Error::invalid(&data, META_SPEC, e.to_string()))?,
    });
    let text = serde_json::to_string_pretty(&metadata).map_err(|e| Error::json(data.join(METADATA_FILE), e))?;
    write_file(&data.join(METADATA_FILE), text.as_bytes())?;
    let out = stage.commit()?;
    Ok(ExportSummary { format: Format::Minari, bytes: super::disk_bytes(&out), out, episodes, transitions: steps })
}

/// `path` may be the dataset folder, its `data/` folder, or `main_data.hdf5`.
fn locate(path: &Path) -> (PathBuf, PathBuf) {
    let data = if path.is_file() {
        path.parent().map(Path::to_path_buf).unwrap_or_default()
    } else if path.join("data").is_dir() {
        path.join("data")
    } else {
        path.to_path_buf()
    };
    let main = if path.is_file() { path.to_path_buf() } else { data.join(MAIN_FILE) };
    (data.join(METADATA_FILE), main)
}

/// The `shape` of a serialised space (which may contain Infinity, so it is not parsed as JSON).
fn space_dim(space: &str) -> Option<usize> {
    let after = space.split("\"shape\"").nth(1)?;
    let inner = after.split('[').nth(1)?.split(']').next()?;
    let dims: Vec<usize> =
        inner.split(',').filter(|s| !s.trim().is_empty()).map(|s| s.trim().parse().ok()).collect::<Option<_>>()?;
    dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d))
}

/// `data/metadata.json`, checked: absent is allowed (Null), but a file that is there must be a
/// JSON object whose known keys have the types Minari writes; anything else is refused, never
/// read as "no metadata".
fn read_metadata(path: &Path) -> Result<Value> {
    let bytes = match fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Value::Null),
        Err(e) => return Err(Error::io(path, e)),
    };
    let text = std::str::from_utf8(&bytes).map_err(|e| {
        Error::invalid(path, "metadata.json", format!("is not UTF-8 text ({e}); Minari writes it as JSON"))
    })?;
    let meta: Value = serde_json::from_str(text).map_err(|e| Error::invalid(path, "metadata.json", e.to_string()))?;
    let Some(obj) = meta.as_object() else {
        return Err(Error::invalid(
            path,
            "metadata.json",
            format!("is a JSON {}, not an object of Minari's keys", json_kind(&meta)),
        ));
    };
    let wrong = |key: &str, want: &str, v: &Value| Error::wrong_type(path, key, json_kind(v), want);
    for (key, v) in obj.iter().filter(|(_, v)| !v.is_null()) {
        match key.as_str() {
            "data_format" | "observation_space" | "action_space" | "dataset_id" | META_SPEC if !v.is_string() => {
                return Err(wrong(key, "a string", v));
            }
            "env_spec" if !(v.is_string() || v.is_object()) => return Err(wrong(key, "a string or an object", v)),
            META_VERSION if !(v.is_string() || v.is_u64()) => return Err(wrong(key, "a string or a whole number", v)),
            "total_episodes" | "total_steps" if !v.is_u64() => return Err(wrong(key, "a whole number, 0 or more", v)),
            "observation_space" | "action_space" => {
                let space = v.as_str().unwrap_or_default();
                if space.contains("\"shape\"") && space_dim(space).is_none() {
                    return Err(Error::invalid(path, key, "has a shape that is not a list of sizes"));
                }
            }
            _ => {}
        }
    }
    Ok(meta)
}

fn json_kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "boolean",
        Value::Number(_) => "number",
        Value::String(_) => "string",
        Value::Array(_) => "array",
        Value::Object(_) => "object",
    }
}

pub fn import(path: &Path, out: &Path, opts: &ImportOptions) -> Result<ImportSummary> {
    let force = super::import_force(opts.mode, out)?;
    let (meta_path, main) = locate(path);
    let meta = read_metadata(&meta_path)?;
    let version = meta.get(META_VERSION).map(|v| v.as_str().map(str::to_string).unwrap_or_else(|| v.to_string()));
    let stored =
        super::stored_spec(version, meta.get(META_SPEC).and_then(Value::as_str).map(str::to_string), &meta_path)?;
    match meta.get("data_format").and_then(Value::as_str) {
        None | Some("hdf5") => import_hdf5(path, &main, &meta_path, &meta, stored, out, opts, force),
        Some(fmt @ ("arrow" | "parquet")) => {
            let data = meta_path.parent().map(Path::to_path_buf).unwrap_or_default();
            let episodes = super::minari_columnar::open(&data, fmt)?;
            let first = episodes.first_dims()?;
            let from_file = stored.is_some();
            let (spec, note) = resolve_spec(path, &meta_path, &meta, stored, first, (None, None), opts)?;
            write_episodes(path, out, opts, force, (&spec, note), from_file, episodes)
        }
        Some(fmt) => Err(Error::invalid(
            &meta_path,
            "data_format",
            format!("is {fmt:?}; cassette imports Minari's hdf5, arrow and parquet storage"),
        )),
    }
}

#[allow(clippy::too_many_arguments)]
fn import_hdf5(
    path: &Path,
    main: &Path,
    meta_path: &Path,
    meta: &Value,
    stored: Option<DatasetSpec>,
    out: &Path,
    opts: &ImportOptions,
    force: bool,
) -> Result<ImportSummary> {
    if !main.exists() {
        return Err(Error::missing(
            main,
            MAIN_FILE,
            "a Minari dataset folder holds data/main_data.hdf5 and data/metadata.json",
        ));
    }
    let file = File::open(main).map_err(|e| Error::hdf5(main, e))?;
    let mut groups: Vec<(u64, String)> = file
        .member_names()
        .map_err(|e| Error::hdf5(main, e))?
        .into_iter()
        .filter_map(|n| n.strip_prefix("episode_").and_then(|i| i.parse().ok()).map(|i| (i, n.clone())))
        .collect();
    groups.sort();
    if groups.is_empty() {
        return Err(Error::missing(main, "episode_0", "the file has no episode_{i} groups"));
    }
    let required = "a Minari episode needs observations, actions, rewards, terminations and truncations";
    let first = file.group(&groups[0].1).map_err(|e| Error::hdf5(main, e))?;
    let (_, od) =
        hdf5_io::rows_width(&hdf5_io::require(&first, "observations", main, required)?, "observations", main)?;
    let (_, ad) = hdf5_io::rows_width(&hdf5_io::require(&first, "actions", main, required)?, "actions", main)?;
    let first_infos = first.group("infos").ok();
    let from_file = stored.is_some();
    let (spec, note) =
        resolve_spec(path, meta_path, meta, stored, (od, ad), infos::q_dims(first_infos.as_ref()), opts)?;
    let read = |(i, name): &(u64, String)| -> Result<RawEpisode> {
        let g = file.group(name).map_err(|e| Error::hdf5(main, e))?;
        let key = |k: &str| format!("{name}/{k}");
        let get = |k: &str| hdf5_io::require(&g, k, main, required).map_err(|_| Error::missing(main, key(k), required));
        let (o_ds, a_ds, r_ds, te_ds, tr_ds) =
            (get("observations")?, get("actions")?, get("rewards")?, get("terminations")?, get("truncations")?);
        let t = hdf5_io::rows_1d(&r_ds, &key("rewards"), main)?;
        let (no, w_o) = hdf5_io::rows_width(&o_ds, &key("observations"), main)?;
        if no != t + 1 || w_o != od || t == 0 {
            return Err(Error::invalid(
                main,
                key("observations"),
                format!("has {no} rows of {w_o}; expected T+1 = {} rows of {od} (T = rewards rows, at least 1)", t + 1),
            ));
        }
        for (k, d) in [("terminations", &te_ds), ("truncations", &tr_ds)] {
            let rows = hdf5_io::rows_1d(d, &key(k), main)?;
            if rows != t {
                return Err(Error::count(main, key(k), rows, "rows", ("rewards", t)));
            }
        }
        let (na, w_a) = hdf5_io::rows_width(&a_ds, &key("actions"), main)?;
        if na != t || w_a != ad {
            return Err(Error::invalid(
                main,
                key("actions"),
                format!("has {na} rows of {w_a}; expected {t} rows of {ad}"),
            ));
        }
        let widest = [od, ad, spec.qpos_dim.unwrap_or(0), spec.qvel_dim.unwrap_or(0)].into_iter().max().unwrap_or(0);
        hdf5_io::check_episode_size(t + 1, widest, &key("observations"), main)?;
        let actions = hdf5_io::expect_len(
            hdf5_io::read_rows::<f32>(&a_ds, 0, t, &key("actions"), main)?,
            t,
            ad,
            &key("actions"),
            main,
        )?;
        let infos_g = g.group("infos").ok();
        Ok(RawEpisode {
            index: *i,
            observations: hdf5_io::expect_len(
                hdf5_io::read_rows::<f32>(&o_ds, 0, t + 1, &key("observations"), main)?,
                t + 1,
                od,
                &key("observations"),
                main,
            )?,
            actions,
            rewards: hdf5_io::expect_len(
                hdf5_io::read_rows::<f32>(&r_ds, 0, t, &key("rewards"), main)?,
                t,
                1,
                &key("rewards"),
                main,
            )?,
            terminations: hdf5_io::read_flags(&te_ds, 0, t, &key("terminations"), main)?,
            truncations: hdf5_io::read_flags(&tr_ds, 0, t, &key("truncations"), main)?,
            extras: infos::InfoSet::open(infos_g.as_ref(), &key("infos"), &spec).read(0, t, &spec, main)?,
        })
    };
    write_episodes(path, out, opts, force, (&spec, note), from_file, groups.iter().map(read))
}

/// The imported dataset's spec: cassette's own (from metadata.json) when present and consistent,
/// else generic names for the stored widths, tagged with its environment (`tag_env`) and the
/// note saying so. The Box spaces must agree with the data.
fn resolve_spec(
    path: &Path,
    meta_path: &Path,
    meta: &Value,
    stored: Option<DatasetSpec>,
    (od, ad): (usize, usize),
    q_dims: (Option<usize>, Option<usize>),
    opts: &ImportOptions,
) -> Result<(DatasetSpec, Option<String>)> {
    for (key, want) in [("observation_space", od), ("action_space", ad)] {
        if let Some(d) = meta.get(key).and_then(Value::as_str).and_then(space_dim)
            && d != want
        {
            return Err(Error::invalid(meta_path, key, format!("has {d} values, but the first episode stores {want}")));
        }
    }
    let mut spec = match stored {
        Some(s) if (s.obs_dim(), s.act_dim()) == (od, ad) => s,
        Some(s) => {
            return Err(Error::invalid(
                meta_path,
                META_SPEC,
                format!(
                    "names {} observations and {} actions, the first episode has {od} and {ad}",
                    s.obs_dim(),
                    s.act_dim()
                ),
            ));
        }
        None => super::foreign_spec(path, od, ad, q_dims, opts.control_hz),
    };
    let note = super::tag_env(&mut spec, gym_id(meta).as_deref(), opts, path)?;
    Ok((spec, note))
}

/// The gymnasium id in a Minari `env_spec` (a JSON string, or an object, holding `id`).
fn gym_id(meta: &Value) -> Option<String> {
    let spec = meta.get("env_spec")?;
    let parsed = match spec {
        Value::String(text) => serde_json::from_str::<Value>(text).ok()?,
        other => other.clone(),
    };
    parsed.get("id").and_then(Value::as_str).map(str::to_string)
}

/// Writes the episodes (one per Minari episode group or folder) into a new dataset at `out`
/// (staged, then renamed).
#[allow(clippy::too_many_arguments)]
fn write_episodes(
    path: &Path,
    out: &Path,
    opts: &ImportOptions,
    force: bool,
    (spec, env_note): (&DatasetSpec, Option<String>),
    spec_from_file: bool,
    episodes: impl Iterator<Item = Result<RawEpisode>>,
) -> Result<ImportSummary> {
    let mut notes: Vec<String> = env_note.into_iter().collect();
    if !spec_from_file {
        notes.push(format!(
            "no cassette metadata: dims named obs_0.., act_0..; control_hz {}; commands 0",
            spec.control_hz
        ));
    }
    let od = spec.obs_dim();
    let stage = Staged::begin(out, force, Kind::Dataset)?;
    let w = DatasetWriter::create(stage.tmp(), spec.clone(), WriteMode::New)?;
    let (mut n, mut transitions, mut both, mut unflagged) = (0u64, 0u64, 0u64, 0u64);
    for raw in episodes {
        let raw = raw?;
        let t = raw.rewards.len();
        both += raw.terminations.iter().zip(&raw.truncations).filter(|(a, b)| **a && **b).count() as u64;
        let terminal = raw.terminations.iter().any(|&x| x);
        unflagged += u64::from(!terminal && !raw.truncations.last().copied().unwrap_or(false));
        let mut all = raw.observations;
        let next = all[od..].to_vec();
        all.truncate(t * od);
        let ep =
            infos::assemble(spec, raw.index, opts.source, all, next, raw.actions, raw.rewards, terminal, raw.extras);
        (n, transitions) = (n + 1, transitions + t as u64);
        w.write_episode(&ep)?;
    }
    if unflagged > 0 {
        notes.push(format!("{unflagged} episodes ended with neither flag; their last row is marked as a timeout"));
    }
    w.finish(super::d4rl::import_meta(path, Format::Minari, opts, &notes))?;
    let out = stage.commit()?;
    Ok(ImportSummary {
        format: Format::Minari,
        file: path.to_path_buf(),
        out,
        episodes: n,
        transitions,
        spec_from_file,
        episode_ends: EpisodeEnds::Groups,
        both_flags_rows: both,
        notes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spaces_and_ids() {
        let s = box_space(&[f64::NEG_INFINITY, -1.0], &[f64::INFINITY, 0.5]);
        assert!(s.contains(r#""low": [-Infinity, -1.0]"#) && s.contains(r#""shape": [2]"#), "{s}");
        assert_eq!(space_dim(&s), Some(2));
        assert_eq!(default_id("speed only"), "cassette/speed_only-v0");
    }
}

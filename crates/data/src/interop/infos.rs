//! Cassette's columns that D4RL and Minari have no slot for, kept under `infos/`: episode_id, time,
//! command_speed, command_turn_rate, perturbed, source (0 unknown, 1 sim, 2 hardware), qpos, qvel and
//! reward_terms/<term>. Other readers ignore them (d4rl loads them as extra `infos/*` keys); cassette's
//! import reads them back so a round trip loses nothing.
use std::path::{Path, PathBuf};

use hdf5::Group;

use super::hdf5_deflate::ChunkPool;
use super::hdf5_io::{Appender, Column, expect_len, write_array};
use crate::error::{Error, Result};
use crate::record::{DatasetSpec, Episode, Source};

pub(crate) enum Values<'a> {
    F32(&'a [f32]),
    F64(&'a [f64]),
    Bool(&'a [bool]),
    U64(Vec<u64>),
    U8(Vec<u8>),
}

pub(crate) struct InfoCol<'a> {
    pub name: String,
    pub width: Option<usize>,
    pub values: Values<'a>,
}

fn source_code(s: Option<Source>) -> u8 {
    match s {
        None => 0,
        Some(Source::Sim) => 1,
        Some(Source::Hardware) => 2,
    }
}

/// The info columns of one episode, in a fixed order.
pub(crate) fn columns<'a>(spec: &DatasetSpec, ep: &'a Episode) -> Vec<InfoCol<'a>> {
    let n = ep.len();
    let col = |name: &str, width, values| InfoCol { name: name.to_string(), width, values };
    let mut cols = vec![
        col("episode_id", None, Values::U64(vec![ep.episode_id; n])),
        col("time", None, Values::F64(&ep.time)),
        col("command_speed", None, Values::F32(&ep.command_speed)),
        col("command_turn_rate", None, Values::F32(&ep.command_turn_rate)),
        col("perturbed", None, Values::Bool(&ep.perturbed)),
        col("source", None, Values::U8(vec![source_code(ep.source); n])),
    ];
    if let (Some(q), Some(d)) = (&ep.qpos, spec.qpos_dim) {
        cols.push(col("qpos", Some(d), Values::F64(q)));
    }
    if let (Some(q), Some(d)) = (&ep.qvel, spec.qvel_dim) {
        cols.push(col("qvel", Some(d), Values::F64(q)));
    }
    for (name, c) in spec.reward_terms.iter().zip(&ep.reward_terms) {
        cols.push(col(&format!("reward_terms/{name}"), None, Values::F32(c)));
    }
    // The spec's own infos under their names (D4RL's Maze2D files call the goal infos/goal too).
    for (info, c) in spec.infos.iter().zip(&ep.infos) {
        cols.push(col(&info.name, Some(info.width()), Values::F64(c)));
    }
    cols
}

/// The group holding `name` (creating `reward_terms/` on the way) and the leaf name.
fn parent_of<'n>(root: &Group, name: &'n str, path: &Path) -> Result<(Group, &'n str)> {
    match name.split_once('/') {
        None => Ok((root.clone(), name)),
        Some((g, leaf)) => {
            let sub = if root.link_exists(g) { root.group(g) } else { root.create_group(g) };
            Ok((sub.map_err(|e| Error::hdf5(path, e))?, leaf))
        }
    }
}

enum AnyAppender {
    F32(Appender<f32>),
    F64(Appender<f64>),
    Bool(Appender<bool>),
    U64(Appender<u64>),
    U8(Appender<u8>),
}

/// D4RL's growing `infos/*` datasets, one appender per column, for the file at `path`.
pub(crate) struct InfoAppenders {
    columns: Vec<AnyAppender>,
    path: PathBuf,
}

impl InfoAppenders {
    /// Datasets of `total` rows, deflated at `gzip` by `pool`.
    pub fn new(
        infos: &Group,
        spec: &DatasetSpec,
        first: &Episode,
        total: usize,
        gzip: Option<u8>,
        pool: &ChunkPool,
        path: &Path,
    ) -> Result<Self> {
        let mut out = Vec::new();
        for c in columns(spec, first) {
            let (g, leaf) = parent_of(infos, &c.name, path)?;
            let (n, z, w) = (total, gzip, c.width);
            out.push(match c.values {
                Values::F32(_) => AnyAppender::F32(Appender::new(&g, leaf, w, n, z, pool, path)?),
                Values::F64(_) => AnyAppender::F64(Appender::new(&g, leaf, w, n, z, pool, path)?),
                Values::Bool(_) => AnyAppender::Bool(Appender::new(&g, leaf, w, n, z, pool, path)?),
                Values::U64(_) => AnyAppender::U64(Appender::new(&g, leaf, w, n, z, pool, path)?),
                Values::U8(_) => AnyAppender::U8(Appender::new(&g, leaf, w, n, z, pool, path)?),
            });
        }
        Ok(InfoAppenders { columns: out, path: path.to_path_buf() })
    }

    pub fn push(&mut self, spec: &DatasetSpec, ep: &Episode) -> Result<()> {
        for (a, c) in self.columns.iter_mut().zip(columns(spec, ep)) {
            match (a, &c.values) {
                (AnyAppender::F32(a), Values::F32(v)) => a.push(v)?,
                (AnyAppender::F64(a), Values::F64(v)) => a.push(v)?,
                (AnyAppender::Bool(a), Values::Bool(v)) => a.push(v)?,
                (AnyAppender::U64(a), Values::U64(v)) => a.push(v)?,
                (AnyAppender::U8(a), Values::U8(v)) => a.push(v)?,
                _ => {
                    // Columns line up by position, so an episode with another set of optional
                    // columns (qpos/qvel) than the first shifts every later one.
                    return Err(Error::invalid(
                        &self.path,
                        format!("infos/{}", c.name),
                        format!(
                            "episode {}: column type differs from the first episode's; every episode must carry the same columns (qpos/qvel)",
                            ep.episode_id
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    pub fn finish(self) -> Result<()> {
        for a in self.columns {
            match a {
                AnyAppender::F32(a) => a.finish()?,
                AnyAppender::F64(a) => a.finish()?,
                AnyAppender::Bool(a) => a.finish()?,
                AnyAppender::U64(a) => a.finish()?,
                AnyAppender::U8(a) => a.finish()?,
            };
        }
        Ok(())
    }
}

/// Minari's per-episode `infos/*`, written whole.
pub(crate) fn write_episode_infos(
    infos: &Group,
    spec: &DatasetSpec,
    ep: &Episode,
    gzip: u8,
    path: &Path,
) -> Result<()> {
    for c in columns(spec, ep) {
        let (g, leaf) = parent_of(infos, &c.name, path)?;
        match &c.values {
            Values::F32(v) => write_array(&g, leaf, v, c.width, gzip, path)?,
            Values::F64(v) => write_array(&g, leaf, v, c.width, gzip, path)?,
            Values::Bool(v) => write_array(&g, leaf, v, c.width, gzip, path)?,
            Values::U64(v) => write_array(&g, leaf, v, c.width, gzip, path)?,
            Values::U8(v) => write_array(&g, leaf, v, c.width, gzip, path)?,
        }
    }
    Ok(())
}

/// What the infos of rows `start..end` give back; `None` where the file has no such key.
#[derive(Debug, Default)]
pub(crate) struct Extras {
    pub episode_id: Option<u64>,
    pub source: Option<Source>,
    pub time: Option<Vec<f64>>,
    pub command_speed: Option<Vec<f32>>,
    pub command_turn_rate: Option<Vec<f32>>,
    pub perturbed: Option<Vec<bool>>,
    pub qpos: Option<Vec<f64>>,
    pub qvel: Option<Vec<f64>>,
    pub reward_terms: Option<Vec<Vec<f32>>>,
    /// The spec's infos columns, in its order (each required: the spec comes from the file).
    pub infos: Vec<Vec<f64>>,
}

/// The info datasets of one group, opened once: HDF5 keeps its chunk cache per open dataset, so
/// reading episode after episode through the same handles decompresses each chunk once.
pub(crate) struct InfoSet {
    prefix: String,
    episode_id: Option<Column<u64>>,
    source: Option<Column<u8>>,
    time: Option<Column<f64>>,
    command_speed: Option<Column<f32>>,
    command_turn_rate: Option<Column<f32>>,
    perturbed: Option<Column<bool>>,
    qpos: Option<Column<f64>>,
    qvel: Option<Column<f64>>,
    /// Only when the file has a column for every term of the spec.
    reward_terms: Option<Vec<Column<f32>>>,
    /// One per `spec.infos` entry; `None` where the file lacks it (an error when read).
    infos: Vec<Option<Column<f64>>>,
}

impl InfoSet {
    /// `prefix` names the group in messages ("infos" or "episode_3/infos").
    pub fn open(infos: Option<&Group>, prefix: &str, spec: &DatasetSpec) -> InfoSet {
        let ds = |k: &str| infos.filter(|g| g.link_exists(k)).and_then(|g| g.dataset(k).ok());
        let reward_terms =
            infos.filter(|g| g.link_exists("reward_terms")).and_then(|g| g.group("reward_terms").ok()).and_then(|t| {
                spec.reward_terms.iter().map(|n| t.dataset(n).ok().map(Column::new)).collect::<Option<Vec<_>>>()
            });
        InfoSet {
            prefix: prefix.to_string(),
            episode_id: ds("episode_id").map(Column::new),
            source: ds("source").map(Column::new),
            time: ds("time").map(Column::new),
            command_speed: ds("command_speed").map(Column::new),
            command_turn_rate: ds("command_turn_rate").map(Column::new),
            perturbed: ds("perturbed").map(Column::new),
            qpos: spec.qpos_dim.and_then(|_| ds("qpos")).map(Column::new),
            qvel: spec.qvel_dim.and_then(|_| ds("qvel")).map(Column::new),
            reward_terms,
            infos: spec.infos.iter().map(|c| ds(&c.name).map(Column::new)).collect(),
        }
    }

    /// Reads rows `start..end` of every info column present.
    pub fn read(&self, start: usize, end: usize, spec: &DatasetSpec, path: &Path) -> Result<Extras> {
        let key = |k: &str| format!("{}/{k}", self.prefix);
        let rows = end.saturating_sub(start);
        // Every column must give exactly its rows: a shorter or wider info dataset is named.
        let f32s = |d: &Option<Column<f32>>, k: &str| {
            d.as_ref().map(|d| expect_len(d.rows(start, end, &key(k), path)?, rows, 1, &key(k), path)).transpose()
        };
        let f64s = |d: &Option<Column<f64>>, k: &str, w: usize| {
            d.as_ref().map(|d| expect_len(d.rows(start, end, &key(k), path)?, rows, w, &key(k), path)).transpose()
        };
        let first = |d: &Option<Column<u64>>, k: &str| -> Result<Option<u64>> {
            Ok(d.as_ref()
                .map(|d| d.rows(start, start + 1, &key(k), path))
                .transpose()?
                .and_then(|v| v.first().copied()))
        };
        let reward_terms = match &self.reward_terms {
            Some(cols) => Some(
                cols.iter()
                    .zip(&spec.reward_terms)
                    .map(|(d, n)| {
                        let k = key(&format!("reward_terms/{n}"));
                        expect_len(d.rows(start, end, &k, path)?, rows, 1, &k, path)
                    })
                    .collect::<Result<Vec<_>>>()?,
            ),
            None => None,
        };
        let infos = self
            .infos
            .iter()
            .zip(&spec.infos)
            .map(|(d, c)| {
                f64s(d, &c.name, c.width())?
                    .ok_or_else(|| Error::missing(path, key(&c.name), "the file's cassette spec names it"))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Extras {
            episode_id: first(&self.episode_id, "episode_id")?,
            source: match self
                .source
                .as_ref()
                .map(|d| d.rows(start, start + 1, &key("source"), path))
                .transpose()?
                .and_then(|v| v.first().copied())
            {
                Some(1) => Some(Source::Sim),
                Some(2) => Some(Source::Hardware),
                _ => None,
            },
            time: f64s(&self.time, "time", 1)?,
            command_speed: f32s(&self.command_speed, "command_speed")?,
            command_turn_rate: f32s(&self.command_turn_rate, "command_turn_rate")?,
            perturbed: self
                .perturbed
                .as_ref()
                .map(|d| expect_len(d.flags(start, end, &key("perturbed"), path)?, rows, 1, &key("perturbed"), path))
                .transpose()?,
            qpos: f64s(&self.qpos, "qpos", spec.qpos_dim.unwrap_or(0))?,
            qvel: f64s(&self.qvel, "qvel", spec.qvel_dim.unwrap_or(0))?,
            reward_terms,
            infos,
        })
    }
}

/// The `qpos`/`qvel` widths of an infos group, if present as 2-D datasets.
pub(crate) fn q_dims(infos: Option<&Group>) -> (Option<usize>, Option<usize>) {
    let width = |k: &str| {
        let g = infos?;
        let d = g.dataset(k).ok()?;
        match d.shape().as_slice() {
            [_, w] if (1..=super::hdf5_io::MAX_WIDTH).contains(w) => Some(*w),
            _ => None,
        }
    };
    (width("qpos"), width("qvel"))
}

/// Builds a cassette episode from what a file holds, filling absent columns the documented way:
/// time = step / control_hz, commands 0, perturbed false, reward_terms = [rewards].
#[allow(clippy::too_many_arguments)]
pub(crate) fn assemble(
    spec: &DatasetSpec,
    default_id: u64,
    default_source: Source,
    observations: Vec<f32>,
    next_observations: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    terminal: bool,
    x: Extras,
) -> Episode {
    let n = rewards.len();
    let last = |flag: bool| (0..n).map(|t| flag && t + 1 == n).collect::<Vec<bool>>();
    let terms = x.reward_terms.unwrap_or_else(|| vec![rewards.clone(); spec.reward_terms.len()]);
    Episode {
        episode_id: x.episode_id.unwrap_or(default_id),
        source: Some(x.source.unwrap_or(default_source)),
        time: x.time.unwrap_or_else(|| (0..n).map(|t| t as f64 / spec.control_hz).collect()),
        observations,
        actions,
        next_observations,
        rewards,
        reward_terms: terms,
        terminals: last(terminal),
        timeouts: last(!terminal),
        command_speed: x.command_speed.unwrap_or_else(|| vec![0.0; n]),
        command_turn_rate: x.command_turn_rate.unwrap_or_else(|| vec![0.0; n]),
        perturbed: x.perturbed.unwrap_or_else(|| vec![false; n]),
        qpos: spec.qpos_dim.and(x.qpos),
        qvel: spec.qvel_dim.and(x.qvel),
        infos: x.infos,
    }
}

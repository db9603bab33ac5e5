//! D4RL HDF5: one flat file of N transitions, read by CORL, d3rlpy and the TD3+BC reference code.
//!
//! Written: observations f32 (N,obs), actions f32 (N,act), next_observations f32 (N,obs), rewards f32 (N,),
//! terminals bool (N,) (true termination only), timeouts bool (N,) (time limit only; never both),
//! infos/qpos, infos/qvel f64 and cassette's other columns under infos/ (see `infos.rs`), metadata/*.
//! All datasets are chunked, resizable and gzip-compressed; episodes are appended one at a time and
//! buffered only up to one chunk per column, so memory does not grow with the dataset.
//!
//! Conventions readers apply (d4rl.qlearning_dataset): next_obs = observations[i+1], the last row is
//! dropped, rows with timeouts are skipped. Cassette writes each episode's true last next observation
//! in next_observations, so readers that use that key (v2 sets) lose nothing.
use std::path::{Path, PathBuf};

use hdf5::{File, Group};

use super::hdf5_deflate::ChunkPool;
use super::hdf5_io::{self, Appender, Column};
use super::infos::{self, InfoAppenders};
use super::{EpisodeEnds, ExportOptions, ExportSummary, Format, ImportOptions, ImportSummary, META_SPEC, META_VERSION};
use crate::dataset::{Dataset, ManifestMeta, SCHEMA_VERSION};
use crate::error::{Error, Result};
use crate::output::{Kind, Staged};
use crate::record::{DatasetSpec, Episode};

/// The keys a D4RL file must have.
pub const REQUIRED: [&str; 4] = ["observations", "actions", "rewards", "terminals"];
const REQUIRED_HINT: &str = "a D4RL file needs observations, actions, rewards and terminals \
    (timeouts, next_observations and infos/* are optional)";

/// Core columns, appended per episode.
struct Columns {
    obs: Appender<f32>,
    act: Appender<f32>,
    next: Appender<f32>,
    rew: Appender<f32>,
    term: Appender<bool>,
    tout: Appender<bool>,
}

/// Writes the dataset at `dataset_dir` to the D4RL file `out`.
pub fn export(dataset_dir: &Path, out: &Path, opts: &ExportOptions) -> Result<ExportSummary> {
    let ds = Dataset::open(dataset_dir)?;
    let spec = &ds.manifest.spec;
    let stage = Staged::begin(out, opts.force, Kind::Hdf5File)?;
    let tmp = stage.tmp().to_path_buf();
    let (mut episodes, mut transitions) = (0u64, 0u64);
    {
        let file = File::create(&tmp).map_err(|e| Error::hdf5(&tmp, e))?;
        let z = Some(opts.gzip_level);
        let root: &Group = &file;
        let (od, ad) = (spec.obs_dim(), spec.act_dim());
        // Datasets are sized from the manifest up front, so every chunk is written once, whole.
        let n = ds.manifest.counts.transitions as usize;
        let pool = ChunkPool::new(z, &tmp);
        let mut c = Columns {
            obs: Appender::new(root, "observations", Some(od), n, z, &pool, &tmp)?,
            act: Appender::new(root, "actions", Some(ad), n, z, &pool, &tmp)?,
            next: Appender::new(root, "next_observations", Some(od), n, z, &pool, &tmp)?,
            rew: Appender::new(root, "rewards", None, n, z, &pool, &tmp)?,
            term: Appender::new(root, "terminals", None, n, z, &pool, &tmp)?,
            tout: Appender::new(root, "timeouts", None, n, z, &pool, &tmp)?,
        };
        let infos_group = file.create_group("infos").map_err(|e| Error::hdf5(&tmp, e))?;
        let mut infos: Option<InfoAppenders> = None;
        super::for_each_episode(&ds, |ep| {
            check_flags(&ep, dataset_dir)?;
            c.obs.push(&ep.observations)?;
            c.act.push(&ep.actions)?;
            c.next.push(&ep.next_observations)?;
            c.rew.push(&ep.rewards)?;
            c.term.push(&ep.terminals)?;
            c.tout.push(&ep.timeouts)?;
            if infos.is_none() {
                infos = Some(InfoAppenders::new(&infos_group, spec, &ep, n, z, &pool, &tmp)?);
            }
            if let Some(i) = infos.as_mut() {
                i.push(spec, &ep)?;
            }
            episodes += 1;
            transitions += ep.len() as u64;
            Ok(())
        })?;
        for a in [c.obs, c.act, c.next, c.rew] {
            a.finish()?;
        }
        c.term.finish()?;
        c.tout.finish()?;
        if let Some(i) = infos {
            i.finish()?;
        }
        pool.finish()?;
        write_metadata(&file, &ds, &tmp)?;
        file.flush().map_err(|e| Error::hdf5(&tmp, e))?;
    }
    let out = stage.commit()?;
    Ok(ExportSummary { format: Format::D4rl, bytes: super::disk_bytes(&out), out, episodes, transitions })
}

/// D4RL's rule (never both flags on a row) holds for cassette data; say which episode breaks it.
fn check_flags(ep: &Episode, dir: &Path) -> Result<()> {
    match ep.terminals.iter().zip(&ep.timeouts).position(|(a, b)| *a && *b) {
        Some(t) => Err(Error::BadRow {
            path: dir.to_path_buf(),
            episode: ep.episode_id,
            row: t as u64,
            reason: "terminals and timeouts are both true; D4RL allows one; run `cassette inspect` and fix the dataset"
                .into(),
        }),
        None => Ok(()),
    }
}

fn write_metadata(file: &File, ds: &Dataset, path: &Path) -> Result<()> {
    let m = &ds.manifest;
    let g = file.create_group("metadata").map_err(|e| Error::hdf5(path, e))?;
    let spec_json = serde_json::to_string(&m.spec).map_err(|e| Error::invalid(path, META_SPEC, e.to_string()))?;
    hdf5_io::write_str(&g, META_VERSION, &SCHEMA_VERSION.to_string(), path)?;
    hdf5_io::write_str(&g, META_SPEC, &spec_json, path)?;
    hdf5_io::write_str(&g, "name", &m.name, path)?;
    hdf5_io::write_str(&g, "observation_layout", &m.spec.observation_layout, path)?;
    hdf5_io::write_str(&g, "cassette_version", crate::VERSION, path)?;
    hdf5_io::write_str(&g, "git_commit", &m.git_commit, path)?;
    hdf5_io::write_str(&g, "created", &m.created, path)?;
    hdf5_io::write_f64(&g, "control_hz", m.spec.control_hz, path)?;
    Ok(())
}

/// One episode's rows `start..end` and whether it ended in a termination.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Span {
    pub start: usize,
    pub end: usize,
    pub terminal: bool,
}

/// Splits rows into episodes at flags. `boundary(i)` says a row ends an episode for another reason
/// (a time limit inferred without `timeouts`). The last row always ends one.
pub fn spans(
    terminals: &[bool],
    timeouts: Option<&[bool]>,
    mut boundary: impl FnMut(usize, usize) -> bool,
) -> (Vec<Span>, u64) {
    let n = terminals.len();
    let (mut out, mut both, mut start) = (Vec::new(), 0u64, 0usize);
    for i in 0..n {
        let tout = timeouts.is_some_and(|t| t[i]);
        both += u64::from(terminals[i] && tout);
        if terminals[i] || tout || boundary(i, i - start + 1) || i + 1 == n {
            out.push(Span { start, end: i + 1, terminal: terminals[i] });
            start = i + 1;
        }
    }
    (out, both)
}

/// An opened D4RL file: the spec and the episode boundaries are known, episodes are read on demand
/// (`episodes()`), one at a time. Memory: the flag columns (one byte per row) and one episode.
pub struct D4rlReader {
    file: PathBuf,
    obs: Column<f32>,
    act: Column<f32>,
    rew: Column<f32>,
    next: Option<Column<f32>>,
    infos: infos::InfoSet,
    source: crate::dataset::Source,
    pub spec: DatasetSpec,
    pub spans: Vec<Span>,
    pub spec_from_file: bool,
    pub episode_ends: EpisodeEnds,
    pub both_flags_rows: u64,
    pub notes: Vec<String>,
}

impl D4rlReader {
    /// Opens any D4RL file (cassette's, D4RL's own, or one written by h5py with the required keys).
    pub fn open(file: &Path, opts: &ImportOptions) -> Result<D4rlReader> {
        Self::from_file(File::open(file).map_err(|e| Error::hdf5(file, e))?, file, opts)
    }

    /// [`open`](Self::open) on a file already open (an in-memory HDF5 image, for one); `file`
    /// names it in errors.
    pub fn from_file(h: File, file: &Path, opts: &ImportOptions) -> Result<D4rlReader> {
        let [obs, act, rew, term] = REQUIRED.map(|k| hdf5_io::require(&h, k, file, REQUIRED_HINT));
        let (obs, act, rew, term) = (obs?, act?, rew?, term?);
        let (n, od) = hdf5_io::rows_width(&obs, "observations", file)?;
        let (na, ad) = hdf5_io::rows_width(&act, "actions", file)?;
        let opt_ds = |k: &str| h.link_exists(k).then(|| h.dataset(k).ok()).flatten();
        let tout = opt_ds("timeouts");
        let next = opt_ds("next_observations");
        let tout_rows = tout.as_ref().map(|d| hdf5_io::rows_1d(d, "timeouts", file)).transpose()?;
        let one_per_row = [
            ("rewards", Some(hdf5_io::rows_1d(&rew, "rewards", file)?)),
            ("terminals", Some(hdf5_io::rows_1d(&term, "terminals", file)?)),
            ("timeouts", tout_rows),
        ];
        for (key, rows) in [("actions", Some(na))].into_iter().chain(one_per_row) {
            if let Some(rows) = rows.filter(|&r| r != n) {
                return Err(Error::count(file, key, rows, "rows", ("observations", n)));
            }
        }
        if let Some(d) = &next
            && d.shape() != obs.shape()
        {
            return Err(Error::invalid(
                file,
                "next_observations",
                format!("has shape {:?}, observations {:?}", d.shape(), obs.shape()),
            ));
        }
        let infos = h.link_exists("infos").then(|| h.group("infos").ok()).flatten();
        let meta = h.link_exists("metadata").then(|| h.group("metadata").ok()).flatten();
        let stored = meta
            .as_ref()
            .map(|g| (hdf5_io::read_str(g, META_VERSION), hdf5_io::read_str(g, META_SPEC)))
            .unwrap_or((None, None));
        let stored = super::stored_spec(stored.0, stored.1, file)?;
        let spec_from_file = stored.is_some();
        let control_hz = meta.as_ref().and_then(|g| hdf5_io::read_f64(g, "control_hz")).unwrap_or(opts.control_hz);
        let spec = match stored {
            Some(s) if s.obs_dim() == od && s.act_dim() == ad => s,
            Some(s) => {
                return Err(Error::invalid(
                    file,
                    META_SPEC,
                    format!(
                        "names {} observations and {} actions, the arrays have {od} and {ad}",
                        s.obs_dim(),
                        s.act_dim()
                    ),
                ));
            }
            None => super::foreign_spec(file, od, ad, infos::q_dims(infos.as_ref()), control_hz),
        };
        let mut spec = spec;
        let mut notes: Vec<String> = super::tag_env(&mut spec, None, opts, file)?.into_iter().collect();
        let terminals = hdf5_io::read_flags(&term, 0, n, "terminals", file)?;
        let timeouts = tout.as_ref().map(|d| hdf5_io::read_flags(d, 0, n, "timeouts", file)).transpose()?;
        let (spans, both, ends) = match (&timeouts, &next) {
            (Some(t), _) => {
                let (s, b) = spans(&terminals, Some(t), |_, _| false);
                (s, b, EpisodeEnds::Flags)
            }
            (None, Some(next)) => {
                notes.push("no timeouts: episodes also end where next_observations[i] != observations[i+1]".into());
                let cut = discontinuities(&obs, next, n, od, file)?;
                let (s, b) = spans(&terminals, None, |i, _| cut.binary_search(&i).is_ok());
                (s, b, EpisodeEnds::TerminalsAndNextObservations)
            }
            (None, None) => {
                let max = opts.max_episode_steps.max(1);
                notes.push(format!(
                    "no timeouts nor next_observations: episodes also end every {max} steps (D4RL's rule)"
                ));
                let (s, b) = spans(&terminals, None, |_, len| len == max);
                (s, b, EpisodeEnds::TerminalsAndMaxEpisodeSteps)
            }
        };
        if next.is_none() {
            notes.push(
                "no next_observations: taken from the next row; an episode's last row repeats its observation".into(),
            );
        }
        if !spec_from_file {
            notes.push(format!(
                "no cassette metadata: dims named obs_0.., act_0..; control_hz {control_hz}; commands 0"
            ));
        }
        Ok(D4rlReader {
            file: file.to_path_buf(),
            obs: Column::new(obs),
            act: Column::new(act),
            rew: Column::new(rew),
            next: next.map(Column::new),
            infos: infos::InfoSet::open(infos.as_ref(), "infos", &spec),
            source: opts.source,
            spec,
            spans,
            spec_from_file,
            episode_ends: ends,
            both_flags_rows: both,
            notes,
        })
    }

    /// Reads episode `i` (of `spans`).
    pub fn episode(&self, i: usize) -> Result<Episode> {
        let (s, f, od, ad) = (self.spans[i], &self.file, self.spec.obs_dim(), self.spec.act_dim());
        let rows = s.end - s.start;
        let widest =
            [od, ad, self.spec.qpos_dim.unwrap_or(0), self.spec.qvel_dim.unwrap_or(0)].into_iter().max().unwrap_or(0);
        hdf5_io::check_episode_size(rows, widest, "observations", f)?;
        let o = hdf5_io::expect_len(self.obs.rows(s.start, s.end, "observations", f)?, rows, od, "observations", f)?;
        let nx = match &self.next {
            Some(d) => {
                hdf5_io::expect_len(d.rows(s.start, s.end, "next_observations", f)?, rows, od, "next_observations", f)?
            }
            None => shifted(&o, od),
        };
        let a = hdf5_io::expect_len(self.act.rows(s.start, s.end, "actions", f)?, rows, ad, "actions", f)?;
        let r = hdf5_io::expect_len(self.rew.rows(s.start, s.end, "rewards", f)?, rows, 1, "rewards", f)?;
        let x = self.infos.read(s.start, s.end, &self.spec, f)?;
        Ok(infos::assemble(&self.spec, i as u64, self.source, o, nx, a, r, s.terminal, x))
    }

    /// Every episode in file order.
    pub fn episodes(&self) -> impl Iterator<Item = Result<Episode>> + '_ {
        (0..self.spans.len()).map(|i| self.episode(i))
    }
}

/// Imports a D4RL file into a new cassette dataset at `out` (written atomically).
pub fn import(file: &Path, out: &Path, opts: &ImportOptions) -> Result<ImportSummary> {
    let force = super::import_force(opts.mode, out)?;
    let r = D4rlReader::open(file, opts)?;
    let (episodes, transitions) =
        super::write_imported(out, force, &r.spec, r.episodes(), import_meta(file, Format::D4rl, opts, &r.notes))?;
    Ok(ImportSummary {
        format: Format::D4rl,
        file: file.to_path_buf(),
        out: out.to_path_buf(),
        episodes,
        transitions,
        spec_from_file: r.spec_from_file,
        episode_ends: r.episode_ends,
        both_flags_rows: r.both_flags_rows,
        notes: r.notes,
    })
}

/// `observations[t+1]` per row; the last row repeats its own observation.
pub(crate) fn shifted(obs: &[f32], od: usize) -> Vec<f32> {
    let mut v = obs[od.min(obs.len())..].to_vec();
    v.extend_from_slice(&obs[obs.len().saturating_sub(od)..]);
    v
}

/// Rows `i` where `next_observations[i] != observations[i+1]`, read in blocks of rows.
fn discontinuities(obs: &hdf5::Dataset, next: &hdf5::Dataset, n: usize, od: usize, file: &Path) -> Result<Vec<usize>> {
    let block = hdf5_io::chunk_rows(od * 4) * 8;
    let mut cut = Vec::new();
    let mut start = 0;
    while start + 1 < n {
        let end = (start + block).min(n - 1);
        let nx = hdf5_io::read_rows::<f32>(next, start, end, "next_observations", file)?;
        let o = hdf5_io::read_rows::<f32>(obs, start + 1, end + 1, "observations", file)?;
        for (k, (a, b)) in nx.chunks_exact(od).zip(o.chunks_exact(od)).enumerate() {
            if a.iter().zip(b).any(|(x, y)| x.to_bits() != y.to_bits()) {
                cut.push(start + k);
            }
        }
        start = end;
    }
    Ok(cut)
}

pub(crate) fn import_meta(file: &Path, format: Format, opts: &ImportOptions, notes: &[String]) -> ManifestMeta {
    let stem = file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "imported".into());
    let file_s = file.display().to_string();
    ManifestMeta {
        name: opts.name.clone().unwrap_or(stem),
        recipe: serde_json::json!({ "import": { "format": format.as_str(), "file": file_s } }),
        recipe_text: String::new(),
        seeds: serde_json::Value::Null,
        assets: Default::default(),
        extra: serde_json::json!({ "import": { "format": format.as_str(), "file": file_s, "notes": notes } }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_follow_flags_and_the_time_limit() {
        let t = [false, false, true, false, false, false, false];
        let o = [false, true, false, false, false, false, false];
        let (s, both) = spans(&t, Some(&o), |_, _| false);
        let ends: Vec<_> = s.iter().map(|s| (s.end, s.terminal)).collect();
        assert_eq!(ends, vec![(2, false), (3, true), (7, false)]);
        assert_eq!(both, 0);
        let (s, _) = spans(&t, None, |_, len| len == 2);
        let ends: Vec<_> = s.iter().map(|s| s.end).collect();
        assert_eq!(ends, vec![2, 3, 5, 7]);
    }

    #[test]
    fn shifted_repeats_the_last_row() {
        assert_eq!(shifted(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 2), vec![3.0, 4.0, 5.0, 6.0, 5.0, 6.0]);
    }
}

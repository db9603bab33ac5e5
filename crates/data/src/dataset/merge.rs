//! `merge`: build a mixture dataset (e.g. hardware + simulation) from several datasets with weights.
//!
//! What the weights mean: after normalising them to sum 1, weight `w_i` is the share of the output's
//! transitions (`By::Transitions`) or episodes (`By::Episodes`) drawn from input `i`. Nothing is
//! repeated: the output is the largest mixture the inputs can fill without replacement,
//! `T = min_i floor(N_i / w_i)` units (N_i = what input i holds), or `size` units if asked (at most T).
//! Input `i` then gives `round(w_i * T)` units, drawn by a seeded shuffle of its episodes, so one seed
//! always gives the same output. By transitions, whole episodes are taken in that order and the last
//! one is cut to hit the count exactly; its last kept row becomes a `timeout` (the episode did not
//! end there, so a learner must bootstrap through it, which is what a time-limit end means).
//!
//! Rows keep their `source`; episodes get new ids 0.. in input order. The manifest lists every input
//! under `parents` and, with its seeds and recipe, under `extra.merge.provenance`; stats and counts
//! are recomputed from the written parts. The output is staged and renamed only when complete.
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde::Serialize;
use sha2::{Digest, Sha256};

use super::manifest::{MANIFEST_FILE, Manifest, ManifestMeta, Parent};
use super::reader::{check_listed, read_part};
use super::writer::DatasetWriter;
use crate::error::{Arg, Error, IoContext, Result};
use crate::output::WriteMode;
use crate::output::{Kind, Staged};
use crate::record::{DatasetSpec, Dim, Episode, InfoColumn, QUALITY_INFOS};
use crate::rng::Rng;

/// What the weights are shares of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum By {
    Transitions,
    Episodes,
}

#[derive(Debug, Clone, PartialEq)]
pub struct MergeOptions {
    pub by: By,
    pub seed: u64,
    /// Output size in units of `by`; `None` = the largest mixture without repeats.
    pub size: Option<u64>,
    /// Manifest name; `None` = the output folder's name.
    pub name: Option<String>,
    pub force: bool,
}

impl Default for MergeOptions {
    fn default() -> Self {
        MergeOptions { by: By::Transitions, seed: 0, size: None, name: None, force: false }
    }
}

impl MergeOptions {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn by(mut self, by: By) -> Self {
        self.by = by;
        self
    }
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
    pub fn size(mut self, size: Option<u64>) -> Self {
        self.size = size;
        self
    }
    pub fn name(mut self, name: impl Into<String>) -> Self {
        self.name = Some(name.into());
        self
    }
    pub fn force(mut self, force: bool) -> Self {
        self.force = force;
        self
    }
}

/// What one input gave.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InputSummary {
    pub path: PathBuf,
    pub name: String,
    /// The normalised weight (the share asked for).
    pub weight: f64,
    /// Units (of `by`) the input holds.
    pub available: u64,
    pub episodes: u64,
    pub transitions: u64,
    /// Episodes cut short to hit a transition count (at most one per input).
    pub truncated_episodes: u64,
    /// The share of the output's units that came from this input.
    pub share: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MergeSummary {
    pub out: PathBuf,
    pub by: By,
    pub seed: u64,
    pub episodes: u64,
    pub transitions: u64,
    pub inputs: Vec<InputSummary>,
    /// How the schemas were reconciled (columns dropped because some input lacks them).
    pub notes: Vec<String>,
}

/// Units per input: `round(w_i * T)` with `T` the largest total no input runs out of (or `size`).
/// `weights` need not sum to 1; they must be finite, non-negative, and not all zero.
pub fn plan(available: &[u64], weights: &[f64], size: Option<u64>) -> Result<Vec<u64>> {
    let bad = |reason: String| Error::argument(None, Arg::Weights, reason);
    if available.len() != weights.len() {
        return Err(bad(format!(
            "has {} values for {} inputs; give one weight per input",
            weights.len(),
            available.len()
        )));
    }
    if let Some(w) = weights.iter().find(|w| !w.is_finite() || **w < 0.0) {
        return Err(bad(format!("{w} is not a finite non-negative number")));
    }
    let sum: f64 = weights.iter().sum();
    if sum <= 0.0 {
        return Err(bad("are all zero; give at least one positive weight".into()));
    }
    let w: Vec<f64> = weights.iter().map(|x| x / sum).collect();
    // The slack absorbs rounding in N/w (e.g. 0.3 * (1000 / 0.3) is 999.9999...).
    let max = (0..w.len())
        .filter(|&i| w[i] > 0.0)
        .map(|i| (available[i] as f64 / w[i] + 1e-6).floor() as u64)
        .min()
        .unwrap_or(0);
    let total = match size {
        Some(s) if s > max => {
            return Err(Error::argument(
                None,
                Arg::Size,
                format!(
                    "is {s}, but the largest mixture with these weights that repeats no data has {max}; ask for at most {max}"
                ),
            ));
        }
        Some(s) => s,
        None => max,
    };
    if total == 0 {
        return Err(bad("leave nothing to take: an input with a positive weight is empty".into()));
    }
    Ok((0..w.len()).map(|i| ((w[i] * total as f64).round() as u64).min(available[i])).collect())
}

/// The output spec: the first input's, with columns that not every input has dropped (qpos/qvel of
/// hardware data, sim_hz, infos other than the quality ones). The quality infos of any input
/// (`record::QUALITY_INFOS`: noise level, random action, command offset, degraded) are kept for all,
/// 0 for the episodes of an input that did not record them, so a mixture keeps each episode's
/// quality. Observations, actions, reward terms and control rate must agree; the error lists every
/// field that does not.
pub fn reconcile(inputs: &[(PathBuf, DatasetSpec)]) -> Result<(DatasetSpec, Vec<String>)> {
    let Some((first_path, first)) = inputs.first() else {
        return Err(Error::invalid("merge", "inputs", "none given; name at least two datasets"));
    };
    let mut out = first.clone();
    let mut notes = Vec::new();
    for (path, spec) in &inputs[1..] {
        let fields = hard_differences(first, spec);
        if !fields.is_empty() {
            return Err(Error::SpecMismatch { path: path.clone(), other: first_path.clone(), fields });
        }
        for (name, a, b) in [("qpos_dim", first.qpos_dim, spec.qpos_dim), ("qvel_dim", first.qvel_dim, spec.qvel_dim)] {
            if let (Some(x), Some(y)) = (a, b)
                && x != y
            {
                return Err(Error::SpecMismatch {
                    path: path.clone(),
                    other: first_path.clone(),
                    fields: vec![format!("{name}: {y} vs {x}")],
                });
            }
        }
        if out.qpos_dim.is_some() && (spec.qpos_dim.is_none() || spec.qvel_dim.is_none()) {
            notes.push(format!("qpos/qvel dropped: {} has no ground-truth state", path.display()));
            (out.qpos_dim, out.qvel_dim) = (None, None);
        }
        if out.sim_hz.is_some() && spec.sim_hz != out.sim_hz {
            notes.push(format!("sim_hz dropped: {} has another or no physics rate", path.display()));
            out.sim_hz = None;
        }
    }
    if out.qvel_dim.is_none() {
        out.qpos_dim = None;
    }
    out.infos = reconcile_infos(inputs, &mut notes)?;
    Ok((out, notes))
}

/// The infos of a mixture: every quality info any input has, then the other infos every input has.
fn reconcile_infos(inputs: &[(PathBuf, DatasetSpec)], notes: &mut Vec<String>) -> Result<Vec<InfoColumn>> {
    let (first_path, _) = &inputs[0];
    let mut out: Vec<InfoColumn> = Vec::new();
    for (path, spec) in inputs {
        for c in &spec.infos {
            match out.iter().find(|o| o.name == c.name) {
                Some(o) if o.dims != c.dims => {
                    let field = format!("infos.{}: {} vs {} values", c.name, c.width(), o.width());
                    return Err(Error::SpecMismatch {
                        path: path.clone(),
                        other: first_path.clone(),
                        fields: vec![field],
                    });
                }
                Some(_) => {}
                None => out.push(c.clone()),
            }
        }
    }
    out.retain(|c| {
        let missing: Vec<String> = inputs
            .iter()
            .filter(|(_, s)| !s.infos.iter().any(|i| i.name == c.name))
            .map(|(p, _)| p.display().to_string())
            .collect();
        if missing.is_empty() {
            return true;
        }
        let quality = QUALITY_INFOS.contains(&c.name.as_str());
        notes.push(if quality {
            format!(
                "infos.{}: 0 for the episodes of {} (they did not record it: none applied)",
                c.name,
                missing.join(", ")
            )
        } else {
            format!("infos.{} dropped: {} did not record it", c.name, missing.join(", "))
        });
        quality
    });
    Ok(out)
}

/// An episode's infos (recorded under `from`) in the order of `to`, 0 where `from` has none.
fn remap_infos(ep: &mut Episode, from: &DatasetSpec, to: &DatasetSpec) {
    if from.infos == to.infos {
        return;
    }
    let n = ep.len();
    let mut old = std::mem::take(&mut ep.infos);
    ep.infos = to
        .infos
        .iter()
        .map(|c| match from.infos.iter().position(|f| f.name == c.name) {
            Some(i) => std::mem::take(&mut old[i]),
            None => vec![0.0; n * c.width()],
        })
        .collect();
}

/// Every field that makes two specs unmergeable, each as "field: theirs vs ours".
fn hard_differences(ours: &DatasetSpec, theirs: &DatasetSpec) -> Vec<String> {
    let mut f = Vec::new();
    if ours.observation_layout != theirs.observation_layout {
        f.push(format!("observation_layout: {:?} vs {:?}", theirs.observation_layout, ours.observation_layout));
    }
    for (name, a, b) in
        [("observations", &ours.observations, &theirs.observations), ("actions", &ours.actions, &theirs.actions)]
    {
        if let Some(d) = dim_difference(a, b) {
            f.push(format!("{name}: {d}"));
        }
    }
    if ours.reward_terms != theirs.reward_terms {
        f.push(format!("reward_terms: {:?} vs {:?}", theirs.reward_terms, ours.reward_terms));
    }
    if ours.control_hz != theirs.control_hz {
        f.push(format!("control_hz: {} vs {}", theirs.control_hz, ours.control_hz));
    }
    f
}

/// The first few dims that differ, e.g. `49 vs 40 dims; [3] "a" (m) vs "b" (m)`.
fn dim_difference(ours: &[Dim], theirs: &[Dim]) -> Option<String> {
    if ours == theirs {
        return None;
    }
    let show = |d: Option<&Dim>| d.map_or_else(|| "missing".to_string(), |d| format!("{:?} ({})", d.name, d.unit));
    let diffs: Vec<String> = (0..ours.len().max(theirs.len()))
        .filter(|&i| ours.get(i) != theirs.get(i))
        .take(4)
        .map(|i| format!("[{i}] {} vs {}", show(theirs.get(i)), show(ours.get(i))))
        .collect();
    let count =
        if ours.len() == theirs.len() { String::new() } else { format!("{} vs {} dims; ", theirs.len(), ours.len()) };
    Some(format!("{count}{}", diffs.join(", ")))
}

/// One input, opened: its manifest, the bytes that pin it (provenance) and what it holds.
struct Input {
    dir: PathBuf,
    manifest: Manifest,
    manifest_sha256: String,
    content: String,
}

fn open_input(dir: &Path) -> Result<Input> {
    let manifest = Manifest::read(dir)?;
    let path = dir.join(MANIFEST_FILE);
    let sha = Sha256::digest(std::fs::read(&path).at(&path)?);
    let content = content_fingerprint(&manifest);
    Ok(Input { dir: dir.to_path_buf(), manifest, manifest_sha256: hex(&sha), content })
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// What a dataset holds, whatever its manifest's formatting, name or provenance say: its spec,
/// its episodes (ids, rows, how they end) and the statistics of every column. A copy of a
/// dataset has the same, however its manifest was rewritten.
fn content_fingerprint(m: &Manifest) -> String {
    let c = &m.counts;
    let episodes: Vec<_> = m.episodes.iter().map(|e| (e.episode_id, e.rows, e.terminal, e.timeout)).collect();
    let key = serde_json::json!({
        "spec": m.spec,
        "episodes": episodes,
        "counts": [c.episodes, c.transitions, c.terminals, c.timeouts, c.perturbed],
        "stats": m.stats,
    });
    hex(&Sha256::digest(serde_json::to_vec(&key).expect("a manifest serialises")))
}

/// An episode's content (observations, actions, rewards) as a 64-bit hash, to find the same
/// episode among several inputs.
fn episode_fingerprint(ep: &Episode) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    for column in [&ep.observations, &ep.actions, &ep.rewards] {
        column.len().hash(&mut h);
        column.iter().for_each(|x| x.to_bits().hash(&mut h));
    }
    h.finish()
}

/// The episodes taken from one input: (episode id, rows kept), in output order (by id).
fn choose(m: &Manifest, by: By, units: u64, seed: u64, input: u64) -> Vec<(u64, u64)> {
    let mut order: Vec<(u64, u64)> = m.episodes.iter().map(|e| (e.episode_id, e.rows)).collect();
    order.sort_unstable();
    let mut rng = Rng::for_item(seed, input);
    for i in (1..order.len()).rev() {
        order.swap(i, rng.below(i + 1));
    }
    let mut taken = Vec::new();
    let mut left = units;
    for (id, rows) in order {
        if left == 0 {
            break;
        }
        let keep = match by {
            By::Episodes => rows,
            By::Transitions => rows.min(left),
        };
        left -= if by == By::Episodes { 1 } else { keep };
        taken.push((id, keep));
    }
    taken.sort_unstable();
    taken
}

/// Keeps the first `rows` rows; a cut episode ends in a timeout.
fn truncate(ep: &mut Episode, rows: usize, spec: &DatasetSpec) {
    if rows >= ep.len() {
        return;
    }
    let (od, ad) = (spec.obs_dim(), spec.act_dim());
    ep.observations.truncate(rows * od);
    ep.next_observations.truncate(rows * od);
    ep.actions.truncate(rows * ad);
    for c in [&mut ep.rewards, &mut ep.command_speed, &mut ep.command_turn_rate] {
        c.truncate(rows);
    }
    for c in ep.reward_terms.iter_mut() {
        c.truncate(rows);
    }
    for c in [&mut ep.terminals, &mut ep.timeouts, &mut ep.perturbed] {
        c.truncate(rows);
    }
    ep.time.truncate(rows);
    if let (Some(q), Some(d)) = (ep.qpos.as_mut(), spec.qpos_dim) {
        q.truncate(rows * d);
    }
    if let (Some(q), Some(d)) = (ep.qvel.as_mut(), spec.qvel_dim) {
        q.truncate(rows * d);
    }
    for (c, info) in ep.infos.iter_mut().zip(&spec.infos) {
        c.truncate(rows * info.width());
    }
    ep.terminals[rows - 1] = false;
    ep.timeouts[rows - 1] = true;
}

/// Merges `inputs` (dataset folder, weight) into a new dataset at `out`.
pub fn merge(inputs: &[(PathBuf, f64)], out: &Path, opts: &MergeOptions) -> Result<MergeSummary> {
    if inputs.len() < 2 {
        return Err(Error::invalid(out, "inputs", "merge needs at least two datasets"));
    }
    let opened = open_distinct(inputs)?;
    let specs: Vec<(PathBuf, DatasetSpec)> = opened.iter().map(|i| (i.dir.clone(), i.manifest.spec.clone())).collect();
    let (spec, mut notes) = reconcile(&specs)?;
    let available: Vec<u64> = opened.iter().map(|i| units_of(&i.manifest, opts.by)).collect();
    let weights: Vec<f64> = inputs.iter().map(|(_, w)| *w).collect();
    let units = plan(&available, &weights, opts.size)?;
    let sum: f64 = weights.iter().sum();

    let stage = Staged::begin(out, opts.force, Kind::Dataset)?;
    let writer = DatasetWriter::create(stage.tmp(), spec.clone(), WriteMode::New)?;
    let (mut next_id, mut summaries, mut provenance) = (0u64, Vec::new(), Vec::new());
    let mut seen = Seen::default();
    for (k, input) in opened.iter().enumerate() {
        let taken = choose(&input.manifest, opts.by, units[k], opts.seed, k as u64);
        let first_id = next_id;
        let copied = copy_taken(&writer, input, &taken, &spec, &mut next_id, &mut seen, k)?;
        let weight = weights[k] / sum;
        summaries.push(input_summary(input, weight, available[k], &taken, &copied));
        provenance.push(provenance_entry(input, weight, &taken, copied, first_id));
    }
    set_shares(&mut summaries, opts.by);
    notes.extend(seen.notes(&opened));
    let meta = merge_meta(inputs, out, opts, &opened, notes.clone(), provenance);
    let mut manifest = writer.finish(meta)?;
    manifest.parents = opened.iter().map(Input::as_parent).collect();
    manifest.write(stage.tmp())?;
    let out = stage.commit()?;
    Ok(MergeSummary {
        out,
        by: opts.by,
        seed: opts.seed,
        episodes: manifest.counts.episodes,
        transitions: manifest.counts.transitions,
        inputs: summaries,
        notes,
    })
}

/// Opens every input, refusing the same dataset twice (by path, or a copy: the same content
/// however its manifest was rewritten), which would repeat its data.
fn open_distinct(inputs: &[(PathBuf, f64)]) -> Result<Vec<Input>> {
    let opened = inputs.iter().map(|(d, _)| open_input(d)).collect::<Result<Vec<_>>>()?;
    for (k, a) in opened.iter().enumerate() {
        if let Some(b) = opened[..k].iter().find(|b| b.content == a.content) {
            let why = format!(
                "is the same dataset as {} (the same spec, episodes and column statistics, whatever its manifest's bytes); merging it twice would repeat its episodes",
                b.dir.display()
            );
            return Err(Error::invalid(&a.dir, "inputs", why));
        }
    }
    Ok(opened)
}

/// What a dataset holds in units of `by`.
fn units_of(m: &Manifest, by: By) -> u64 {
    match by {
        By::Transitions => m.counts.transitions,
        By::Episodes => m.counts.episodes,
    }
}

/// What one input gave the output: the input ids written, in output order, and the cut ones.
struct Copied {
    source_ids: Vec<u64>,
    /// Input episode id (as a JSON key) → rows kept.
    truncated: BTreeMap<String, u64>,
}

/// Writes the `taken` episodes of one input under new ids from `next_id`, cut where `taken` says.
/// Only the parts holding them are read, and each must hold what the manifest lists for it, or a
/// copied part would be read twice.
fn copy_taken(
    writer: &DatasetWriter,
    input: &Input,
    taken: &[(u64, u64)],
    spec: &DatasetSpec,
    next_id: &mut u64,
    seen: &mut Seen,
    k: usize,
) -> Result<Copied> {
    let m = &input.manifest;
    let keep: BTreeMap<u64, u64> = taken.iter().copied().collect();
    let parts: BTreeSet<&str> =
        m.episodes.iter().filter(|e| keep.contains_key(&e.episode_id)).map(|e| e.part.as_str()).collect();
    let mut listed: BTreeMap<&str, Vec<(u64, u64)>> = BTreeMap::new();
    for e in &m.episodes {
        listed.entry(e.part.as_str()).or_default().push((e.episode_id, e.rows));
    }
    let mut copied = Copied { source_ids: Vec::new(), truncated: BTreeMap::new() };
    for part in parts {
        let path = input.dir.join(part);
        let eps = read_part(&path, &m.spec)?;
        let want = listed.remove(part).unwrap_or_default();
        check_listed(&path, eps.iter().map(|e| (e.episode_id, e.len() as u64)).collect(), want)?;
        for mut ep in eps {
            let Some(&rows) = keep.get(&ep.episode_id) else { continue };
            if (rows as usize) < ep.len() {
                copied.truncated.insert(ep.episode_id.to_string(), rows);
                truncate(&mut ep, rows as usize, &m.spec);
            }
            if spec.qpos_dim.is_none() {
                (ep.qpos, ep.qvel) = (None, None);
            }
            remap_infos(&mut ep, &m.spec, spec);
            seen.add(&ep, k);
            copied.source_ids.push(ep.episode_id);
            ep.episode_id = *next_id;
            *next_id += 1;
            writer.write_episode(&ep)?;
        }
    }
    if copied.source_ids.len() != taken.len() {
        let missing = taken.iter().find(|t| !copied.source_ids.contains(&t.0)).map_or(0, |t| t.0);
        return Err(Error::invalid(
            Manifest::path(&input.dir),
            "episodes",
            format!("lists episode {missing}, but its part does not hold it; run `cassette inspect` on it"),
        ));
    }
    Ok(copied)
}

/// Episodes taken so far, by content, and those of a later input equal to an earlier one's.
/// Two inputs can share an episode legitimately (a deterministic expert given the same command
/// twice), so this is reported in the notes, not refused; a whole copy is refused up front.
#[derive(Default)]
struct Seen {
    first: std::collections::HashMap<u64, (usize, u64)>,
    /// (input, episode id) → the (input, episode id) seen first with the same content.
    repeats: Vec<((usize, u64), (usize, u64))>,
}

impl Seen {
    fn add(&mut self, ep: &Episode, input: usize) {
        let here = (input, ep.episode_id);
        let first = *self.first.entry(episode_fingerprint(ep)).or_insert(here);
        if first != here {
            self.repeats.push((here, first));
        }
    }

    fn notes(&self, inputs: &[Input]) -> Vec<String> {
        let mut by_pair: BTreeMap<(usize, usize), Vec<u64>> = BTreeMap::new();
        for &((i, id), (j, _)) in &self.repeats {
            by_pair.entry((i, j)).or_default().push(id);
        }
        by_pair
            .into_iter()
            .map(|((i, j), ids)| {
                let shown: Vec<String> = ids.iter().take(5).map(u64::to_string).collect();
                let (a, b) = (inputs[i].dir.display(), inputs[j].dir.display());
                let more = if ids.len() > 5 { ", …" } else { "" };
                format!("{} episodes taken from {a} (ids {}{more}) hold the same observations, actions and rewards as episodes of {b}", ids.len(), shown.join(", "))
            })
            .collect()
    }
}

/// The summary line of one input; its `share` is set once every input is in.
fn input_summary(input: &Input, weight: f64, available: u64, taken: &[(u64, u64)], copied: &Copied) -> InputSummary {
    InputSummary {
        path: input.dir.clone(),
        name: input.manifest.name.clone(),
        weight,
        available,
        episodes: taken.len() as u64,
        transitions: taken.iter().map(|t| t.1).sum(),
        truncated_episodes: copied.truncated.len() as u64,
        share: 0.0,
    }
}

/// Sets each input's share of the output's units.
fn set_shares(summaries: &mut [InputSummary], by: By) {
    let total = |s: &InputSummary| match by {
        By::Transitions => s.transitions,
        By::Episodes => s.episodes,
    };
    let grand: u64 = summaries.iter().map(total).sum();
    for s in summaries {
        s.share = total(s) as f64 / grand.max(1) as f64;
    }
}

/// One input's entry under `extra.merge.provenance`: enough to trace every output episode back.
fn provenance_entry(
    input: &Input,
    weight: f64,
    taken: &[(u64, u64)],
    copied: Copied,
    first_id: u64,
) -> serde_json::Value {
    let m = &input.manifest;
    let transitions: u64 = taken.iter().map(|t| t.1).sum();
    serde_json::json!({
        "name": m.name,
        "path": input.dir.display().to_string(),
        "manifest_sha256": input.manifest_sha256,
        "created": m.created,
        "weight": weight,
        "seeds": m.seeds,
        "recipe": m.recipe,
        "parents": m.parents,
        "episodes_available": m.counts.episodes,
        "transitions_available": m.counts.transitions,
        "episodes_taken": taken.len(),
        "transitions_taken": transitions,
        "first_output_episode_id": first_id,
        // Output episode first_output_episode_id + i is input episode source_episode_ids[i].
        "source_episode_ids": copied.source_ids,
        "truncated": copied.truncated,
    })
}

/// The output's manifest fields: named after the folder unless asked, the merge itself as the
/// recipe, the inputs' asset hashes, and the provenance.
fn merge_meta(
    inputs: &[(PathBuf, f64)],
    out: &Path,
    opts: &MergeOptions,
    opened: &[Input],
    notes: Vec<String>,
    provenance: Vec<serde_json::Value>,
) -> ManifestMeta {
    let name = opts
        .name
        .clone()
        .unwrap_or_else(|| out.file_name().map_or("merge".into(), |n| n.to_string_lossy().into_owned()));
    let recipe = serde_json::json!({
        "merge": {
            "inputs": inputs.iter().map(|(d, w)| serde_json::json!({ "path": d.display().to_string(), "weight": w })).collect::<Vec<_>>(),
            "by": opts.by, "seed": opts.seed, "size": opts.size,
        }
    });
    ManifestMeta {
        name,
        recipe_text: serde_json::to_string_pretty(&recipe).unwrap_or_default(),
        recipe,
        seeds: serde_json::json!({ "merge": opts.seed }),
        assets: opened.iter().flat_map(|i| i.manifest.assets.clone()).collect(),
        extra: serde_json::json!({ "merge": { "by": opts.by, "seed": opts.seed, "notes": notes, "provenance": provenance } }),
    }
}

impl Input {
    /// This input as a `parents` entry of the output's manifest.
    fn as_parent(&self) -> Parent {
        Parent {
            name: self.manifest.name.clone(),
            path: self.dir.display().to_string(),
            manifest_sha256: self.manifest_sha256.clone(),
            episodes: self.manifest.counts.episodes,
            transitions: self.manifest.counts.transitions,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::synthetic::{synthetic_episode, synthetic_spec};
    use crate::dataset::{Dataset, inspect};
    use crate::record::Source;

    /// `n` episodes of 5..=40 rows; hardware sets carry no qpos/qvel.
    fn build(dir: &Path, n: u64, source: Source, spec: &DatasetSpec) {
        let w = DatasetWriter::create(dir, spec.clone(), WriteMode::New).unwrap();
        for id in 0..n {
            let mut ep = synthetic_episode(spec, id, 5 + (id * 7 % 36) as usize);
            ep.source = Some(source);
            w.write_episode(&ep).unwrap();
        }
        let meta = ManifestMeta {
            name: source.as_str().into(),
            seeds: serde_json::json!({ "base": 11 }),
            ..Default::default()
        };
        w.finish(meta).unwrap();
    }

    fn pair(tmp: &Path) -> (PathBuf, PathBuf) {
        let (sim, hw) = (tmp.join("sim"), tmp.join("hw"));
        build(&sim, 150, Source::Sim, &synthetic_spec(6, 2, true));
        build(&hw, 120, Source::Hardware, &synthetic_spec(6, 2, false));
        (sim, hw)
    }

    /// (episodes, transitions) per source, read back from the parts.
    fn by_source(dir: &Path) -> BTreeMap<&'static str, (u64, u64)> {
        let mut m = BTreeMap::new();
        for ep in Dataset::open(dir).unwrap().episodes() {
            let ep = ep.unwrap();
            let e = m.entry(ep.source.unwrap().as_str()).or_insert((0, 0));
            *e = (e.0 + 1, e.1 + ep.len() as u64);
        }
        m
    }

    #[test]
    fn plan_takes_the_largest_mixture_without_repeats() {
        assert_eq!(plan(&[1000, 1000], &[0.7, 0.3], None).unwrap(), vec![1000, 428]);
        assert_eq!(plan(&[1000, 300], &[7.0, 3.0], None).unwrap(), vec![700, 300]);
        assert_eq!(plan(&[1000, 1000], &[0.5, 0.5], Some(100)).unwrap(), vec![50, 50]);
        assert_eq!(plan(&[10, 5], &[1.0, 0.0], None).unwrap(), vec![10, 0]);
        let msg = plan(&[1000, 300], &[0.7, 0.3], Some(2000)).unwrap_err().to_string();
        assert!(msg.contains("the size") && msg.contains("at most 1000"), "{msg}");
        assert!(plan(&[1, 1], &[0.5], None).unwrap_err().to_string().contains("2 inputs"));
        assert!(plan(&[1, 1], &[-1.0, 2.0], None).is_err());
        assert!(plan(&[0, 5], &[0.5, 0.5], None).unwrap_err().to_string().contains("empty"));
    }

    #[test]
    fn transition_weights_are_honoured_and_sources_kept() {
        let tmp = tempfile::tempdir().unwrap();
        let (sim, hw) = pair(tmp.path());
        let out = tmp.path().join("mix");
        let s = merge(&[(sim.clone(), 0.7), (hw.clone(), 0.3)], &out, &MergeOptions::new().seed(3)).unwrap();
        let got = by_source(&out);
        let (ts, th) = (got["sim"].1 as f64, got["hardware"].1 as f64);
        assert!((ts / (ts + th) - 0.7).abs() < 0.01, "{got:?}");
        assert_eq!((s.inputs[0].transitions, s.inputs[1].transitions), (got["sim"].1, got["hardware"].1));
        assert!((s.inputs[0].share - 0.7).abs() < 0.01 && s.inputs.iter().all(|i| i.truncated_episodes <= 1));
        // The binding input is used up; nothing repeats.
        assert!(s.inputs.iter().any(|i| i.transitions == i.available), "{s:?}");
        // Hardware has no qpos: the mixture drops it and says so; it passes inspect (cut episodes end in timeouts).
        let ds = Dataset::open(&out).unwrap();
        assert_eq!(ds.manifest.spec.qpos_dim, None);
        assert!(s.notes.iter().any(|n| n.contains("qpos")), "{:?}", s.notes);
        let report = inspect(&out).unwrap();
        assert!(report.is_ok(), "{report}");
        assert_eq!(ds.manifest.counts.transitions, s.transitions);
    }

    #[test]
    fn episode_weights_are_honoured_with_size() {
        let tmp = tempfile::tempdir().unwrap();
        let (sim, hw) = pair(tmp.path());
        let out = tmp.path().join("mix");
        let s = merge(&[(sim, 1.0), (hw, 3.0)], &out, &MergeOptions::new().by(By::Episodes).size(Some(120))).unwrap();
        let got = by_source(&out);
        assert_eq!((got["sim"].0, got["hardware"].0), (30, 90));
        assert_eq!(s.episodes, 120);
        assert!(s.inputs.iter().all(|i| i.truncated_episodes == 0));
        // Without --size: the hardware set (120 episodes at 3/4) bounds the mixture at 160.
        let s = merge(
            &[(tmp.path().join("sim"), 1.0), (tmp.path().join("hw"), 3.0)],
            &out,
            &MergeOptions::new().by(By::Episodes).force(true),
        )
        .unwrap();
        assert_eq!((s.inputs[0].episodes, s.inputs[1].episodes), (40, 120));
        assert!((s.inputs[1].share - 0.75).abs() < 0.01);
    }

    #[test]
    fn same_seed_same_output_and_provenance_recorded() {
        let tmp = tempfile::tempdir().unwrap();
        let (sim, hw) = pair(tmp.path());
        let inputs = [(sim.clone(), 0.5), (hw.clone(), 0.5)];
        let (a, b, c) = (tmp.path().join("a"), tmp.path().join("b"), tmp.path().join("c"));
        merge(&inputs, &a, &MergeOptions::new().seed(9)).unwrap();
        merge(&inputs, &b, &MergeOptions::new().seed(9)).unwrap();
        merge(&inputs, &c, &MergeOptions::new().seed(10)).unwrap();
        let eps = |d: &Path| Dataset::open(d).unwrap().episodes().map(|e| e.unwrap()).collect::<Vec<_>>();
        assert_eq!(eps(&a), eps(&b));
        assert_ne!(eps(&a), eps(&c));
        let err = merge(&inputs, &a, &MergeOptions::new().seed(9)).unwrap_err();
        assert!(matches!(err, Error::OutputExists { .. }), "{err}");

        let m = Dataset::open(&a).unwrap().manifest;
        let sha = |d: &Path| format!("{:x}", Sha256::digest(std::fs::read(d.join(MANIFEST_FILE)).unwrap()));
        assert_eq!(m.parents.len(), 2);
        assert_eq!((m.parents[0].name.as_str(), m.parents[0].manifest_sha256.clone()), ("sim", sha(&sim)));
        let prov = &m.extra["merge"]["provenance"];
        assert_eq!(prov[1]["manifest_sha256"], sha(&hw).as_str());
        assert_eq!(prov[1]["seeds"]["base"], 11);
        assert_eq!(prov[1]["path"], hw.display().to_string().as_str());
        assert!(prov[0]["recipe"].is_object() || prov[0]["recipe"].is_null());
        // The id map leads back to the input episode.
        let ids = prov[1]["source_episode_ids"].as_array().unwrap();
        let first = prov[1]["first_output_episode_id"].as_u64().unwrap();
        let out_ep = eps(&a).into_iter().find(|e| e.episode_id == first).unwrap();
        let in_ep = eps(&hw).into_iter().find(|e| e.episode_id == ids[0].as_u64().unwrap()).unwrap();
        assert_eq!(out_ep.observations[..6], in_ep.observations[..6]);
        assert_eq!(out_ep.source, Some(Source::Hardware));
    }

    /// Mixtures keep each episode's quality: a quality info any input has is kept, 0 for inputs
    /// without it; another info not every input has is dropped; a width clash is refused.
    #[test]
    fn quality_infos_are_kept_across_inputs_and_others_dropped() {
        let tmp = tempfile::tempdir().unwrap();
        let info = |n: &str, w: usize| InfoColumn::new(n, (0..w).map(|i| Dim::new(format!("v{i}"), "")).collect());
        let mut explored = synthetic_spec(6, 2, false);
        explored.infos = vec![info("action_noise", 1), info("goal", 2)];
        let mut degraded = synthetic_spec(6, 2, false);
        degraded.infos = vec![info("degraded", 1)];
        let (a, b, c) = (tmp.path().join("a"), tmp.path().join("b"), tmp.path().join("c"));
        build(&a, 20, Source::Sim, &explored);
        build(&b, 20, Source::Sim, &degraded);
        build(&c, 20, Source::Sim, &synthetic_spec(6, 2, false));
        let out = tmp.path().join("mix");
        let s = merge(&[(a.clone(), 0.4), (b.clone(), 0.3), (c, 0.3)], &out, &MergeOptions::new().by(By::Episodes))
            .unwrap();
        let ds = Dataset::open(&out).unwrap();
        let names: Vec<&str> = ds.manifest.spec.infos.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["action_noise", "degraded"]);
        assert!(s.notes.iter().any(|n| n.starts_with("infos.goal dropped")), "{:?}", s.notes);
        assert!(
            s.notes.iter().any(|n| n.starts_with("infos.degraded: 0 for the episodes of")
                && n.contains("/a")
                && n.contains("/c")),
            "{:?}",
            s.notes
        );
        // Each output episode holds its source's values (the provenance maps it back), 0 for what
        // its source did not record.
        let sources: Vec<Vec<Episode>> =
            [&a, &b].map(|d| Dataset::open(d).unwrap().episodes().collect::<Result<Vec<_>>>().unwrap()).into();
        let output: Vec<Episode> = ds.episodes().collect::<Result<Vec<_>>>().unwrap();
        let provenance = ds.manifest.extra["merge"]["provenance"].as_array().unwrap();
        for (input, p) in provenance.iter().enumerate() {
            let first = p["first_output_episode_id"].as_u64().unwrap();
            let ids = p["source_episode_ids"].as_array().unwrap();
            assert!(!ids.is_empty(), "input {input} contributes");
            for (i, id) in ids.iter().enumerate() {
                let ep = output.iter().find(|e| e.episode_id == first + i as u64).unwrap();
                let n = ep.len();
                let zero = vec![0.0; n];
                let expected: [&[f64]; 2] = match input {
                    0 => [
                        &sources[0].iter().find(|e| e.episode_id == id.as_u64().unwrap()).unwrap().infos[0][..n],
                        &zero,
                    ],
                    1 => [
                        &zero,
                        &sources[1].iter().find(|e| e.episode_id == id.as_u64().unwrap()).unwrap().infos[0][..n],
                    ],
                    _ => [&zero, &zero],
                };
                assert_eq!([&ep.infos[0][..], &ep.infos[1][..]], expected, "input {input}, episode {id}");
            }
        }
        assert!(inspect(&out).unwrap().is_ok());

        let mut wide = synthetic_spec(6, 2, false);
        wide.infos = vec![info("action_noise", 3)];
        let w = tmp.path().join("w");
        build(&w, 3, Source::Sim, &wide);
        let msg = merge(&[(a, 0.5), (w, 0.5)], &tmp.path().join("bad"), &MergeOptions::new()).unwrap_err().to_string();
        assert!(msg.contains("infos.action_noise: 3 vs 1 values"), "{msg}");
    }

    #[test]
    fn mismatched_specs_are_refused_naming_every_field() {
        let tmp = tempfile::tempdir().unwrap();
        let a = tmp.path().join("a");
        build(&a, 3, Source::Sim, &synthetic_spec(6, 2, false));
        let mut other = synthetic_spec(6, 2, false);
        other.observation_layout = "apex49".into();
        other.observations[2].name = "pelvis_z".into();
        other.reward_terms[1] = "orientation".into();
        other.control_hz = 33.0;
        let b = tmp.path().join("b");
        build(&b, 3, Source::Sim, &other);
        let out = tmp.path().join("mix");
        let msg = merge(&[(a, 0.5), (b, 0.5)], &out, &MergeOptions::new()).unwrap_err().to_string();
        for want in [
            "observation_layout",
            "\"apex49\"",
            "observations: [2] \"pelvis_z\" (rad) vs \"obs2\" (rad)",
            "reward_terms",
            "orientation",
            "control_hz: 33 vs 40",
        ] {
            assert!(msg.contains(want), "{want}: {msg}");
        }
        assert!(!msg.contains("actions:"), "{msg}");
        assert!(!out.exists());
    }
}

//! Episode <-> Arrow RecordBatch. Arrays are built straight from the episode's flat buffers (one
//! copy per column, no per-row allocation) and read back the same way.
use std::path::Path;
use std::sync::Arc;

use arrow_array::{
    Array, ArrayRef, BooleanArray, FixedSizeListArray, Float32Array, Float64Array, GenericListArray, LargeListArray,
    LargeStringArray, ListArray, RecordBatch, StringArray, StringViewArray, StructArray, UInt32Array, UInt64Array,
    cast::AsArray,
};
use arrow_buffer::BooleanBuffer;
use arrow_schema::{DataType, Field, Fields, Schema, SchemaRef};

use super::schema::{LIST_ITEM, col};
use crate::error::{Error, Result};
use crate::record::{DatasetSpec, Episode, Source};

/// Checks that every buffer of `ep` has the length its row count and the spec imply.
pub(crate) fn check_shape(spec: &DatasetSpec, ep: &Episode, path: &Path) -> Result<()> {
    let n = ep.len();
    let bad = |field: &str, got: usize, want: usize, per: usize| {
        let reason = if per == 1 {
            format!("has {got} values, but the episode has {n} rows (rewards)")
        } else {
            format!("has {got} values, expected {n} rows x {per} = {want}")
        };
        Error::invalid(path, format!("episode {}: {field}", ep.episode_id), reason)
    };
    let check = |field: &str, got: usize, per: usize| {
        if got != n * per { Err(bad(field, got, n * per, per)) } else { Ok(()) }
    };
    check(col::TIME, ep.time.len(), 1)?;
    check(col::OBSERVATIONS, ep.observations.len(), spec.obs_dim())?;
    check(col::ACTIONS, ep.actions.len(), spec.act_dim())?;
    check(col::NEXT_OBSERVATIONS, ep.next_observations.len(), spec.obs_dim())?;
    check(col::TERMINALS, ep.terminals.len(), 1)?;
    check(col::TIMEOUTS, ep.timeouts.len(), 1)?;
    check(col::COMMAND_SPEED, ep.command_speed.len(), 1)?;
    check(col::COMMAND_TURN_RATE, ep.command_turn_rate.len(), 1)?;
    check(col::PERTURBED, ep.perturbed.len(), 1)?;
    if ep.reward_terms.len() != spec.reward_terms.len() {
        let field = format!("episode {}: reward_terms", ep.episode_id);
        return Err(Error::count(path, field, ep.reward_terms.len(), "columns", ("the spec", spec.reward_terms.len())));
    }
    for (name, c) in spec.reward_terms.iter().zip(&ep.reward_terms) {
        check(&format!("reward_terms.{name}"), c.len(), 1)?;
    }
    for (field, dim, buf) in [(col::QPOS, spec.qpos_dim, &ep.qpos), (col::QVEL, spec.qvel_dim, &ep.qvel)] {
        match (dim, buf) {
            (Some(d), Some(b)) => check(field, b.len(), d)?,
            (None, None) => {}
            (Some(_), None) => {
                return Err(Error::missing(path, format!("episode {}: {field}", ep.episode_id), "the spec has it"));
            }
            (None, Some(_)) => {
                return Err(Error::invalid(
                    path,
                    format!("episode {}: {field}", ep.episode_id),
                    "is set, but the spec has no such column",
                ));
            }
        }
    }
    if ep.infos.len() != spec.infos.len() {
        let field = format!("episode {}: infos", ep.episode_id);
        return Err(Error::count(path, field, ep.infos.len(), "columns", ("the spec", spec.infos.len())));
    }
    for (info, c) in spec.infos.iter().zip(&ep.infos) {
        check(&format!("infos.{}", info.name), c.len(), info.width())?;
    }
    if ep.source.is_none() {
        return Err(Error::invalid(path, format!("episode {}: source", ep.episode_id), "is not set (sim or hardware)"));
    }
    Ok(())
}

fn vector<T: Array + 'static>(values: T, size: usize) -> ArrayRef {
    let item = Arc::new(Field::new(LIST_ITEM, values.data_type().clone(), false));
    Arc::new(FixedSizeListArray::new(item, size as i32, Arc::new(values), None))
}

/// Builds the record batch of one episode. `path` is only for error messages.
pub(crate) fn encode(spec: &DatasetSpec, schema: &SchemaRef, ep: &Episode, path: &Path) -> Result<RecordBatch> {
    check_shape(spec, ep, path)?;
    let n = ep.len();
    let (od, ad) = (spec.obs_dim(), spec.act_dim());
    let term_fields: Fields = spec.reward_terms.iter().map(|t| Field::new(t, DataType::Float32, false)).collect();
    let term_arrays: Vec<ArrayRef> =
        ep.reward_terms.iter().map(|c| Arc::new(Float32Array::from(c.clone())) as ArrayRef).collect();
    let source = ep.source.map(Source::as_str).unwrap_or("sim");
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(UInt64Array::from(vec![ep.episode_id; n])),
        Arc::new(UInt32Array::from_iter_values(0..n as u32)),
        Arc::new(Float64Array::from(ep.time.clone())),
        vector(Float32Array::from(ep.observations.clone()), od),
        vector(Float32Array::from(ep.actions.clone()), ad),
        vector(Float32Array::from(ep.next_observations.clone()), od),
        Arc::new(Float32Array::from(ep.rewards.clone())),
        Arc::new(StructArray::new(term_fields, term_arrays, None)),
        Arc::new(BooleanArray::from(ep.terminals.clone())),
        Arc::new(BooleanArray::from(ep.timeouts.clone())),
        Arc::new(Float32Array::from(ep.command_speed.clone())),
        Arc::new(Float32Array::from(ep.command_turn_rate.clone())),
        Arc::new(BooleanArray::from(ep.perturbed.clone())),
        Arc::new(StringArray::from_iter_values(std::iter::repeat_n(source, n))),
    ];
    if let (Some(d), Some(q)) = (spec.qpos_dim, &ep.qpos) {
        columns.push(vector(Float64Array::from(q.clone()), d));
    }
    if let (Some(d), Some(q)) = (spec.qvel_dim, &ep.qvel) {
        columns.push(vector(Float64Array::from(q.clone()), d));
    }
    if !spec.infos.is_empty() {
        let DataType::Struct(fields) = super::schema::infos_type(spec) else { unreachable!("infos_type is a struct") };
        let arrays =
            spec.infos.iter().zip(&ep.infos).map(|(c, v)| vector(Float64Array::from(v.clone()), c.width())).collect();
        columns.push(Arc::new(StructArray::new(fields, arrays, None)));
    }
    RecordBatch::try_new(schema.clone(), columns).map_err(|source| Error::Arrow { path: path.to_path_buf(), source })
}

/// `batch` with those columns of `expected` that it holds, in `expected`'s order and exact types.
/// What other writers vary and `schema::schema_mismatch` accepts is undone here (list child
/// names, variable lists, string encodings, nullable flags); nulls and wrong list lengths are
/// refused, naming the column.
pub fn conform(batch: &RecordBatch, expected: &Schema, path: &Path) -> Result<RecordBatch> {
    let (mut fields, mut columns) = (Vec::new(), Vec::new());
    for want in expected.fields() {
        let Some(c) = batch.column_by_name(want.name()) else { continue };
        columns.push(conform_array(c, want.data_type(), want.name(), path)?);
        fields.push(want.clone());
    }
    RecordBatch::try_new(Arc::new(Schema::new(fields)), columns)
        .map_err(|source| Error::Arrow { path: path.to_path_buf(), source })
}

fn conform_array(a: &ArrayRef, want: &DataType, name: &str, path: &Path) -> Result<ArrayRef> {
    if a.null_count() > 0 {
        return Err(Error::invalid(
            path,
            name,
            format!("has {} null values; cassette's columns have none", a.null_count()),
        ));
    }
    match want {
        DataType::FixedSizeList(item, n) => {
            let values = list_values(a, *n as usize, name, path)?;
            let values = conform_array(&values, item.data_type(), name, path)?;
            Ok(Arc::new(FixedSizeListArray::new(item.clone(), *n, values, None)))
        }
        DataType::Struct(fields) => {
            let s = a
                .as_any()
                .downcast_ref::<StructArray>()
                .ok_or_else(|| Error::wrong_type(path, name, a.data_type(), "a struct"))?;
            let mut children = Vec::with_capacity(fields.len());
            for f in fields {
                let key = format!("{name}.{}", f.name());
                let c = s.column_by_name(f.name()).ok_or_else(|| Error::missing(path, &key, ""))?;
                children.push(conform_array(c, f.data_type(), &key, path)?);
            }
            let s = StructArray::try_new(fields.clone(), children, None)
                .map_err(|source| Error::Arrow { path: path.to_path_buf(), source })?;
            Ok(Arc::new(s))
        }
        _ if a.data_type() == want => Ok(a.clone()),
        DataType::Utf8 => Ok(Arc::new(utf8(a, name, path)?)),
        _ => Err(Error::wrong_type(path, name, a.data_type(), want.to_string())),
    }
}

/// A string column in any of the encodings other writers use (large, view, dictionary of
/// those) as plain Utf8: the only conversion `schema::compatible` admits besides list shapes.
fn utf8(a: &ArrayRef, name: &str, path: &Path) -> Result<StringArray> {
    if let Some(s) = a.as_any().downcast_ref::<StringArray>() {
        return Ok(s.clone());
    }
    if let Some(s) = a.as_any().downcast_ref::<LargeStringArray>() {
        return Ok(s.iter().collect());
    }
    if let Some(s) = a.as_any().downcast_ref::<StringViewArray>() {
        return Ok(s.iter().collect());
    }
    if let Some(d) = a.as_any_dictionary_opt() {
        let values = utf8(d.values(), name, path)?;
        return d
            .normalized_keys()
            .into_iter()
            .map(|k| match values.is_valid(k) {
                true => Ok(Some(values.value(k))),
                false => Err(Error::invalid(
                    path,
                    name,
                    "a dictionary key points at a null string; cassette's columns have none",
                )),
            })
            .collect();
    }
    Err(Error::wrong_type(path, name, a.data_type(), "a string column"))
}

/// The values of a list column whose every row must hold `n` of them, flat.
fn list_values(a: &ArrayRef, n: usize, name: &str, path: &Path) -> Result<ArrayRef> {
    let wrong = |row: usize, len: usize| {
        Error::invalid(path, name, format!("row {row} has {len} values, the manifest spec says {n}"))
    };
    let rows = a.len();
    if let Some(l) = a.as_any().downcast_ref::<FixedSizeListArray>() {
        let w = l.value_length() as usize;
        return if w == n { Ok(l.values().slice(0, rows * n)) } else { Err(wrong(0, w)) };
    }
    fn check<O: arrow_array::OffsetSizeTrait>(
        l: &GenericListArray<O>,
        n: usize,
        wrong: impl Fn(usize, usize) -> Error,
    ) -> Result<ArrayRef> {
        let offsets = l.value_offsets();
        if let Some((row, w)) = offsets.windows(2).enumerate().find(|(_, w)| (w[1] - w[0]).as_usize() != n) {
            return Err(wrong(row, (w[1] - w[0]).as_usize()));
        }
        Ok(l.values().slice(offsets[0].as_usize(), l.len() * n))
    }
    if let Some(l) = a.as_any().downcast_ref::<ListArray>() {
        return check(l, n, wrong);
    }
    if let Some(l) = a.as_any().downcast_ref::<LargeListArray>() {
        return check(l, n, wrong);
    }
    Err(Error::invalid(path, name, format!("has type {}, expected a list of {n} values", a.data_type())))
}

/// One episode read back from a part, with its `step` column (which `Episode` does not carry).
#[derive(Debug, Clone)]
pub(crate) struct PartEpisode {
    pub episode: Episode,
    pub steps: Vec<u32>,
}

/// What the format promises of a part's rows, checked as they stream by (batch after batch): an
/// episode's rows are contiguous and ordered by step from 0, and episode ids rise through the part.
/// Every reader of parts (episodes, the replay-buffer loader) runs it, so no consumer can take rows
/// out of order.
#[derive(Debug, Default)]
pub struct RowOrder {
    /// The episode of the last row and the step its next row must have.
    last: Option<(u64, u32)>,
}

impl RowOrder {
    pub fn check(&mut self, path: &Path, ids: &[u64], steps: &[u32]) -> Result<()> {
        for (&id, &step) in ids.iter().zip(steps) {
            let want = match self.last {
                Some((last, next)) if last == id => next,
                Some((last, next)) if id < last => {
                    let reason = format!(
                        "follows a row of episode {last}; a part's episodes must be contiguous, with ids rising"
                    );
                    return Err(bad_row(path, id, u64::from(next), reason));
                }
                _ => 0,
            };
            if step != want {
                let reason = format!(
                    "step is {step}, expected {want} (rows must be in step order, counting from 0 without gaps)"
                );
                return Err(bad_row(path, id, u64::from(want), reason));
            }
            self.last = Some((id, want + 1));
        }
        Ok(())
    }
}

fn column<'a, T: 'static>(batch: &'a RecordBatch, name: &str, path: &Path) -> Result<&'a T> {
    batch
        .column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<T>())
        .ok_or_else(|| Error::invalid(path, name, "column is missing or has an unexpected type"))
}

/// The flat values of a fixed-size list column (already sliced to the batch).
fn flat<'a, T: 'static>(batch: &'a RecordBatch, name: &str, path: &Path) -> Result<&'a T> {
    let list: &FixedSizeListArray = column(batch, name, path)?;
    list.values()
        .as_any()
        .downcast_ref::<T>()
        .ok_or_else(|| Error::invalid(path, name, "list items have an unexpected type"))
}

/// Appends the rows of `batch` to `out`, starting a new episode wherever `episode_id` changes.
/// Rows continuing the last episode of the previous batch are appended to it.
pub(crate) fn decode_into(
    spec: &DatasetSpec,
    batch: &RecordBatch,
    path: &Path,
    order: &mut RowOrder,
    out: &mut Vec<PartEpisode>,
) -> Result<()> {
    let cols = BatchColumns::of(spec, batch, path)?;
    order.check(path, cols.ids, cols.steps)?;
    let n = batch.num_rows();
    let mut a = 0;
    while a < n {
        let id = cols.ids[a];
        let mut b = a + 1;
        while b < n && cols.ids[b] == id {
            b += 1;
        }
        let pe = episode_for(out, &cols, a, b, path)?;
        cols.append(a, b, pe);
        a = b;
    }
    Ok(())
}

/// The columns of one batch, looked up and type-checked once (the first missing one is named).
struct BatchColumns<'a> {
    obs_dim: usize,
    act_dim: usize,
    ids: &'a [u64],
    steps: &'a [u32],
    time: &'a [f64],
    obs: &'a [f32],
    act: &'a [f32],
    next: &'a [f32],
    rewards: &'a [f32],
    /// One per reward term of the spec, in its order.
    terms: Vec<&'a [f32]>,
    terminals: &'a BooleanBuffer,
    timeouts: &'a BooleanBuffer,
    speed: &'a [f32],
    turn: &'a [f32],
    perturbed: &'a BooleanBuffer,
    source: &'a StringArray,
    /// Flat values and width, where the spec has the column.
    qpos: Option<(&'a [f64], usize)>,
    qvel: Option<(&'a [f64], usize)>,
    /// Flat values and width of every `spec.infos` column, in its order.
    infos: Vec<(&'a [f64], usize)>,
}

impl<'a> BatchColumns<'a> {
    fn of(spec: &DatasetSpec, batch: &'a RecordBatch, path: &Path) -> Result<Self> {
        let ids = column::<UInt64Array>(batch, col::EPISODE_ID, path)?.values();
        let steps = column::<UInt32Array>(batch, col::STEP, path)?.values();
        let time = column::<Float64Array>(batch, col::TIME, path)?.values();
        let obs = flat::<Float32Array>(batch, col::OBSERVATIONS, path)?.values();
        let act = flat::<Float32Array>(batch, col::ACTIONS, path)?.values();
        let next = flat::<Float32Array>(batch, col::NEXT_OBSERVATIONS, path)?.values();
        let rewards = column::<Float32Array>(batch, col::REWARDS, path)?.values();
        let terms = reward_term_columns(spec, batch, path)?;
        let wide = |name: &str, dim: Option<usize>| -> Result<Option<(&'a [f64], usize)>> {
            dim.map(|d| Ok((&flat::<Float64Array>(batch, name, path)?.values()[..], d))).transpose()
        };
        Ok(BatchColumns {
            obs_dim: spec.obs_dim(),
            act_dim: spec.act_dim(),
            ids,
            steps,
            time,
            obs,
            act,
            next,
            rewards,
            terms,
            terminals: column::<BooleanArray>(batch, col::TERMINALS, path)?.values(),
            timeouts: column::<BooleanArray>(batch, col::TIMEOUTS, path)?.values(),
            speed: column::<Float32Array>(batch, col::COMMAND_SPEED, path)?.values(),
            turn: column::<Float32Array>(batch, col::COMMAND_TURN_RATE, path)?.values(),
            perturbed: column::<BooleanArray>(batch, col::PERTURBED, path)?.values(),
            source: column::<StringArray>(batch, col::SOURCE, path)?,
            qpos: wide(col::QPOS, spec.qpos_dim)?,
            qvel: wide(col::QVEL, spec.qvel_dim)?,
            infos: info_columns(spec, batch, path)?,
        })
    }

    /// Copies batch rows `a..b` (all of one episode) onto the end of `pe`.
    fn append(&self, a: usize, b: usize, pe: &mut PartEpisode) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let ep = &mut pe.episode;
        pe.steps.extend_from_slice(&self.steps[a..b]);
        ep.time.extend_from_slice(&self.time[a..b]);
        ep.observations.extend_from_slice(&self.obs[a * od..b * od]);
        ep.actions.extend_from_slice(&self.act[a * ad..b * ad]);
        ep.next_observations.extend_from_slice(&self.next[a * od..b * od]);
        ep.rewards.extend_from_slice(&self.rewards[a..b]);
        for (dst, src) in ep.reward_terms.iter_mut().zip(&self.terms) {
            dst.extend_from_slice(&src[a..b]);
        }
        ep.terminals.extend((a..b).map(|i| self.terminals.value(i)));
        ep.timeouts.extend((a..b).map(|i| self.timeouts.value(i)));
        ep.command_speed.extend_from_slice(&self.speed[a..b]);
        ep.command_turn_rate.extend_from_slice(&self.turn[a..b]);
        ep.perturbed.extend((a..b).map(|i| self.perturbed.value(i)));
        if let (Some(dst), Some((q, d))) = (ep.qpos.as_mut(), self.qpos) {
            dst.extend_from_slice(&q[a * d..b * d]);
        }
        if let (Some(dst), Some((q, d))) = (ep.qvel.as_mut(), self.qvel) {
            dst.extend_from_slice(&q[a * d..b * d]);
        }
        for (dst, &(v, d)) in ep.infos.iter_mut().zip(&self.infos) {
            dst.extend_from_slice(&v[a * d..b * d]);
        }
    }
}

/// The flat float64 values of every `infos` column the spec names, in its order.
fn info_columns<'a>(spec: &DatasetSpec, batch: &'a RecordBatch, path: &Path) -> Result<Vec<(&'a [f64], usize)>> {
    if spec.infos.is_empty() {
        return Ok(Vec::new());
    }
    let infos: &StructArray = column(batch, col::INFOS, path)?;
    spec.infos
        .iter()
        .map(|c| {
            let key = format!("{}.{}", col::INFOS, c.name);
            let list = infos.column_by_name(&c.name).and_then(|l| l.as_any().downcast_ref::<FixedSizeListArray>());
            let values = list.and_then(|l| l.values().as_any().downcast_ref::<Float64Array>());
            let values =
                values.ok_or_else(|| Error::invalid(path, &key, "field is missing or not a list of float64"))?;
            Ok((&values.values()[..], c.width()))
        })
        .collect()
}

/// The float32 column of every reward term the spec names, in its order.
fn reward_term_columns<'a>(spec: &DatasetSpec, batch: &'a RecordBatch, path: &Path) -> Result<Vec<&'a [f32]>> {
    let terms_col: &StructArray = column(batch, col::REWARD_TERMS, path)?;
    let mut terms = Vec::with_capacity(spec.reward_terms.len());
    for name in &spec.reward_terms {
        let c = terms_col
            .column_by_name(name)
            .and_then(|c| c.as_any().downcast_ref::<Float32Array>())
            .ok_or_else(|| Error::invalid(path, format!("reward_terms.{name}"), "field is missing or not float32"))?;
        terms.push(&c.values()[..]);
    }
    Ok(terms)
}

/// The episode that batch rows `a..b` (one id) belong to: the last one of `out` if they continue
/// it, else a new one pushed for them. Their source must be the episode's.
fn episode_for<'o>(
    out: &'o mut Vec<PartEpisode>,
    cols: &BatchColumns,
    a: usize,
    b: usize,
    path: &Path,
) -> Result<&'o mut PartEpisode> {
    let id = cols.ids[a];
    let base = out.last().filter(|p| p.episode.episode_id == id).map_or(0, |p| p.steps.len());
    let src = parse_source(cols.source, a, b, id, base, path)?;
    if out.last().is_none_or(|p| p.episode.episode_id != id) {
        out.push(PartEpisode {
            episode: Episode {
                episode_id: id,
                source: Some(src),
                reward_terms: vec![Vec::new(); cols.terms.len()],
                qpos: cols.qpos.map(|_| Vec::new()),
                qvel: cols.qvel.map(|_| Vec::new()),
                infos: vec![Vec::new(); cols.infos.len()],
                ..Episode::default()
            },
            steps: Vec::new(),
        });
    }
    let pe = out.last_mut().expect("pushed above");
    if pe.episode.source != Some(src) {
        return Err(bad_row(path, id, base as u64, "source changes inside the episode"));
    }
    Ok(pe)
}

fn bad_row(path: &Path, episode: u64, row: u64, reason: impl Into<String>) -> Error {
    Error::BadRow { path: path.to_path_buf(), episode, row, reason: reason.into() }
}

/// The one source of batch rows `a..b` (all of one episode, whose row `base` is batch row `a`).
fn parse_source(col: &StringArray, a: usize, b: usize, id: u64, base: usize, path: &Path) -> Result<Source> {
    let first = col.value(a);
    let src = match first {
        "sim" => Source::Sim,
        "hardware" => Source::Hardware,
        other => {
            return Err(bad_row(
                path,
                id,
                base as u64,
                format!("source is {other:?}, expected \"sim\" or \"hardware\""),
            ));
        }
    };
    if let Some(i) = (a..b).find(|&i| col.value(i) != first) {
        return Err(bad_row(path, id, (base + i - a) as u64, "source changes inside the episode"));
    }
    Ok(src)
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow_array::{
        DictionaryArray,
        types::{Int8Type, UInt32Type},
    };

    #[test]
    fn every_string_encoding_reads_as_utf8() {
        let path = Path::new("part.parquet");
        let want = ["walk", "turn", "walk"];
        let encodings: Vec<ArrayRef> = vec![
            Arc::new(LargeStringArray::from(want.to_vec())),
            Arc::new(StringViewArray::from(want.to_vec())),
            Arc::new(want.into_iter().collect::<DictionaryArray<Int8Type>>()),
            Arc::new(want.into_iter().collect::<DictionaryArray<UInt32Type>>()),
        ];
        for a in encodings {
            let got = conform_array(&a, &DataType::Utf8, "source.recipe", path).unwrap();
            let got = got
                .as_any()
                .downcast_ref::<StringArray>()
                .unwrap_or_else(|| panic!("{} not read as Utf8", a.data_type()));
            assert_eq!(got.iter().flatten().collect::<Vec<_>>(), want, "{}", a.data_type());
        }
        let numbers: ArrayRef = Arc::new(Float64Array::from(vec![1.0]));
        let e = conform_array(&numbers, &DataType::Utf8, "source.recipe", path).unwrap_err().to_string();
        assert!(e.contains("part.parquet") && e.contains("source.recipe") && e.contains("Float64"), "{e}");
    }
}

//! The Arrow schema of a transition row, built from a `DatasetSpec`. This is the one place the column
//! names, types and order are defined; `schemas/transition.json` mirrors it (a test keeps them equal).
use std::sync::Arc;

use arrow_schema::{DataType, Field, Fields, Schema, SchemaRef};

use crate::record::DatasetSpec;

/// Version of the on-disk layout (columns, manifest). Bump it when either changes incompatibly.
pub const SCHEMA_VERSION: u32 = 1;

/// Parquet key-value metadata keys written into every part.
pub const META_SCHEMA_VERSION: &str = "cassette.schema_version";
pub const META_SPEC: &str = "cassette.spec";

/// Column names, in schema order.
pub mod col {
    pub const EPISODE_ID: &str = "episode_id";
    pub const STEP: &str = "step";
    pub const TIME: &str = "time";
    pub const OBSERVATIONS: &str = "observations";
    pub const ACTIONS: &str = "actions";
    pub const NEXT_OBSERVATIONS: &str = "next_observations";
    pub const REWARDS: &str = "rewards";
    pub const REWARD_TERMS: &str = "reward_terms";
    pub const TERMINALS: &str = "terminals";
    pub const TIMEOUTS: &str = "timeouts";
    pub const COMMAND_SPEED: &str = "command_speed";
    pub const COMMAND_TURN_RATE: &str = "command_turn_rate";
    pub const PERTURBED: &str = "perturbed";
    pub const SOURCE: &str = "source";
    pub const QPOS: &str = "qpos";
    pub const QVEL: &str = "qvel";
    pub const INFOS: &str = "infos";
}

/// Name of the child field of every fixed-size list column (Arrow's conventional "item").
pub const LIST_ITEM: &str = "item";

/// The fixed-size list type used for vector columns. Items are non-nullable: every value is present.
pub fn vector_type(item: DataType, size: usize) -> DataType {
    DataType::FixedSizeList(Arc::new(Field::new(LIST_ITEM, item, false)), size as i32)
}

/// The struct type of the `reward_terms` column: one non-nullable f32 field per term, in spec order.
pub fn reward_terms_type(spec: &DatasetSpec) -> DataType {
    let fields: Fields = spec.reward_terms.iter().map(|n| Field::new(n, DataType::Float32, false)).collect();
    DataType::Struct(fields)
}

/// The struct type of the `infos` column: one fixed-size float64 list per `spec.infos` entry.
pub fn infos_type(spec: &DatasetSpec) -> DataType {
    let fields: Fields =
        spec.infos.iter().map(|c| Field::new(&c.name, vector_type(DataType::Float64, c.width()), false)).collect();
    DataType::Struct(fields)
}

/// The Arrow schema of one transition row for `spec`. No column is nullable. `qpos`/`qvel` exist
/// only when the spec gives their widths (sim data), `infos` only when the spec names some.
pub fn arrow_schema(spec: &DatasetSpec) -> SchemaRef {
    let f = |name: &str, dt: DataType| Field::new(name, dt, false);
    let mut fields = vec![
        f(col::EPISODE_ID, DataType::UInt64),
        f(col::STEP, DataType::UInt32),
        f(col::TIME, DataType::Float64),
        f(col::OBSERVATIONS, vector_type(DataType::Float32, spec.obs_dim())),
        f(col::ACTIONS, vector_type(DataType::Float32, spec.act_dim())),
        f(col::NEXT_OBSERVATIONS, vector_type(DataType::Float32, spec.obs_dim())),
        f(col::REWARDS, DataType::Float32),
        f(col::REWARD_TERMS, reward_terms_type(spec)),
        f(col::TERMINALS, DataType::Boolean),
        f(col::TIMEOUTS, DataType::Boolean),
        f(col::COMMAND_SPEED, DataType::Float32),
        f(col::COMMAND_TURN_RATE, DataType::Float32),
        f(col::PERTURBED, DataType::Boolean),
        f(col::SOURCE, DataType::Utf8),
    ];
    if let Some(n) = spec.qpos_dim {
        fields.push(f(col::QPOS, vector_type(DataType::Float64, n)));
    }
    if let Some(n) = spec.qvel_dim {
        fields.push(f(col::QVEL, vector_type(DataType::Float64, n)));
    }
    if !spec.infos.is_empty() {
        fields.push(f(col::INFOS, infos_type(spec)));
    }
    Arc::new(Schema::new(fields))
}

/// The first difference between a file's schema and the expected one, as (column, reason).
/// Columns are matched by name so the message names the column that differs. What other
/// writers (pyarrow, polars, DuckDB) vary is accepted: column order, nullable flags (nulls are
/// refused when the values are read), the name of a list's child (`item`, `element`), variable
/// lists for fixed-size ones (each row's length is checked when read) and string encodings.
pub fn schema_mismatch(expected: &Schema, found: &Schema) -> Option<(String, String)> {
    for want in expected.fields() {
        let Ok(got) = found.field_with_name(want.name()) else {
            return Some((want.name().clone(), format!("column is missing (expected {})", want.data_type())));
        };
        if !compatible(want.data_type(), got.data_type()) {
            return Some((
                want.name().clone(),
                format!("has type {}, the manifest spec says {}", got.data_type(), want.data_type()),
            ));
        }
    }
    for got in found.fields() {
        if expected.field_with_name(got.name()).is_err() {
            return Some((got.name().clone(), "column is not in the manifest spec".into()));
        }
    }
    None
}

/// Whether values of type `got` can be read as `want` without loss (see `schema_mismatch`).
pub fn compatible(want: &DataType, got: &DataType) -> bool {
    use DataType::*;
    match (want, got) {
        (a, b) if a == b => true,
        (FixedSizeList(w, n), FixedSizeList(g, m)) => n == m && compatible(w.data_type(), g.data_type()),
        (FixedSizeList(w, _), List(g) | LargeList(g)) => compatible(w.data_type(), g.data_type()),
        (Struct(w), Struct(g)) => {
            w.len() == g.len()
                && w.iter().all(|f| g.find(f.name()).is_some_and(|(_, h)| compatible(f.data_type(), h.data_type())))
        }
        (Utf8, LargeUtf8 | Utf8View) => true,
        (Utf8, Dictionary(_, v)) => matches!(**v, Utf8 | LargeUtf8 | Utf8View),
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::synthetic::synthetic_spec;
    use serde_json::Value;

    /// Builds the Arrow schema that `schemas/transition.json` describes for `spec`.
    fn schema_from_json(doc: &Value, spec: &DatasetSpec) -> Schema {
        let prim = |s: &str| match s {
            "uint64" => DataType::UInt64,
            "uint32" => DataType::UInt32,
            "float64" => DataType::Float64,
            "float32" => DataType::Float32,
            "bool" => DataType::Boolean,
            "string" => DataType::Utf8,
            other => panic!("unknown type {other} in schemas/transition.json"),
        };
        let size = |s: &str| match s {
            "obs_dim" => Some(spec.obs_dim()),
            "act_dim" => Some(spec.act_dim()),
            "qpos_dim" => spec.qpos_dim,
            "qvel_dim" => spec.qvel_dim,
            other => panic!("unknown size {other}"),
        };
        let mut fields = vec![];
        for c in doc["columns"].as_array().unwrap() {
            let name = c["name"].as_str().unwrap();
            if let Some(key) = c.get("present_when").and_then(Value::as_str) {
                let present = if key == "infos" { !spec.infos.is_empty() } else { size(key).is_some() };
                if !present {
                    continue;
                }
            }
            let ty = &c["type"];
            let dt = match ty {
                Value::String(s) => prim(s),
                Value::Object(o) if o.contains_key("fixed_size_list") => {
                    let item = prim(o["fixed_size_list"].as_str().unwrap());
                    vector_type(item, size(o["size"].as_str().unwrap()).unwrap())
                }
                Value::Object(o) if o.contains_key("struct") && o["fields"] == "reward_terms" => {
                    let item = prim(o["struct"].as_str().unwrap());
                    DataType::Struct(spec.reward_terms.iter().map(|n| Field::new(n, item.clone(), false)).collect())
                }
                Value::Object(o) if o.contains_key("struct") && o["fields"] == "infos" => {
                    let item = prim(o["struct"]["fixed_size_list"].as_str().unwrap());
                    let fields =
                        spec.infos.iter().map(|i| Field::new(&i.name, vector_type(item.clone(), i.width()), false));
                    DataType::Struct(fields.collect())
                }
                other => panic!("bad type {other}"),
            };
            fields.push(Field::new(name, dt, c["nullable"].as_bool().unwrap()));
        }
        Schema::new(fields)
    }

    #[test]
    fn json_schema_file_matches_arrow_schema() {
        let doc: Value = serde_json::from_str(include_str!("../../../../schemas/transition.json")).unwrap();
        assert_eq!(doc["schema_version"], SCHEMA_VERSION);
        for with_q in [false, true] {
            let spec = synthetic_spec(49, 10, with_q);
            assert_eq!(schema_from_json(&doc, &spec), *arrow_schema(&spec), "qpos/qvel present: {with_q}");
        }
        let mut spec = synthetic_spec(4, 2, true);
        spec.infos = vec![crate::record::InfoColumn::new("goal", vec![crate::record::Dim::new("goal_x", "m"); 2])];
        assert_eq!(schema_from_json(&doc, &spec), *arrow_schema(&spec), "with infos");
    }

    #[test]
    fn mismatch_names_the_column() {
        let a = arrow_schema(&synthetic_spec(49, 10, false));
        let b = arrow_schema(&synthetic_spec(48, 10, false));
        let (col, reason) = schema_mismatch(&a, &b).unwrap();
        assert_eq!(col, "observations");
        assert!(reason.contains("48"), "{reason}");
        let c = arrow_schema(&synthetic_spec(49, 10, true));
        assert_eq!(schema_mismatch(&a, &c).unwrap().0, "qpos");
        assert_eq!(schema_mismatch(&c, &a).unwrap().0, "qpos");
        assert!(schema_mismatch(&a, &a).is_none());
    }

    #[test]
    fn other_writers_list_names_nullability_and_variable_lists_are_compatible() {
        let want = vector_type(DataType::Float32, 3);
        let element = DataType::FixedSizeList(Arc::new(Field::new("element", DataType::Float32, true)), 3);
        let list = DataType::List(Arc::new(Field::new("element", DataType::Float32, true)));
        assert!(compatible(&want, &element) && compatible(&want, &list));
        assert!(!compatible(&want, &vector_type(DataType::Float32, 4)));
        assert!(!compatible(&want, &DataType::List(Arc::new(Field::new("item", DataType::Float64, true)))));
        assert!(compatible(&DataType::Utf8, &DataType::LargeUtf8) && !compatible(&DataType::Utf8, &DataType::Binary));
        let spec = synthetic_spec(4, 2, false);
        let shuffled: Vec<_> =
            arrow_schema(&spec).fields().iter().rev().map(|f| f.as_ref().clone().with_nullable(true)).collect();
        assert!(schema_mismatch(&arrow_schema(&spec), &Schema::new(shuffled)).is_none());
    }
}

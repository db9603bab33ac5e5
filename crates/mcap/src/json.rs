//! Messages with message encoding "json": one JSON object per message (the schema, if any, is a
//! JSON Schema and only documents it).
use std::sync::Arc;

use super::cdr::DecodeError;
use super::value::Value;

pub fn decode(data: &[u8]) -> Result<Value, DecodeError> {
    let v: serde_json::Value = serde_json::from_slice(data).map_err(|e| DecodeError {
        field: String::new(),
        offset: e.column(),
        reason: format!("invalid JSON: {e}"),
    })?;
    Ok(convert(v))
}

/// A tree as JSON (bytes as a list of numbers, non-finite floats as null), for dumps and `--json`.
pub fn to_json(v: &Value) -> serde_json::Value {
    use serde_json::Value as J;
    match v {
        Value::Null => J::Null,
        Value::Bool(b) => J::Bool(*b),
        Value::I64(x) => J::from(*x),
        Value::U64(x) => J::from(*x),
        Value::F32(x) => serde_json::Number::from_f64(*x as f64).map_or(J::Null, J::Number),
        Value::F64(x) => serde_json::Number::from_f64(*x).map_or(J::Null, J::Number),
        Value::String(s) => J::String(s.clone()),
        Value::Bytes(b) => J::Array(b.iter().map(|&x| J::from(x)).collect()),
        Value::Array(items) => J::Array(items.iter().map(to_json).collect()),
        Value::Struct(fields) => J::Object(fields.iter().map(|(k, v)| (k.to_string(), to_json(v))).collect()),
    }
}

fn convert(v: serde_json::Value) -> Value {
    use serde_json::Value as J;
    match v {
        J::Null => Value::Null,
        J::Bool(b) => Value::Bool(b),
        J::Number(n) => match (n.as_i64(), n.as_u64()) {
            (Some(i), _) => Value::I64(i),
            (None, Some(u)) => Value::U64(u),
            _ => Value::F64(n.as_f64().unwrap_or(f64::NAN)),
        },
        J::String(s) => Value::String(s),
        J::Array(items) => Value::Array(items.into_iter().map(convert).collect()),
        J::Object(map) => Value::Struct(map.into_iter().map(|(k, v)| (Arc::from(k.as_str()), convert(v))).collect()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_messages_decode_to_trees_and_bad_json_is_an_error() {
        let v = decode(br#"{"header":{"stamp":{"sec":3,"nanosec":500000000}},"position":[1.5,-2],"ok":true}"#).unwrap();
        assert_eq!(v.get("header.stamp").unwrap().as_f64(), Some(3.5));
        assert_eq!(v.get("position").unwrap().to_f64s().unwrap(), [1.5, -2.0]);
        assert_eq!(v.get("ok"), Some(&Value::Bool(true)));
        assert!(decode(b"{\"a\":").unwrap_err().reason.contains("invalid JSON"));
    }
}

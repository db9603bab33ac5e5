//! A decoded message as a tree. Field names are shared with the schema (`Arc<str>`), so building
//! a tree allocates values, not names. Depends on nothing else in the crate (the fuzz crate
//! includes it by path).
use std::sync::Arc;

#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Bool(bool),
    I64(i64),
    U64(u64),
    F32(f32),
    F64(f64),
    String(String),
    /// `uint8[]`, `byte[]` and `char[]` arrays, kept as bytes.
    Bytes(Vec<u8>),
    Array(Vec<Value>),
    Struct(Vec<(Arc<str>, Value)>),
    /// JSON `null` (JSON-encoded messages only).
    Null,
}

impl Value {
    /// The field called `name` of a struct.
    pub fn field(&self, name: &str) -> Option<&Value> {
        match self {
            Value::Struct(fields) => fields.iter().find(|(n, _)| &**n == name).map(|(_, v)| v),
            _ => None,
        }
    }

    /// Follows a path such as `pose.pose.position.x`, `name[2]` or `transforms[0].header`.
    pub fn get(&self, path: &str) -> Option<&Value> {
        let mut v = self;
        for part in path.split('.').filter(|p| !p.is_empty()) {
            let (name, index) = split_index(part)?;
            if !name.is_empty() {
                v = v.field(name)?;
            }
            if let Some(i) = index {
                v = v.index(i)?;
            }
        }
        Some(v)
    }

    pub fn index(&self, i: usize) -> Option<&Value> {
        match self {
            Value::Array(items) => items.get(i),
            _ => None,
        }
    }

    /// A number (or bool) as f64; time-shaped structs give seconds: ROS 2's `sec`/`nanosec`,
    /// ROS 1's `secs`/`nsecs`, protobuf's `google.protobuf.Timestamp` `seconds`/`nanos`.
    pub fn as_f64(&self) -> Option<f64> {
        Some(match self {
            Value::Bool(b) => *b as u8 as f64,
            Value::I64(x) => *x as f64,
            Value::U64(x) => *x as f64,
            Value::F32(x) => *x as f64,
            Value::F64(x) => *x,
            Value::Struct(_) => {
                let (sec, ns) = [("sec", "nanosec"), ("secs", "nsecs"), ("seconds", "nanos")]
                    .into_iter()
                    .find_map(|(s, n)| Some((self.field(s)?, self.field(n)?)))?;
                sec.as_f64()? + ns.as_f64()? * 1e-9
            }
            _ => return None,
        })
    }

    pub fn as_str(&self) -> Option<&str> {
        match self {
            Value::String(s) => Some(s),
            _ => None,
        }
    }

    /// Appends every number inside, in field order, as the compiled extractor does: time-shaped
    /// structs as seconds, strings skipped.
    pub fn numbers(&self, out: &mut Vec<f64>) {
        match self {
            Value::Array(items) => items.iter().for_each(|v| v.numbers(out)),
            Value::Bytes(b) => out.extend(b.iter().map(|&x| x as f64)),
            Value::Struct(fields) => match self.as_f64() {
                Some(t) => out.push(t),
                None => fields.iter().for_each(|(_, v)| v.numbers(out)),
            },
            v => out.extend(v.as_f64()),
        }
    }

    /// Every number in an array (or the one number) as f64.
    pub fn to_f64s(&self) -> Option<Vec<f64>> {
        match self {
            Value::Array(items) => items.iter().map(Value::as_f64).collect(),
            Value::Bytes(b) => Some(b.iter().map(|&x| x as f64).collect()),
            v => v.as_f64().map(|x| vec![x]),
        }
    }
}

/// `name[3]` → ("name", Some(3)); `name` → ("name", None).
pub(crate) fn split_index(part: &str) -> Option<(&str, Option<usize>)> {
    match part.find('[') {
        None => Some((part, None)),
        Some(i) => {
            let n = part[i + 1..].strip_suffix(']')?.parse().ok()?;
            Some((&part[..i], Some(n)))
        }
    }
}

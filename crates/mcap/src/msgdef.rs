//! ROS 2 `.msg` definitions as MCAP stores them (schema encoding "ros2msg"): the root message's
//! text, then each dependency after a line of `=` and a `MSG: pkg/Type` line. Parsing resolves
//! every field type to a primitive or to another message of the same [`MsgSchema`], so the CDR
//! decoder never looks names up. Constants are skipped (they are not on the wire); defaults are
//! kept as written. The same parser reads ROS 1 definitions ("ros1msg", see [`Dialect::Ros1`]).
//!
//! This file depends on nothing else in the crate, so the fuzz crate can include it by path.
use std::fmt;
use std::sync::Arc;

/// Which ROS a definition is written for. ROS 1 differs in a few names: `byte` is int8 and
/// `char` uint8, `time` and `duration` are built-in (two 32-bit words, here the messages
/// [`ROS1_TIME`] and [`ROS1_DURATION`] with fields `secs`, `nsecs` as rospy names them), and
/// `Header` carries a `seq` before its stamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Dialect {
    #[default]
    Ros2,
    Ros1,
}

/// The names ROS 1's built-in `time` and `duration` resolve to.
pub const ROS1_TIME: &str = "ros1/time";
pub const ROS1_DURATION: &str = "ros1/duration";

/// A primitive ROS 2 type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Prim {
    Bool,
    Byte,
    Char,
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
    String,
    WString,
}

impl Prim {
    pub fn parse(name: &str) -> Option<Prim> {
        Some(match name {
            "bool" => Prim::Bool,
            "byte" => Prim::Byte,
            "char" => Prim::Char,
            "int8" => Prim::I8,
            "uint8" => Prim::U8,
            "int16" => Prim::I16,
            "uint16" => Prim::U16,
            "int32" => Prim::I32,
            "uint32" => Prim::U32,
            "int64" => Prim::I64,
            "uint64" => Prim::U64,
            "float32" => Prim::F32,
            "float64" => Prim::F64,
            "string" => Prim::String,
            "wstring" => Prim::WString,
            _ => return None,
        })
    }
    fn parse_in(dialect: Dialect, name: &str) -> Option<Prim> {
        match (dialect, name) {
            (Dialect::Ros1, "byte") => Some(Prim::I8),
            (Dialect::Ros1, "char") => Some(Prim::U8),
            _ => Prim::parse(name),
        }
    }
    /// Size and CDR alignment in bytes; 0 for the variable-length strings.
    pub fn size(self) -> usize {
        match self {
            Prim::Bool | Prim::Byte | Prim::Char | Prim::I8 | Prim::U8 => 1,
            Prim::I16 | Prim::U16 => 2,
            Prim::I32 | Prim::U32 | Prim::F32 => 4,
            Prim::I64 | Prim::U64 | Prim::F64 => 8,
            Prim::String | Prim::WString => 0,
        }
    }
    pub fn is_numeric(self) -> bool {
        !matches!(self, Prim::String | Prim::WString)
    }
    /// The ROS 2 spelling.
    pub fn name(self) -> &'static str {
        match self {
            Prim::Bool => "bool",
            Prim::Byte => "byte",
            Prim::Char => "char",
            Prim::I8 => "int8",
            Prim::U8 => "uint8",
            Prim::I16 => "int16",
            Prim::U16 => "uint16",
            Prim::I32 => "int32",
            Prim::U32 => "uint32",
            Prim::I64 => "int64",
            Prim::U64 => "uint64",
            Prim::F32 => "float32",
            Prim::F64 => "float64",
            Prim::String => "string",
            Prim::WString => "wstring",
        }
    }
}

/// Most field paths [`MsgSchema::field_paths`] lists (a listing, not a limit on decoding).
pub const MAX_LISTED: usize = 400;

/// A field's base type: a primitive or a message (an index into [`MsgSchema::msgs`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldType {
    Prim(Prim),
    Msg(usize),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Array {
    /// A single value.
    None,
    /// `T[N]`: N values, no length prefix.
    Fixed(usize),
    /// `T[<=N]`: length-prefixed, at most N.
    Bounded(usize),
    /// `T[]`: length-prefixed.
    Unbounded,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    pub name: Arc<str>,
    pub ty: FieldType,
    pub array: Array,
    /// `string<=N`: the bound on each string's length.
    pub string_bound: Option<usize>,
    /// The default value as written in the definition (`float64 w 1.0`).
    pub default: Option<String>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct MsgDef {
    /// Full name, `pkg/msg/Type` (or `pkg/srv/Type_Request` for service parts).
    pub name: String,
    pub fields: Vec<Field>,
}

/// A root message and every message it uses, with all names resolved.
#[derive(Debug, Clone, PartialEq)]
pub struct MsgSchema {
    pub msgs: Vec<MsgDef>,
    /// Index of the root message (always 0).
    pub root: usize,
    pub dialect: Dialect,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SchemaError {
    /// The message whose definition is at fault.
    pub msg: String,
    /// 1-based line in the schema text, 0 when the fault is not on one line.
    pub line: usize,
    pub reason: String,
}

impl fmt::Display for SchemaError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line > 0 {
            write!(f, "definition of {} (schema line {}): {}", self.msg, self.line, self.reason)
        } else {
            write!(f, "definition of {}: {}", self.msg, self.reason)
        }
    }
}
impl std::error::Error for SchemaError {}

/// Definitions that rosbag2 sometimes leaves out of a schema because every ROS 2 install has them.
const BUILTIN: &[(&str, &str)] = &[
    ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n"),
    ("builtin_interfaces/Duration", "int32 sec\nuint32 nanosec\n"),
    ("std_msgs/Header", "builtin_interfaces/Time stamp\nstring frame_id\n"),
    // Jazzy spells client_gid char[16], Iron uint8[16]; both are 16 bytes on the wire.
    (
        "service_msgs/ServiceEventInfo",
        "uint8 event_type\nbuiltin_interfaces/Time stamp\nchar[16] client_gid\nint64 sequence_number\n",
    ),
];

/// Whether `name` (`pkg/msg/Type` or `pkg/Type`) is a ROS 2 definition the resolver supplies
/// when a schema leaves it out.
pub(crate) fn is_builtin(name: &str) -> bool {
    let key = short_key(name);
    BUILTIN.iter().any(|(n, _)| *n == key)
}

/// ROS 1's built-ins, used whether or not a schema spells them out.
const BUILTIN_ROS1: &[(&str, &str)] = &[
    (ROS1_TIME, "uint32 secs\nuint32 nsecs\n"),
    (ROS1_DURATION, "int32 secs\nint32 nsecs\n"),
    ("std_msgs/Header", "uint32 seq\ntime stamp\nstring frame_id\n"),
];

/// Deepest message nesting accepted, so a hostile schema cannot exhaust the decoder's stack.
pub const MAX_DEPTH: usize = 64;

/// Most fields one message of a type may hold with its nested messages (and fixed-length arrays
/// of them) expanded, arrays of other lengths counted once: a type that uses another many times
/// over at many levels grows as the power of its depth.
pub const MAX_FIELDS: usize = 1 << 16;

/// `pkg/msg/Type` or `pkg/Type` → `pkg/Type` (the key names are compared by).
pub fn short_key(name: &str) -> String {
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        [pkg, _, ty] => format!("{pkg}/{ty}"),
        _ => name.to_string(),
    }
}

/// A section of the schema text: its name, its first line number, its lines.
struct Section<'a> {
    name: String,
    first_line: usize,
    lines: Vec<&'a str>,
}

fn sections<'a>(root_name: &str, text: &'a str) -> Result<Vec<Section<'a>>, SchemaError> {
    let mut out = vec![Section { name: root_name.to_string(), first_line: 1, lines: Vec::new() }];
    let mut expect_header = false;
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.len() >= 3 && t.bytes().all(|b| b == b'=') {
            expect_header = true;
            continue;
        }
        if expect_header {
            if t.is_empty() {
                continue;
            }
            let Some(name) = t.strip_prefix("MSG:") else {
                return Err(SchemaError {
                    msg: root_name.into(),
                    line: i + 1,
                    reason: format!("expected `MSG: pkg/Type` after a line of '=', found `{t}`"),
                });
            };
            out.push(Section { name: name.trim().to_string(), first_line: i + 2, lines: Vec::new() });
            expect_header = false;
            continue;
        }
        out.last_mut().expect("root section").lines.push(line);
    }
    Ok(out)
}

/// A field line before its type is resolved.
struct RawField<'a> {
    type_name: &'a str,
    field: Field,
    line: usize,
}

/// Strips a `#` comment, leaving `#` inside quotes alone.
fn strip_comment(line: &str) -> &str {
    let mut quote: Option<char> = None;
    for (i, c) in line.char_indices() {
        match (quote, c) {
            (None, '#') => return &line[..i],
            (None, '"' | '\'') => quote = Some(c),
            (Some(q), c) if c == q => quote = None,
            _ => {}
        }
    }
    line
}

fn parse_usize(s: &str) -> Option<usize> {
    s.trim().parse::<usize>().ok()
}

/// Parses `uint8`, `string<=10`, `Type[]`, `pkg/Type[<=3]`, `float64[9]`.
fn parse_type(tok: &str) -> Result<(&str, Array, Option<usize>), String> {
    let (base, array) = match tok.find('[') {
        None => (tok, Array::None),
        Some(i) => {
            let inner = tok[i + 1..].strip_suffix(']').ok_or_else(|| format!("unclosed array bracket in `{tok}`"))?;
            let array = if inner.is_empty() {
                Array::Unbounded
            } else if let Some(n) = inner.strip_prefix("<=") {
                Array::Bounded(parse_usize(n).ok_or_else(|| format!("bad array bound in `{tok}`"))?)
            } else {
                Array::Fixed(parse_usize(inner).ok_or_else(|| format!("bad array size in `{tok}`"))?)
            };
            (&tok[..i], array)
        }
    };
    let (base, string_bound) = match base.split_once("<=") {
        Some((b, n)) if b == "string" || b == "wstring" => {
            (b, Some(parse_usize(n).ok_or_else(|| format!("bad string bound in `{tok}`"))?))
        }
        Some(_) => return Err(format!("only strings take a `<=` bound: `{tok}`")),
        None => (base, None),
    };
    if base.is_empty() {
        return Err(format!("missing type name in `{tok}`"));
    }
    Ok((base, array, string_bound))
}

fn is_ident(s: &str) -> bool {
    let mut chars = s.chars();
    chars.next().is_some_and(|c| c.is_ascii_alphabetic()) && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

fn parse_fields<'a>(msg: &str, first_line: usize, lines: &[&'a str]) -> Result<Vec<RawField<'a>>, SchemaError> {
    let mut out = Vec::new();
    for (i, raw) in lines.iter().enumerate() {
        let line_no = first_line + i;
        let err = |reason: String| SchemaError { msg: msg.to_string(), line: line_no, reason };
        let line = strip_comment(raw).trim();
        if line.is_empty() {
            continue;
        }
        let (type_tok, rest) = line
            .split_once(char::is_whitespace)
            .ok_or_else(|| err(format!("`{line}` has a type but no field name")))?;
        let rest = rest.trim_start();
        let name_end = rest.find(|c: char| c.is_whitespace() || c == '=').unwrap_or(rest.len());
        let name = &rest[..name_end];
        let after = rest[name_end..].trim_start();
        if after.starts_with('=') {
            // A constant (`uint8 OK=0`): not part of the wire format.
            continue;
        }
        if !is_ident(name) {
            return Err(err(format!("`{name}` is not a valid field name")));
        }
        let (type_name, array, string_bound) = parse_type(type_tok).map_err(err)?;
        let default = (!after.is_empty()).then(|| after.to_string());
        let field = Field {
            name: Arc::from(name),
            ty: FieldType::Prim(Prim::Bool), // resolved later
            array,
            string_bound,
            default,
        };
        out.push(RawField { type_name, field, line: line_no });
    }
    Ok(out)
}

/// The message types one definition uses, as `pkg/Type` keys in field order (not recursive).
pub fn dependencies(name: &str, def: &str) -> Result<Vec<String>, SchemaError> {
    let lines: Vec<&str> = def.lines().collect();
    let pkg = name.split('/').next().unwrap_or("");
    let mut out = Vec::new();
    for rf in parse_fields(name, 1, &lines)? {
        if Prim::parse(rf.type_name).is_none() {
            out.push(resolve_key(Dialect::Ros2, pkg, rf.type_name));
        }
    }
    Ok(out)
}

/// ROS resolves `Header` to std_msgs, other bare names to the user's package.
fn resolve_key(dialect: Dialect, pkg: &str, type_name: &str) -> String {
    if dialect == Dialect::Ros1 && matches!(type_name, "time" | "duration") {
        if type_name == "time" { ROS1_TIME } else { ROS1_DURATION }.to_string()
    } else if type_name.contains('/') {
        short_key(type_name)
    } else if type_name == "Header" {
        "std_msgs/Header".to_string()
    } else {
        format!("{pkg}/{type_name}")
    }
}

impl MsgSchema {
    /// Parses the schema text stored for a channel whose schema is named `name`
    /// (`pkg/msg/Type`). A service event schema (`pkg/srv/X_Event` whose text is the `.srv`
    /// request `---` response) is expanded into the event message rosbag2 records.
    pub fn parse(name: &str, text: &str) -> Result<MsgSchema, SchemaError> {
        let mut secs = sections(name, text)?;
        let mut extra: Vec<(String, String)> = Vec::new();
        if let Some(sep) = secs[0].lines.iter().position(|l| strip_comment(l).trim() == "---") {
            let Some(base) = name.strip_suffix("_Event").filter(|_| name.contains("/srv/")) else {
                return Err(SchemaError {
                    msg: name.into(),
                    line: secs[0].first_line + sep,
                    reason: "a `---` separator (a .srv or .action definition) is only understood for service event schemas named pkg/srv/Name_Event".into(),
                });
            };
            let root = &mut secs[0];
            let response = root.lines.split_off(sep + 1);
            root.lines.pop();
            let request = std::mem::take(&mut root.lines);
            let (req, resp) = (format!("{base}_Request"), format!("{base}_Response"));
            let first = root.first_line;
            root.lines = Vec::new();
            extra.push((
                name.to_string(),
                format!("service_msgs/ServiceEventInfo info\n{req}[<=1] request\n{resp}[<=1] response\n"),
            ));
            secs.push(Section { name: req, first_line: first, lines: request });
            secs.push(Section { name: resp, first_line: first + sep + 1, lines: response });
        }
        let root_override = extra.iter().find(|(n, _)| n == name).map(|(_, t)| t.clone());
        let mut sources: Vec<(String, usize, Vec<String>)> = secs
            .into_iter()
            .map(|s| (s.name, s.first_line, s.lines.into_iter().map(str::to_string).collect()))
            .collect();
        if let Some(t) = root_override {
            sources[0].1 = 0;
            sources[0].2 = t.lines().map(str::to_string).collect();
        }
        Resolver::new(sources, Dialect::Ros2).run()
    }

    /// Parses a ROS 1 "ros1msg" schema (`pkg/Type`, the `gendeps --cat` layout: the root's text,
    /// then `MSG: pkg/Type` sections).
    pub fn parse_ros1(name: &str, text: &str) -> Result<MsgSchema, SchemaError> {
        let sources = sections(name, text)?
            .into_iter()
            .map(|s| (s.name, s.first_line, s.lines.into_iter().map(str::to_string).collect()))
            .collect();
        Resolver::new(sources, Dialect::Ros1).run()
    }

    /// Resolves `.msg` field lists given as (name, first line, lines), the root first: how
    /// another schema language ("ros2idl") becomes a ROS 2 schema.
    pub(crate) fn from_sources(sources: Vec<(String, usize, Vec<String>)>) -> Result<MsgSchema, SchemaError> {
        Resolver::new(sources, Dialect::Ros2).run()
    }

    pub fn root(&self) -> &MsgDef {
        &self.msgs[self.root]
    }

    /// The two field types of a Time/Duration message (ROS 2's or ROS 1's built-in), None for
    /// other messages. A path naming one reads as seconds.
    pub fn time_prims(&self, msg: usize) -> Option<[Prim; 2]> {
        let def = &self.msgs[msg];
        let key = short_key(&def.name);
        let named = matches!(
            key.as_str(),
            "builtin_interfaces/Time" | "builtin_interfaces/Duration" | ROS1_TIME | ROS1_DURATION
        );
        match def.fields.as_slice() {
            [a, b] if named => match (a.ty, b.ty, a.array, b.array) {
                (FieldType::Prim(x), FieldType::Prim(y), Array::None, Array::None)
                    if x.is_numeric() && y.is_numeric() =>
                {
                    Some([x, y])
                }
                _ => None,
            },
            _ => None,
        }
    }

    /// Every leaf a field path can name, as `path: type` (`header.stamp: time`,
    /// `position: float64[]`, `points[].x: float64`); times are leaves.
    pub fn field_paths(&self) -> Vec<String> {
        let mut out = Vec::new();
        self.list(self.root, "", &mut out);
        out
    }

    fn list(&self, msg: usize, prefix: &str, out: &mut Vec<String>) {
        for f in &self.msgs[msg].fields {
            if out.len() >= MAX_LISTED {
                return;
            }
            let dims = match f.array {
                Array::None => String::new(),
                Array::Fixed(n) => format!("[{n}]"),
                Array::Bounded(n) => format!("[<={n}]"),
                Array::Unbounded => "[]".into(),
            };
            let path = format!("{prefix}{}", f.name);
            match f.ty {
                FieldType::Prim(p) => out.push(format!("{path}: {}{dims}", p.name())),
                FieldType::Msg(m) if self.time_prims(m).is_some() => {
                    let what = if self.msgs[m].name.ends_with("uration") { "duration" } else { "time" };
                    out.push(format!("{path}: {what}{dims}"))
                }
                FieldType::Msg(m) if dims.is_empty() => self.list(m, &format!("{path}."), out),
                FieldType::Msg(m) => self.list(m, &format!("{path}{dims}."), out),
            }
        }
    }

    /// The fields of one message of type `msg` with its nested messages expanded (saturating; each
    /// type counted once, the types form no cycle).
    fn expanded(&self, msg: usize, memo: &mut Vec<Option<usize>>) -> usize {
        if let Some(n) = memo[msg] {
            return n;
        }
        let mut n = 1usize;
        for f in &self.msgs[msg].fields {
            let one = match f.ty {
                FieldType::Prim(_) => 1,
                FieldType::Msg(m) => self.expanded(m, memo),
            };
            n = n.saturating_add(match (f.array, f.ty) {
                (Array::Fixed(len), FieldType::Msg(_)) => one.saturating_mul(len).saturating_add(1),
                (Array::None, _) => one,
                _ => one.saturating_add(1),
            });
        }
        memo[msg] = Some(n);
        n
    }

    /// Names of every message in the schema (root first), as `pkg/msg/Type` or as written.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.msgs.iter().map(|m| m.name.as_str())
    }
}

/// Resolves field types section by section, pulling in built-in definitions when a schema omits
/// them, and rejects cycles and unknown types.
struct Resolver {
    sources: Vec<(String, usize, Vec<String>)>,
    msgs: Vec<MsgDef>,
    keys: Vec<String>,
    /// `loading[i]`: message i is an ancestor of the one being loaded (a reference to it is a cycle).
    loading: Vec<bool>,
    dialect: Dialect,
}

impl Resolver {
    fn new(sources: Vec<(String, usize, Vec<String>)>, dialect: Dialect) -> Self {
        Resolver { sources, msgs: Vec::new(), keys: Vec::new(), loading: Vec::new(), dialect }
    }

    fn run(mut self) -> Result<MsgSchema, SchemaError> {
        self.load(0, 0)?;
        let schema = MsgSchema { msgs: self.msgs, root: 0, dialect: self.dialect };
        let fields = schema.expanded(schema.root, &mut vec![None; schema.msgs.len()]);
        if fields > MAX_FIELDS {
            return Err(SchemaError {
                msg: schema.root().name.clone(),
                line: 0,
                reason: format!(
                    "one message holds more than {MAX_FIELDS} fields once its nested types are expanded (a type used many times over at many levels)"
                ),
            });
        }
        Ok(schema)
    }

    /// Loads source `src` into `msgs`, returning its index.
    fn load(&mut self, src: usize, depth: usize) -> Result<usize, SchemaError> {
        let (name, first_line, lines) = self.sources[src].clone();
        if depth > MAX_DEPTH {
            return Err(SchemaError {
                msg: name,
                line: 0,
                reason: format!("messages nest deeper than {MAX_DEPTH} levels"),
            });
        }
        let idx = self.msgs.len();
        self.msgs.push(MsgDef { name: name.clone(), fields: Vec::new() });
        self.keys.push(short_key(&name));
        self.loading.push(true);
        let pkg = name.split('/').next().unwrap_or("").to_string();
        let refs: Vec<&str> = lines.iter().map(String::as_str).collect();
        let raw = parse_fields(&name, first_line.max(1), &refs)?;
        let mut fields = Vec::with_capacity(raw.len());
        for rf in raw {
            let ty = match Prim::parse_in(self.dialect, rf.type_name) {
                Some(p) => FieldType::Prim(p),
                None => {
                    let key = resolve_key(self.dialect, &pkg, rf.type_name);
                    FieldType::Msg(self.resolve(&key, &name, rf.line, depth)?)
                }
            };
            let mut f = rf.field;
            f.ty = ty;
            fields.push(f);
        }
        self.msgs[idx].fields = fields;
        self.loading[idx] = false;
        Ok(idx)
    }

    fn resolve(&mut self, key: &str, user: &str, line: usize, depth: usize) -> Result<usize, SchemaError> {
        if let Some(i) = self.keys.iter().position(|k| k == key) {
            if self.loading[i] {
                return Err(SchemaError { msg: user.into(), line, reason: format!("{key} contains itself") });
            }
            return Ok(i);
        }
        if let Some(src) = self.sources.iter().position(|(n, _, _)| short_key(n) == key) {
            return self.load(src, depth + 1);
        }
        let builtin = if self.dialect == Dialect::Ros1 { BUILTIN_ROS1 } else { BUILTIN };
        if let Some((_, text)) = builtin.iter().find(|(n, _)| *n == key) {
            self.sources.push((key.to_string(), 0, text.lines().map(str::to_string).collect()));
            return self.load(self.sources.len() - 1, depth + 1);
        }
        Err(SchemaError {
            msg: user.into(),
            line,
            reason: format!("type {key} is used but its definition is not in the schema (no `MSG: {key}` section)"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const IMU_LIKE: &str = "std_msgs/Header header # stamp\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\nuint8 OK=0\nstring<=8[<=2] tags\nint32[] data\n\n================================================================================\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n================================================================================\nMSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";

    #[test]
    fn parses_fields_arrays_defaults_and_resolves_names() {
        let s = MsgSchema::parse("my_msgs/msg/Thing", IMU_LIKE).unwrap();
        let root = s.root();
        let names: Vec<&str> = root.fields.iter().map(|f| &*f.name).collect();
        assert_eq!(names, ["header", "orientation", "orientation_covariance", "tags", "data"]);
        assert_eq!(root.fields[2].array, Array::Fixed(9));
        assert_eq!(root.fields[3].array, Array::Bounded(2));
        assert_eq!(root.fields[3].string_bound, Some(8));
        assert_eq!(root.fields[4].array, Array::Unbounded);
        let FieldType::Msg(h) = root.fields[0].ty else { panic!() };
        assert_eq!(s.msgs[h].name, "std_msgs/Header");
        // Time was not in the text: the built-in definition fills in.
        let FieldType::Msg(t) = s.msgs[h].fields[0].ty else { panic!() };
        assert_eq!(s.msgs[t].name, "builtin_interfaces/Time");
        let FieldType::Msg(q) = root.fields[1].ty else { panic!() };
        assert_eq!(s.msgs[q].fields[3].default.as_deref(), Some("1"));
    }

    #[test]
    fn short_names_resolve_in_the_same_package() {
        let text = "Inner a\nHeader h\n===\nMSG: pkg/Inner\nint8 x\n";
        let s = MsgSchema::parse("pkg/msg/Outer", text).unwrap();
        let FieldType::Msg(i) = s.root().fields[0].ty else { panic!() };
        assert_eq!(s.msgs[i].name, "pkg/Inner");
    }

    #[test]
    fn missing_types_and_cycles_are_errors_not_panics() {
        let e = MsgSchema::parse("p/msg/A", "Missing m\n").unwrap_err();
        assert!(e.reason.contains("p/Missing"), "{e}");
        assert_eq!(e.line, 1);
        let e = MsgSchema::parse("p/msg/A", "B b\n===\nMSG: p/B\nA a\n").unwrap_err();
        assert!(e.reason.contains("contains itself"), "{e}");
        for bad in ["int32", "int32[ x", "int32[x] y", "float64<=3 x", "===\nnot a header\n", "int32 9x"] {
            assert!(MsgSchema::parse("p/msg/A", bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn service_event_schema_expands_to_event_message() {
        let s =
            MsgSchema::parse("example_interfaces/srv/AddTwoInts_Event", "int64 a\nint64 b\n---\nint64 sum\n").unwrap();
        let names: Vec<&str> = s.root().fields.iter().map(|f| &*f.name).collect();
        assert_eq!(names, ["info", "request", "response"]);
        assert_eq!(s.root().fields[1].array, Array::Bounded(1));
        let FieldType::Msg(r) = s.root().fields[2].ty else { panic!() };
        assert_eq!(s.msgs[r].name, "example_interfaces/srv/AddTwoInts_Response");
        assert_eq!(&*s.msgs[r].fields[0].name, "sum");
    }

    #[test]
    fn empty_and_constant_only_messages_have_no_fields() {
        let s = MsgSchema::parse("test_msgs/msg/Constants", "bool B=true\nstring S = \"a # b\"\n").unwrap();
        assert!(s.root().fields.is_empty());
    }
}

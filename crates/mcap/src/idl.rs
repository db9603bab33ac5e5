//! ROS 2 IDL schemas (schema encoding "ros2idl"): the OMG IDL 4.2 subset that rosidl generates
//! and rosbag2 stores, every definition after a line of `=` and an `IDL: pkg/msg/Type` line, in
//! any order. Each struct becomes the `.msg` field list it stands for (`double__9` typedefs as
//! `float64[9]`, `sequence<T, N>` as `T[<=N]`, `a::b::C` as `a/b/C`), which [`MsgSchema`]
//! resolves as it does a "ros2msg" schema, so the CDR decoder and the field paths are the same.
//!
//! Read: modules, structs, typedefs, enums (a uint32 on the wire), constants and their modules
//! (not on the wire), annotations (`@verbatim`, `@default`, …, skipped), `#include`/`#pragma`
//! lines and comments. Refused with the line: unions, struct inheritance, `long double`, `any`,
//! multi-dimensional arrays and sequences of sequences (no `.msg` spelling), unknown types.
use std::collections::{HashMap, HashSet};

use super::msgdef::{MsgSchema, SchemaError, is_builtin, short_key};

/// Deepest `sequence<…>` or module nesting accepted.
const MAX_NESTING: usize = 32;

/// Parses a "ros2idl" schema for the channel schema `name` (`pkg/msg/Type`).
pub fn parse(name: &str, text: &str) -> Result<MsgSchema, SchemaError> {
    let mut items = Vec::new();
    for section in sections(name, text)? {
        let tokens = tokenize(name, text, section)?;
        Parser { schema: name, tokens: &tokens, at: 0, modules: Vec::new(), items: &mut items }.definitions(0)?;
    }
    let mut table = Table::default();
    for item in &items {
        let key = item.path.join("/");
        // rosidl writes a package's `typedef double double__36[36];` into the IDL of each message
        // that uses it, so one schema repeats it; the same typedef again is no conflict.
        let same_typedef = match (&item.kind, table.typedefs.get(&key)) {
            (ItemKind::Typedef(t), Some(old)) => t.ty == old.ty && t.dims == old.dims,
            _ => false,
        };
        if !table.named.insert(key.clone()) && !same_typedef {
            return Err(SchemaError { msg: name.into(), line: item.line, reason: format!("{key} is defined twice") });
        }
        match &item.kind {
            ItemKind::Typedef(t) => {
                table.typedefs.insert(key, t.clone());
            }
            ItemKind::Enum => {
                table.enums.insert(key);
            }
            ItemKind::Struct(_) => {}
        }
    }
    let mut sources: Vec<(String, usize, Vec<String>)> = Vec::new();
    for item in &items {
        let ItemKind::Struct(members) = &item.kind else { continue };
        let scope = &item.path[..item.path.len() - 1];
        let mut lines = Vec::with_capacity(members.len());
        for m in members {
            lines.push(format!("{} {}", table.msg_type(name, scope, &m.ty, &m.dims, m.line, 0)?, m.name));
        }
        sources.push((item.path.join("/"), item.line, lines));
    }
    let Some(root) = sources.iter().position(|(n, _, _)| *n == name || short_key(n) == short_key(name)) else {
        let have: Vec<&str> = sources.iter().map(|(n, _, _)| n.as_str()).collect();
        return Err(SchemaError {
            msg: name.into(),
            line: 0,
            reason: format!("the IDL defines no struct {name} (it defines: {})", have.join(", ")),
        });
    };
    sources.swap(0, root);
    MsgSchema::from_sources(sources)
}

/// The byte range of each definition's text, and its first line.
#[derive(Clone, Copy)]
struct Section {
    start: usize,
    end: usize,
    first_line: usize,
}

fn sections(name: &str, text: &str) -> Result<Vec<Section>, SchemaError> {
    let mut out = Vec::new();
    let (mut start, mut first_line, mut expect_header) = (0, 1, false);
    let mut offset = 0;
    for (i, line) in text.split_inclusive('\n').enumerate() {
        let t = line.trim();
        let line_start = offset;
        offset += line.len();
        if t.len() >= 3 && t.bytes().all(|b| b == b'=') {
            if line_start > start {
                out.push(Section { start, end: line_start, first_line });
            }
            expect_header = true;
            continue;
        }
        if expect_header {
            if t.is_empty() {
                continue;
            }
            if t.strip_prefix("IDL:").is_none() {
                return Err(SchemaError {
                    msg: name.into(),
                    line: i + 1,
                    reason: format!("expected `IDL: pkg/msg/Type` after a line of '=', found `{t}`"),
                });
            }
            expect_header = false;
            (start, first_line) = (offset, i + 2);
        }
    }
    if !expect_header && offset > start {
        out.push(Section { start, end: offset, first_line });
    }
    Ok(out)
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Ident(String),
    Int(u64),
    /// A number that is not a non-negative integer, a string or a character literal: only ever
    /// skipped (constant values, annotation arguments).
    Other,
    Punct(char),
    /// `::`
    Scope,
}

fn tokenize(name: &str, text: &str, s: Section) -> Result<Vec<(Tok, usize)>, SchemaError> {
    let bytes = &text.as_bytes()[s.start..s.end];
    let mut out = Vec::new();
    let (mut i, mut line) = (0, s.first_line);
    let err = |line: usize, reason: String| SchemaError { msg: name.into(), line, reason };
    let mut line_start = true;
    while i < bytes.len() {
        let c = bytes[i];
        match c {
            b'\n' => {
                line += 1;
                line_start = true;
                i += 1;
                continue;
            }
            c if c.is_ascii_whitespace() => {
                i += 1;
                continue;
            }
            b'#' if line_start => {
                // A preprocessor line (#include, #pragma): nothing rosidl writes there matters.
                while i < bytes.len() && bytes[i] != b'\n' {
                    i += 1;
                }
            }
            b'/' if bytes.get(i + 1) == Some(&b'/') => {
                while i < bytes.len() && bytes[i] != b'\n' {
                    i += 1;
                }
            }
            b'/' if bytes.get(i + 1) == Some(&b'*') => {
                let open = line;
                i += 2;
                loop {
                    match bytes.get(i) {
                        None => return Err(err(open, "a /* comment is never closed".into())),
                        Some(b'*') if bytes.get(i + 1) == Some(&b'/') => break i += 2,
                        Some(b'\n') => line += 1,
                        _ => {}
                    }
                    i += 1;
                }
            }
            b'"' | b'\'' => {
                let open = line;
                i += 1;
                loop {
                    match bytes.get(i) {
                        None => return Err(err(open, "a quoted literal is never closed".into())),
                        Some(b'\\') => i += 1,
                        Some(&q) if q == c => break,
                        Some(b'\n') => line += 1,
                        _ => {}
                    }
                    i += 1;
                }
                i += 1;
                out.push((Tok::Other, open));
            }
            b':' if bytes.get(i + 1) == Some(&b':') => {
                out.push((Tok::Scope, line));
                i += 2;
            }
            c if c.is_ascii_alphabetic() || c == b'_' => {
                let from = i;
                while i < bytes.len() && (bytes[i].is_ascii_alphanumeric() || bytes[i] == b'_') {
                    i += 1;
                }
                out.push((Tok::Ident(String::from_utf8_lossy(&bytes[from..i]).into_owned()), line));
            }
            c if c.is_ascii_digit() => {
                let from = i;
                while i < bytes.len() && (bytes[i].is_ascii_alphanumeric() || matches!(bytes[i], b'.' | b'_')) {
                    i += 1;
                }
                let text = std::str::from_utf8(&bytes[from..i]).unwrap_or("");
                out.push((text.parse().map_or(Tok::Other, Tok::Int), line));
            }
            c if c.is_ascii() => {
                out.push((Tok::Punct(c as char), line));
                i += 1;
            }
            _ => return Err(err(line, "a character outside ASCII outside a comment or a literal".into())),
        }
        line_start = false;
    }
    Ok(out)
}

/// A member or typedef's type as written.
#[derive(Debug, Clone, PartialEq)]
enum IdlType {
    /// A primitive's `.msg` name (`float64`, `string<=10`).
    Prim(String),
    /// A scoped or bare name, as its parts.
    Named(Vec<String>),
    Sequence(Box<IdlType>, Option<u64>),
}

#[derive(Debug, Clone)]
struct Member {
    ty: IdlType,
    name: String,
    /// Fixed-array sizes (`x[3]`).
    dims: Vec<u64>,
    line: usize,
}

#[derive(Debug, Clone)]
struct Typedef {
    ty: IdlType,
    dims: Vec<u64>,
    /// The module the typedef is declared in, for resolving the names it uses.
    scope: Vec<String>,
}

enum ItemKind {
    Struct(Vec<Member>),
    Typedef(Typedef),
    Enum,
}

struct Item {
    /// Module path and name (`["sensor_msgs", "msg", "Imu"]`).
    path: Vec<String>,
    line: usize,
    kind: ItemKind,
}

struct Parser<'a> {
    schema: &'a str,
    tokens: &'a [(Tok, usize)],
    at: usize,
    modules: Vec<String>,
    items: &'a mut Vec<Item>,
}

impl Parser<'_> {
    fn line(&self) -> usize {
        self.tokens.get(self.at).or(self.tokens.last()).map_or(0, |t| t.1)
    }
    fn err(&self, reason: String) -> SchemaError {
        SchemaError { msg: self.schema.into(), line: self.line(), reason }
    }
    fn peek(&self) -> Option<&Tok> {
        self.tokens.get(self.at).map(|t| &t.0)
    }
    fn next(&mut self) -> Result<Tok, SchemaError> {
        let t = self.tokens.get(self.at).map(|t| t.0.clone()).ok_or_else(|| self.err("the IDL ends early".into()))?;
        self.at += 1;
        Ok(t)
    }
    fn is_punct(&self, c: char) -> bool {
        self.peek() == Some(&Tok::Punct(c))
    }
    fn is_word(&self, w: &str) -> bool {
        matches!(self.peek(), Some(Tok::Ident(x)) if x == w)
    }
    fn expect(&mut self, c: char) -> Result<(), SchemaError> {
        self.take(&format!("`{c}`"), |t| if t == Tok::Punct(c) { Ok(()) } else { Err(t) })
    }
    /// The next token as `pick` reads it, or an error saying `what` was expected.
    fn take<T>(&mut self, what: &str, pick: impl Fn(Tok) -> Result<T, Tok>) -> Result<T, SchemaError> {
        pick(self.next()?).map_err(|t| {
            self.at -= 1;
            self.err(format!("expected {what}, found {}", describe(&t)))
        })
    }
    fn ident(&mut self) -> Result<String, SchemaError> {
        self.take("a name", |t| if let Tok::Ident(s) = t { Ok(s) } else { Err(t) })
    }
    fn int(&mut self) -> Result<u64, SchemaError> {
        self.take("a whole number", |t| if let Tok::Int(n) = t { Ok(n) } else { Err(t) })
    }

    /// `@name` or `@name(...)`, any number of them.
    fn annotations(&mut self) -> Result<(), SchemaError> {
        while self.is_punct('@') {
            self.at += 1;
            self.scoped()?;
            if self.is_punct('(') {
                self.skip_balanced('(', ')')?;
            }
        }
        Ok(())
    }

    fn skip_balanced(&mut self, open: char, close: char) -> Result<(), SchemaError> {
        let mut depth = 0usize;
        loop {
            match self.next()? {
                Tok::Punct(c) if c == open => depth += 1,
                Tok::Punct(c) if c == close => {
                    depth -= 1;
                    if depth == 0 {
                        return Ok(());
                    }
                }
                _ => {}
            }
        }
    }

    fn skip_to_semicolon(&mut self) -> Result<(), SchemaError> {
        while !self.is_punct(';') {
            self.next()?;
        }
        self.at += 1;
        Ok(())
    }

    /// Definitions up to a closing `}` (inside a module) or the end.
    fn definitions(&mut self, depth: usize) -> Result<(), SchemaError> {
        if depth > MAX_NESTING {
            return Err(self.err(format!("modules nest deeper than {MAX_NESTING} levels")));
        }
        loop {
            self.annotations()?;
            let line = self.line();
            match self.peek() {
                None => return Ok(()),
                Some(Tok::Punct('}')) if depth > 0 => return Ok(()),
                Some(Tok::Punct(';')) => self.at += 1,
                Some(Tok::Ident(w)) => match w.as_str() {
                    "module" => {
                        self.at += 1;
                        let name = self.ident()?;
                        self.expect('{')?;
                        self.modules.push(name);
                        self.definitions(depth + 1)?;
                        self.modules.pop();
                        self.expect('}')?;
                    }
                    "struct" => {
                        self.at += 1;
                        let name = self.ident()?;
                        if self.is_punct(';') {
                            continue; // a forward declaration
                        }
                        if self.is_punct(':') {
                            return Err(self.err(format!("struct {name} inherits from another; not supported")));
                        }
                        self.expect('{')?;
                        let mut members = Vec::new();
                        while !self.is_punct('}') {
                            members.extend(self.member()?);
                        }
                        self.expect('}')?;
                        self.push(name, line, ItemKind::Struct(members));
                    }
                    "typedef" => {
                        self.at += 1;
                        let ty = self.type_spec(0)?;
                        let name = self.ident()?;
                        let dims = self.dims()?;
                        self.expect(';')?;
                        let scope = self.modules.clone();
                        self.push(name, line, ItemKind::Typedef(Typedef { ty, dims, scope }));
                    }
                    "enum" => {
                        self.at += 1;
                        let name = self.ident()?;
                        self.skip_balanced('{', '}')?;
                        self.push(name, line, ItemKind::Enum);
                    }
                    "const" => self.skip_to_semicolon()?,
                    "union" | "interface" | "valuetype" | "exception" | "bitset" | "bitmask" => {
                        return Err(self.err(format!("`{w}` definitions are not supported")));
                    }
                    _ => return Err(self.err(format!("expected a definition, found `{w}`"))),
                },
                Some(t) => {
                    let t = describe(t);
                    return Err(self.err(format!("expected a definition, found {t}")));
                }
            }
        }
    }

    fn push(&mut self, name: String, line: usize, kind: ItemKind) {
        let mut path = self.modules.clone();
        path.push(name);
        self.items.push(Item { path, line, kind });
    }

    /// `T a[2], b;` — one member per declarator.
    fn member(&mut self) -> Result<Vec<Member>, SchemaError> {
        self.annotations()?;
        let line = self.line();
        let ty = self.type_spec(0)?;
        let mut out = Vec::new();
        loop {
            let name = self.ident()?;
            let dims = self.dims()?;
            out.push(Member { ty: ty.clone(), name, dims, line });
            if self.is_punct(',') {
                self.at += 1;
                continue;
            }
            self.expect(';')?;
            return Ok(out);
        }
    }

    fn dims(&mut self) -> Result<Vec<u64>, SchemaError> {
        let mut dims = Vec::new();
        while self.is_punct('[') {
            self.at += 1;
            dims.push(self.int()?);
            self.expect(']')?;
        }
        Ok(dims)
    }

    fn scoped(&mut self) -> Result<Vec<String>, SchemaError> {
        if self.peek() == Some(&Tok::Scope) {
            self.at += 1;
        }
        let mut parts = vec![self.ident()?];
        while self.peek() == Some(&Tok::Scope) {
            self.at += 1;
            parts.push(self.ident()?);
        }
        Ok(parts)
    }

    fn type_spec(&mut self, depth: usize) -> Result<IdlType, SchemaError> {
        if depth > MAX_NESTING {
            return Err(self.err(format!("sequences nest deeper than {MAX_NESTING} levels")));
        }
        let word = match self.peek() {
            Some(Tok::Ident(w)) => w.clone(),
            Some(Tok::Scope) => return Ok(IdlType::Named(self.scoped()?)),
            Some(t) => {
                let t = describe(t);
                return Err(self.err(format!("expected a type, found {t}")));
            }
            None => return Err(self.err("the IDL ends early".into())),
        };
        let prim = |s: &str| Ok(IdlType::Prim(s.to_string()));
        match word.as_str() {
            "sequence" => {
                self.at += 1;
                self.expect('<')?;
                let inner = self.type_spec(depth + 1)?;
                let bound = if self.is_punct(',') {
                    self.at += 1;
                    Some(self.int()?)
                } else {
                    None
                };
                self.expect('>')?;
                Ok(IdlType::Sequence(Box::new(inner), bound))
            }
            "string" | "wstring" => {
                self.at += 1;
                let base = if word == "string" { "string" } else { "wstring" };
                if self.is_punct('<') {
                    self.at += 1;
                    let n = self.int()?;
                    self.expect('>')?;
                    return prim(&format!("{base}<={n}"));
                }
                prim(base)
            }
            "unsigned" => {
                self.at += 1;
                match self.ident()?.as_str() {
                    "short" => prim("uint16"),
                    "long" if self.is_word("long") => {
                        self.at += 1;
                        prim("uint64")
                    }
                    "long" => prim("uint32"),
                    w => Err(self.err(format!("`unsigned {w}` is not a type"))),
                }
            }
            "long" => {
                self.at += 1;
                if self.is_word("long") {
                    self.at += 1;
                    return prim("int64");
                }
                if self.is_word("double") {
                    return Err(self.err("`long double` has no ROS 2 wire form; not supported".into()));
                }
                prim("int32")
            }
            _ => {
                let msg = match word.as_str() {
                    "boolean" => "bool",
                    "octet" => "byte",
                    "char" => "char",
                    "short" | "int16" => "int16",
                    "int8" | "uint8" | "int32" | "uint32" | "int64" | "uint64" | "uint16" => word.as_str(),
                    "float" => "float32",
                    "double" => "float64",
                    "wchar" | "any" | "fixed" | "map" => {
                        return Err(self.err(format!("the IDL type `{word}` is not supported")));
                    }
                    _ => return Ok(IdlType::Named(self.scoped()?)),
                };
                let msg = msg.to_string();
                self.at += 1;
                Ok(IdlType::Prim(msg))
            }
        }
    }
}

fn describe(t: &Tok) -> String {
    match t {
        Tok::Ident(s) => format!("`{s}`"),
        Tok::Int(n) => format!("`{n}`"),
        Tok::Other => "a literal".into(),
        Tok::Punct(c) => format!("`{c}`"),
        Tok::Scope => "`::`".into(),
    }
}

/// Every name the IDL defines (`pkg/msg/Type` keys), its typedefs and its enums.
#[derive(Default)]
struct Table {
    named: HashSet<String>,
    typedefs: HashMap<String, Typedef>,
    enums: HashSet<String>,
}

impl Table {
    /// The key a name used in `scope` stands for: the innermost enclosing module that defines
    /// it (IDL's scoping rule), else the name as written.
    fn lookup(&self, scope: &[String], parts: &[String]) -> String {
        for n in (0..=scope.len()).rev() {
            let key = scope[..n].iter().chain(parts).cloned().collect::<Vec<_>>().join("/");
            if self.named.contains(&key) {
                return key;
            }
        }
        parts.join("/")
    }

    /// The `.msg` type of a member (or typedef) of type `ty` with fixed dimensions `dims`;
    /// `depth` counts the sequences and typedefs it is inside.
    fn msg_type(
        &self,
        schema: &str,
        scope: &[String],
        ty: &IdlType,
        dims: &[u64],
        line: usize,
        depth: usize,
    ) -> Result<String, SchemaError> {
        let err = |reason: String| SchemaError { msg: schema.into(), line, reason };
        if depth > MAX_NESTING {
            return Err(err(format!("typedefs nest deeper than {MAX_NESTING} levels (or refer to themselves)")));
        }
        let array = |base: String, seq: Option<Option<u64>>| -> Result<String, SchemaError> {
            match (seq, dims) {
                (None, []) => Ok(base),
                (None, [n]) => Ok(format!("{base}[{n}]")),
                (Some(None), []) => Ok(format!("{base}[]")),
                (Some(Some(n)), []) => Ok(format!("{base}[<={n}]")),
                _ => Err(err("arrays of more than one dimension (or arrays of sequences) are not supported".into())),
            }
        };
        match ty {
            IdlType::Prim(p) => array(p.clone(), None),
            IdlType::Sequence(inner, bound) => {
                let base = self.msg_type(schema, scope, inner, &[], line, depth + 1)?;
                if base.ends_with(']') {
                    return Err(err("sequences of sequences (or of arrays) are not supported".into()));
                }
                array(base, Some(*bound))
            }
            IdlType::Named(parts) => {
                let key = self.lookup(scope, parts);
                if let Some(t) = self.typedefs.get(&key) {
                    let inner = self.msg_type(schema, &t.scope, &t.ty, &t.dims, line, depth + 1)?;
                    return match (inner.ends_with(']'), dims) {
                        (_, []) => Ok(inner),
                        (false, [n]) => Ok(format!("{inner}[{n}]")),
                        _ => Err(err(format!("an array of the array type {key} is not supported"))),
                    };
                }
                if self.enums.contains(&key) {
                    return array("uint32".into(), None);
                }
                // Names every ROS 2 install defines, which rosbag2 may leave out of a schema.
                if !self.named.contains(&key) && !is_builtin(&key) {
                    return Err(err(format!(
                        "type {} is used but the schema does not define it (no `IDL: {key}` section)",
                        parts.join("::")
                    )));
                }
                array(key, None)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgdef::{Array, FieldType, Prim};

    /// rosidl_adapter's output for sensor_msgs/Imu and its dependencies, comments and all.
    pub(crate) const IMU: &str = r#"================================================================================
IDL: sensor_msgs/msg/Imu
// generated from rosidl_adapter/resource/msg.idl.em
// with input from sensor_msgs/msg/Imu.msg
// generated code does not contain a copyright notice

#include "geometry_msgs/msg/Quaternion.idl"
#include "geometry_msgs/msg/Vector3.idl"
#include "std_msgs/msg/Header.idl"

module sensor_msgs {
  module msg {
    typedef double double__9[9];
    @verbatim (language="comment", text=
      "This is a message to hold data from an IMU (Inertial Measurement Unit)" "\n"
      "Accelerations should be in m/s^2 (not in g's); {braces}; and rotational velocity in rad/sec")
    struct Imu {
      std_msgs::msg::Header header;

      geometry_msgs::msg::Quaternion orientation;

      @verbatim (language="comment", text=
        "Row major about x, y, z axes")
      double__9 orientation_covariance;

      geometry_msgs::msg::Vector3 angular_velocity;

      double__9 angular_velocity_covariance;

      geometry_msgs::msg::Vector3 linear_acceleration;

      double__9 linear_acceleration_covariance;
    };
  };
};
================================================================================
IDL: geometry_msgs/msg/Vector3
module geometry_msgs {
  module msg {
    struct Vector3 {
      double x;
      double y;
      double z;
    };
  };
};
================================================================================
IDL: geometry_msgs/msg/Quaternion
module geometry_msgs {
  module msg {
    struct Quaternion {
      @default (value=0.0)
      double x;
      @default (value=0.0)
      double y;
      @default (value=0.0)
      double z;
      @default (value=1.0)
      double w;
    };
  };
};
================================================================================
IDL: std_msgs/msg/Header
#include "builtin_interfaces/msg/Time.idl"
module std_msgs {
  module msg {
    struct Header {
      builtin_interfaces::msg::Time stamp;
      string frame_id;
    };
  };
};
================================================================================
IDL: builtin_interfaces/msg/Time
module builtin_interfaces {
  module msg {
    struct Time {
      int32 sec;
      uint32 nanosec;
    };
  };
};
"#;

    #[test]
    fn rosidl_output_resolves_like_the_msg_text() {
        let idl = parse("sensor_msgs/msg/Imu", IMU).unwrap();
        let msg = MsgSchema::parse(
            "sensor_msgs/msg/Imu",
            "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n\
             geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n\
             geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n\
             ================================================================================\n\
             MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n\
             ================================================================================\n\
             MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n",
        )
        .unwrap();
        assert_eq!(idl.field_paths(), msg.field_paths());
        assert_eq!(idl.root().name, "sensor_msgs/msg/Imu");
    }

    #[test]
    fn sequences_strings_enums_constants_and_relative_names() {
        let text = "module p {\n module msg {\n  module S_Constants { const uint8 OK = 0; const string N = \"x;y\"; };\n  \
                    enum Mode { A, B };\n  typedef sequence<float, 4> f4;\n  struct Pt { float x; };\n  \
                    struct S {\n   sequence<double> a;\n   sequence<Pt, 3> pts;\n   string<8> s;\n   wstring w;\n   \
                    Mode m;\n   f4 q;\n   unsigned long long u;\n   long i;\n   octet b[2], c;\n   boolean ok;\n  };\n };\n};\n";
        let s = parse("p/msg/S", text).unwrap();
        let f = &s.root().fields;
        let shape: Vec<(&str, Array)> = f.iter().map(|f| (&*f.name, f.array)).collect();
        assert_eq!(
            shape,
            [
                ("a", Array::Unbounded),
                ("pts", Array::Bounded(3)),
                ("s", Array::None),
                ("w", Array::None),
                ("m", Array::None),
                ("q", Array::Bounded(4)),
                ("u", Array::None),
                ("i", Array::None),
                ("b", Array::Fixed(2)),
                ("c", Array::None),
                ("ok", Array::None),
            ]
        );
        let prims: Vec<Option<Prim>> =
            f.iter().map(|f| if let FieldType::Prim(p) = f.ty { Some(p) } else { None }).collect();
        use Prim::*;
        assert_eq!(
            prims,
            [
                Some(F64),
                None,
                Some(String),
                Some(WString),
                Some(U32),
                Some(F32),
                Some(U64),
                Some(I32),
                Some(Byte),
                Some(Byte),
                Some(Bool)
            ]
        );
        assert_eq!(f[2].string_bound, Some(8));
        assert!(matches!(f[1].ty, FieldType::Msg(m) if s.msgs[m].name == "p/msg/Pt"));
    }

    #[test]
    fn what_it_cannot_read_is_refused_with_its_line() {
        let err = |text: &str| parse("p/msg/S", text).unwrap_err();
        let e = err("module p { module msg {\n struct S {\n  q::msg::Missing m;\n }; }; };");
        assert_eq!(e.line, 3);
        assert!(e.reason.contains("q::msg::Missing") && e.reason.contains("IDL: q/msg/Missing"), "{e}");
        assert!(
            err("module p { module msg { union U switch (long) { case 1: long a; }; }; };").reason.contains("union")
        );
        assert!(err("module p { module msg { struct S { double m[2][3]; }; }; };").reason.contains("dimension"));
        assert!(
            err("module p { module msg { struct S { sequence<sequence<double>> m; }; }; };")
                .reason
                .contains("sequences of sequences")
        );
        assert!(err("module p { module msg { struct S { long double m; }; }; };").reason.contains("long double"));
        assert!(err("module p { module msg { struct S : B { double m; }; }; };").reason.contains("inherits"));
        assert!(err("module p { module msg { struct S { double m; };").reason.contains("ends early"));
        assert!(
            err("module p { module msg { struct T { double m; }; }; };").reason.contains("defines no struct p/msg/S")
        );
        assert!(err("/* open").reason.contains("never closed"));
        let twice = "module p { module msg { typedef double d3[3]; typedef double d3[3]; struct S { d3 m; }; }; };";
        assert_eq!(parse("p/msg/S", twice).unwrap().field_paths(), ["m: float64[3]"]);
        let clash = "module p { module msg { typedef double d3[3]; typedef double d3[4]; struct S { d3 m; }; }; };";
        assert!(err(clash).reason.contains("p/msg/d3 is defined twice"));
        assert!(err("module p { module msg { typedef t t; struct S { t m; }; }; };").reason.contains("deeper"));
        let deep = format!("{}struct S {{ double m; }};{}", "module m { ".repeat(40), "};".repeat(40));
        assert!(parse("m/S", &deep).unwrap_err().reason.contains("nest deeper"));
    }
}

//! The converter's fast path: pull numeric fields out of CDR (and ROS 1) payloads by field path
//! straight into f64 columns, skipping everything else without building a [`Value`](super::Value) tree.
//!
//! Paths are dotted field names with optional element indexes: `header.stamp` (a Time gives
//! seconds), `position` (every element), `position[3]`, `pose.pose.orientation` (every number
//! inside, in field order; strings are skipped). Paths are compiled once per schema into a plan
//! that reads the fields in wire order and stops after the last one needed (a ROS 1 plan reads to
//! the end: a ROS 1 payload must end with its last field).
//!
//! Depends only on `msgdef` and `cdr` (the fuzz crate includes it by path).
use std::collections::BTreeMap;

use super::cdr::{Cursor, DecodeError, array_len, skip_field, skip_msg};
use super::field_path::{FieldPathError, PathProblem};
use super::msgdef::{Array, Dialect, FieldType, MsgSchema, Prim};

/// What one path (or the paths sharing a prefix) needs from a value.
#[derive(Default, Clone)]
struct Sel {
    /// Outputs that take every number in the value.
    whole: Vec<usize>,
    /// Per field (for message values).
    fields: BTreeMap<usize, Sel>,
    /// Per element (for array values).
    elems: BTreeMap<usize, Sel>,
}

impl Sel {
    fn merge_whole(&self, inherited: &[usize]) -> Sel {
        let mut s = self.clone();
        s.whole.extend_from_slice(inherited);
        s
    }
    /// Adds everything `other` selects.
    fn merge(&mut self, other: &Sel) {
        self.whole.extend_from_slice(&other.whole);
        for (k, v) in &other.fields {
            self.fields.entry(*k).or_default().merge(v);
        }
        for (k, v) in &other.elems {
            self.elems.entry(*k).or_default().merge(v);
        }
    }
}

enum Op {
    Skip(usize),
    Prim {
        fi: usize,
        prim: Prim,
        all: Vec<usize>,
        elems: Vec<(usize, Vec<usize>)>,
    },
    /// A Time/Duration taken whole: seconds as one number (`prims`: its two fields' types).
    /// `sec` and `nanosec` list outputs that also asked for those fields alone.
    Time {
        fi: usize,
        prims: [Prim; 2],
        outs: Vec<usize>,
        sec: Vec<usize>,
        nanosec: Vec<usize>,
    },
    Msg {
        fi: usize,
        msg: usize,
        all: Option<Plan>,
        elems: Vec<(usize, Plan)>,
    },
}

struct Plan {
    ops: Vec<Op>,
    /// False only for the root: it may stop after its last needed field.
    complete: bool,
    msg: usize,
}

pub struct Extractor {
    schema: MsgSchema,
    plan: Plan,
    paths: Vec<String>,
}

impl Extractor {
    /// Compiles `paths` against the schema's root message. Errors name the path and the fields
    /// that do exist.
    pub fn new(schema: &MsgSchema, paths: &[&str]) -> Result<Extractor, FieldPathError> {
        let mut root = Sel::default();
        for (out, path) in paths.iter().enumerate() {
            add_path(schema, &mut root, path, out)?;
        }
        // A ROS 1 payload is walked to its end, so a message longer than its schema is caught.
        let plan = compile(schema, schema.root, &root, schema.dialect == Dialect::Ros1);
        Ok(Extractor { schema: schema.clone(), plan, paths: paths.iter().map(|p| p.to_string()).collect() })
    }

    pub fn paths(&self) -> &[String] {
        &self.paths
    }

    /// Appends each path's numbers to `out[i]` (one Vec per path). On error nothing is appended.
    pub fn extract(&self, data: &[u8], out: &mut [Vec<f64>]) -> Result<(), DecodeError> {
        assert_eq!(out.len(), self.paths.len(), "one output column per path");
        let lens: Vec<usize> = out.iter().map(Vec::len).collect();
        let r = Cursor::for_schema(&self.schema, data).and_then(|mut cur| {
            run(&mut cur, &self.schema, &self.plan, out)?;
            cur.finish()
        });
        if r.is_err() {
            for (o, n) in out.iter_mut().zip(lens) {
                o.truncate(n);
            }
        }
        r
    }
}

fn add_path(schema: &MsgSchema, root: &mut Sel, path: &str, out: usize) -> Result<(), FieldPathError> {
    let err = |problem| FieldPathError::new(path, problem);
    let mut sel = root;
    let mut msg = Some(schema.root);
    let mut prim: Option<Prim> = None;
    let parts: Vec<&str> = path.split('.').collect();
    for part in &parts {
        let (name, index) = super::value::split_index(part)
            .ok_or_else(|| err(PathProblem::BadSegment { segment: part.to_string() }))?;
        let Some(m) = msg else {
            let inside = prim.map(|p| format!("{p:?}"));
            return Err(err(PathProblem::InsideLeaf { name: name.to_string(), inside }));
        };
        let def = &schema.msgs[m];
        let fi = def.fields.iter().position(|f| &*f.name == name).ok_or_else(|| {
            let fields = def.fields.iter().map(|f| f.name.to_string()).collect();
            err(PathProblem::NoField { message: def.name.to_string(), name: name.to_string(), fields })
        })?;
        let f = &def.fields[fi];
        sel = sel.fields.entry(fi).or_default();
        if let Some(i) = index {
            match f.array {
                Array::None => return Err(err(PathProblem::NotArray { name: name.to_string(), repeated: false })),
                Array::Fixed(len) if i >= len => {
                    return Err(err(PathProblem::PastFixedEnd { name: name.to_string(), len }));
                }
                _ => {}
            }
            sel = sel.elems.entry(i).or_default();
        }
        (msg, prim) = match f.ty {
            FieldType::Msg(m) => (Some(m), None),
            FieldType::Prim(p) => (None, Some(p)),
        };
    }
    if let Some(p) = prim.filter(|p| !p.is_numeric()) {
        return Err(err(PathProblem::NotNumeric { kind: format!("{p:?}") }));
    }
    sel.whole.push(out);
    Ok(())
}

fn compile(schema: &MsgSchema, msg: usize, sel: &Sel, complete: bool) -> Plan {
    let def = &schema.msgs[msg];
    let inherited = &sel.whole;
    let empty = Sel::default();
    let mut ops = Vec::new();
    let mut last_needed = 0;
    for (fi, f) in def.fields.iter().enumerate() {
        let fsel = sel.fields.get(&fi).unwrap_or(&empty).merge_whole(inherited);
        let needed = !fsel.whole.is_empty() || !fsel.fields.is_empty() || !fsel.elems.is_empty();
        if !needed {
            ops.push(Op::Skip(fi));
            continue;
        }
        last_needed = ops.len() + 1;
        ops.push(match f.ty {
            FieldType::Prim(prim) if !prim.is_numeric() => Op::Skip(fi),
            FieldType::Prim(prim) => Op::Prim {
                fi,
                prim,
                all: fsel.whole.clone(),
                elems: fsel.elems.iter().map(|(i, s)| (*i, s.whole.clone())).collect(),
            },
            FieldType::Msg(m) if f.array == Array::None && !fsel.whole.is_empty() && schema.time_prims(m).is_some() => {
                let part = |i: usize| fsel.fields.get(&i).map(|s| s.whole.clone()).unwrap_or_default();
                let prims = schema.time_prims(m).expect("checked");
                Op::Time { fi, prims, outs: fsel.whole.clone(), sec: part(0), nanosec: part(1) }
            }
            FieldType::Msg(m) if f.array == Array::None => {
                Op::Msg { fi, msg: m, all: Some(compile(schema, m, &fsel, true)), elems: Vec::new() }
            }
            FieldType::Msg(m) => {
                // Fields named without an index (`pairs.b`) apply to every element.
                let every = Sel { whole: fsel.whole.clone(), fields: fsel.fields.clone(), elems: BTreeMap::new() };
                let all =
                    (!every.whole.is_empty() || !every.fields.is_empty()).then(|| compile(schema, m, &every, true));
                let elems = fsel
                    .elems
                    .iter()
                    .map(|(i, s)| {
                        let mut s = s.clone();
                        s.merge(&every);
                        (*i, compile(schema, m, &s, true))
                    })
                    .collect();
                Op::Msg { fi, msg: m, all, elems }
            }
        });
    }
    if !complete {
        ops.truncate(last_needed);
    }
    Plan { ops, complete, msg }
}

fn run(cur: &mut Cursor<'_>, schema: &MsgSchema, plan: &Plan, out: &mut [Vec<f64>]) -> Result<(), DecodeError> {
    let def = &schema.msgs[plan.msg];
    if def.fields.is_empty() {
        return if plan.complete { cur.empty_msg() } else { Ok(()) };
    }
    for op in &plan.ops {
        match op {
            Op::Skip(fi) => {
                let f = &def.fields[*fi];
                skip_field(cur, schema, f).map_err(|e| e.within(&f.name, None))?
            }
            Op::Prim { fi, prim, all, elems } => {
                let f = &def.fields[*fi];
                read_prims(cur, f, *prim, all, elems, out).map_err(|e| e.within(&f.name, None))?
            }
            Op::Time { fi, prims, outs, sec, nanosec } => {
                let f = &def.fields[*fi];
                let (s, ns) = (|| Ok::<_, DecodeError>((cur.prim_f64(prims[0])?, cur.prim_f64(prims[1])?)))()
                    .map_err(|e| e.within(&f.name, None))?;
                outs.iter().for_each(|&o| out[o].push(s + ns * 1e-9));
                sec.iter().for_each(|&o| out[o].push(s));
                nanosec.iter().for_each(|&o| out[o].push(ns));
            }
            Op::Msg { fi, msg, all, elems } => {
                let f = &def.fields[*fi];
                read_msgs(cur, schema, f, *msg, all.as_ref(), elems, out).map_err(|e| e.within(&f.name, None))?
            }
        }
    }
    Ok(())
}

fn read_prims(
    cur: &mut Cursor<'_>,
    f: &super::msgdef::Field,
    prim: Prim,
    all: &[usize],
    elems: &[(usize, Vec<usize>)],
    out: &mut [Vec<f64>],
) -> Result<(), DecodeError> {
    let Some(n) = array_len(cur, f, prim.size())? else {
        let x = cur.prim_f64(prim)?;
        all.iter().for_each(|&o| out[o].push(x));
        return Ok(());
    };
    if all.is_empty() {
        // Only some elements: read up to the last one wanted, skip the rest.
        let last = elems.iter().map(|(i, _)| *i).max().unwrap_or(0);
        if last >= n {
            return Err(DecodeError {
                field: format!("[{last}]"),
                offset: cur.pos,
                reason: format!("the array has only {n} elements"),
            });
        }
        if n > 0 {
            cur.align(prim.size())?;
        }
        for i in 0..=last {
            let x = cur.prim_f64(prim)?;
            for (_, outs) in elems.iter().filter(|(e, _)| *e == i) {
                outs.iter().for_each(|&o| out[o].push(x));
            }
        }
        return cur.skip_prim(prim, n - last - 1);
    }
    if let ([o], Prim::F64, true) = (all, prim, elems.is_empty()) {
        // The common case (a float64 array into one column): one bounds check, then a tight loop.
        if n > 0 {
            cur.align(8)?;
        }
        let little = cur.little_endian();
        let bytes = cur.take(n.checked_mul(8).ok_or_else(|| DecodeError {
            field: String::new(),
            offset: cur.pos,
            reason: "array too long".into(),
        })?)?;
        let col = &mut out[*o];
        col.reserve(n);
        col.extend(bytes.chunks_exact(8).map(|c| {
            let b: [u8; 8] = c.try_into().expect("chunks of 8");
            if little { f64::from_le_bytes(b) } else { f64::from_be_bytes(b) }
        }));
        return Ok(());
    }
    for i in 0..n {
        let x = cur.prim_f64(prim)?;
        all.iter().for_each(|&o| out[o].push(x));
        for (_, outs) in elems.iter().filter(|(e, _)| *e == i) {
            outs.iter().for_each(|&o| out[o].push(x));
        }
    }
    if let Some((last, _)) = elems.iter().filter(|(e, _)| *e >= n).max_by_key(|(e, _)| *e) {
        return Err(DecodeError {
            field: format!("[{last}]"),
            offset: cur.pos,
            reason: format!("the array has only {n} elements"),
        });
    }
    Ok(())
}

fn read_msgs(
    cur: &mut Cursor<'_>,
    schema: &MsgSchema,
    f: &super::msgdef::Field,
    msg: usize,
    all: Option<&Plan>,
    elems: &[(usize, Plan)],
    out: &mut [Vec<f64>],
) -> Result<(), DecodeError> {
    let Some(n) = array_len(cur, f, 1)? else {
        return match all {
            Some(p) => run(cur, schema, p, out),
            None => skip_msg(cur, schema, msg),
        };
    };
    for i in 0..n {
        let plan = elems.iter().find(|(e, _)| *e == i).map(|(_, p)| p).or(all);
        match plan {
            Some(p) => run(cur, schema, p, out),
            None => skip_msg(cur, schema, msg),
        }
        .map_err(|e| e.within("", Some(i)))?;
    }
    if let Some((last, _)) = elems.iter().filter(|(e, _)| *e >= n).max_by_key(|(e, _)| *e) {
        return Err(DecodeError {
            field: format!("[{last}]"),
            offset: cur.pos,
            reason: format!("the array has only {n} elements"),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::cdr::decode;
    use super::*;

    const TEXT: &str = "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat32[3] small\nPair[] pairs\nint64 tail\n===\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n===\nMSG: t/Pair\nint8 a\nstring s\nuint16 b\n";

    fn payload() -> Vec<u8> {
        let mut w = super::super::encode::CdrWriter::new();
        w.i32(12);
        w.u32(500_000_000);
        w.string("base");
        w.u32(2);
        w.string("j0");
        w.string("j1");
        w.f64_seq(&[1.5, -2.0]);
        for x in [0.5f32, 1.0, 2.0] {
            w.f32(x);
        }
        w.u32(2);
        for (a, s, b) in [(-1i8, "x", 7u16), (3, "yy", 9)] {
            w.i8(a);
            w.string(s);
            w.u16(b);
        }
        w.i64(-42);
        w.finish()
    }

    #[test]
    fn extracted_columns_match_the_tree_decoder() {
        let s = MsgSchema::parse("t/msg/T", TEXT).unwrap();
        let data = payload();
        let paths =
            ["header.stamp", "position", "position[1]", "small", "pairs[1]", "tail", "header.stamp.sec", "pairs.b"];
        let ex = Extractor::new(&s, &paths).unwrap();
        let mut out = vec![Vec::new(); paths.len()];
        ex.extract(&data, &mut out).unwrap();
        let tree = decode(&s, &data).unwrap();
        assert_eq!(out[0], [12.5]);
        assert_eq!(out[1], tree.get("position").unwrap().to_f64s().unwrap());
        assert_eq!(out[2], [-2.0]);
        assert_eq!(out[3], [0.5, 1.0, 2.0]);
        assert_eq!(out[4], [3.0, 9.0]);
        assert_eq!(out[5], [-42.0]);
        assert_eq!(out[6], [12.0]);
        assert_eq!(out[7], [7.0, 9.0]);
        // Appends: a second message adds to the same columns.
        ex.extract(&data, &mut out).unwrap();
        assert_eq!(out[1], [1.5, -2.0, 1.5, -2.0]);
    }

    #[test]
    fn bad_paths_and_bad_bytes_are_errors_and_append_nothing() {
        let s = MsgSchema::parse("t/msg/T", TEXT).unwrap();
        let problem = |path: &str| Extractor::new(&s, &[path]).err().map(|e| e.problem);
        let fields = ["header", "name", "position", "small", "pairs", "tail"].map(String::from).to_vec();
        assert_eq!(
            problem("nope"),
            Some(PathProblem::NoField { message: "t/msg/T".into(), name: "nope".into(), fields })
        );
        assert_eq!(problem("header.frame_id"), Some(PathProblem::NotNumeric { kind: "String".into() }));
        assert_eq!(problem("small[3]"), Some(PathProblem::PastFixedEnd { name: "small".into(), len: 3 }));
        assert_eq!(problem("tail[0]"), Some(PathProblem::NotArray { name: "tail".into(), repeated: false }));
        assert_eq!(problem("tail.x"), Some(PathProblem::InsideLeaf { name: "x".into(), inside: Some("I64".into()) }));
        let e = Extractor::new(&s, &["small[3]"]).err().unwrap();
        assert_eq!(e.to_string(), "path small[3]: `small` has 3 elements");
        let ex = Extractor::new(&s, &["tail", "position[5]"]).unwrap();
        let mut out = vec![vec![1.0], Vec::new()];
        let data = payload();
        let e = ex.extract(&data, &mut out).unwrap_err();
        assert!(e.field.starts_with("position"), "{e}");
        assert_eq!(out, [vec![1.0], vec![]]);
        let ex = Extractor::new(&s, &["tail"]).unwrap();
        assert!(ex.extract(&data[..data.len() - 3], &mut out[..1]).is_err());
    }
}

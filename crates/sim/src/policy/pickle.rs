//! A small pickle virtual machine: enough of protocols 0-4 to read what `torch.save` writes.
//!
//! Nothing is executed. Globals stay names (`Value::Global`), calls stay descriptions
//! (`Value::Reduce`, `Value::NewObj`), `BUILD` stays `Value::Build`, and persistent ids stay
//! `Value::Persistent`; the torch layer decides what a tensor is. The one interpretation made here is
//! `collections.OrderedDict()` → `Value::Dict`, because torch fills state dicts with SETITEMS.
//!
//! The machine works on an arena so that memo references share one object, as in Python (an object
//! that is memoised, then filled by SETITEMS or BUILD, is seen filled through the memo). The result is
//! expanded into a tree at STOP, with a nesting limit (it also stops self-referencing objects) and a
//! size budget (it stops memo fan-out bombs). Bad input is an `Err`, never a panic.
use std::collections::HashMap;

/// A decoded pickle object.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    None,
    Bool(bool),
    Int(i64),
    /// An integer wider than i64: little-endian two's-complement bytes, as LONG1/LONG4 store it.
    BigInt(Vec<u8>),
    Float(f64),
    Str(String),
    Bytes(Vec<u8>),
    Tuple(Vec<Value>),
    List(Vec<Value>),
    /// Key/value pairs in insertion order (dict and OrderedDict).
    Dict(Vec<(Value, Value)>),
    /// set or frozenset.
    Set(Vec<Value>),
    /// A class or function named by GLOBAL / STACK_GLOBAL / INST, never imported.
    Global {
        module: String,
        name: String,
    },
    /// `func(*args)` (REDUCE, INST, OBJ).
    Reduce {
        func: Box<Value>,
        args: Box<Value>,
    },
    /// `cls.__new__(cls, *args, **kwargs)` (NEWOBJ, NEWOBJ_EX; kwargs is an empty Dict for NEWOBJ).
    NewObj {
        cls: Box<Value>,
        args: Box<Value>,
        kwargs: Box<Value>,
    },
    /// `obj.__setstate__(state)` or `obj.__dict__.update(state)`.
    Build {
        obj: Box<Value>,
        state: Box<Value>,
    },
    /// The object the unpickler's `persistent_load(pid)` would return.
    Persistent(Box<Value>),
    /// SETITEM(S) applied to something that is not a dict (e.g. a dict subclass built by REDUCE).
    SetItems {
        obj: Box<Value>,
        items: Vec<(Value, Value)>,
    },
    /// APPEND(S) applied to something that is not a list.
    Appends {
        obj: Box<Value>,
        items: Vec<Value>,
    },
}

impl Value {
    pub fn as_str(&self) -> Option<&str> {
        if let Value::Str(s) = self { Some(s) } else { None }
    }
    pub fn as_int(&self) -> Option<i64> {
        match self {
            Value::Int(i) => Some(*i),
            Value::Bool(b) => Some(*b as i64),
            _ => None,
        }
    }
    pub fn as_float(&self) -> Option<f64> {
        match self {
            Value::Float(f) => Some(*f),
            Value::Int(i) => Some(*i as f64),
            _ => None,
        }
    }
    /// Items of a tuple or list.
    pub fn as_seq(&self) -> Option<&[Value]> {
        match self {
            Value::Tuple(v) | Value::List(v) => Some(v),
            _ => None,
        }
    }
    /// The pairs of a dict, looking through a BUILD on it (torch's OrderedDict carries `_metadata`).
    pub fn as_dict(&self) -> Option<&[(Value, Value)]> {
        match self {
            Value::Dict(d) => Some(d),
            Value::Build { obj, .. } => obj.as_dict(),
            _ => None,
        }
    }
    /// The value stored under a string key, if this is a dict.
    pub fn get(&self, key: &str) -> Option<&Value> {
        self.as_dict()?.iter().find(|(k, _)| k.as_str() == Some(key)).map(|(_, v)| v)
    }
    pub fn is_global(&self, module: &str, name: &str) -> bool {
        matches!(self, Value::Global { module: m, name: n } if m == module && n == name)
    }
    /// (module, name) of a global.
    pub fn global(&self) -> Option<(&str, &str)> {
        if let Value::Global { module, name } = self { Some((module, name)) } else { None }
    }
}

/// Where and why a pickle could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("pickle byte {offset}: {problem}")]
pub struct PickleError {
    /// Byte offset (from the start of this pickle) of the opcode that failed.
    pub offset: usize,
    pub problem: Problem,
}

/// What was wrong at that byte.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Problem {
    #[error("truncated: needs {need} more bytes, {left} left")]
    Truncated { need: usize, left: usize },
    #[error("truncated: text argument has no newline")]
    NoNewline,
    #[error("length {0} does not fit in memory")]
    TooLong(u64),
    #[error("{0} is not valid UTF-8")]
    NotUtf8(&'static str),
    #[error("stack underflow")]
    StackUnderflow,
    #[error("no MARK on the stack")]
    NoMark,
    #[error("{0} must be a string")]
    NotAString(&'static str),
    #[error("odd number of items for a dict")]
    OddDict,
    #[error("unsupported pickle protocol {0}")]
    Protocol(u8),
    #[error("frame of {0} bytes runs past the end")]
    FramePastEnd(usize),
    /// A protocol-0 number (INT, LONG, FLOAT) that does not parse, or does not fit 64 bits.
    #[error("bad {opcode} {text:?}: not a number that fits 64 bits")]
    BadNumber { opcode: &'static str, text: String },
    #[error("LONG4 with a negative length")]
    NegativeLength,
    #[error("ADDITEMS on something that is not a set")]
    NotASet,
    #[error("OBJ without a class")]
    ObjWithoutClass,
    #[error("bad {0} index")]
    BadMemoIndex(&'static str),
    #[error("memo key {0} was never stored")]
    MemoMissing(u64),
    #[error("objects nested deeper than {MAX_DEPTH} levels (or an object that contains itself)")]
    TooDeep,
    #[error("object graph expands too far (shared references fan out)")]
    TooWide,
    #[error("{0} are not supported")]
    Unsupported(&'static str),
    #[error("unknown opcode 0x{0:02x}")]
    UnknownOpcode(u8),
}

/// Reads one pickle from the start of `data`; returns the object and the bytes consumed (through STOP),
/// so several pickles written back to back (the legacy torch format) can be read in turn.
pub fn load(data: &[u8]) -> Result<(Value, usize), PickleError> {
    let mut vm =
        Vm { data, pos: 0, op_at: 0, arena: Vec::new(), stack: Vec::new(), marks: Vec::new(), memo: HashMap::new() };
    let root = vm.run()?;
    let mut budget = BUDGET_BASE + 4 * data.len();
    let value = vm.expand(root, 0, &mut budget).map_err(|problem| PickleError { offset: vm.op_at, problem })?;
    Ok((value, vm.pos))
}

/// Deepest nesting accepted in the result (torch module pickles need a few dozen levels).
const MAX_DEPTH: usize = 200;
/// Size budget of the expanded tree, in nodes plus leaf bytes, on top of 4 per input byte.
const BUDGET_BASE: usize = 1 << 20;

type Id = usize;

/// Arena node: like `Value`, with children as arena ids.
enum Node {
    Leaf(Value),
    Tuple(Vec<Id>),
    List(Vec<Id>),
    Dict(Vec<(Id, Id)>),
    Set(Vec<Id>),
    Reduce(Id, Id),
    NewObj(Id, Id, Id),
    Build(Id, Id),
    Persistent(Id),
    SetItems(Id, Vec<(Id, Id)>),
    Appends(Id, Vec<Id>),
}

struct Vm<'a> {
    data: &'a [u8],
    pos: usize,
    op_at: usize,
    arena: Vec<Node>,
    stack: Vec<Id>,
    /// Stacks saved by MARK (Python's metastack), so nothing below a mark can be popped by mistake.
    marks: Vec<Vec<Id>>,
    memo: HashMap<u64, Id>,
}

type R<T> = Result<T, Problem>;

/// The pickle opcodes `step` reads, by their names in CPython's `pickletools` (protocols 0-5).
mod op {
    pub const PROTO: u8 = 0x80;
    pub const FRAME: u8 = 0x95;
    pub const STOP: u8 = b'.';
    pub const MARK: u8 = b'(';
    pub const POP: u8 = b'0';
    pub const POP_MARK: u8 = b'1';
    pub const DUP: u8 = b'2';
    pub const NONE: u8 = b'N';
    pub const NEWTRUE: u8 = 0x88;
    pub const NEWFALSE: u8 = 0x89;
    pub const INT: u8 = b'I';
    pub const BININT: u8 = b'J';
    pub const BININT1: u8 = b'K';
    pub const BININT2: u8 = b'M';
    pub const LONG: u8 = b'L';
    pub const LONG1: u8 = 0x8a;
    pub const LONG4: u8 = 0x8b;
    pub const FLOAT: u8 = b'F';
    pub const BINFLOAT: u8 = b'G';
    pub const STRING: u8 = b'S';
    pub const BINSTRING: u8 = b'T';
    pub const SHORT_BINSTRING: u8 = b'U';
    pub const UNICODE: u8 = b'V';
    pub const BINUNICODE: u8 = b'X';
    pub const SHORT_BINUNICODE: u8 = 0x8c;
    pub const BINUNICODE8: u8 = 0x8d;
    pub const BINBYTES: u8 = b'B';
    pub const SHORT_BINBYTES: u8 = b'C';
    pub const BINBYTES8: u8 = 0x8e;
    pub const BYTEARRAY8: u8 = 0x96;
    pub const EMPTY_TUPLE: u8 = b')';
    pub const TUPLE: u8 = b't';
    pub const TUPLE1: u8 = 0x85;
    pub const TUPLE3: u8 = 0x87;
    pub const EMPTY_LIST: u8 = b']';
    pub const LIST: u8 = b'l';
    pub const APPEND: u8 = b'a';
    pub const APPENDS: u8 = b'e';
    pub const EMPTY_DICT: u8 = b'}';
    pub const DICT: u8 = b'd';
    pub const SETITEM: u8 = b's';
    pub const SETITEMS: u8 = b'u';
    pub const EMPTY_SET: u8 = 0x8f;
    pub const ADDITEMS: u8 = 0x90;
    pub const FROZENSET: u8 = 0x91;
    pub const GLOBAL: u8 = b'c';
    pub const STACK_GLOBAL: u8 = 0x93;
    pub const REDUCE: u8 = b'R';
    pub const INST: u8 = b'i';
    pub const OBJ: u8 = b'o';
    pub const NEWOBJ: u8 = 0x81;
    pub const NEWOBJ_EX: u8 = 0x92;
    pub const BUILD: u8 = b'b';
    pub const PERSID: u8 = b'P';
    pub const BINPERSID: u8 = b'Q';
    pub const PUT: u8 = b'p';
    pub const BINPUT: u8 = b'q';
    pub const LONG_BINPUT: u8 = b'r';
    pub const MEMOIZE: u8 = 0x94;
    pub const GET: u8 = b'g';
    pub const BINGET: u8 = b'h';
    pub const LONG_BINGET: u8 = b'j';
    pub const EXT1: u8 = 0x82;
    pub const EXT4: u8 = 0x84;
    pub const NEXT_BUFFER: u8 = 0x97;
    pub const READONLY_BUFFER: u8 = 0x98;
}

impl<'a> Vm<'a> {
    fn run(&mut self) -> Result<Id, PickleError> {
        loop {
            self.op_at = self.pos;
            match self.step() {
                Ok(Some(root)) => return Ok(root),
                Ok(None) => {}
                Err(problem) => return Err(PickleError { offset: self.op_at, problem }),
            }
        }
    }

    fn take(&mut self, n: usize) -> R<&'a [u8]> {
        let data: &'a [u8] = self.data;
        let end = self.pos.checked_add(n).filter(|&e| e <= data.len());
        let Some(end) = end else {
            return Err(Problem::Truncated { need: n, left: data.len() - self.pos });
        };
        let s = &data[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn u8(&mut self) -> R<u8> {
        Ok(self.take(1)?[0])
    }
    fn le<const N: usize>(&mut self) -> R<[u8; N]> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }
    fn len_u32(&mut self) -> R<usize> {
        Ok(u32::from_le_bytes(self.le()?) as usize)
    }
    fn len_u64(&mut self) -> R<usize> {
        let n = u64::from_le_bytes(self.le()?);
        usize::try_from(n).map_err(|_| Problem::TooLong(n))
    }
    /// A text argument of the protocol-0 opcodes, up to the newline.
    fn line(&mut self) -> R<&'a str> {
        let rest = &self.data[self.pos..];
        let Some(n) = rest.iter().position(|&b| b == b'\n') else {
            return Err(Problem::NoNewline);
        };
        let s = std::str::from_utf8(&rest[..n]).map_err(|_| Problem::NotUtf8("text argument"))?;
        self.pos += n + 1;
        Ok(s)
    }

    fn node(&mut self, n: Node) -> Id {
        self.arena.push(n);
        self.arena.len() - 1
    }
    fn push(&mut self, n: Node) {
        let id = self.node(n);
        self.stack.push(id);
    }
    fn push_leaf(&mut self, v: Value) {
        self.push(Node::Leaf(v));
    }
    fn pop(&mut self) -> R<Id> {
        self.stack.pop().ok_or(Problem::StackUnderflow)
    }
    fn top(&self) -> R<Id> {
        self.stack.last().copied().ok_or(Problem::StackUnderflow)
    }
    fn pop_mark(&mut self) -> R<Vec<Id>> {
        let saved = self.marks.pop().ok_or(Problem::NoMark)?;
        Ok(std::mem::replace(&mut self.stack, saved))
    }
    fn leaf(&self, id: Id) -> Option<&Value> {
        if let Node::Leaf(v) = &self.arena[id] { Some(v) } else { None }
    }
    fn string_arg(&self, id: Id, what: &'static str) -> R<String> {
        match self.leaf(id) {
            Some(Value::Str(s)) => Ok(s.clone()),
            _ => Err(Problem::NotAString(what)),
        }
    }
    /// Moves the node at `id` into a fresh slot and puts `wrap(fresh)` in its place, so memo entries and
    /// stack slots pointing at `id` now see the wrapped (mutated) object.
    fn wrap(&mut self, id: Id, wrap: impl FnOnce(Id) -> Node) {
        let inner = std::mem::replace(&mut self.arena[id], Node::Leaf(Value::None));
        let fresh = self.node(inner);
        self.arena[id] = wrap(fresh);
    }
    fn append(&mut self, target: Id, items: Vec<Id>) {
        match &mut self.arena[target] {
            Node::List(v) | Node::Appends(_, v) => v.extend(items),
            _ => self.wrap(target, |inner| Node::Appends(inner, items)),
        }
    }
    fn set_items(&mut self, target: Id, pairs: Vec<(Id, Id)>) {
        match &mut self.arena[target] {
            Node::Dict(d) | Node::SetItems(_, d) => d.extend(pairs),
            _ => self.wrap(target, |inner| Node::SetItems(inner, pairs)),
        }
    }
    fn pairs(items: Vec<Id>) -> R<Vec<(Id, Id)>> {
        if !items.len().is_multiple_of(2) {
            return Err(Problem::OddDict);
        }
        Ok(items.chunks_exact(2).map(|c| (c[0], c[1])).collect())
    }
    fn int(&mut self, bytes: &[u8]) {
        let v = if bytes.is_empty() {
            Value::Int(0)
        } else if bytes.len() <= 8 {
            let fill = if bytes[bytes.len() - 1] & 0x80 != 0 { 0xff } else { 0 };
            let mut a = [fill; 8];
            a[..bytes.len()].copy_from_slice(bytes);
            Value::Int(i64::from_le_bytes(a))
        } else {
            Value::BigInt(bytes.to_vec())
        };
        self.push_leaf(v);
    }
    fn reduce(&mut self, func: Id, args: Id) {
        let is_odict = matches!(self.leaf(func), Some(v) if v.is_global("collections", "OrderedDict"));
        let empty_args = matches!(&self.arena[args], Node::Tuple(a) if a.is_empty());
        if is_odict && empty_args { self.push(Node::Dict(Vec::new())) } else { self.push(Node::Reduce(func, args)) }
    }
    fn utf8(bytes: &[u8]) -> R<String> {
        String::from_utf8(bytes.to_vec()).map_err(|_| Problem::NotUtf8("string"))
    }

    /// Executes one opcode; returns the root id at STOP.
    fn step(&mut self) -> R<Option<Id>> {
        let op = self.u8()?;
        if op == op::STOP {
            return self.pop().map(Some);
        }
        // Each family handler says whether the opcode was one of its own.
        let known = self.control(op)?
            || self.number(op)?
            || self.text(op)?
            || self.container(op)?
            || self.object(op)?
            || self.memo_op(op)?;
        if !known {
            return Err(unsupported(op));
        }
        Ok(None)
    }

    /// Stack and framing opcodes.
    fn control(&mut self, op: u8) -> R<bool> {
        match op {
            op::PROTO => {
                let p = self.u8()?;
                if p > 5 {
                    return Err(Problem::Protocol(p));
                }
            }
            op::FRAME => {
                // FRAME: only a read-ahead hint; check it is plausible and go on.
                let n = self.len_u64()?;
                if n > self.data.len() - self.pos {
                    return Err(Problem::FramePastEnd(n));
                }
            }
            op::MARK => self.marks.push(std::mem::take(&mut self.stack)),
            op::POP => {
                if self.stack.pop().is_none() {
                    self.pop_mark()?;
                }
            }
            op::POP_MARK => {
                self.pop_mark()?;
            }
            op::DUP => {
                let t = self.top()?;
                self.stack.push(t);
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// None, booleans, integers and floats.
    fn number(&mut self, op: u8) -> R<bool> {
        match op {
            op::NONE => self.push_leaf(Value::None),
            op::NEWTRUE => self.push_leaf(Value::Bool(true)),
            op::NEWFALSE => self.push_leaf(Value::Bool(false)),
            op::BININT => {
                let b = self.le::<4>()?;
                self.push_leaf(Value::Int(i32::from_le_bytes(b) as i64));
            }
            op::BININT1 => {
                let b = self.u8()?;
                self.push_leaf(Value::Int(b as i64));
            }
            op::BININT2 => {
                let b = self.le::<2>()?;
                self.push_leaf(Value::Int(u16::from_le_bytes(b) as i64));
            }
            op::LONG1 => {
                let n = self.u8()? as usize;
                let b = self.take(n)?;
                self.int(b);
            }
            op::LONG4 => {
                let n = i32::from_le_bytes(self.le()?);
                let n = usize::try_from(n).map_err(|_| Problem::NegativeLength)?;
                let b = self.take(n)?;
                self.int(b);
            }
            op::INT => {
                let v = match self.line()? {
                    "00" => Value::Bool(false),
                    "01" => Value::Bool(true),
                    s => {
                        Value::Int(s.trim().parse().map_err(|_| Problem::BadNumber { opcode: "INT", text: s.into() })?)
                    }
                };
                self.push_leaf(v);
            }
            op::LONG => {
                let s = self.line()?;
                let t = s.trim().trim_end_matches('L');
                self.push_leaf(Value::Int(
                    t.parse().map_err(|_| Problem::BadNumber { opcode: "LONG", text: s.into() })?,
                ));
            }
            op::FLOAT => {
                let s = self.line()?;
                self.push_leaf(Value::Float(
                    s.trim().parse().map_err(|_| Problem::BadNumber { opcode: "FLOAT", text: s.into() })?,
                ));
            }
            op::BINFLOAT => {
                let b = self.le::<8>()?;
                self.push_leaf(Value::Float(f64::from_be_bytes(b)));
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// Strings and bytes.
    fn text(&mut self, op: u8) -> R<bool> {
        match op {
            op::BINUNICODE | op::SHORT_BINUNICODE | op::BINUNICODE8 => {
                let n = match op {
                    b'X' => self.len_u32()?,
                    0x8c => self.u8()? as usize,
                    _ => self.len_u64()?,
                };
                let s = Self::utf8(self.take(n)?)?;
                self.push_leaf(Value::Str(s));
            }
            op::BINSTRING | op::SHORT_BINSTRING => {
                // BINSTRING / SHORT_BINSTRING (Python 2 str): text if it is UTF-8, else bytes.
                let n = if op == b'T' { self.len_u32()? } else { self.u8()? as usize };
                let b = self.take(n)?;
                let v = std::str::from_utf8(b)
                    .map(|s| Value::Str(s.to_string()))
                    .unwrap_or_else(|_| Value::Bytes(b.to_vec()));
                self.push_leaf(v);
            }
            op::BINBYTES | op::SHORT_BINBYTES | op::BINBYTES8 | op::BYTEARRAY8 => {
                let n = match op {
                    b'B' => self.len_u32()?,
                    b'C' => self.u8()? as usize,
                    _ => self.len_u64()?,
                };
                let b = self.take(n)?.to_vec();
                self.push_leaf(Value::Bytes(b));
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// Tuples, lists, dicts and sets.
    fn container(&mut self, op: u8) -> R<bool> {
        match op {
            op::EMPTY_TUPLE => self.push(Node::Tuple(Vec::new())),
            op::TUPLE => {
                let items = self.pop_mark()?;
                self.push(Node::Tuple(items));
            }
            op::TUPLE1..=op::TUPLE3 => {
                let n = (op - 0x84) as usize;
                if self.stack.len() < n {
                    return Err(Problem::StackUnderflow);
                }
                let items = self.stack.split_off(self.stack.len() - n);
                self.push(Node::Tuple(items));
            }
            op::EMPTY_LIST => self.push(Node::List(Vec::new())),
            op::LIST => {
                let items = self.pop_mark()?;
                self.push(Node::List(items));
            }
            op::APPEND => {
                let v = self.pop()?;
                let t = self.top()?;
                self.append(t, vec![v]);
            }
            op::APPENDS => {
                let items = self.pop_mark()?;
                let t = self.top()?;
                self.append(t, items);
            }
            op::EMPTY_DICT => self.push(Node::Dict(Vec::new())),
            op::DICT => {
                let items = self.pop_mark()?;
                let pairs = Self::pairs(items)?;
                self.push(Node::Dict(pairs));
            }
            op::SETITEM => {
                let v = self.pop()?;
                let k = self.pop()?;
                let t = self.top()?;
                self.set_items(t, vec![(k, v)]);
            }
            op::SETITEMS => {
                let items = self.pop_mark()?;
                let pairs = Self::pairs(items)?;
                let t = self.top()?;
                self.set_items(t, pairs);
            }
            op::EMPTY_SET => self.push(Node::Set(Vec::new())),
            op::ADDITEMS => {
                let items = self.pop_mark()?;
                let t = self.top()?;
                match &mut self.arena[t] {
                    Node::Set(s) => s.extend(items),
                    _ => return Err(Problem::NotASet),
                }
            }
            op::FROZENSET => {
                let items = self.pop_mark()?;
                self.push(Node::Set(items));
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// Globals, calls and object construction (`REDUCE`, `NEWOBJ`, `BUILD`), persistent ids.
    fn object(&mut self, op: u8) -> R<bool> {
        match op {
            op::GLOBAL => {
                let module = self.line()?.to_string();
                let name = self.line()?.to_string();
                self.push_leaf(Value::Global { module, name });
            }
            op::STACK_GLOBAL => {
                let name = self.pop()?;
                let module = self.pop()?;
                let name = self.string_arg(name, "STACK_GLOBAL name")?;
                let module = self.string_arg(module, "STACK_GLOBAL module")?;
                self.push_leaf(Value::Global { module, name });
            }
            op::REDUCE => {
                let args = self.pop()?;
                let func = self.pop()?;
                self.reduce(func, args);
            }
            op::INST => {
                let module = self.line()?.to_string();
                let name = self.line()?.to_string();
                let args = self.pop_mark()?;
                let func = self.node(Node::Leaf(Value::Global { module, name }));
                let args = self.node(Node::Tuple(args));
                self.reduce(func, args);
            }
            op::OBJ => {
                let mut items = self.pop_mark()?;
                if items.is_empty() {
                    return Err(Problem::ObjWithoutClass);
                }
                let func = items.remove(0);
                let args = self.node(Node::Tuple(items));
                self.reduce(func, args);
            }
            op::NEWOBJ => {
                let args = self.pop()?;
                let cls = self.pop()?;
                let kwargs = self.node(Node::Dict(Vec::new()));
                self.push(Node::NewObj(cls, args, kwargs));
            }
            op::NEWOBJ_EX => {
                let kwargs = self.pop()?;
                let args = self.pop()?;
                let cls = self.pop()?;
                self.push(Node::NewObj(cls, args, kwargs));
            }
            op::BUILD => {
                let state = self.pop()?;
                let t = self.top()?;
                self.wrap(t, |inner| Node::Build(inner, state));
            }
            op::PERSID => {
                let pid = self.line()?.to_string();
                let pid = self.node(Node::Leaf(Value::Str(pid)));
                self.push(Node::Persistent(pid));
            }
            op::BINPERSID => {
                let pid = self.pop()?;
                self.push(Node::Persistent(pid));
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// The memo: `PUT` stores the top of the stack under a key, `GET` pushes it back.
    fn memo_op(&mut self, op: u8) -> R<bool> {
        match op {
            op::PUT | op::BINPUT | op::LONG_BINPUT | op::MEMOIZE => {
                let key = match op {
                    b'p' => self.line()?.trim().parse::<u64>().map_err(|_| Problem::BadMemoIndex("PUT"))?,
                    b'q' => self.u8()? as u64,
                    b'r' => self.len_u32()? as u64,
                    _ => self.memo.len() as u64,
                };
                let t = self.top()?;
                self.memo.insert(key, t);
            }
            op::GET | op::BINGET | op::LONG_BINGET => {
                let key = match op {
                    b'g' => self.line()?.trim().parse::<u64>().map_err(|_| Problem::BadMemoIndex("GET"))?,
                    b'h' => self.u8()? as u64,
                    _ => self.len_u32()? as u64,
                };
                let id = *self.memo.get(&key).ok_or(Problem::MemoMissing(key))?;
                self.stack.push(id);
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    fn expand(&self, id: Id, depth: usize, budget: &mut usize) -> R<Value> {
        if depth > MAX_DEPTH {
            return Err(Problem::TooDeep);
        }
        let cost = match &self.arena[id] {
            Node::Leaf(Value::Str(s)) => 1 + s.len(),
            Node::Leaf(Value::Bytes(b) | Value::BigInt(b)) => 1 + b.len(),
            _ => 1,
        };
        *budget = budget.checked_sub(cost).ok_or(Problem::TooWide)?;
        let d = depth + 1;
        let boxed = |i: Id, b: &mut usize| self.expand(i, d, b).map(Box::new);
        let seq = |v: &[Id], b: &mut usize| v.iter().map(|&i| self.expand(i, d, b)).collect::<R<Vec<_>>>();
        let pairs = |v: &[(Id, Id)], b: &mut usize| {
            v.iter().map(|&(k, x)| Ok((self.expand(k, d, b)?, self.expand(x, d, b)?))).collect::<R<Vec<_>>>()
        };
        Ok(match &self.arena[id] {
            Node::Leaf(v) => v.clone(),
            Node::Tuple(v) => Value::Tuple(seq(v, budget)?),
            Node::List(v) => Value::List(seq(v, budget)?),
            Node::Set(v) => Value::Set(seq(v, budget)?),
            Node::Dict(v) => Value::Dict(pairs(v, budget)?),
            Node::Reduce(f, a) => Value::Reduce { func: boxed(*f, budget)?, args: boxed(*a, budget)? },
            Node::NewObj(c, a, k) => {
                Value::NewObj { cls: boxed(*c, budget)?, args: boxed(*a, budget)?, kwargs: boxed(*k, budget)? }
            }
            Node::Build(o, s) => Value::Build { obj: boxed(*o, budget)?, state: boxed(*s, budget)? },
            Node::Persistent(p) => Value::Persistent(boxed(*p, budget)?),
            Node::SetItems(o, v) => Value::SetItems { obj: boxed(*o, budget)?, items: pairs(v, budget)? },
            Node::Appends(o, v) => Value::Appends { obj: boxed(*o, budget)?, items: seq(v, budget)? },
        })
    }
}

/// Why an opcode that no family handles is refused.
fn unsupported(op: u8) -> Problem {
    match op {
        op::STRING | op::UNICODE => Problem::Unsupported("text STRING/UNICODE opcodes (protocol 0)"),
        op::EXT1..=op::EXT4 => Problem::Unsupported("extension registry codes (EXT1/2/4)"),
        op::NEXT_BUFFER | op::READONLY_BUFFER => Problem::Unsupported("out-of-band buffers (protocol 5)"),
        _ => Problem::UnknownOpcode(op),
    }
}

#[cfg(test)]
#[path = "pickle_tests.rs"]
mod tests;

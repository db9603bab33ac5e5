//! Why a field path (`a.b`, `a[3]`) cannot be read from a message type: the extractor and the
//! protobuf reader check a recipe's paths against the schema before any message is read.
use std::fmt;

/// A field path the schema cannot serve; each names the path and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldPathError {
    pub path: String,
    pub problem: PathProblem,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PathProblem {
    /// A segment that is not `name` or `name[index]`.
    BadSegment { segment: String },
    /// `name` follows a field that has no fields (`inside`: its type, when known).
    InsideLeaf { name: String, inside: Option<String> },
    /// The message type has no field `name`; `fields` are the ones it has.
    NoField { message: String, name: String, fields: Vec<String> },
    /// `name[i]` on a field that is not an array (protobuf: not a repeated field).
    NotArray { name: String, repeated: bool },
    /// `name[i]` past the end of a fixed-size array of `len`.
    PastFixedEnd { name: String, len: usize },
    /// The path ends on a field of this type, not a number.
    NotNumeric { kind: String },
}

impl FieldPathError {
    pub fn new(path: &str, problem: PathProblem) -> Self {
        FieldPathError { path: path.to_string(), problem }
    }
}

impl fmt::Display for FieldPathError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let path = &self.path;
        match &self.problem {
            PathProblem::BadSegment { segment } => write!(f, "path {path}: bad segment `{segment}`"),
            PathProblem::InsideLeaf { name, inside: Some(t) } => {
                write!(f, "path {path}: `{name}` is inside a {t}, which has no fields")
            }
            PathProblem::InsideLeaf { name, inside: None } => {
                write!(f, "path {path}: `{name}` is inside a field that has no fields")
            }
            PathProblem::NoField { message, name, fields } => {
                write!(f, "path {path}: {message} has no field `{name}` (fields: {})", fields.join(", "))
            }
            PathProblem::NotArray { name, repeated: false } => write!(f, "path {path}: `{name}` is not an array"),
            PathProblem::NotArray { name, repeated: true } => {
                write!(f, "path {path}: `{name}` is not a repeated field")
            }
            PathProblem::PastFixedEnd { name, len } => write!(f, "path {path}: `{name}` has {len} elements"),
            PathProblem::NotNumeric { kind } => write!(f, "path {path}: the field is a {kind}, not a number"),
        }
    }
}

impl std::error::Error for FieldPathError {}

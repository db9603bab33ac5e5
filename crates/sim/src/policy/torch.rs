//! PyTorch files read without Python: the legacy format (torch < 1.6, a run of pickles then raw storages)
//! and the zip format (`<dir>/data.pkl` plus `<dir>/data/<key>` raw storages).
//!
//! Tensors are found by walking what the pickle holds: an `nn.Module` (its `_parameters`, `_buffers`,
//! `_modules`, and attributes that are tensors or numpy arrays, such as apex's `obs_mean`), or a dict /
//! state dict (tensor values by key; `model_state_dict` and `state_dict` entries are walked in place, so
//! their keys keep their usual names). Every tensor is returned contiguous, row-major, as f32.
use super::pickle::{self, Value};
use cassette_data::error::{Error, IoContext, Result};
use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

/// The first pickle of a legacy file: 0x1950a86a20f9469cfc6c, little-endian, as LONG1 stores it.
const LEGACY_MAGIC: [u8; 10] = [0x6c, 0xfc, 0x9c, 0x46, 0xf9, 0x20, 0x6a, 0xa8, 0x50, 0x19];
/// Largest tensor accepted, in elements (1 GiB of f32), so a bad shape cannot ask for all memory.
const MAX_NUMEL: usize = 1 << 28;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TorchFormat {
    Legacy,
    Zip,
}

/// A dense tensor in row-major order.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

#[derive(Debug)]
pub struct TorchFile {
    pub path: PathBuf,
    pub format: TorchFormat,
    /// The decoded main pickle (module or dict), for reading non-tensor attributes.
    pub root: Value,
    tensors: Vec<(String, Tensor)>,
}

impl TorchFile {
    pub fn open(path: impl AsRef<Path>) -> Result<TorchFile> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).at(path)?;
        Self::from_bytes(path, &bytes)
    }

    /// Parses file contents; `path` is only used in error messages.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<TorchFile> {
        let (format, root, storages) = if bytes.starts_with(b"PK\x03\x04") {
            let (root, st) = read_zip(path, bytes)?;
            (TorchFormat::Zip, root, st)
        } else if bytes.first() == Some(&0x80) {
            let (root, st) = read_legacy(path, bytes)?;
            (TorchFormat::Legacy, root, st)
        } else {
            let head: Vec<String> = bytes.iter().take(4).map(|b| format!("{b:02x}")).collect();
            return Err(Error::invalid(
                path,
                "file header",
                format!("not a PyTorch file: starts with {} (want a zip archive or a pickle)", head.join(" ")),
            ));
        };
        let mut tensors = Vec::new();
        Walker { path, storages: &storages, out: &mut tensors }.walk(&root, "", 0)?;
        Ok(TorchFile { path: path.to_path_buf(), format, root, tensors })
    }

    pub fn tensors(&self) -> &[(String, Tensor)] {
        &self.tensors
    }
    pub fn get(&self, name: &str) -> Option<&Tensor> {
        self.tensors.iter().find(|(n, _)| n == name).map(|(_, t)| t)
    }
    /// The named tensor, or an error listing the tensors the file does hold.
    pub fn require(&self, name: &str) -> Result<&Tensor> {
        self.get(name).ok_or_else(|| {
            let names: Vec<&str> = self.tensors.iter().map(|(n, _)| n.as_str()).collect();
            Error::missing(&self.path, name, format!("the file holds [{}]", names.join(", ")))
        })
    }
    /// The named tensor with its shape checked.
    pub fn require_shape(&self, name: &str, shape: &[usize]) -> Result<&Tensor> {
        let t = self.require(name)?;
        if t.shape != shape {
            return Err(Error::invalid(&self.path, name, format!("shape {:?}, expected {shape:?}", t.shape)));
        }
        Ok(t)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum DType {
    F32,
    F64,
    F16,
    BF16,
}

impl DType {
    fn from_storage(name: &str) -> Option<DType> {
        Some(match name {
            "FloatStorage" => DType::F32,
            "DoubleStorage" => DType::F64,
            "HalfStorage" => DType::F16,
            "BFloat16Storage" => DType::BF16,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            DType::F32 => 4,
            DType::F64 => 8,
            DType::F16 | DType::BF16 => 2,
        }
    }
    /// Element `i` of little-endian storage bytes, as f32.
    fn read(self, b: &[u8], i: usize) -> f32 {
        let n = self.size();
        let e = &b[i * n..i * n + n];
        match self {
            DType::F32 => f32::from_le_bytes([e[0], e[1], e[2], e[3]]),
            DType::F64 => f64::from_le_bytes([e[0], e[1], e[2], e[3], e[4], e[5], e[6], e[7]]) as f32,
            DType::BF16 => f32::from_bits((u16::from_le_bytes([e[0], e[1]]) as u32) << 16),
            DType::F16 => f16_to_f32(u16::from_le_bytes([e[0], e[1]])),
        }
    }
}

fn f16_to_f32(h: u16) -> f32 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = ((h >> 10) & 0x1f) as i32;
    let frac = (h & 0x3ff) as f32;
    sign * match exp {
        0 => frac * 2f32.powi(-24),
        31 => {
            if frac == 0.0 {
                f32::INFINITY
            } else {
                f32::NAN
            }
        }
        _ => (1.0 + frac / 1024.0) * 2f32.powi(exp - 15),
    }
}

/// Raw storage bytes by key.
struct Storage {
    dtype: DType,
    bytes: Vec<u8>,
}

/// What a storage persistent id says: ('storage', torch.XStorage, key, location, numel[, view]).
struct StorageRef {
    dtype: DType,
    key: String,
    numel: usize,
    /// Element offset of a legacy storage view into its root storage.
    view_offset: usize,
}

/// Why a pickled tensor could not be rebuilt.
#[derive(Debug, thiserror::Error)]
enum Unreadable {
    /// A part of the object graph that is not the shape PyTorch or numpy writes.
    #[error("{0}")]
    Malformed(&'static str),
    #[error("persistent id is not a storage: {0}")]
    NotAStorage(String),
    #[error("storage type {0} is not supported (want Float/Double/Half/BFloat16)")]
    StorageType(String),
    #[error("storage {0} is missing from the file")]
    MissingStorage(String),
    #[error("storage {0} is used with two element types")]
    TwoElementTypes(String),
    #[error("tensor shape {0:?} is too large")]
    TooLarge(Vec<usize>),
    #[error("tensor (offset {offset}, shape {shape:?}, stride {stride:?}) reaches past its storage of {len} elements")]
    PastStorage { offset: usize, shape: Vec<usize>, stride: Vec<usize>, len: usize },
    #[error("numpy dtype {0} is not supported (want f2/f4/f8)")]
    NumpyDtype(String),
}

fn storage_ref(pid: &Value) -> std::result::Result<StorageRef, Unreadable> {
    let t = pid.as_seq().ok_or(Unreadable::Malformed("persistent id is not a tuple"))?;
    if t.len() < 5 || t[0].as_str() != Some("storage") {
        return Err(Unreadable::NotAStorage(format!("{pid:?}")));
    }
    let (module, name) = t[1].global().ok_or(Unreadable::Malformed("storage type is not a class name"))?;
    let dtype = DType::from_storage(name)
        .filter(|_| module == "torch")
        .ok_or_else(|| Unreadable::StorageType(format!("{module}.{name}")))?;
    let key = t[2].as_str().ok_or(Unreadable::Malformed("storage key is not a string"))?.to_string();
    let numel = t[4]
        .as_int()
        .and_then(|n| usize::try_from(n).ok())
        .ok_or(Unreadable::Malformed("storage size is not a count"))?;
    let mut view_offset = 0;
    if let Some(view) = t.get(5).filter(|v| **v != Value::None) {
        let v = view
            .as_seq()
            .filter(|v| v.len() == 3)
            .ok_or(Unreadable::Malformed("storage view is not (key, offset, size)"))?;
        view_offset = v[1]
            .as_int()
            .and_then(|n| usize::try_from(n).ok())
            .ok_or(Unreadable::Malformed("bad storage view offset"))?;
    }
    Ok(StorageRef { dtype, key, numel, view_offset })
}

/// All storage ids the object refers to (so the legacy reader knows each key's element size).
fn collect_storage_refs(v: &Value, out: &mut Vec<StorageRef>) {
    match v {
        Value::Persistent(pid) => {
            if let Ok(r) = storage_ref(pid) {
                out.push(r);
            }
        }
        Value::Tuple(x) | Value::List(x) | Value::Set(x) => x.iter().for_each(|i| collect_storage_refs(i, out)),
        Value::Dict(d) => d.iter().for_each(|(k, i)| {
            collect_storage_refs(k, out);
            collect_storage_refs(i, out)
        }),
        Value::Reduce { func: a, args: b } | Value::Build { obj: a, state: b } => {
            collect_storage_refs(a, out);
            collect_storage_refs(b, out);
        }
        Value::NewObj { cls, args, kwargs } => [cls, args, kwargs].iter().for_each(|i| collect_storage_refs(i, out)),
        Value::SetItems { obj, items } => {
            collect_storage_refs(obj, out);
            items.iter().for_each(|(k, i)| {
                collect_storage_refs(k, out);
                collect_storage_refs(i, out)
            });
        }
        Value::Appends { obj, items } => {
            collect_storage_refs(obj, out);
            items.iter().for_each(|i| collect_storage_refs(i, out));
        }
        _ => {}
    }
}

fn pickle_at(path: &Path, bytes: &[u8], start: usize, what: &str) -> Result<(Value, usize)> {
    pickle::load(&bytes[start..])
        .map(|(v, n)| (v, start + n))
        .map_err(|e| Error::invalid(path, what, format!("byte {}: {}", start + e.offset, e.problem)))
}

fn read_legacy(path: &Path, bytes: &[u8]) -> Result<(Value, HashMap<String, Storage>)> {
    let (magic, pos) = pickle_at(path, bytes, 0, "legacy header")?;
    if magic != Value::BigInt(LEGACY_MAGIC.to_vec()) {
        return Err(Error::invalid(path, "legacy header", "a pickle, but not a PyTorch file (magic number missing)"));
    }
    let (protocol, pos) = pickle_at(path, bytes, pos, "legacy protocol version")?;
    if protocol.as_int() != Some(1001) {
        return Err(Error::invalid(path, "legacy protocol version", format!("{protocol:?}, only 1001 is supported")));
    }
    let (sys_info, pos) = pickle_at(path, bytes, pos, "legacy sys info")?;
    if sys_info.get("little_endian") == Some(&Value::Bool(false)) {
        return Err(Error::invalid(path, "legacy sys info", "big-endian files are not supported"));
    }
    let (root, pos) = pickle_at(path, bytes, pos, "module pickle")?;
    let (keys, mut pos) = pickle_at(path, bytes, pos, "storage key list")?;
    let keys = keys.as_seq().ok_or_else(|| Error::invalid(path, "storage key list", "not a list"))?;
    let mut refs = Vec::new();
    collect_storage_refs(&root, &mut refs);
    let dtypes: HashMap<&str, DType> = refs.iter().map(|r| (r.key.as_str(), r.dtype)).collect();
    let mut storages = HashMap::new();
    for key in keys {
        let key = key.as_str().ok_or_else(|| Error::invalid(path, "storage key list", "a key is not a string"))?;
        let field = || format!("storage {key}");
        let dtype =
            *dtypes.get(key).ok_or_else(|| Error::invalid(path, field(), "listed but never used, type unknown"))?;
        let head = bytes.get(pos..pos + 8).ok_or_else(|| Error::invalid(path, field(), "file ends before its size"))?;
        let n = u64::from_le_bytes(head.try_into().expect("8 bytes"));
        let len = usize::try_from(n).ok().and_then(|n| n.checked_mul(dtype.size()));
        let end = len.and_then(|l| (pos + 8).checked_add(l)).filter(|&e| e <= bytes.len());
        let end =
            end.ok_or_else(|| Error::invalid(path, field(), format!("{n} elements run past the end of the file")))?;
        storages.insert(key.to_string(), Storage { dtype, bytes: bytes[pos + 8..end].to_vec() });
        pos = end;
    }
    Ok((root, storages))
}

fn read_zip(path: &Path, bytes: &[u8]) -> Result<(Value, HashMap<String, Storage>)> {
    let zerr = |e: zip::result::ZipError| Error::invalid(path, "zip archive", e.to_string());
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes)).map_err(zerr)?;
    let pkl_name = zip.file_names().filter(|n| n.ends_with("data.pkl")).min_by_key(|n| n.len()).map(str::to_string);
    let pkl_name =
        pkl_name.ok_or_else(|| Error::invalid(path, "zip archive", "no data.pkl inside: not a torch.save archive"))?;
    let dir = &pkl_name[..pkl_name.len() - "data.pkl".len()];
    if let Ok(mut f) = zip.by_name(&format!("{dir}byteorder")) {
        let mut order = String::new();
        let _ = f.by_ref().take(16).read_to_string(&mut order);
        if order.trim() == "big" {
            return Err(Error::invalid(path, "byteorder", "big-endian archives are not supported"));
        }
    }
    let pkl = read_entry(&mut zip, path, &pkl_name, None)?;
    let root = pickle::load(&pkl).map_err(|e| Error::invalid(path, &pkl_name, e.to_string()))?.0;
    let mut refs = Vec::new();
    collect_storage_refs(&root, &mut refs);
    let mut storages = HashMap::new();
    for r in refs {
        if storages.contains_key(&r.key) {
            continue;
        }
        let name = format!("{dir}data/{}", r.key);
        let want = r.numel.checked_mul(r.dtype.size()).ok_or_else(|| Error::invalid(path, &name, "size overflows"))?;
        let data = read_entry(&mut zip, path, &name, Some(want))?;
        storages.insert(r.key, Storage { dtype: r.dtype, bytes: data });
    }
    Ok((root, storages))
}

/// Reads an archive entry; with `want`, exactly that many bytes (never more, whatever the entry claims).
fn read_entry(
    zip: &mut zip::ZipArchive<std::io::Cursor<&[u8]>>,
    path: &Path,
    name: &str,
    want: Option<usize>,
) -> Result<Vec<u8>> {
    let mut f = zip.by_name(name).map_err(|e| Error::invalid(path, name, format!("zip entry: {e}")))?;
    let limit = want.unwrap_or(64 << 20) as u64;
    let mut out = Vec::new();
    f.by_ref()
        .take(limit + 1)
        .read_to_end(&mut out)
        .map_err(|e| Error::invalid(path, name, format!("zip entry: {e}")))?;
    match want {
        Some(w) if out.len() < w => {
            Err(Error::invalid(path, name, format!("{} bytes, the pickle says {w}", out.len())))
        }
        Some(w) => {
            out.truncate(w);
            Ok(out)
        }
        None if out.len() as u64 > limit => Err(Error::invalid(path, name, "larger than 64 MiB")),
        None => Ok(out),
    }
}

struct Walker<'a> {
    path: &'a Path,
    storages: &'a HashMap<String, Storage>,
    out: &'a mut Vec<(String, Tensor)>,
}

impl Walker<'_> {
    fn walk(&mut self, v: &Value, prefix: &str, depth: usize) -> Result<()> {
        if depth > 64 {
            return Ok(());
        }
        if let Some(t) = self.tensor(v, prefix)? {
            self.out.push((prefix.trim_end_matches('.').to_string(), t));
            return Ok(());
        }
        // nn.Module: Build { NewObj(cls), state: {'_parameters': .., '_buffers': .., '_modules': .., attrs } }
        if let Value::Build { state, obj } = v
            && matches!(**obj, Value::NewObj { .. } | Value::Reduce { .. })
            && state.get("_parameters").is_some()
        {
            for (k, x) in state.as_dict().unwrap_or(&[]) {
                let Some(k) = k.as_str() else { continue };
                match k {
                    "_parameters" | "_buffers" | "_modules" => {
                        for (name, child) in x.as_dict().unwrap_or(&[]) {
                            if let Some(name) = name.as_str() {
                                self.walk(child, &format!("{prefix}{name}."), depth + 1)?;
                            }
                        }
                    }
                    _ => {
                        if let Some(t) = self.tensor(x, k)? {
                            self.out.push((format!("{prefix}{k}"), t));
                        }
                    }
                }
            }
            return Ok(());
        }
        if let Some(d) = v.as_dict() {
            for (k, x) in d {
                let Some(k) = k.as_str() else { continue };
                let p = if matches!(k, "state_dict" | "model_state_dict") {
                    prefix.to_string()
                } else {
                    format!("{prefix}{k}.")
                };
                self.walk(x, &p, depth + 1)?;
            }
        }
        Ok(())
    }

    /// A torch tensor, parameter or numpy array/scalar as a dense tensor; None for anything else.
    fn tensor(&self, v: &Value, name: &str) -> Result<Option<Tensor>> {
        let name = name.trim_end_matches('.');
        let bad = |why: Unreadable| Error::invalid(self.path, name, why.to_string());
        match v {
            Value::Reduce { func, args } => {
                let args = args.as_seq().unwrap_or(&[]);
                match func.global() {
                    Some(("torch._utils", "_rebuild_parameter" | "_rebuild_parameter_with_state")) => {
                        match args.first() {
                            Some(inner) => self.tensor(inner, name),
                            None => Err(bad(Unreadable::Malformed("parameter without data"))),
                        }
                    }
                    Some(("torch._utils", "_rebuild_tensor_v2" | "_rebuild_tensor")) => {
                        self.torch_tensor(args).map(Some).map_err(bad)
                    }
                    Some((m, "scalar")) if m.starts_with("numpy") => numpy_scalar(args).map(Some).map_err(bad),
                    _ => Ok(None),
                }
            }
            Value::Build { obj, state } => match &**obj {
                Value::Reduce { func, .. } if matches!(func.global(), Some((m, "_reconstruct")) if m.starts_with("numpy")) => {
                    numpy_array(state).map(Some).map_err(bad)
                }
                _ => Ok(None),
            },
            _ => Ok(None),
        }
    }

    /// `_rebuild_tensor_v2(storage, storage_offset, size, stride, ...)`.
    fn torch_tensor(&self, args: &[Value]) -> std::result::Result<Tensor, Unreadable> {
        let [storage, offset, size, stride, ..] = args else {
            return Err(Unreadable::Malformed("tensor rebuild with too few arguments"));
        };
        let Value::Persistent(pid) = storage else {
            return Err(Unreadable::Malformed("tensor storage is not a persistent id"));
        };
        let r = storage_ref(pid)?;
        let st = self.storages.get(&r.key).ok_or_else(|| Unreadable::MissingStorage(r.key.clone()))?;
        if st.dtype != r.dtype {
            return Err(Unreadable::TwoElementTypes(r.key.clone()));
        }
        let dims = |v: &Value, what: &'static str| -> std::result::Result<Vec<usize>, Unreadable> {
            let s = v.as_seq().ok_or(Unreadable::Malformed(what))?;
            s.iter()
                .map(|d| d.as_int().and_then(|d| usize::try_from(d).ok()).ok_or(Unreadable::Malformed(what)))
                .collect()
        };
        let shape = dims(size, "tensor size is not a tuple of counts")?;
        let stride = dims(stride, "tensor stride is not a tuple of counts")?;
        if shape.len() != stride.len() {
            return Err(Unreadable::Malformed("tensor size and stride differ in length"));
        }
        let offset =
            offset.as_int().and_then(|o| usize::try_from(o).ok()).ok_or(Unreadable::Malformed("bad storage offset"))?
                + r.view_offset;
        gather(&st.bytes, st.dtype, offset, &shape, &stride).map(|data| Tensor { shape, data })
    }
}

/// Reads a strided view of a storage into a dense row-major buffer, checking every bound first.
fn gather(
    bytes: &[u8],
    dtype: DType,
    offset: usize,
    shape: &[usize],
    stride: &[usize],
) -> std::result::Result<Vec<f32>, Unreadable> {
    let len = bytes.len() / dtype.size();
    let numel = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).filter(|&n| n <= MAX_NUMEL);
    let numel = numel.ok_or_else(|| Unreadable::TooLarge(shape.to_vec()))?;
    if numel == 0 {
        return Ok(Vec::new());
    }
    let last =
        shape.iter().zip(stride).try_fold(offset, |a, (&d, &s)| (d - 1).checked_mul(s).and_then(|x| a.checked_add(x)));
    if last.is_none_or(|l| l >= len) {
        return Err(Unreadable::PastStorage { offset, shape: shape.to_vec(), stride: stride.to_vec(), len });
    }
    let mut out = Vec::with_capacity(numel);
    let mut idx = vec![0usize; shape.len()];
    for _ in 0..numel {
        let at = offset + idx.iter().zip(stride).map(|(i, s)| i * s).sum::<usize>();
        out.push(dtype.read(bytes, at));
        for k in (0..shape.len()).rev() {
            idx[k] += 1;
            if idx[k] < shape[k] {
                break;
            }
            idx[k] = 0;
        }
    }
    Ok(out)
}

/// numpy dtype from `numpy.dtype('f4', ...)` with BUILD state (version, byteorder, ...).
fn numpy_dtype(v: &Value) -> std::result::Result<DType, Unreadable> {
    let (reduce, state) = match v {
        Value::Build { obj, state } => (&**obj, Some(&**state)),
        other => (other, None),
    };
    let Value::Reduce { args, .. } = reduce else { return Err(Unreadable::Malformed("numpy dtype is not dtype(...)")) };
    let code = args
        .as_seq()
        .and_then(|a| a.first())
        .and_then(Value::as_str)
        .ok_or(Unreadable::Malformed("numpy dtype has no type code"))?;
    let order = state.and_then(Value::as_seq).and_then(|s| s.get(1)).and_then(Value::as_str).unwrap_or("<");
    if order == ">" {
        return Err(Unreadable::Malformed("big-endian numpy arrays are not supported"));
    }
    match code {
        "f4" => Ok(DType::F32),
        "f8" => Ok(DType::F64),
        "f2" => Ok(DType::F16),
        c => Err(Unreadable::NumpyDtype(c.to_string())),
    }
}

/// Raw bytes pickled as bytes (protocol 3+) or as `_codecs.encode(str, 'latin1')` (protocol 2).
fn numpy_bytes(v: &Value) -> std::result::Result<Vec<u8>, Unreadable> {
    match v {
        Value::Bytes(b) => Ok(b.clone()),
        Value::Reduce { func, args } if func.is_global("_codecs", "encode") => {
            let a = args.as_seq().unwrap_or(&[]);
            let s =
                a.first().and_then(Value::as_str).ok_or(Unreadable::Malformed("encoded numpy data is not a string"))?;
            s.chars()
                .map(|c| u8::try_from(c as u32).map_err(|_| Unreadable::Malformed("numpy data is not latin-1")))
                .collect()
        }
        _ => Err(Unreadable::Malformed("numpy data is neither bytes nor latin-1 text")),
    }
}

/// BUILD state of `numpy.core.multiarray._reconstruct`: (version, shape, dtype, is_fortran, data).
fn numpy_array(state: &Value) -> std::result::Result<Tensor, Unreadable> {
    let s = state
        .as_seq()
        .filter(|s| s.len() == 5)
        .ok_or(Unreadable::Malformed("numpy array state is not (version, shape, dtype, fortran, data)"))?;
    let shape: Vec<usize> = s[1]
        .as_seq()
        .ok_or(Unreadable::Malformed("numpy shape is not a tuple"))?
        .iter()
        .map(|d| d.as_int().and_then(|d| usize::try_from(d).ok()).ok_or(Unreadable::Malformed("bad numpy shape")))
        .collect::<std::result::Result<_, _>>()?;
    let dtype = numpy_dtype(&s[2])?;
    let bytes = numpy_bytes(&s[4])?;
    // Fortran order is column-major: strides grow from the first axis.
    let mut stride = vec![1usize; shape.len()];
    let fortran = s[3] == Value::Bool(true);
    for k in 1..shape.len() {
        if fortran {
            stride[k] = stride[k - 1].saturating_mul(shape[k - 1]);
        } else {
            let j = shape.len() - 1 - k;
            stride[j] = stride[j + 1].saturating_mul(shape[j + 1]);
        }
    }
    let data = gather(&bytes, dtype, 0, &shape, &stride)?;
    Ok(Tensor { shape, data })
}

/// `numpy.core.multiarray.scalar(dtype, bytes)` as a 0-d tensor.
fn numpy_scalar(args: &[Value]) -> std::result::Result<Tensor, Unreadable> {
    let [dtype, data] = args else { return Err(Unreadable::Malformed("numpy scalar is not (dtype, data)")) };
    let dtype = numpy_dtype(dtype)?;
    let bytes = numpy_bytes(data)?;
    if bytes.len() != dtype.size() {
        return Err(Unreadable::Malformed("numpy scalar has the wrong number of bytes"));
    }
    Ok(Tensor { shape: vec![], data: vec![dtype.read(&bytes, 0)] })
}

#[cfg(test)]
#[path = "torch_tests.rs"]
mod tests;

//! Shared by cdr_decode and ros1_decode (a module of each, not a target): the field paths to try
//! against whatever schema is in play, and the compiled extractor run over them.
use std::borrow::Cow;

use cassette_mcap::{extract, msgdef};

/// A fuzzed schema and payload: a u16 length, that many bytes of schema text, the rest.
pub fn schema_and_payload(data: &[u8]) -> Option<(Cow<'_, str>, &[u8])> {
    let (len, rest) = data.split_first_chunk::<2>().map(|(l, r)| (u16::from_le_bytes(*l) as usize, r))?;
    let (text, payload) = rest.split_at(len.min(rest.len()));
    Some((String::from_utf8_lossy(text), payload))
}

/// Every top-level field, and one level below the first message-typed field.
fn paths(s: &msgdef::MsgSchema) -> Vec<String> {
    let root = s.root();
    let mut out: Vec<String> = root.fields.iter().map(|f| f.name.to_string()).collect();
    for f in &root.fields {
        if let (msgdef::FieldType::Msg(m), msgdef::Array::None) = (f.ty, f.array) {
            out.extend(s.msgs[m].fields.iter().map(|g| format!("{}.{}", f.name, g.name)));
            break;
        }
    }
    out
}

pub fn extract_all(s: &msgdef::MsgSchema, payload: &[u8]) {
    let paths = paths(s);
    let refs: Vec<&str> = paths.iter().map(String::as_str).collect();
    for chunk in refs.chunks(3) {
        if let Ok(x) = extract::Extractor::new(s, chunk) {
            let mut out = vec![Vec::new(); chunk.len()];
            let _ = x.extract(payload, &mut out);
        }
    }
}

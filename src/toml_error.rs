//! Recipe files' TOML errors, as errors naming the file, the line and column, and the line.
use std::path::Path;

use cassette_data::error::Error;

/// A TOML error as "FILE: line L, column C: `the line`: what is wrong" (toml's own rendering
/// carries the position and the line when it has the text).
pub fn toml_error(e: &toml::de::Error, path: &Path) -> Error {
    let shown = e.to_string();
    let position = shown.lines().next().and_then(|l| l.strip_prefix("TOML parse error at ")).map(str::to_string);
    let source_line = shown.lines().find_map(|l| {
        l.split_once(" | ").filter(|(n, _)| n.trim().parse::<u32>().is_ok()).map(|(_, t)| t.trim().to_string())
    });
    let field = position.or_else(|| e.span().map(|s| format!("byte {}", s.start))).unwrap_or_else(|| "recipe".into());
    let what = match source_line {
        Some(l) if !l.is_empty() => format!("`{l}`: {}", e.message()),
        _ => e.message().to_string(),
    };
    Error::invalid(path, field, what)
}

//! The MCAP conformance inputs: six record sets, each written with every valid combination of ten
//! writer features (chunks, message and chunk indexes, statistics, schemas and channels repeated
//! in the summary, attachment and metadata indexes, summary offsets, padded records): 416 files,
//! written by tests/conformance/generate.mjs with the pinned @mcap/core, each beside a JSON of
//! what it holds. Cassette's reader must report every file exactly, answer from the summary
//! whenever the summary holds the answer, and agree with the Python mcap reader.
mod mcap_common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use cassette::mcap::{LogInfo, LogReader};
use mcap_common::*;
use serde_json::{Value as J, json};

const FILES: usize = 416;

/// The generated inputs, (re)written when the generator or the @mcap/core pin changed.
fn inputs() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("mcap-conformance");
        let generator = repo().join("tests/conformance/generate.mjs");
        let lock = repo().join("tests/conformance/package-lock.json");
        let stamp = format!(
            "{:08x}",
            crc32fast::hash(&[std::fs::read(&generator).unwrap(), std::fs::read(&lock).unwrap()].concat())
        );
        if std::fs::read_to_string(out.join("stamp")).ok().as_deref() == Some(stamp.as_str()) {
            return out;
        }
        let node_dir = repo().join(".deps/node");
        assert!(
            node_dir.join("node_modules/@mcap/core").is_dir(),
            "the pinned @mcap/core is missing from {} (run `make deps`)",
            node_dir.display()
        );
        let fresh = out.with_extension("tmp");
        let _ = std::fs::remove_dir_all(&fresh);
        let run = Command::new("node")
            .arg(&generator)
            .arg(&fresh)
            .arg(&node_dir)
            .output()
            .expect("node runs (run `make deps`)");
        assert!(run.status.success(), "generate.mjs failed: {}", String::from_utf8_lossy(&run.stderr));
        std::fs::write(fresh.join("stamp"), &stamp).unwrap();
        let _ = std::fs::remove_dir_all(&out);
        std::fs::rename(&fresh, &out).unwrap();
        out
    })
}

/// Every input with its truth JSON; exactly [`FILES`] of them.
fn cases() -> Vec<(PathBuf, J)> {
    let files = mcap_files(inputs());
    assert_eq!(files.len(), FILES, "MCAP conformance inputs in {}", inputs().display());
    files
        .into_iter()
        .map(|f| {
            let truth = std::fs::read(f.with_extension("json"))
                .unwrap_or_else(|e| panic!("{}: no truth JSON: {e}", f.display()));
            (f, serde_json::from_slice(&truth).unwrap())
        })
        .collect()
}

fn has(truth: &J, feature: &str) -> bool {
    truth["features"].as_array().unwrap().iter().any(|f| f == feature)
}

fn non_empty(truth: &J, field: &str) -> bool {
    !truth[field].as_array().unwrap().is_empty()
}

/// Whether the summary alone answers: statistics, and every channel, attachment and metadata
/// record repeated or indexed in it (schemas the summary lacks may be looked up; that reads no
/// messages).
fn summary_answers(truth: &J) -> bool {
    has(truth, "st")
        && (!non_empty(truth, "topics") || has(truth, "rch"))
        && (!non_empty(truth, "attachments") || has(truth, "ax"))
        && (!non_empty(truth, "metadata") || has(truth, "mdx"))
}

/// The reader's answer in the truth JSON's terms.
fn as_truth(info: &LogInfo) -> J {
    let topics: Vec<J> = info
        .topics
        .iter()
        .map(|t| {
            json!({"topic": t.topic, "message_encoding": t.message_encoding, "schema_name": t.message_type,
                   "schema_encoding": t.schema_encoding, "messages": t.messages})
        })
        .collect();
    let attachments: Vec<J> = info
        .attachments
        .iter()
        .map(|a| json!({"name": a.name, "media_type": a.media_type, "log_time": a.log_time_ns, "create_time": a.create_time_ns, "size": a.bytes}))
        .collect();
    json!({"profile": info.profile, "library": info.library, "messages": info.messages, "start_ns": info.start_ns,
           "end_ns": info.end_ns, "topics": topics, "attachments": attachments, "metadata": info.metadata})
}

/// The truth JSON without what the reader does not report (channel ids, schema list, entries).
fn expected(truth: &J) -> J {
    let mut want = truth.clone();
    let w = want.as_object_mut().unwrap();
    for t in w["topics"].as_array_mut().unwrap() {
        t.as_object_mut().unwrap().remove("channel_id");
    }
    w["metadata"] = w["metadata"].as_array().unwrap().iter().map(|m| m["name"].clone()).collect();
    w.remove("features");
    w.remove("schemas");
    want
}

/// What is wrong with cassette's reading of one file, if anything.
fn check(file: &Path, truth: &J) -> Result<(), String> {
    let log = LogReader::open(file).map_err(|e| format!("open: {e}"))?;
    let info = log.info().map_err(|e| format!("info: {e}"))?;
    json_eq(&as_truth(&info), &expected(truth), "info")?;
    let summary = ["st", "rsh", "rch", "ax", "mdx", "chx"].iter().any(|f| has(truth, f));
    if info.has_summary != summary {
        return Err(format!(
            "has_summary {} but the file {} a summary",
            info.has_summary,
            if summary { "has" } else { "has no" }
        ));
    }
    if info.scanned == summary_answers(truth) {
        return Err(format!(
            "scanned is {}, the summary {} the answer",
            info.scanned,
            if info.scanned { "holds" } else { "does not hold" }
        ));
    }
    if info.damage().is_some() {
        return Err(format!("reported damaged: {:?}", info.damage()));
    }
    for m in truth["metadata"].as_array().unwrap() {
        let got = log.metadata(m["name"].as_str().unwrap()).map_err(|e| format!("metadata: {e}"))?;
        let want: BTreeMap<String, String> = serde_json::from_value(m["entries"].clone()).unwrap();
        if got.as_ref() != Some(&want) {
            return Err(format!("metadata {}: {got:?} != {want:?}", m["name"]));
        }
    }
    // The stream: every message once, under its declared channel and schema.
    let mut streamed: BTreeMap<String, u64> = BTreeMap::new();
    for m in LogReader::open(file).unwrap().messages() {
        let m = m.map_err(|e| format!("stream: {e}"))?;
        *streamed.entry(format!("{}|{}", m.channel.topic, m.channel.schema_name)).or_default() += 1;
    }
    let declared: BTreeMap<String, u64> = truth["topics"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|t| t["messages"].as_u64().unwrap() > 0)
        .map(|t| {
            (
                format!("{}|{}", t["topic"].as_str().unwrap(), t["schema_name"].as_str().unwrap()),
                t["messages"].as_u64().unwrap(),
            )
        })
        .collect();
    if streamed != declared {
        return Err(format!("streamed {streamed:?} != {declared:?}"));
    }
    Ok(())
}

#[test]
fn every_conformance_file_reads_exactly_as_written() {
    let cases = cases();
    let failures: Vec<String> = cases
        .iter()
        .filter_map(|(f, truth)| {
            check(f, truth).err().map(|why| format!("{}: {why}", f.strip_prefix(inputs()).unwrap().display()))
        })
        .collect();
    assert!(
        failures.is_empty(),
        "{} of {FILES} conformance files read wrong:\n{}",
        failures.len(),
        failures.join("\n")
    );
    // Statistics with every channel, attachment and metadata record listed: 112 variants.
    let from_summary = cases.iter().filter(|(_, t)| summary_answers(t)).count();
    assert_eq!(from_summary, 112, "variants answered from the summary");
}

#[test]
fn python_mcap_reader_agrees_with_the_truth() {
    let peer: J = serde_json::from_str(&run_py("mcap_conformance_peer.py", &[inputs()])).unwrap();
    let cases = cases();
    assert_eq!(peer.as_object().unwrap().len(), FILES);
    for (f, truth) in &cases {
        let key = f.strip_prefix(inputs()).unwrap().to_str().unwrap();
        let counts: serde_json::Map<String, J> = truth["topics"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|t| t["messages"].as_u64().unwrap() > 0)
            .map(|t| (t["channel_id"].to_string(), t["messages"].clone()))
            .collect();
        let names = |field: &str| -> J { truth[field].as_array().unwrap().iter().map(|x| x["name"].clone()).collect() };
        let want = json!({"counts": counts, "start_ns": truth["start_ns"], "end_ns": truth["end_ns"],
                          "attachments": names("attachments"), "metadata": names("metadata")});
        json_eq(&peer[key], &want, key).unwrap();
    }
}

#[test]
fn log_info_json_is_the_reader_info() {
    // One file of each record set with the fullest summary, and one with none.
    let cases = cases();
    let mut sample: Vec<&Path> = Vec::new();
    for set in ["NoData", "OneSchemalessMessage", "OneMessage", "OneAttachment", "OneMetadata", "TenMessages"] {
        let of_set: Vec<&Path> =
            cases.iter().map(|(f, _)| f.as_path()).filter(|f| f.parent().unwrap().ends_with(set)).collect();
        let fullest = of_set.iter().max_by_key(|f| f.file_name().unwrap().len()).unwrap();
        let bare = inputs().join(set).join(format!("{set}.mcap"));
        sample.extend([*fullest, of_set.iter().find(|f| **f == bare).unwrap()]);
    }
    let out =
        Command::new(env!("CARGO_BIN_EXE_cassette")).arg("log-info").args(&sample).arg("--json").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let printed: Vec<J> = serde_json::Deserializer::from_slice(&out.stdout).into_iter().map(|v| v.unwrap()).collect();
    assert_eq!(printed.len(), sample.len());
    for (f, p) in sample.iter().zip(&printed) {
        assert_eq!(p["file"], f.to_str().unwrap());
        let info = serde_json::to_value(LogReader::open(f).unwrap().info().unwrap()).unwrap();
        json_eq(&p["info"], &info, f.to_str().unwrap()).unwrap();
    }
}

use crate::cli::LogInfoArgs;
use crate::printer::Printer;
use cassette::mcap::reader::LogReader;

/// Prints every file's topics; a file that cannot be opened, is truncated or has unreadable
/// chunks is reported and the run goes on with the next, then ends with the first such error
/// (exit 1), as docs/reliability.md promises.
pub fn run(printer: &Printer, args: &LogInfoArgs) -> anyhow::Result<i32> {
    let mut first_bad: Option<cassette::Error> = None;
    let mut bad = 0usize;
    for path in &args.logs {
        let info = match LogReader::open(path).and_then(|r| r.info()) {
            Ok(info) => info,
            Err(e) => {
                bad += 1;
                eprintln!("error: {e}");
                first_bad.get_or_insert(e.into());
                continue;
            }
        };
        printer.summary(&serde_json::json!({ "file": path.to_string_lossy(), "info": info }), || {
            let secs = info.end_ns.saturating_sub(info.start_ns) as f64 * 1e-9;
            let how = match (info.scanned, info.has_summary) {
                (false, _) => "",
                (true, true) => " (summary incomplete: scanned)",
                (true, false) => " (no usable summary: scanned)",
            };
            println!(
                "{}: profile {:?}, {} messages over {:.3} s{how}",
                path.display(),
                info.profile,
                info.messages,
                secs
            );
            for t in &info.topics {
                let note = t.unsupported.as_deref().map(|u| format!("  [cannot decode: {u}]")).unwrap_or_default();
                println!(
                    "  {:40} {:40} {:>8} {}/{}{note}",
                    t.topic, t.message_type, t.messages, t.message_encoding, t.schema_encoding
                );
                if args.fields {
                    t.fields.iter().for_each(|f| println!("      {f}"));
                }
            }
            for a in &info.attachments {
                println!("  attachment {:?} ({}, {} bytes)", a.name, a.media_type, a.bytes);
            }
            for name in &info.metadata {
                println!("  metadata {name:?}");
            }
        })?;
        if let Some(why) = info.damage() {
            bad += 1;
            printer.text(|| println!("  damaged: {why}"));
            first_bad.get_or_insert(cassette::Error::Mcap { path: path.clone(), reason: why });
        }
    }
    match first_bad {
        None => Ok(0),
        Some(e) if bad == 1 => Err(e.into()),
        Some(e) => Err(anyhow::Error::new(e)
            .context(format!("{bad} of {} logs are unreadable, truncated or corrupt", args.logs.len()))),
    }
}

use crate::cli::{Cli, LogInfoArgs};
use crate::commands::print_json;
use cassette::mcap::reader::LogReader;

pub fn run(cli: &Cli, args: &LogInfoArgs) -> anyhow::Result<i32> {
    for path in &args.logs {
        let info = LogReader::open(path)?.info()?;
        if cli.json {
            print_json(&serde_json::json!({ "file": path, "info": info }))?;
            continue;
        }
        let secs = info.end_ns.saturating_sub(info.start_ns) as f64 * 1e-9;
        println!("{}: profile {:?}, {} messages over {:.3} s{}", path.display(), info.profile, info.messages, secs, if info.has_summary { "" } else { " (no summary: scanned)" });
        for t in &info.topics {
            let note = t.unsupported.as_deref().map(|u| format!("  [cannot decode: {u}]")).unwrap_or_default();
            println!("  {:40} {:40} {:>8} {}/{}{note}", t.topic, t.message_type, t.messages, t.message_encoding, t.schema_encoding);
        }
        if let Some(why) = &info.truncated {
            println!("  truncated: {why}");
        }
    }
    Ok(0)
}

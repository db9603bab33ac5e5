use crate::cli::{Cli, InspectArgs};
use crate::commands::print_json;
use cassette::dataset::inspect;

pub fn run(cli: &Cli, args: &InspectArgs) -> anyhow::Result<i32> {
    let report = inspect(&args.dataset)?;
    if cli.json {
        print_json(&serde_json::json!({ "ok": report.is_ok(), "summary": report.summary, "violations": report.violations }))?;
    } else {
        print!("{report}");
    }
    Ok(if report.is_ok() { 0 } else { 1 })
}

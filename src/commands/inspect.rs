use crate::cli::InspectArgs;
use crate::printer::Printer;
use cassette::dataset::inspect;
use cassette::dataset::limits::{deep_inspect, write_coverage_png};

pub fn run(printer: &Printer, args: &InspectArgs) -> anyhow::Result<i32> {
    // Checked before the deep pass, so a refusal costs nothing.
    if let Some(png) = args.heatmap.as_ref().filter(|p| p.exists() && !args.force) {
        return Err(cassette::Error::OutputExists { path: png.clone() }.into());
    }
    let report = inspect(&args.dataset)?;
    let deep = if args.deep { Some(deep_inspect(&args.dataset)?) } else { None };
    if let (Some(d), Some(png)) = (&deep, &args.heatmap) {
        write_coverage_png(&d.coverage, png)?;
    }
    printer.summary(&serde_json::json!({ "ok": report.is_ok(), "summary": report.summary, "violations": report.violations, "deep": deep }), || {
        print!("{report}");
        if let Some(d) = &deep {
            print!("{d}");
        }
        if let Some(png) = &args.heatmap {
            println!("coverage heat map: {}", png.display());
        }
    })?;
    Ok(if report.is_ok() { 0 } else { 1 })
}

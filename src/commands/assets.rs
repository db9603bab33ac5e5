use crate::cli::{AssetsAction, AssetsArgs, Cli};
use crate::printer::Printer;
use cassette::assets;

pub fn run(printer: &Printer, cli: &Cli, args: &AssetsArgs) -> anyhow::Result<i32> {
    // From $HOME when no flag or variable names it; JSON shows it lossily (never reopened from it).
    let dir = assets::resolve_dir(cli.assets.as_deref());
    match args.action {
        AssetsAction::Path => println!("{}", dir.display()),
        AssetsAction::Check => {
            let rows = assets::check(&dir);
            let bad = rows.iter().filter(|r| r.status != "ok").count();
            printer.summary(
                &serde_json::json!({ "dir": dir.to_string_lossy(), "files": rows, "ok": bad == 0 }),
                || {
                    for r in &rows {
                        println!("{:14} {}", r.status, r.path);
                    }
                    println!("{}: {} of {} files ok", dir.display(), rows.len() - bad, rows.len());
                },
            )?;
            if bad > 0 {
                return Ok(1);
            }
        }
        AssetsAction::Fetch => {
            let fetched = assets::fetch(&dir)?;
            printer.summary(&serde_json::json!({ "dir": dir.to_string_lossy(), "fetched": fetched }), || {
                println!("{}: fetched {} file(s), all pinned files present and verified", dir.display(), fetched.len());
            })?;
        }
    }
    Ok(0)
}

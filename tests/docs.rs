//! The docs stay true: every `cassette …` command line in README.md and docs/**/*.md, in code
//! blocks and in inline code spans, parses with the real CLI definition (src/cli.rs, included
//! here as the binary includes it), and so does every example in `cassette SUB --help`. And the
//! tracked text files speak of the project only, never of a work diary.
#[allow(dead_code)]
#[path = "../src/cli.rs"]
mod cli;

use clap::error::ErrorKind;
use clap::{CommandFactory, Parser};
use std::path::{Path, PathBuf};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// README.md and every Markdown file under docs/.
fn doc_files() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        let mut entries: Vec<_> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|e| e == "md") {
                out.push(p);
            }
        }
    }
    let mut files = vec![Path::new(ROOT).join("README.md")];
    walk(&Path::new(ROOT).join("docs"), &mut files);
    files
}

/// A command found in a file, with the line it starts on.
struct Found {
    file: PathBuf,
    line: usize,
    text: String,
}

/// The `cassette …` lines of fenced code blocks (continued with a trailing `\`, shell comments
/// cut), and the inline code spans outside them that start with `cassette `.
fn commands_in(file: &Path, text: &str) -> Vec<Found> {
    let mut found = Vec::new();
    let mut in_fence = false;
    let mut prose = String::new(); // the text outside fences, line breaks kept
    let mut lines = text.lines().enumerate().peekable();
    while let Some((i, line)) = lines.next() {
        if line.trim_start().starts_with("```") {
            in_fence = !in_fence;
            prose.push('\n');
            continue;
        }
        if !in_fence {
            prose.push_str(line);
            prose.push('\n');
            continue;
        }
        prose.push('\n');
        let mut cmd = line.trim_start().trim_start_matches("$ ").to_string();
        if !cmd.starts_with("cassette ") {
            continue;
        }
        while cmd.trim_end().ends_with('\\') {
            let Some((_, next)) = lines.next() else { break };
            prose.push('\n');
            cmd = format!("{} {}", cmd.trim_end().trim_end_matches('\\'), next.trim());
        }
        found.push(Found { file: file.to_path_buf(), line: i + 1, text: squash(&cut_comment(&cmd)) });
    }
    // Inline spans may wrap over a line break.
    let mut rest = prose.as_str();
    let mut offset = 0;
    while let Some(start) = rest.find('`') {
        let after = &rest[start + 1..];
        let Some(len) = after.find('`') else { break };
        let span = &after[..len];
        if span.starts_with("cassette ") {
            let line = prose[..offset + start].matches('\n').count() + 1;
            // A `|` inside a table cell is written `\|`.
            let text = squash(&cut_comment(&span.replace("\\|", "|")));
            found.push(Found { file: file.to_path_buf(), line, text });
        }
        let used = start + 1 + len + 1;
        offset += used;
        rest = &rest[used..];
    }
    found
}

/// One space between words.
fn squash(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Drops a shell comment (` # …` outside quotes) and a redirection (`> FILE`).
fn cut_comment(cmd: &str) -> String {
    let mut quote = None;
    let bytes: Vec<char> = cmd.chars().collect();
    for (i, &c) in bytes.iter().enumerate() {
        match (quote, c) {
            (None, '\'' | '"') => quote = Some(c),
            (Some(q), c) if c == q => quote = None,
            (None, '#' | '>' | '|') if i > 0 && bytes[i - 1].is_whitespace() => {
                return bytes[..i].iter().collect::<String>().trim().to_string();
            }
            _ => {}
        }
    }
    cmd.trim().to_string()
}

/// Splits a command line into words as a shell would (quotes, no expansion).
fn words(cmd: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quote = None;
    let mut any = false;
    for c in cmd.chars() {
        match (quote, c) {
            (None, '\'' | '"') => {
                quote = Some(c);
                any = true;
            }
            (Some(q), c) if c == q => quote = None,
            (None, c) if c.is_whitespace() => {
                if any {
                    out.push(std::mem::take(&mut cur));
                    any = false;
                }
            }
            (_, c) => {
                cur.push(c);
                any = true;
            }
        }
    }
    if any {
        out.push(cur);
    }
    out
}

/// Parses one command line with the real CLI. A bare `cassette SUB` (prose naming a
/// subcommand) must name one that exists.
fn check(text: &str) -> Result<(), String> {
    let argv = words(text);
    if argv.len() == 2 && !argv[1].starts_with('-') {
        return match cli::Cli::command().find_subcommand(&argv[1]) {
            Some(_) => Ok(()),
            None => Err(format!("no subcommand {:?}", argv[1])),
        };
    }
    match cli::Cli::try_parse_from(&argv) {
        Ok(_) => Ok(()),
        Err(e) if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) => Ok(()),
        Err(e) => Err(e.to_string().lines().next().unwrap_or_default().to_string()),
    }
}

#[test]
fn every_documented_command_parses() {
    let mut found = Vec::new();
    for file in doc_files() {
        let text = std::fs::read_to_string(&file).unwrap();
        found.extend(commands_in(&file, &text));
    }
    let mut bad = Vec::new();
    for f in &found {
        if let Err(e) = check(&f.text) {
            let rel = f.file.strip_prefix(ROOT).unwrap_or(&f.file).display().to_string();
            bad.push(format!("{rel}:{}: `{}`: {e}", f.line, f.text));
        }
    }
    println!("{} command lines from {} files", found.len(), doc_files().len());
    assert!(found.len() > 100, "only {} command lines found: is the extraction broken?", found.len());
    assert!(bad.is_empty(), "{} documented commands do not parse:\n{}", bad.len(), bad.join("\n"));
}

#[test]
fn every_help_example_parses() {
    let mut cmd = cli::Cli::command();
    cmd.build();
    let mut n = 0;
    let mut bad = Vec::new();
    for sub in cmd.get_subcommands() {
        let help = sub.get_after_help().map(|h| h.to_string()).unwrap_or_default();
        let examples: Vec<_> = help.lines().map(str::trim).filter(|l| l.starts_with("cassette ")).collect();
        if examples.is_empty() && sub.get_name() != "help" {
            bad.push(format!("{}: no examples in --help", sub.get_name()));
        }
        for e in examples {
            n += 1;
            if let Err(err) = check(&cut_comment(e)) {
                bad.push(format!("{}: `{e}`: {err}", sub.get_name()));
            }
        }
    }
    println!("{n} --help examples");
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

/// The reference page of each subcommand with flags of its own.
const PAGES: &[(&str, &str)] = &[
    ("collect", "docs/collect.md"),
    ("inspect", "docs/inspect-merge-split.md"),
    ("split", "docs/inspect-merge-split.md"),
    ("merge", "docs/inspect-merge-split.md"),
    ("export", "docs/interop.md"),
    ("import", "docs/interop.md"),
    ("log-info", "docs/convert.md"),
    ("convert", "docs/convert.md"),
    ("train", "docs/training.md"),
    ("validate", "docs/training.md"),
    ("evaluate", "docs/training.md"),
    ("study", "docs/study.md"),
];

#[test]
fn every_flag_has_its_row_in_the_reference() {
    let cmd = cli::Cli::command();
    let mut bad = Vec::new();
    for sub in cmd.get_subcommands() {
        let name = sub.get_name();
        if matches!(name, "assets" | "envs" | "completions" | "help") {
            continue;
        }
        let Some((_, page)) = PAGES.iter().find(|(s, _)| *s == name) else {
            bad.push(format!("{name}: no reference page in PAGES"));
            continue;
        };
        let text = std::fs::read_to_string(Path::new(ROOT).join(page)).unwrap();
        let Some(table) = text.split(&format!("### `cassette {name}`")).nth(1) else {
            bad.push(format!("{page}: no flags table `### `cassette {name}``"));
            continue;
        };
        let table = table.split("\n### ").next().unwrap_or_default();
        for arg in sub.get_arguments().filter(|a| !a.is_global_set()) {
            let Some(long) = arg.get_long() else { continue };
            if long == "help" || table.contains(&format!("| `--{long}")) {
                continue;
            }
            bad.push(format!("{page}: `cassette {name}` has --{long}, its flags table does not"));
        }
        for row in table.lines().filter(|l| l.starts_with("| `--")) {
            let long = row[4..].split([' ', '`']).next().unwrap_or_default().trim_start_matches('-');
            if !sub.get_arguments().any(|a| a.get_long() == Some(long)) {
                bad.push(format!(
                    "{page}: the flags table of `cassette {name}` lists --{long}, which it does not take"
                ));
            }
        }
    }
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn the_extraction_sees_what_it_should() {
    let text = "Run `cassette inspect datasets/a\n--deep` then\n\n```sh\ncassette collect r.toml --out d \\\n    --workers 2   # a comment\nmake demo\n```\n";
    let f = commands_in(Path::new("x.md"), text);
    let texts: Vec<_> = f.iter().map(|f| f.text.as_str()).collect();
    assert_eq!(texts, ["cassette collect r.toml --out d --workers 2", "cassette inspect datasets/a --deep"]);
    assert_eq!(f[1].line, 1);
    assert!(check("cassette collect r.toml --out d --workers 2").is_ok());
    assert!(check("cassette collect r.toml --out d --wrokers 2").is_err(), "a renamed flag must fail");
    assert!(check("cassette colect").is_err());
}

/// The phrases of a work diary: a numbered session or issue of this project, or the present
/// session named as such.
/// (Another project's issue is cited as owner/repo#N.) Built from parts so this file passes.
fn diary_phrase(line: &str) -> Option<&'static str> {
    let l = line.to_lowercase();
    let followed_by_digit = |word: &str| {
        l.match_indices(word).any(|(i, _)| {
            let rest = &l[i + word.len()..];
            let digits = rest.strip_prefix(' ').map(|r| r.starts_with(|c: char| c.is_ascii_digit()));
            digits == Some(true)
        })
    };
    let session = ["ses", "sion"].concat();
    let issue = ["iss", "ue"].concat();
    if followed_by_digit(&session) {
        Some("a numbered session")
    } else if l.contains(&format!("this {session}")) {
        Some("the present session")
    } else if followed_by_digit(&issue) {
        Some("a numbered issue")
    } else {
        None
    }
}

#[test]
fn tracked_text_speaks_of_the_project_only() {
    let out = match std::process::Command::new("git").args(["ls-files", "-z"]).current_dir(ROOT).output() {
        Ok(o) if o.status.success() => o,
        _ => {
            eprintln!("not a git checkout: skipped");
            return;
        }
    };
    let mut bad = Vec::new();
    let mut checked = 0;
    for name in out.stdout.split(|&b| b == 0).filter(|n| !n.is_empty()) {
        let name = String::from_utf8_lossy(name).to_string();
        if name == "CHANGELOG.md" {
            continue;
        }
        let Ok(bytes) = std::fs::read(Path::new(ROOT).join(&name)) else { continue };
        if bytes.contains(&0) {
            continue; // binary
        }
        let Ok(text) = String::from_utf8(bytes) else { continue };
        checked += 1;
        for (i, line) in text.lines().enumerate() {
            if let Some(what) = diary_phrase(line) {
                bad.push(format!("{name}:{}: {what}: {}", i + 1, line.trim()));
            }
        }
    }
    println!("{checked} tracked text files checked");
    assert!(bad.is_empty(), "tracked files speak of a work diary (say it as a plain fact):\n{}", bad.join("\n"));
}

#[test]
fn the_diary_check_sees_what_it_should() {
    let s = ["Ses", "sion 7 measured"].concat();
    assert!(diary_phrase(&s).is_some());
    assert!(diary_phrase(&["on this ses", "sion's machine"].concat()).is_some());
    assert!(diary_phrase(&["see iss", "ue 12"].concat()).is_some());
    assert!(diary_phrase("Farama-Foundation/D4RL#194, kept so scores compare").is_none());
    assert!(diary_phrase("a study session of the robot").is_none());
}

//! Running the release binary against a fault: a timeout per case, and the checks every case makes
//! (no panic, no abort, no hang, the exit code, the words the message must contain).
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

pub const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// Longest any case may take; a run past it is a hang.
const TIMEOUT: Duration = Duration::from_secs(90);

pub fn assets() -> PathBuf {
    std::env::var_os("CASSETTE_ASSETS").map(PathBuf::from).unwrap_or_else(|| format!("{ROOT}/../shared/assets").into())
}

#[derive(Debug)]
pub struct Run {
    pub args: Vec<String>,
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
}

/// How the child starts: plain, or with files limited to `fsize` bytes (a full disk: writes past
/// the limit fail with EFBIG instead of killing the process).
#[derive(Clone, Copy)]
pub enum Limit {
    None,
    FileSize(u64),
}

pub fn cassette(args: &[&str]) -> Run {
    cassette_with(args, Limit::None)
}

pub fn cassette_with(args: &[&str], limit: Limit) -> Run {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_cassette"));
    cmd.arg("--assets").arg(assets()).args(args).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
    // Tests run side by side: a child spawned while another test writes an HDF5 fixture inherits
    // that file's descriptor (HDF5 does not open with O_CLOEXEC) and with it the file's lock, so a
    // second child could not open the finished fixture. The fixtures are closed before use.
    cmd.env("HDF5_USE_FILE_LOCKING", "FALSE");
    if let Limit::FileSize(bytes) = limit {
        use std::os::unix::process::CommandExt;
        // SAFETY: only async-signal-safe calls (setrlimit, signal) between fork and exec.
        unsafe {
            cmd.pre_exec(move || {
                let lim = libc::rlimit { rlim_cur: bytes, rlim_max: bytes };
                libc::setrlimit(libc::RLIMIT_FSIZE, &lim);
                libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
                Ok(())
            });
        }
    }
    let mut child = cmd.spawn().expect("cassette binary starts");
    // Drain the pipes on threads so a chatty child cannot block on a full pipe.
    let (mut out, mut err) = (child.stdout.take().unwrap(), child.stderr.take().unwrap());
    let t_out = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut out, &mut s).ok();
        s
    });
    let t_err = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut err, &mut s).ok();
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().expect("wait") {
            break st;
        }
        if start.elapsed() > TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            panic!("cassette {args:?} hung: no exit after {TIMEOUT:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let run = Run { args: args.iter().map(|s| s.to_string()).collect(), code: status.code(), stdout: t_out.join().unwrap(), stderr: t_err.join().unwrap() };
    assert!(run.code.is_some(), "cassette {args:?} was killed by a signal ({status:?}): {}", run.stderr);
    assert_ne!(run.code, Some(101), "cassette {args:?} panicked: {}", run.stderr);
    assert_ne!(run.code, Some(134), "cassette {args:?} aborted: {}", run.stderr);
    // A panic inside the Parquet decoder on a corrupt page is caught and reported as a damaged
    // part (the hook still prints it); any other panic message is a bug.
    let caught = run.stderr.contains("the part is damaged") || run.stdout.contains("the part is damaged");
    assert!(caught || !run.stderr.contains("panicked at"), "cassette {args:?} panicked: {}", run.stderr);
    run
}

impl Run {
    /// Exit code `code`, and stderr (or the JSON error on stdout) containing every one of `words`.
    pub fn fails(&self, code: i32, words: &[&str]) -> &Self {
        assert_eq!(self.code, Some(code), "cassette {:?}: exit code\nstdout: {}\nstderr: {}", self.args, self.stdout, self.stderr);
        let text = format!("{}\n{}", self.stderr, self.stdout);
        for w in words {
            assert!(text.contains(w), "cassette {:?}: the message should name {w:?}:\n{}", self.args, self.stderr);
        }
        self
    }

    /// The one JSON error object on stdout: its kind, and a path when the error names one.
    pub fn json_error(&self) -> serde_json::Value {
        let lines: Vec<&str> = self.stdout.lines().filter(|l| l.contains("\"error\"")).collect();
        assert_eq!(lines.len(), 1, "cassette {:?}: one JSON error object on stdout, got {:?}", self.args, self.stdout);
        let v: serde_json::Value = serde_json::from_str(lines[0]).expect("the error line is JSON");
        assert!(v["error"].is_string() && v["kind"].is_string() && v.get("path").is_some(), "{v}");
        v
    }
}

/// Every file under `paths` with its bytes, to show that a failed run changed no input or output.
pub fn snapshot(paths: &[&Path]) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(p: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        match std::fs::symlink_metadata(p) {
            Ok(m) if m.is_dir() => {
                out.insert(p.to_path_buf(), Vec::new());
                for e in std::fs::read_dir(p).unwrap() {
                    walk(&e.unwrap().path(), out);
                }
            }
            Ok(_) => {
                out.insert(p.to_path_buf(), std::fs::read(p).unwrap());
            }
            Err(_) => {}
        }
    }
    let mut out = BTreeMap::new();
    for p in paths {
        walk(p, &mut out);
    }
    out
}

/// The names in `dir` (hidden temporaries included), sorted.
pub fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

//! Running the release binary against a fault: a timeout per case, and the checks every case makes
//! (no panic, no abort, no hang, the exit code, the words the message must contain).
use std::collections::BTreeMap;
use std::ffi::OsStr;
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
    pub signal: Option<i32>,
    pub stdout: String,
    pub stderr: String,
}

/// How the child starts: plain, with files limited to `fsize` bytes (a full disk: writes past
/// the limit fail with EFBIG instead of killing the process), or as user and group 65534
/// (nobody), whom permission bits bind (root's writes ignore them), with stdout a pipe whose
/// reader has gone (`cassette … | head -0`), or with stdout or stderr on a full disk (`> /dev/full`).
#[derive(Clone, Copy)]
pub enum Limit {
    None,
    ClosedStdout,
    FullStdout,
    FullStderr,
    FileSize(u64),
    Nobody,
}

pub fn cassette(args: &[&str]) -> Run {
    cassette_with(args, Limit::None)
}

pub fn cassette_with<S: AsRef<OsStr>>(argv: &[S], limit: Limit) -> Run {
    let args: Vec<String> = argv.iter().map(|s| s.as_ref().to_string_lossy().into_owned()).collect();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_cassette"));
    cmd.arg("--assets").arg(assets()).args(argv).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
    // Tests run side by side: a child spawned while another test writes an HDF5 fixture inherits
    // that file's descriptor (HDF5 does not open with O_CLOEXEC) and with it the file's lock, so a
    // second child could not open the finished fixture. The fixtures are closed before use.
    cmd.env("HDF5_USE_FILE_LOCKING", "FALSE");
    use std::os::unix::process::CommandExt;
    match limit {
        Limit::None => {}
        Limit::ClosedStdout => {
            let (reader, writer) = std::io::pipe().unwrap();
            drop(reader);
            cmd.stdout(writer);
        }
        Limit::FullStdout => {
            cmd.stdout(std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap());
        }
        Limit::FullStderr => {
            cmd.stderr(std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap());
        }
        // SAFETY: only async-signal-safe calls (setrlimit, signal) between fork and exec.
        Limit::FileSize(bytes) => unsafe {
            cmd.pre_exec(move || {
                let lim = libc::rlimit { rlim_cur: bytes, rlim_max: bytes };
                libc::setrlimit(libc::RLIMIT_FSIZE, &lim);
                libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
                Ok(())
            });
        },
        // SAFETY: only async-signal-safe calls (setgroups, setgid, setuid) between fork and exec.
        Limit::Nobody => unsafe {
            cmd.pre_exec(|| {
                if libc::setgroups(0, std::ptr::null()) != 0 || libc::setgid(65534) != 0 || libc::setuid(65534) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        },
    }
    let mut child = cmd.spawn().expect("cassette binary starts");
    // Drain the pipes on threads so a chatty child cannot block on a full pipe.
    let (out, err) = (child.stdout.take(), child.stderr.take());
    let drain = |pipe: Option<Box<dyn std::io::Read + Send>>| {
        std::thread::spawn(move || {
            let mut s = String::new();
            pipe.map(|mut p| p.read_to_string(&mut s).ok());
            s
        })
    };
    let (t_out, t_err) = (drain(out.map(|p| Box::new(p) as _)), drain(err.map(|p| Box::new(p) as _)));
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
    use std::os::unix::process::ExitStatusExt;
    let run = Run {
        args: args.clone(),
        code: status.code(),
        signal: status.signal(),
        stdout: t_out.join().unwrap(),
        stderr: t_err.join().unwrap(),
    };
    // With stdout closed, SIGPIPE ends the process as it ends any pipeline tool.
    let pipe = matches!(limit, Limit::ClosedStdout) && run.signal == Some(libc::SIGPIPE);
    assert!(run.code.is_some() || pipe, "cassette {args:?} was killed by a signal ({status:?}): {}", run.stderr);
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
        assert_eq!(
            self.code,
            Some(code),
            "cassette {:?}: exit code\nstdout: {}\nstderr: {}",
            self.args,
            self.stdout,
            self.stderr
        );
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
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

/// A case that cannot run here, said where it cannot be missed: straight to the terminal (the test
/// harness captures only `eprintln!`) and as a line in `target/tmp/faults-skipped.txt`, which
/// counts the skips. With `CASSETTE_NO_SKIP` set a skip fails instead.
pub fn skip(case: &str, reason: &str) {
    use std::io::Write;
    assert!(
        std::env::var_os("CASSETTE_NO_SKIP").is_none(),
        "{case}: cannot run here ({reason}) and CASSETTE_NO_SKIP is set"
    );
    let line = format!("SKIPPED: {case}: {reason}\n");
    let _ = std::io::stderr().write_all(line.as_bytes());
    let log = Path::new(env!("CARGO_TARGET_TMPDIR")).join("faults-skipped.txt");
    let _ =
        std::fs::OpenOptions::new().create(true).append(true).open(log).and_then(|mut f| f.write_all(line.as_bytes()));
}

/// A tmpfs of `bytes` mounted on a fresh folder, unmounted on drop: a real full disk (ENOSPC), or,
/// remounted read-only, a real EROFS. `None` (after a counted skip) where mounting is not allowed.
pub struct Tmpfs {
    pub dir: tempfile::TempDir,
}

impl Tmpfs {
    pub fn mount(case: &str, bytes: u64) -> Option<Tmpfs> {
        let dir = tempfile::tempdir().unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={bytes},mode=0755"), "tmpfs"])
            .arg(dir.path())
            .stderr(Stdio::null())
            .status();
        if !ok.is_ok_and(|s| s.success()) {
            skip(case, "cannot mount a tmpfs (needs root, as CI runs)");
            return None;
        }
        Some(Tmpfs { dir })
    }

    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    pub fn read_only(&self) {
        let ok = Command::new("mount").args(["-o", "remount,ro"]).arg(self.path()).status().unwrap();
        assert!(ok.success(), "remount read-only");
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(self.path()).status();
    }
}

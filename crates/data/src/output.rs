//! The one output policy every writer follows. An output (a file or a folder) is written under a
//! hidden temporary sibling, synced to disk and renamed into place only when complete, so a failed
//! or interrupted run never leaves a half-written result under the name the user asked for.
//!
//! - One writer at a time: a writer holds an advisory lock on `.NAME.lock` beside its output
//!   ([`Claim`]) for as long as it runs, so a second writer (or a `--resume`) onto the same output
//!   fails at once, naming the first one's pid and command. The kernel drops the lock when the
//!   process ends, however it ends, so a killed run never leaves the output locked.
//! - Every folder cassette makes carries a marker file ([`MARKER_FILE`]) naming the command that
//!   made it. An existing non-empty output is refused without `--force` (`Error::OutputExists`);
//!   with `--force` it is replaced only if cassette made it (the marker, or for a dataset of an
//!   older version its manifest), or if it is a file of the kind being written, so `--force`
//!   never deletes a user's folder. The old output is moved aside, the new one renamed in, then
//!   the old one removed: a failure at any step leaves the old output or the new one under the
//!   name, never neither.
//! - A stage dropped before `commit` (an error, a panic) removes its temporary; a resumable stage
//!   keeps it for the next run (`convert --resume`).
//!
//! Files written inside an output being built (a manifest, a report) go through [`write_file`]:
//! temporary file, fsync, rename.
use std::fs;
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use crate::error::{Error, IoContext, Result};

/// The file inside every folder cassette writes that says cassette made it.
pub const MARKER_FILE: &str = ".cassette-output.json";

/// What an output is, for its marker and for what `--force` may replace.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Dataset,
    HardwareLogs,
    MinariExport,
    LeRobotExport,
    RllibExport,
    /// A D4RL-style HDF5 file (the one file output).
    Hdf5File,
    TrainRun,
    OnlineRun,
    ValidateReport,
    Study,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Dataset => "dataset",
            Kind::HardwareLogs => "hardware-logs",
            Kind::MinariExport => "minari-export",
            Kind::LeRobotExport => "lerobot-export",
            Kind::RllibExport => "rllib-export",
            Kind::Hdf5File => "hdf5-file",
            Kind::TrainRun => "train-run",
            Kind::OnlineRun => "online-run",
            Kind::ValidateReport => "validate-report",
            Kind::Study => "study",
        }
    }

    /// A file output: `--force` replaces an existing file whose contents are of this kind.
    fn file_is_of_kind(self, p: &Path) -> bool {
        match self {
            Kind::Hdf5File => {
                let mut magic = [0u8; 8];
                fs::File::open(p).and_then(|mut f| f.read_exact(&mut magic)).is_ok() && magic == *b"\x89HDF\r\n\x1a\n"
            }
            _ => false,
        }
    }
}

static COMMAND: OnceLock<String> = OnceLock::new();

/// The command recorded in markers and lock files (`cassette collect`); set once by the binary.
pub fn set_command(name: &str) {
    let _ = COMMAND.set(format!("cassette {name}"));
}

fn command() -> &'static str {
    COMMAND.get().map_or("cassette (library)", String::as_str)
}

/// The marker's contents. Fixed for a version and command, so outputs stay byte-identical.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct Marker {
    made_by: String,
    kind: String,
    command: String,
    cassette_version: String,
}

/// Marks `dir` (a folder being written) as made by cassette, as `kind`.
pub fn mark(dir: &Path, kind: Kind) -> Result<()> {
    let m = Marker {
        made_by: "cassette".into(),
        kind: kind.name().into(),
        command: command().into(),
        cassette_version: crate::VERSION.into(),
    };
    let path = dir.join(MARKER_FILE);
    let mut bytes = serde_json::to_vec_pretty(&m).expect("marker serialises");
    bytes.push(b'\n');
    if fs::read(&path).is_ok_and(|old| old == bytes) {
        return Ok(());
    }
    write_file(&path, &bytes)
}

/// Whether cassette made the folder `dir`: its marker, or (a dataset of a version before markers)
/// a manifest that parses as cassette's, or (hardware logs of such a version) nothing but logs.
/// A log folder holds only logs, so one with a file of the user's in it is not cassette's to replace.
pub fn made_by_cassette(dir: &Path) -> bool {
    let marker = fs::read(dir.join(MARKER_FILE)).ok().and_then(|b| serde_json::from_slice::<Marker>(&b).ok());
    if let Some(m) = marker {
        return m.made_by == "cassette" && (m.kind != Kind::HardwareLogs.name() || is_log_dir(dir));
    }
    let legacy_logs = dir.join(crate::log_dir::STATE_FILE).is_file() && is_log_dir(dir);
    legacy_logs || crate::dataset::Manifest::read(dir).is_ok()
}

/// What a dataset writer does with an existing output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WriteMode {
    /// The output must be missing or empty, else `Error::OutputExists`.
    New,
    /// Replace the existing output (only if it looks like one of ours).
    Force,
    /// Keep what an interrupted run finished and continue it.
    Resume,
}

impl WriteMode {
    /// `--force` / `--resume` flags as a mode (clap makes them exclusive).
    pub fn from_flags(force: bool, resume: bool) -> WriteMode {
        match (force, resume) {
            (_, true) => WriteMode::Resume,
            (true, false) => WriteMode::Force,
            (false, false) => WriteMode::New,
        }
    }
}

/// A file or directory being written at `tmp()`, moved to its final path by `commit()`. It holds
/// the output's [`Claim`] until dropped.
#[derive(Debug)]
pub struct Staged {
    out: PathBuf,
    tmp: PathBuf,
    force: bool,
    kind: Kind,
    /// Keep the temporary when dropped uncommitted (a resumable run).
    keep_on_drop: bool,
    committed: bool,
    _claim: Claim,
}

impl Staged {
    /// Claims `out`, checks it (exists without `force` → `Error::OutputExists`; not cassette's →
    /// refused) and clears a stale temporary from an earlier failed run.
    pub fn begin(out: &Path, force: bool, kind: Kind) -> Result<Staged> {
        Self::start(out, force, kind, tmp_sibling(out, "tmp"), false)
    }

    /// A stage whose temporary (`.NAME.partial`) survives failures and is picked up again by the
    /// next run, for outputs that resume from what an interrupted run finished.
    pub fn resumable(out: &Path, force: bool, resume: bool, kind: Kind) -> Result<Staged> {
        let tmp = tmp_sibling(out, "partial");
        let mut s = Self::start(out, force, kind, tmp.clone(), resume)?;
        s.keep_on_drop = resume;
        Ok(s)
    }

    fn start(out: &Path, force: bool, kind: Kind, tmp: PathBuf, keep_tmp: bool) -> Result<Staged> {
        // Claimed first (which makes the parent folder): a temporary left here may be a live writer's, not a stale one.
        let claim = Claim::take(out)?;
        check_target(out, force, kind)?;
        if !keep_tmp {
            remove_any(&tmp)?;
        }
        Ok(Staged { out: out.to_path_buf(), tmp, force, kind, keep_on_drop: false, committed: false, _claim: claim })
    }

    pub fn tmp(&self) -> &Path {
        &self.tmp
    }

    pub fn out(&self) -> &Path {
        &self.out
    }

    /// Marks a folder output, syncs the temporary to disk and puts it at `out`, replacing an
    /// existing `out` (if `force`) only now that the new one is complete. The check is repeated,
    /// since `out` may have appeared while we wrote.
    pub fn commit(mut self) -> Result<PathBuf> {
        check_target(&self.out, self.force, self.kind)?;
        if self.tmp.is_dir() {
            mark(&self.tmp, self.kind)?;
        }
        sync_tree(&self.tmp)?;
        replace(&self.tmp, &self.out)?;
        self.committed = true;
        Ok(self.out.clone())
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if !self.committed && !self.keep_on_drop {
            let _ = remove_any(&self.tmp);
        }
    }
}

/// The one writer of an output: an exclusive `flock` on `.NAME.lock` beside it, held until drop.
/// The file says who holds it (pid and command line), so the next writer can name them. Shards
/// of one collect (`--shard I/N`, each writing its own episodes into one folder) share the lock
/// instead: they run side by side, and any other writer is refused while they do.
#[derive(Debug)]
pub struct Claim {
    path: PathBuf,
    file: fs::File,
    shared: bool,
}

impl Claim {
    /// Takes the lock on `out` (making its parent folder), or fails at once with `Error::Busy`
    /// naming the holder.
    pub fn take(out: &Path) -> Result<Claim> {
        Self::lock(out, false)
    }

    /// The lock a shard takes: shared with the other shards of the same output.
    pub fn take_shared(out: &Path) -> Result<Claim> {
        Self::lock(out, true)
    }

    fn lock(out: &Path, shared: bool) -> Result<Claim> {
        let path = tmp_sibling(out, "lock");
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            fs::create_dir_all(parent).at(parent)?;
        }
        loop {
            let mut file =
                fs::OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).at(&path)?;
            let locked = if shared { file.try_lock_shared() } else { file.try_lock() };
            match locked {
                Ok(()) => {}
                Err(fs::TryLockError::WouldBlock) => {
                    let mut holder = String::new();
                    let _ = file.read_to_string(&mut holder);
                    let holder = holder.trim();
                    let holder =
                        if holder.is_empty() { "another cassette process".to_string() } else { holder.to_string() };
                    return Err(Error::Busy { path: out.to_path_buf(), holder });
                }
                Err(fs::TryLockError::Error(e)) => return Err(Error::io(&path, e)),
            }
            // The holder before us may have removed the file between our open and our lock: then
            // we hold a lock on a file nobody else will open, so start again on the path's file.
            if !same_file(&file, &path) {
                continue;
            }
            let args: Vec<String> = std::env::args_os().map(|a| a.to_string_lossy().into_owned()).collect();
            let who = format!(
                "pid {}: {}",
                std::process::id(),
                if args.is_empty() { command().to_string() } else { args.join(" ") }
            );
            file.set_len(0).and_then(|()| file.rewind()).and_then(|()| file.write_all(who.as_bytes())).at(&path)?;
            return Ok(Claim { path, file, shared });
        }
    }
}

impl Drop for Claim {
    fn drop(&mut self) {
        // Removed only while held exclusively, so no other process holds a lock on this file
        // (a shard that cannot get it leaves the file to the last shard).
        if !self.shared || self.file.try_lock().is_ok() {
            let _ = fs::remove_file(&self.path);
        }
        let _ = self.file.unlock();
    }
}

fn same_file(file: &fs::File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (file.metadata(), fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

/// Writes `bytes` to `path` atomically: a temporary sibling, fsync, rename over `path`.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    write_with(path, |tmp| fs::write(tmp, bytes).at(tmp))
}

/// Writes `path` atomically with `write`, which creates the file it is given (`tmp_path(path)`);
/// then fsync and rename. On failure the temporary is removed and `path` is untouched.
pub fn write_with(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    publish(&tmp_path(path), path, write)
}

fn publish(tmp: &Path, path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let res = write(tmp).and_then(|()| {
        fs::File::open(tmp).and_then(|f| f.sync_all()).at(tmp)?;
        fs::rename(tmp, path).at(path)?;
        sync_parent(path)
    });
    if res.is_err() {
        let _ = fs::remove_file(tmp);
    }
    res
}

/// `x.parquet` → `x.parquet.tmp`: the temporary of a file written in place.
pub fn tmp_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".tmp");
    PathBuf::from(s)
}

/// `dir/name` → `dir/.name.KIND` (hidden, so globbing readers never pick it up).
pub fn tmp_sibling(out: &Path, kind: &str) -> PathBuf {
    // Built from the raw name, so a name that is not UTF-8 keeps its bytes.
    let mut name = std::ffi::OsString::from(".");
    name.push(out.file_name().unwrap_or(std::ffi::OsStr::new("out")));
    name.push(format!(".{kind}"));
    out.with_file_name(name)
}

/// Whether `out` may be written: absent or an empty folder; otherwise only with `force`, and then
/// only if cassette made it (a folder) or it is a file of `kind`, so --force never deletes a
/// stranger's folder.
pub fn check_target(out: &Path, force: bool, kind: Kind) -> Result<()> {
    if is_empty_or_missing(out)? {
        return Ok(());
    }
    if !force {
        return Err(Error::OutputExists { path: out.to_path_buf() });
    }
    let ours = if out.is_dir() { made_by_cassette(out) } else { kind.file_is_of_kind(out) };
    if !ours {
        return Err(not_ours(out));
    }
    Ok(())
}

/// The refusal of `--force` (or `--resume`) onto `p`, which cassette did not make, saying why.
pub fn not_ours(p: &Path) -> Error {
    let marked = fs::metadata(p.join(MARKER_FILE)).is_ok();
    let why = if marked && p.is_dir() {
        format!("holds files cassette did not write there ({})", describe(p))
    } else if p.is_dir() {
        format!("was not made by cassette (it has no {MARKER_FILE}; it is {})", describe(p))
    } else {
        format!("was not made by cassette (it is {}, not a file of the kind being written)", describe(p))
    };
    Error::NotOurs { path: p.to_path_buf(), why }
}

/// Whether `p` is missing or an empty folder.
pub fn is_empty_or_missing(p: &Path) -> Result<bool> {
    if fs::symlink_metadata(p).is_err() {
        return Ok(true);
    }
    Ok(p.is_dir() && fs::read_dir(p).at(p)?.next().is_none())
}

/// What a path holds, for an error: "a file of N bytes" or "a folder holding a, b/, c, … (N entries)".
fn describe(p: &Path) -> String {
    if !p.is_dir() {
        return format!("a file of {} bytes", fs::metadata(p).map_or(0, |m| m.len()));
    }
    let mut names: Vec<String> = fs::read_dir(p)
        .map(|rd| {
            rd.flatten()
                .map(|e| {
                    let dir = e.file_type().is_ok_and(|t| t.is_dir());
                    format!("{}{}", e.file_name().to_string_lossy(), if dir { "/" } else { "" })
                })
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    let n = names.len();
    let shown = names.iter().take(5).cloned().collect::<Vec<_>>().join(", ");
    format!(
        "a folder holding {shown}{} ({n} {})",
        if n > 5 { ", …" } else { "" },
        if n == 1 { "entry" } else { "entries" }
    )
}

/// Puts `tmp` at `out`. An existing `out` is moved aside first and removed only after the rename,
/// and moved back if the rename fails.
fn replace(tmp: &Path, out: &Path) -> Result<()> {
    let out_exists = fs::symlink_metadata(out).is_ok();
    if !out_exists {
        fs::rename(tmp, out).at(out)?;
        return sync_parent(out);
    }
    let old = tmp_sibling(out, "old");
    remove_any(&old)?;
    fs::rename(out, &old).at(out)?;
    if let Err(e) = fs::rename(tmp, out) {
        let _ = fs::rename(&old, out);
        return Err(Error::io(out, e));
    }
    sync_parent(out)?;
    remove_any(&old)
}

/// fsyncs every file under `p` (or `p` itself), then the folders, so a rename that follows
/// publishes data that is on disk.
fn sync_tree(p: &Path) -> Result<()> {
    let meta = fs::symlink_metadata(p).at(p)?;
    if meta.is_dir() {
        for e in fs::read_dir(p).at(p)? {
            sync_tree(&e.at(p)?.path())?;
        }
    }
    if meta.is_file() || meta.is_dir() {
        fs::File::open(p).and_then(|f| f.sync_all()).at(p)?;
    }
    Ok(())
}

fn sync_parent(p: &Path) -> Result<()> {
    let parent = p.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    fs::File::open(parent).and_then(|f| f.sync_all()).at(parent)
}

/// Removes a file or a folder tree; a missing path is fine.
pub fn remove_any(p: &Path) -> Result<()> {
    match fs::symlink_metadata(p) {
        Err(_) => Ok(()),
        Ok(m) if m.is_dir() => fs::remove_dir_all(p).at(p),
        Ok(_) => fs::remove_file(p).at(p),
    }
}

/// Whether `dir` holds only what `collect --hardware-log` writes (so `--force` may replace it).
pub fn is_log_dir(dir: &Path) -> bool {
    let Ok(entries) = fs::read_dir(dir) else { return false };
    entries.flatten().all(|e| {
        let name = e.file_name().to_string_lossy().into_owned();
        name == MARKER_FILE || crate::log_dir::is_log_file(&name)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const HDF5_MAGIC: &[u8] = b"\x89HDF\r\n\x1a\n";

    #[test]
    fn refuses_without_force_and_replaces_only_a_file_of_its_kind() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("x.hdf5");
        fs::write(&out, [HDF5_MAGIC, b"old"].concat()).unwrap();
        let err = Staged::begin(&out, false, Kind::Hdf5File).unwrap_err();
        assert!(matches!(err, Error::OutputExists { .. }), "{err}");
        assert_eq!(err.to_string(), format!("{} already exists", out.display()));
        let s = Staged::begin(&out, true, Kind::Hdf5File).unwrap();
        fs::write(s.tmp(), "new").unwrap();
        s.commit().unwrap();
        assert_eq!(fs::read_to_string(&out).unwrap(), "new");
        // "new" is not an HDF5 file, so it is not ours to replace any more.
        let err = Staged::begin(&out, true, Kind::Hdf5File).unwrap_err();
        assert!(matches!(err, Error::NotOurs { .. }) && err.to_string().contains("a file of 3 bytes"), "{err}");
    }

    #[test]
    fn force_replaces_only_folders_cassette_marked() {
        let dir = tempfile::tempdir().unwrap();
        let user = dir.path().join("project");
        fs::create_dir_all(user.join("data")).unwrap();
        fs::write(user.join("notes.txt"), "mine").unwrap();
        let err = Staged::begin(&user, true, Kind::Dataset).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, Error::NotOurs { .. }) && msg.contains("data/") && msg.contains("notes.txt"), "{msg}");
        assert_eq!(fs::read_to_string(user.join("notes.txt")).unwrap(), "mine");
        // A folder cassette wrote carries the marker, and is replaced.
        let ours = dir.path().join("ours");
        let s = Staged::begin(&ours, false, Kind::TrainRun).unwrap();
        fs::create_dir_all(s.tmp()).unwrap();
        s.commit().unwrap();
        let m: serde_json::Value = serde_json::from_slice(&fs::read(ours.join(MARKER_FILE)).unwrap()).unwrap();
        assert_eq!((m["made_by"].as_str(), m["kind"].as_str()), (Some("cassette"), Some("train-run")));
        Staged::begin(&ours, true, Kind::Dataset).unwrap();
    }

    #[test]
    fn a_second_writer_is_refused_naming_the_first_and_the_lock_goes_with_it() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("d");
        let first = Staged::begin(&out, false, Kind::Dataset).unwrap();
        fs::create_dir_all(first.tmp()).unwrap();
        let err = Staged::begin(&out, true, Kind::Dataset).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, Error::Busy { .. }) && msg.contains(&format!("pid {}", std::process::id())), "{msg}");
        assert!(first.tmp().is_dir(), "the live temporary is not cleared as stale");
        let err = Staged::resumable(&out, false, true, Kind::Dataset).unwrap_err();
        assert!(matches!(err, Error::Busy { .. }), "{err}");
        first.commit().unwrap();
        let names: Vec<_> = fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, ["d"], "no lock file left once the writer is done");
        drop(Staged::begin(&out, true, Kind::Dataset).unwrap());
    }

    #[test]
    fn dropped_stage_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("d");
        {
            let s = Staged::begin(&out, false, Kind::Dataset).unwrap();
            fs::create_dir_all(s.tmp().join("data")).unwrap();
        }
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn forced_folder_is_replaced_whole_and_only_when_the_new_one_is_done() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run");
        fs::create_dir_all(&out).unwrap();
        mark(&out, Kind::TrainRun).unwrap();
        fs::write(out.join("stale.txt"), "from the last run").unwrap();
        fs::write(out.join("a.json"), "old").unwrap();
        {
            // A run that fails before committing leaves the old output as it was.
            let s = Staged::begin(&out, true, Kind::TrainRun).unwrap();
            fs::create_dir_all(s.tmp()).unwrap();
            fs::write(s.tmp().join("a.json"), "half").unwrap();
        }
        assert_eq!(fs::read_to_string(out.join("a.json")).unwrap(), "old");
        let s = Staged::begin(&out, true, Kind::TrainRun).unwrap();
        fs::create_dir_all(s.tmp()).unwrap();
        fs::write(s.tmp().join("a.json"), "new").unwrap();
        s.commit().unwrap();
        assert_eq!(fs::read_to_string(out.join("a.json")).unwrap(), "new");
        assert!(!out.join("stale.txt").exists(), "--force replaces the folder's contents");
        let names: Vec<_> = fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, ["run"], "no temporary, lock or old copy left");
    }

    #[test]
    fn resumable_stage_survives_a_failure() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("ds");
        {
            let s = Staged::resumable(&out, false, true, Kind::Dataset).unwrap();
            fs::create_dir_all(s.tmp()).unwrap();
            fs::write(s.tmp().join("part"), "done").unwrap();
        }
        let s = Staged::resumable(&out, false, true, Kind::Dataset).unwrap();
        assert_eq!(fs::read_to_string(s.tmp().join("part")).unwrap(), "done");
        s.commit().unwrap();
        assert!(out.join("part").exists());
    }

    #[test]
    fn files_are_written_whole_or_not_at_all() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("curve.png");
        write_file(&p, b"one").unwrap();
        let err = write_with(&p, |tmp| {
            assert!(tmp.to_string_lossy().ends_with("curve.png.tmp"));
            fs::write(tmp, b"half").at(tmp)?;
            Err(Error::invalid(tmp, "plot", "failed midway"))
        });
        assert!(err.is_err());
        assert_eq!(fs::read(&p).unwrap(), b"one");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary left behind");
    }
}

//! The one output policy every writer follows. An output (a file or a folder) is written under a
//! hidden temporary sibling, synced to disk and renamed into place only when complete, so a failed
//! or interrupted run never leaves a half-written result under the name the user asked for.
//!
//! - An existing non-empty output is refused without `--force` (`Error::OutputExists`).
//! - With `--force` it is replaced only if it looks like what we would write (so `--force` cannot
//!   delete an unrelated folder), and only once the new output is complete: the old one is moved
//!   aside, the new one renamed in, then the old one removed. A failure at any step leaves the old
//!   output or the new one under the name, never neither.
//! - A stage dropped before `commit` (an error, a panic) removes its temporary; a resumable stage
//!   keeps it for the next run (`convert --resume`).
//!
//! Files written inside an output being built (a manifest, a report) go through [`write_file`]:
//! temporary file, fsync, rename.
use std::fs;
use std::path::{Path, PathBuf};

use crate::error::{Error, IoContext, Result};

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

/// A file or directory being written at `tmp()`, moved to its final path by `commit()`.
#[derive(Debug)]
pub struct Staged {
    out: PathBuf,
    tmp: PathBuf,
    force: bool,
    looks_right: fn(&Path) -> bool,
    /// Keep the temporary when dropped uncommitted (a resumable run).
    keep_on_drop: bool,
    committed: bool,
}

impl Staged {
    /// Checks `out` up front (exists without `force` → `Error::OutputExists`) and clears a stale
    /// temporary from an earlier failed run. `looks_right` says whether an existing `out` may be deleted.
    pub fn begin(out: &Path, force: bool, looks_right: fn(&Path) -> bool) -> Result<Staged> {
        Self::start(out, force, looks_right, tmp_sibling(out, "tmp"), false)
    }

    /// A stage whose temporary (`.NAME.partial`) survives failures and is picked up again by the
    /// next run, for outputs that resume from what an interrupted run finished.
    pub fn resumable(out: &Path, force: bool, resume: bool, looks_right: fn(&Path) -> bool) -> Result<Staged> {
        let tmp = tmp_sibling(out, "partial");
        let mut s = Self::start(out, force, looks_right, tmp.clone(), resume)?;
        s.keep_on_drop = resume;
        Ok(s)
    }

    fn start(out: &Path, force: bool, looks_right: fn(&Path) -> bool, tmp: PathBuf, keep_tmp: bool) -> Result<Staged> {
        check_target(out, force, looks_right)?;
        if !keep_tmp {
            remove_any(&tmp)?;
        }
        if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
            fs::create_dir_all(parent).at(parent)?;
        }
        Ok(Staged { out: out.to_path_buf(), tmp, force, looks_right, keep_on_drop: false, committed: false })
    }

    pub fn tmp(&self) -> &Path {
        &self.tmp
    }

    pub fn out(&self) -> &Path {
        &self.out
    }

    /// Syncs the temporary to disk and puts it at `out`, replacing an existing `out` (if `force`)
    /// only now that the new one is complete. The check is repeated, since `out` may have appeared
    /// while we wrote.
    pub fn commit(mut self) -> Result<PathBuf> {
        check_target(&self.out, self.force, self.looks_right)?;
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
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
    out.with_file_name(format!(".{name}.{kind}"))
}

/// Whether `out` may be written: absent or an empty folder; otherwise only with `force`, and then
/// only if it looks like an output of this kind (`looks_right`), so --force never deletes a
/// stranger's folder.
pub fn check_target(out: &Path, force: bool, looks_right: fn(&Path) -> bool) -> Result<()> {
    let exists = fs::symlink_metadata(out).is_ok();
    let empty_dir = out.is_dir() && fs::read_dir(out).at(out)?.next().is_none();
    if !exists || empty_dir {
        return Ok(());
    }
    if !force {
        return Err(Error::OutputExists { path: out.to_path_buf() });
    }
    if !looks_right(out) {
        return Err(Error::invalid(
            out,
            "--force",
            "does not look like an output of this kind, refusing to delete it; pick another output path",
        ));
    }
    Ok(())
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_without_force_and_replaces_with_it() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("x.txt");
        fs::write(&out, "old").unwrap();
        let err = Staged::begin(&out, false, |_| true).unwrap_err();
        assert!(matches!(err, Error::OutputExists { .. }), "{err}");
        assert!(err.to_string().contains("--force"));
        let s = Staged::begin(&out, true, |_| true).unwrap();
        fs::write(s.tmp(), "new").unwrap();
        s.commit().unwrap();
        assert_eq!(fs::read_to_string(&out).unwrap(), "new");
        assert!(Staged::begin(&out, true, |_| false).unwrap_err().to_string().contains("refusing"));
    }

    #[test]
    fn dropped_stage_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("d");
        {
            let s = Staged::begin(&out, false, |_| true).unwrap();
            fs::create_dir_all(s.tmp().join("data")).unwrap();
        }
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn forced_folder_is_replaced_whole_and_only_when_the_new_one_is_done() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run");
        fs::create_dir_all(&out).unwrap();
        fs::write(out.join("stale.txt"), "from the last run").unwrap();
        fs::write(out.join("a.json"), "old").unwrap();
        {
            // A run that fails before committing leaves the old output as it was.
            let s = Staged::begin(&out, true, |_| true).unwrap();
            fs::create_dir_all(s.tmp()).unwrap();
            fs::write(s.tmp().join("a.json"), "half").unwrap();
        }
        assert_eq!(fs::read_to_string(out.join("a.json")).unwrap(), "old");
        let s = Staged::begin(&out, true, |_| true).unwrap();
        fs::create_dir_all(s.tmp()).unwrap();
        fs::write(s.tmp().join("a.json"), "new").unwrap();
        s.commit().unwrap();
        assert_eq!(fs::read_to_string(out.join("a.json")).unwrap(), "new");
        assert!(!out.join("stale.txt").exists(), "--force replaces the folder's contents");
        let names: Vec<_> = fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, ["run"], "no temporary or old copy left");
    }

    #[test]
    fn resumable_stage_survives_a_failure() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("ds");
        {
            let s = Staged::resumable(&out, false, true, |_| true).unwrap();
            fs::create_dir_all(s.tmp()).unwrap();
            fs::write(s.tmp().join("part"), "done").unwrap();
        }
        let s = Staged::resumable(&out, false, true, |_| true).unwrap();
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

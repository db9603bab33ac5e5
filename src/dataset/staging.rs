//! Atomic outputs: everything is written under a temporary sibling name and renamed into place only
//! when complete, so a failed or interrupted export/import/split never leaves a half-written result
//! under the name the user asked for. An existing output is replaced only with `force`, and only if
//! it looks like what we would write (so `--force` cannot delete an unrelated folder).
use std::fs;
use std::path::{Path, PathBuf};

use crate::error::{Error, IoContext, Result};

/// A file or directory being written at `tmp()`, moved to its final path by `commit()`.
/// Dropping it uncommitted removes the temporary.
#[derive(Debug)]
pub struct Staged {
    out: PathBuf,
    tmp: PathBuf,
    force: bool,
    looks_right: fn(&Path) -> bool,
    committed: bool,
}

impl Staged {
    /// Checks `out` up front (exists without `force` → `Error::OutputExists`) and clears a stale
    /// temporary from an earlier failed run. `looks_right` says whether an existing `out` may be deleted.
    pub fn begin(out: &Path, force: bool, looks_right: fn(&Path) -> bool) -> Result<Staged> {
        check_target(out, force, looks_right)?;
        let tmp = tmp_sibling(out);
        remove_any(&tmp)?;
        if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
            fs::create_dir_all(parent).at(parent)?;
        }
        Ok(Staged { out: out.to_path_buf(), tmp, force, looks_right, committed: false })
    }

    pub fn tmp(&self) -> &Path {
        &self.tmp
    }

    pub fn out(&self) -> &Path {
        &self.out
    }

    /// Replaces `out` (if `force`) by the temporary. The check is repeated, since `out` may have
    /// appeared while we wrote.
    pub fn commit(mut self) -> Result<PathBuf> {
        check_target(&self.out, self.force, self.looks_right)?;
        remove_any(&self.out)?;
        fs::rename(&self.tmp, &self.out).at(&self.out)?;
        self.committed = true;
        Ok(self.out.clone())
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if !self.committed {
            let _ = remove_any(&self.tmp);
        }
    }
}

fn check_target(out: &Path, force: bool, looks_right: fn(&Path) -> bool) -> Result<()> {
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

/// `dir/name` -> `dir/.name.tmp` (hidden, so globbing readers never pick it up).
fn tmp_sibling(out: &Path) -> PathBuf {
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
    out.with_file_name(format!(".{name}.tmp"))
}

fn remove_any(p: &Path) -> Result<()> {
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
}

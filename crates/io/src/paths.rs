//! Output paths: never overwrite an input, never leave a half-written file.
//!
//! Every femor writer writes to a temporary sibling (`out.h5.tmp.PID`) and renames it onto
//! the output when complete. [`TempFile`] records the temporary name while it exists, so
//! that an interrupted run can remove it ([`remove_pending`], called by the command line's
//! SIGINT/SIGTERM handler); a later run removes stale temporaries of dead processes
//! ([`remove_stale_temps`]). [`Inputs`] refuses an output that is one of the run's inputs.
//!
//! ```
//! use femor_io::paths::Inputs;
//! let dir = std::env::temp_dir().join(format!("femor-paths-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let model = dir.join("model.h5");
//! std::fs::write(&model, b"x").unwrap();
//! let inputs = Inputs::new([model.as_path()]);
//! assert!(inputs.check_output(&dir.join("./model.h5")).is_err());
//! assert!(inputs.check_output(&dir.join("reduced.h5")).is_ok());
//! std::fs::remove_dir_all(&dir).unwrap();
//! ```

use crate::IoError;
use femor_distmat::Comm;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The temporary names of this process's writes in progress (for the signal handler).
static PENDING: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// A file's identity: its canonical path and, where it exists, (device, inode).
#[derive(Clone, Debug)]
struct Identity {
    shown: PathBuf,
    canonical: PathBuf,
    inode: Option<(u64, u64)>,
}

impl Identity {
    fn of(path: &Path) -> Identity {
        let inode = std::fs::metadata(path).ok().map(|m| (m.dev(), m.ino()));
        let canonical = std::fs::canonicalize(path).unwrap_or_else(|_| {
            // not there yet: the canonical parent joined with the name
            let parent = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
            let parent = std::fs::canonicalize(parent).unwrap_or_else(|_| parent.to_path_buf());
            path.file_name().map(|n| parent.join(n)).unwrap_or(parent)
        });
        Identity { shown: path.to_path_buf(), canonical, inode }
    }

    fn same(&self, other: &Identity) -> bool {
        self.canonical == other.canonical || (self.inode.is_some() && self.inode == other.inode)
    }
}

/// The files a run reads; an output that is one of them is refused.
#[derive(Clone, Debug, Default)]
pub struct Inputs {
    files: Vec<Identity>,
}

impl Inputs {
    /// The inputs `paths` (files that do not exist are kept by canonical path).
    pub fn new<'a>(paths: impl IntoIterator<Item = &'a Path>) -> Inputs {
        Inputs { files: paths.into_iter().map(Identity::of).collect() }
    }

    /// Adds `path` to the inputs.
    pub fn add(&mut self, path: &Path) {
        self.files.push(Identity::of(path));
    }

    /// An error when `output` is one of the inputs: the same canonical path, or the same
    /// file through a hard link.
    pub fn check_output(&self, output: &Path) -> Result<(), IoError> {
        let out = Identity::of(output);
        match self.files.iter().find(|i| i.same(&out)) {
            Some(i) => Err(IoError::Invalid(format!(
                "{}: this output is the input {}; refusing to overwrite it (choose another output path)",
                output.display(),
                i.shown.display()
            ))),
            None => Ok(()),
        }
    }

    /// [`Inputs::check_output`] on every rank, agreed: when any rank refuses, every rank
    /// stops, and only the lowest refusing rank reports it. Collective.
    pub fn check_output_all(&self, comm: &Comm, output: &Path) -> Result<(), IoError> {
        crate::agree(comm, self.check_output(output))
    }
}

/// The temporary sibling `NAME.tmp.TAG` of `path`.
fn temp_name(path: &Path, tag: u32) -> PathBuf {
    let mut name = path.file_name().map(|s| s.to_os_string()).unwrap_or_default();
    name.push(format!(".tmp.{tag}"));
    path.with_file_name(name)
}

/// A temporary sibling of `path` (tagged with this process's id) that is renamed onto it
/// when complete.
pub fn temp_path(path: &Path) -> PathBuf {
    temp_name(path, std::process::id())
}

/// The temporary name all ranks agree on (rank 0's process id). Collective.
pub fn shared_temp_path(comm: &Comm, path: &Path) -> PathBuf {
    let mut pid = [std::process::id()];
    comm.broadcast(&mut pid, 0);
    temp_name(path, pid[0])
}

/// A registered temporary for `path` that all ranks agree on, after rank 0 removed the
/// stale temporaries of `path`. Collective.
pub fn shared_temp(comm: &Comm, path: &Path) -> TempFile {
    if comm.is_root() {
        remove_stale_temps(path);
    }
    TempFile::new(shared_temp_path(comm, path))
}

/// A registered temporary for `path` of this process, after removing the stale
/// temporaries of `path`.
pub fn local_temp(path: &Path) -> TempFile {
    remove_stale_temps(path);
    TempFile::new(temp_path(path))
}

/// A temporary file in progress: registered for removal on a signal, removed on drop
/// unless [`TempFile::commit`] renamed it onto its destination.
#[derive(Debug)]
pub struct TempFile {
    path: PathBuf,
}

impl TempFile {
    /// Registers `path` (a name from [`temp_path`] or [`shared_temp_path`]).
    pub fn new(path: PathBuf) -> TempFile {
        PENDING.lock().unwrap_or_else(|e| e.into_inner()).push(path.clone());
        TempFile { path }
    }

    /// The temporary path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Renames the temporary file onto `dest`.
    pub fn commit(self, dest: &Path) -> Result<(), IoError> {
        std::fs::rename(&self.path, dest).map_err(|e| IoError::Io { path: dest.display().to_string(), cause: e })
    }

    /// Forgets the file without removing it (another rank owns it).
    pub fn release(self) {
        unregister(&self.path);
        std::mem::forget(self);
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
        unregister(&self.path);
    }
}

fn unregister(path: &Path) {
    let mut pending = PENDING.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(i) = pending.iter().position(|p| p == path) {
        pending.swap_remove(i);
    }
}

/// Writes `bytes` to `path` through a registered temporary sibling: the file is either
/// complete or absent, never half-written.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    use std::io::Write;
    let tmp = local_temp(path);
    let ioe = |e| IoError::Io { path: path.display().to_string(), cause: e };
    let mut f = std::fs::File::create(tmp.path()).map_err(ioe)?;
    f.write_all(bytes).and_then(|_| f.sync_all()).map_err(ioe)?;
    drop(f);
    tmp.commit(path)
}

/// Removes every temporary file this process has in progress (what the signal handler
/// does before the process ends). Returns how many were removed.
pub fn remove_pending() -> usize {
    let pending = PENDING.lock().unwrap_or_else(|e| e.into_inner());
    pending.iter().filter(|p| std::fs::remove_file(p).is_ok()).count()
}

/// Removes the temporaries `NAME.tmp.PID` of `path` left by processes of this machine that
/// no longer run (an interrupted earlier write). Returns the paths removed.
pub fn remove_stale_temps(path: &Path) -> Vec<PathBuf> {
    let (Some(dir), Some(name)) = (path.parent(), path.file_name()) else { return vec![] };
    let dir = if dir.as_os_str().is_empty() { Path::new(".") } else { dir };
    let prefix = format!("{}.tmp.", name.to_string_lossy());
    let Ok(entries) = std::fs::read_dir(dir) else { return vec![] };
    let mut removed = Vec::new();
    for e in entries.flatten() {
        let file = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = file.strip_prefix(&prefix).and_then(|t| t.parse::<u32>().ok()) else { continue };
        let alive = pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists();
        if !alive && std::fs::remove_file(e.path()).is_ok() {
            removed.push(e.path());
        }
    }
    removed
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("femor-paths-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn an_output_equal_to_an_input_is_refused_by_path_link_and_symlink() {
        let d = scratch("inputs");
        let model = d.join("model.h5");
        std::fs::write(&model, b"model").unwrap();
        std::fs::hard_link(&model, d.join("hard.h5")).unwrap();
        std::os::unix::fs::symlink(&model, d.join("soft.h5")).unwrap();
        let inputs = Inputs::new([model.as_path()]);
        for out in ["model.h5", "./model.h5", "hard.h5", "soft.h5"] {
            let e = inputs.check_output(&d.join(out)).unwrap_err().to_string();
            assert!(e.contains("refusing to overwrite") && e.contains("model.h5"), "{out}: {e}");
        }
        // a relative spelling of the same file
        let cwd = std::env::current_dir().unwrap();
        let rel = pathdiff(&model, &cwd);
        assert!(inputs.check_output(&rel).is_err(), "{}", rel.display());
        assert!(inputs.check_output(&d.join("other.h5")).is_ok());
        assert!(inputs.check_output(&d.join("new/deeper.h5")).is_ok());
        std::fs::remove_dir_all(&d).unwrap();
    }

    /// `path` relative to `base` through `..` steps.
    fn pathdiff(path: &Path, base: &Path) -> PathBuf {
        let mut rel = PathBuf::new();
        for _ in base.components().skip(1) {
            rel.push("..");
        }
        rel.join(path.strip_prefix("/").unwrap())
    }

    #[test]
    fn temp_files_are_registered_until_dropped_or_committed() {
        let d = scratch("temps");
        let out = d.join("out.h5");
        let t = TempFile::new(temp_path(&out));
        std::fs::write(t.path(), b"half").unwrap();
        assert!(t.path().exists());
        let p = t.path().to_path_buf();
        assert!(PENDING.lock().unwrap().contains(&p));
        drop(t);
        assert!(!p.exists() && !PENDING.lock().unwrap().contains(&p));
        let t = TempFile::new(temp_path(&out));
        std::fs::write(t.path(), b"whole").unwrap();
        t.commit(&out).unwrap();
        assert_eq!(std::fs::read(&out).unwrap(), b"whole");
        let t = TempFile::new(temp_path(&d.join("gone.h5")));
        std::fs::write(t.path(), b"half").unwrap();
        let p = t.path().to_path_buf();
        drop(t);
        assert!(!p.exists());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn stale_temporaries_of_dead_processes_are_removed_live_ones_kept() {
        let d = scratch("stale");
        let out = d.join("out.h5");
        // pid 2^31 - 2 runs nowhere (above every pid_max)
        let dead = temp_name(&out, 2_147_483_646);
        let live = temp_path(&out);
        let other = d.join("out.h5.tmp.notapid");
        for p in [&dead, &live, &other] {
            std::fs::write(p, b"x").unwrap();
        }
        let removed = remove_stale_temps(&out);
        assert_eq!(removed, vec![dead.clone()]);
        assert!(!dead.exists() && live.exists() && other.exists());
        std::fs::remove_dir_all(&d).unwrap();
    }
}

//! Owns the file operations of the capture writer behind one small trait, [`Store`], so
//! that a full disk or any other write error can be injected in tests ([`FailingStore`])
//! where no small filesystem can be mounted. [`FsStore`] is the real one: files are
//! written to `<name>.tmp` and renamed over `<name>` (a reader never sees half a file),
//! created `0640`, folders `0750` (the status page's group may read them).

use std::io::Write as _;
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// What the capture writer does to the disk.
pub trait Store: Send + 'static {
    /// Creates `dir` and its parents.
    fn create_dir_all(&mut self, dir: &Path) -> std::io::Result<()>;
    /// Writes `bytes` as the whole of `path` (atomically: through a temporary file).
    fn write(&mut self, path: &Path, bytes: &[u8]) -> std::io::Result<()>;
    /// Removes the file `path`; a missing file is not an error.
    fn remove_file(&mut self, path: &Path) -> std::io::Result<()>;
    /// Removes the folder `dir` and what is in it; a missing folder is not an error.
    fn remove_dir_all(&mut self, dir: &Path) -> std::io::Result<()>;
}

/// The real filesystem.
#[derive(Debug, Default)]
pub struct FsStore;

/// File mode of capture files.
pub const FILE_MODE: u32 = 0o640;
/// File mode of capture folders.
pub const DIR_MODE: u32 = 0o750;

fn tmp_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".tmp");
    PathBuf::from(s)
}

fn missing_ok(r: std::io::Result<()>) -> std::io::Result<()> {
    match r {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        other => other,
    }
}

impl Store for FsStore {
    fn create_dir_all(&mut self, dir: &Path) -> std::io::Result<()> {
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(DIR_MODE)
            .create(dir)
    }

    fn write(&mut self, path: &Path, bytes: &[u8]) -> std::io::Result<()> {
        let tmp = tmp_path(path);
        let r = (|| {
            let mut f = std::fs::OpenOptions::new()
                .write(true)
                .create(true)
                .truncate(true)
                .mode(FILE_MODE)
                .open(&tmp)?;
            f.write_all(bytes)?;
            drop(f);
            std::fs::rename(&tmp, path)
        })();
        if r.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        r
    }

    fn remove_file(&mut self, path: &Path) -> std::io::Result<()> {
        missing_ok(std::fs::remove_file(path))
    }

    fn remove_dir_all(&mut self, dir: &Path) -> std::io::Result<()> {
        missing_ok(std::fs::remove_dir_all(dir))
    }
}

/// The real filesystem, except that while [`FailingStore::full`] is set every write
/// fails with `ENOSPC` ("No space left on device"), as on a full disk (removing still
/// works, as it does there).
#[derive(Debug, Clone, Default)]
pub struct FailingStore {
    /// Set: the disk is "full".
    pub full: Arc<AtomicBool>,
}

impl Store for FailingStore {
    fn create_dir_all(&mut self, dir: &Path) -> std::io::Result<()> {
        FsStore.create_dir_all(dir)
    }

    fn write(&mut self, path: &Path, bytes: &[u8]) -> std::io::Result<()> {
        if self.full.load(Ordering::SeqCst) {
            return Err(std::io::Error::from_raw_os_error(libc::ENOSPC));
        }
        FsStore.write(path, bytes)
    }

    fn remove_file(&mut self, path: &Path) -> std::io::Result<()> {
        FsStore.remove_file(path)
    }

    fn remove_dir_all(&mut self, dir: &Path) -> std::io::Result<()> {
        FsStore.remove_dir_all(dir)
    }
}

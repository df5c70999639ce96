//! Locating the read-only data set beside the project (`../shared/data`).
//!
//! Order: the `DCSPOSE_DATA` environment variable, then a `shared/data` folder in the
//! current directory or any ancestor, then `../shared/data` beside any ancestor. Tests and
//! tools that need real meshes call [`shared_data_dir`] and say clearly when it is absent.

use std::path::{Path, PathBuf};

/// The shared data folder, if one can be found from `start` (usually the current
/// directory or `CARGO_MANIFEST_DIR`).
pub fn shared_data_dir_from(start: &Path) -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("DCSPOSE_DATA") {
        let p = PathBuf::from(p);
        return p.is_dir().then_some(p);
    }
    start.ancestors().find_map(|dir| {
        [dir.join("shared/data"), dir.join("../shared/data")]
            .into_iter()
            .find(|c| c.join("tless").is_dir())
    })
}

/// The shared data folder found from the current directory.
pub fn shared_data_dir() -> Option<PathBuf> {
    shared_data_dir_from(&std::env::current_dir().ok()?)
}

//! Owns the `[capture]` section of `dcsposed.toml` (docs/captures.md): whether and where
//! the daemon keeps the frames of failed triggers (and one in N good ones) as BOP scene
//! folders, and how much of them. The writer is the daemon's (`daemon/src/capture.rs`);
//! the range checks are in the daemon's validation (`daemon/src/check.rs`).

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// `[capture]`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct CaptureConfig {
    /// Keep captures at all.
    pub enabled: bool,
    /// The folder of capture scene folders (`<dir>/<scene_id:06>/`).
    pub dir: PathBuf,
    /// Most captures (images) kept, over all scene folders; the oldest go first.
    pub max_count: u32,
    /// Most bytes kept (images and their metadata lines), over all scene folders.
    pub max_bytes: u64,
    /// Also keep one in this many `ok` results (0: none).
    pub every_ok: u32,
}

impl Default for CaptureConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            dir: PathBuf::from("/var/lib/dcspose/captures"),
            max_count: 500,
            max_bytes: 1 << 30,
            every_ok: 0,
        }
    }
}

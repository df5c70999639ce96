//! Shared helpers of the engine's integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

/// tests/data/models of the workspace.
pub fn models_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/data/models")
}

/// The ONNX Runtime library for tests (`ORT_DYLIB_PATH`, else the repository's venv).
pub fn ort_library() -> Option<PathBuf> {
    dcspose_engine::extractor::dev_library(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".."))
}

//! Shared helpers of the engine's integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

/// tests/data/models of the workspace.
pub fn models_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/data/models")
}

/// The ONNX Runtime library for tests: `ORT_DYLIB_PATH`, else the onnxruntime wheel in the
/// repository's `.venv` or in /work/main/.venv. None when none exists.
pub fn ort_library() -> Option<PathBuf> {
    let rel = "lib/python3.11/site-packages/onnxruntime/capi/libonnxruntime.so.1.31.1";
    let mut c: Vec<PathBuf> = Vec::new();
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        c.push(p.into());
    }
    c.push(
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../.venv")
            .join(rel),
    );
    c.push(PathBuf::from("/work/main/.venv").join(rel));
    c.into_iter().find(|p| p.is_file())
}

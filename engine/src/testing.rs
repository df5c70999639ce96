//! Owns the one gate of every test that needs ONNX Runtime: [`ort_or_skip`] finds the
//! library (`ORT_DYLIB_PATH`, else the checkout's `.venv`) and, when there is none,
//! either skips the test (prints why and returns `None`) or, with
//! `DCSPOSE_REQUIRE_ORT=1` (scripts/test.sh and CI), fails it. Used by the engine's,
//! the tools' and the end-to-end tests alike. Also the fixture bank those tests build
//! ([`catalogue_bank`]).

use std::path::{Path, PathBuf};

/// The environment variable that turns a skip into a failure.
pub const REQUIRE_ORT: &str = "DCSPOSE_REQUIRE_ORT";

/// The checkout's root (the workspace this crate was built in).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The tiny fixture extractor, `tests/data/models/tiny_extractor.onnx` (made by
/// `tools/train/make_fixture_onnx.py`).
pub fn tiny_model() -> PathBuf {
    repo_root().join("tests/data/models/tiny_extractor.onnx")
}

/// Builds the bank of the procedural catalogue part `obj_id`
/// (`dcspose_vision::parts::catalogue`) on `grid` with the tiny model, loaded from ONNX
/// Runtime `lib`, into `out` (masked depth variant, one thread).
///
/// # Panics
/// When the catalogue has no part `obj_id`.
pub fn catalogue_bank(
    lib: &Path,
    obj_id: u32,
    grid: &dcspose_vision::viewpoints::TemplateGrid,
    out: &Path,
) -> Result<(), crate::build::BuildError> {
    let mesh = dcspose_vision::parts::catalogue()
        .into_iter()
        .find(|p| p.obj_id == obj_id)
        .unwrap_or_else(|| panic!("the catalogue has no part {obj_id}"))
        .mesh;
    let mut extractor = crate::extractor::Extractor::load(&crate::extractor::ExtractorConfig {
        library: lib.to_path_buf(),
        model: tiny_model(),
        intra_threads: 1,
        spinning: false,
        contract: crate::extractor::ModelContract::default(),
    })?;
    let spec = crate::build::BuildSpec {
        mesh: &mesh,
        obj_id,
        grid,
        variant: crate::bank::DepthVariant::Masked,
        batch: 16,
    };
    crate::build::build_bank(&spec, &mut extractor, out, &mut |_| {})?;
    Ok(())
}

/// The ONNX Runtime library for test `test`, or `None` (after printing "skipped") when
/// there is none.
///
/// # Panics
/// When there is none and `DCSPOSE_REQUIRE_ORT=1`: a run that must test the engine does
/// not pass by skipping.
pub fn ort_or_skip(test: &str) -> Option<PathBuf> {
    let required = std::env::var(REQUIRE_ORT).as_deref() == Ok("1");
    gate(crate::extractor::dev_library(&repo_root()), required, test)
}

fn gate(lib: Option<PathBuf>, required: bool, test: &str) -> Option<PathBuf> {
    if lib.is_none() {
        assert!(
            !required,
            "{test}: {REQUIRE_ORT}=1 but no ONNX Runtime library: set ORT_DYLIB_PATH or \
             install the onnxruntime wheel into .venv (scripts/setup.sh)"
        );
        eprintln!("{test}: skipped: no ONNX Runtime library (ORT_DYLIB_PATH or .venv)");
    }
    lib
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_library_skips_unless_required() {
        assert_eq!(gate(None, false, "t"), None);
        let lib = PathBuf::from("/x/libonnxruntime.so");
        assert_eq!(gate(Some(lib.clone()), true, "t"), Some(lib));
        let failed = std::panic::catch_unwind(|| gate(None, true, "the_test"));
        let msg = failed.unwrap_err();
        let msg = msg.downcast_ref::<String>().unwrap();
        assert!(
            msg.contains("the_test") && msg.contains(REQUIRE_ORT),
            "{msg}"
        );
    }
}

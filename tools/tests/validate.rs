//! `dcspose validate -c FILE`: the daemon's validation from the tool (exit 78 on a bad
//! file, naming the key and line; 0 on the shipped example without file checks).

use std::path::PathBuf;
use std::process::{Command, Output};

fn validate(args: &[&str], file: &str) -> Output {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(file);
    Command::new(env!("CARGO_BIN_EXE_dcspose"))
        .arg("validate")
        .args(args)
        .arg("-c")
        .arg(path)
        .output()
        .unwrap()
}

#[test]
fn a_bad_file_exits_78_naming_the_key() {
    let out = validate(&[], "config/testdata/invalid/unknown-key.toml");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{err}");
    assert!(
        err.contains("unknown-key.toml:4:") && err.contains("camera.pth"),
        "{err}"
    );
    let out = validate(&["--no-file-checks"], "config/testdata/invalid/ranges.toml");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{err}");
    assert!(err.contains("pipeline.segmentation.max-depth-mm"), "{err}");
}

#[test]
fn the_example_passes_without_file_checks_and_fails_with_them() {
    let out = validate(&["--no-file-checks"], "config/dcsposed.example.toml");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("dcsposed.example.toml: ok"));
    // Its files belong to the target machine: checked here, they are missing.
    let out = validate(&[], "config/dcsposed.example.toml");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{err}");
    assert!(err.contains("model.path"), "{err}");
}

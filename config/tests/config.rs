//! Config tests through the public interface: the shipped example parses and
//! validates, every fixture in `testdata/invalid/` is rejected, and each error names
//! the file, the key path and the line.

use dcspose_config::{
    load_file, load_from, parse_str, validate_file, CameraBackend, CheckOptions, Config,
    ConfigError, GpioBackend, Origin,
};
use std::path::{Path, PathBuf};

fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn invalid(name: &str) -> PathBuf {
    crate_dir().join("testdata/invalid").join(name)
}

const NO_FILES: CheckOptions = CheckOptions { check_files: false };

#[test]
fn example_parses_and_validates() {
    let path = crate_dir().join("dcsposed.example.toml");
    let loaded = validate_file(&path, NO_FILES).unwrap_or_else(|e| panic!("{e}"));
    let c = &loaded.config;
    assert_eq!(c.camera.backend, CameraBackend::Replay);
    assert_eq!(c.camera.rate_hz, 5.0);
    assert_eq!(c.gpio.backend, GpioBackend::Sim);
    assert_eq!(c.gpio.outputs.ok.as_ref().unwrap().pulse_ms, 200);
    assert!(c.gpio.outputs.fault.as_ref().unwrap().active_low);
    assert_eq!(c.socket.mode, 0o660);
    assert_eq!(c.parts.len(), 2);
    assert_eq!(c.parts[1].roi, Some([160, 120, 320, 240]));
    assert_eq!(loaded.origin, Origin::File(path));
}

#[test]
fn example_sets_every_default_it_does_not_change() {
    // Keys left out take the same values the example writes for them, so the example
    // documents the defaults (except the values it deliberately sets).
    let text = std::fs::read_to_string(crate_dir().join("dcsposed.example.toml")).unwrap();
    let example = parse_str(&text, Path::new("example")).unwrap();
    let d = Config::default();
    assert_eq!(example.gpio.trigger, d.gpio.trigger);
    assert_eq!(example.journal, d.journal);
    assert_eq!(example.pipeline, d.pipeline);
    assert_eq!(example.logging, d.logging);
    assert_eq!(example.camera.pool_frames, d.camera.pool_frames);
    // Captures are on in the example (off by default), with the default limits.
    let capture = dcspose_config::CaptureConfig {
        enabled: true,
        ..d.capture.clone()
    };
    assert_eq!(example.capture, capture);
}

#[test]
fn a_typo_is_an_error_naming_key_and_line() {
    let err = load_file(&invalid("unknown-key.toml")).unwrap_err();
    let msg = err.to_string();
    match &err {
        ConfigError::Parse { line, key, .. } => {
            assert_eq!(*line, 4);
            assert_eq!(key.as_deref(), Some("camera.pth"));
        }
        other => panic!("expected a parse error, got {other}"),
    }
    assert!(msg.contains("unknown-key.toml:4:"), "{msg}");
    assert!(
        msg.contains("camera.pth") && msg.contains("unknown field"),
        "{msg}"
    );
}

#[test]
fn a_typo_inside_an_inline_table_names_the_nested_key() {
    let err = load_file(&invalid("unknown-inline-key.toml")).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("unknown-inline-key.toml:4:"), "{msg}");
    assert!(msg.contains("gpio.outputs.ok.pulse"), "{msg}");
}

#[test]
fn a_wrong_type_names_key_and_line() {
    let err = load_file(&invalid("wrong-type.toml")).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, ConfigError::Parse { line: 4, .. }), "{msg}");
    assert!(msg.contains("gpio.trigger.debounce-ms"), "{msg}");
    assert!(msg.contains("integer") || msg.contains("u64"), "{msg}");
    let err = load_file(&invalid("bad-enum.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("bad-enum.toml:3:") && err.contains("gpio.trigger.edge"),
        "{err}"
    );
    assert!(err.contains("rising"), "lists the variants: {err}");
}

#[test]
fn duplicate_offsets_are_reported_at_each_clashing_key() {
    let loaded = load_file(&invalid("duplicate-offsets.toml")).unwrap();
    let err = loaded.validate(NO_FILES).unwrap_err();
    let issues = err.issues();
    let ng = issues
        .iter()
        .find(|i| i.key == "gpio.outputs.ng.offset")
        .expect("ng clash");
    assert_eq!(ng.line, Some(11));
    assert!(ng.message.contains("line 23") && ng.message.contains("gpio.outputs.ok.offset"));
    let fault = issues
        .iter()
        .find(|i| i.key == "gpio.outputs.fault.offset")
        .expect("fault clash");
    assert_eq!(fault.line, Some(12));
    assert!(
        fault.message.contains("gpio.trigger.offset"),
        "{}",
        fault.message
    );
    let msg = err.to_string();
    assert!(
        msg.contains("duplicate-offsets.toml:11: gpio.outputs.ng.offset"),
        "{msg}"
    );
}

#[test]
fn a_missing_bank_file_is_reported_with_key_and_line() {
    let err = validate_file(&invalid("missing-bank.toml"), CheckOptions::default()).unwrap_err();
    let issue = err
        .issues()
        .iter()
        .find(|i| i.key == "parts[1].bank")
        .unwrap_or_else(|| panic!("no bank issue in {err}"));
    assert_eq!(issue.line, Some(13));
    assert!(
        issue.message.contains("no-such-bank.bank") && issue.message.contains("does not exist")
    );
    // The first part's bank exists (it is the fixture itself): no issue for it.
    assert!(
        !err.issues().iter().any(|i| i.key == "parts[0].bank"),
        "{err}"
    );
    // The replay folder exists but is not a scene.
    assert!(err
        .issues()
        .iter()
        .any(|i| i.key == "camera.path" && i.message.contains("scene_camera.json")));
    assert!(
        err.to_string()
            .contains("missing-bank.toml:13: parts[1].bank"),
        "{err}"
    );
}

/// The validation error of fixture `name`, and its issues' keys and lines.
fn issue_lines(name: &str) -> (ConfigError, Vec<(String, Option<usize>)>) {
    let err = load_file(&invalid(name))
        .unwrap()
        .validate(NO_FILES)
        .unwrap_err();
    let lines = err
        .issues()
        .iter()
        .map(|i| (i.key.clone(), i.line))
        .collect();
    (err, lines)
}

/// Asserts that `lines` holds each of `want`.
fn assert_has(lines: &[(String, Option<usize>)], want: &[(&str, Option<usize>)]) {
    for &(k, l) in want {
        assert!(
            lines.iter().any(|(key, line)| key == k && *line == l),
            "{k} at {l:?} missing from {lines:?}"
        );
    }
}

#[test]
fn out_of_range_values_are_each_reported() {
    let (_, lines) = issue_lines("ranges.toml");
    assert_has(
        &lines,
        &[
            ("camera.pool-frames", Some(4)),
            ("camera.reconnect-initial-ms", Some(5)),
            ("socket.mode", Some(9)),
            ("socket.max-clients", Some(10)),
            ("pipeline.k-coarse", Some(18)),
            ("pipeline.screen-n", Some(19)),
            ("pipeline.segmentation.max-depth-mm", Some(22)),
            ("pipeline.segmentation.fine-edge-mm", Some(23)),
            ("logging.level", Some(26)),
        ],
    );
}

#[test]
fn every_invalid_fixture_is_rejected() {
    let dir = crate_dir().join("testdata/invalid");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            n += 1;
            let err = validate_file(&path, CheckOptions::default())
                .err()
                .unwrap_or_else(|| panic!("{} was accepted", path.display()));
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            assert!(err.to_string().contains(&name), "{err}");
        }
    }
    assert!(n >= 7, "only {n} fixtures");
}

#[test]
fn loading_falls_back_to_defaults_and_relative_paths_follow_the_file() {
    let none = crate_dir().join("testdata/does-not-exist.toml");
    let loaded = load_from(None, &none).unwrap();
    assert_eq!(loaded.origin, Origin::Defaults);
    assert_eq!(loaded.config, Config::default());
    assert!(loaded.warnings[0].contains("defaults"));
    // Defaults are not runnable as they are: no parts, no recording.
    let err = loaded.validate(NO_FILES).unwrap_err();
    assert!(err
        .issues()
        .iter()
        .any(|i| i.key == "parts" && i.line.is_none()));
    assert!(err.to_string().starts_with("<defaults>:"), "{err}");
    // An explicit path that does not exist is an error naming it.
    let err = load_from(Some(&none), &none).unwrap_err().to_string();
    assert!(err.contains("does-not-exist.toml"), "{err}");
    // Relative paths resolve against the file's folder.
    let loaded = load_file(&invalid("missing-bank.toml")).unwrap();
    assert_eq!(loaded.config.parts[1].bank, invalid("no-such-bank.bank"));
}

#[test]
fn a_world_writable_file_is_warned_about() {
    use std::os::unix::fs::PermissionsExt;
    let dir = std::env::temp_dir().join(format!("dcspose-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("ww.toml");
    std::fs::write(&path, "[logging]\nlevel = \"debug\"\n").unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o666)).unwrap();
    let loaded = load_file(&path).unwrap();
    assert!(
        loaded.warnings.iter().any(|w| w.contains("world-writable")),
        "{:?}",
        loaded.warnings
    );
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
    assert!(load_file(&path).unwrap().warnings.is_empty());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn ort_dylib_path_overrides_the_configured_library() {
    let mut c = Config::default();
    c.model.onnxruntime = Some("/opt/ort/libonnxruntime.so".into());
    assert_eq!(
        c.model.onnxruntime_path_with(None),
        Some("/opt/ort/libonnxruntime.so".into())
    );
    assert_eq!(
        c.model.onnxruntime_path_with(Some("/env/lib.so".into())),
        Some(PathBuf::from("/env/lib.so"))
    );
    assert_eq!(
        c.model.onnxruntime_path_with(Some("".into())),
        Some(PathBuf::from("/opt/ort/libonnxruntime.so")),
        "an empty variable does not override"
    );
}

#[test]
fn a_pulse_width_on_busy_or_fault_is_refused() {
    let err = load_file(&invalid("pulse-on-level.toml"))
        .unwrap()
        .validate(NO_FILES)
        .unwrap_err();
    let keys: Vec<(&str, Option<usize>)> = err
        .issues()
        .iter()
        .filter(|i| i.key.starts_with("gpio."))
        .map(|i| (i.key.as_str(), i.line))
        .collect();
    // Only busy and fault: the ok and ng widths are fine.
    assert_eq!(
        keys,
        [
            ("gpio.outputs.busy.pulse-ms", Some(3)),
            ("gpio.outputs.fault.pulse-ms", Some(6))
        ],
        "{err}"
    );
    assert!(
        err.to_string().contains("applies to ok and ng only"),
        "{err}"
    );
}

#[test]
fn detect_mode_keys_are_checked_and_need_every_parts_mesh() {
    let (err, lines) = issue_lines("detect.toml");
    assert_has(
        &lines,
        &[
            ("parts[0].mesh", Some(7)),
            ("pipeline.accept-score", Some(14)),
            ("pipeline.max-instances", Some(15)),
            ("pipeline.top-k", Some(16)),
            ("pipeline.rank-direction", Some(18)),
            ("pipeline.rank-frame", Some(19)),
            ("pipeline.ppf-rounds", Some(20)),
        ],
    );
    let msg = err.to_string();
    assert!(
        msg.contains("part `bracket`") && msg.contains("detect"),
        "{msg}"
    );
    assert!(
        msg.contains("pipeline.rank-frame") && msg.contains("needs a [robot] section"),
        "{msg}"
    );
    // The same part is fine in segment mode (the default), and a bad rank is a parse error.
    let text = std::fs::read_to_string(invalid("detect.toml")).unwrap();
    let segment = text.replace("locate = \"detect\"", "locate = \"segment\"");
    let c = parse_str(&segment, Path::new("segment.toml")).unwrap();
    assert!(c.check(NO_FILES).iter().all(|i| i.key != "parts[0].mesh"));
    // A base rank frame is fine with a [robot] section, eye-to-hand or eye-in-hand (the
    // latter ranks through each trigger's flange), and the default frame is the camera's.
    for mode in ["eye-to-hand", "eye-in-hand"] {
        let robot = format!(
            "{text}\n[robot]\nmode = \"{mode}\"\n\
             transform = {{ position = [0, 0, 1000], orientation = [0, 0, 180] }}\n"
        );
        let c = parse_str(&robot, Path::new("robot.toml")).unwrap();
        assert_eq!(c.pipeline.rank_frame, dcspose_config::RankFrame::Base);
        let issues = c.check(NO_FILES);
        assert!(
            issues.iter().all(|i| i.key != "pipeline.rank-frame"),
            "{mode}: {issues:?}"
        );
    }
    let camera = text.replace("rank-frame = \"base\"", "");
    let c = parse_str(&camera, Path::new("camera.toml")).unwrap();
    assert_eq!(c.pipeline.rank_frame, dcspose_config::RankFrame::Camera);
    assert!(c
        .check(NO_FILES)
        .iter()
        .all(|i| i.key != "pipeline.rank-frame"));
    let e = parse_str(
        &text.replace("rank-frame = \"base\"", "rank-frame = \"flange\""),
        Path::new("bad.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("pipeline.rank-frame") && e.contains("flange"),
        "{e}"
    );
    let bad = text.replace("rank = \"highest\"", "rank = \"tallest\"");
    let e = parse_str(&bad, Path::new("bad.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("pipeline.rank") && e.contains("tallest"), "{e}");
}

/// Issue 18: `locate = "auto"`, the default, is detect mode (every result verified) when
/// every part has its mesh, else segment mode; the others are themselves.
#[test]
fn auto_locate_is_detect_only_when_every_part_has_a_mesh() {
    use dcspose_config::LocateMethod::{Auto, Detect, Segment};
    assert_eq!(dcspose_config::Config::default().pipeline.locate, Auto);
    assert_eq!(Auto.resolve([true, true]), Detect);
    assert_eq!(Auto.resolve([true, false]), Segment);
    assert_eq!(Segment.resolve([true]), Segment);
    assert_eq!(Detect.resolve([false]), Detect);
}

//! The `[robot]` section: a full section parses into its values, and bad values are
//! reported at their key paths and lines.

use dcspose_config::robot::{Convention, HandEyeMode, LengthUnit};
use dcspose_config::{parse_str, CheckOptions, ConfigError, Loaded, Origin};
use std::path::Path;

const PARTS: &str = r#"
[[parts]]
name = "bracket"
obj-id = 1
bank = "bracket.bank"
"#;

fn loaded(robot: &str) -> Loaded {
    let text = format!("{PARTS}{robot}");
    let config = parse_str(&text, Path::new("t.toml")).unwrap_or_else(|e| panic!("{e}"));
    Loaded {
        config,
        origin: Origin::File("t.toml".into()),
        source: Some(text),
        warnings: vec![],
    }
}

const NO_FILES: CheckOptions = CheckOptions { check_files: false };

#[test]
fn a_full_robot_section_parses_and_validates() {
    let l = loaded(
        r#"
[robot]
mode = "eye-in-hand"
convention = "rotation-vector"
length-unit = "m"
angle-unit = "rad"
transform = { position = [0.0, 0.05, 0.1], orientation = [0.0, 0.0, 1.5708] }

[[robot.grasps]]
part = "bracket"
name = "top"
priority = 0
position = [0.0, 0.0, 12.0]
approach = [0.0, 0.0, -1.0]

[[robot.symmetries]]
part = "bracket"
axis = [0.0, 0.0, 1.0]
fold = 2
"#,
    );
    let issues = l.config.check(NO_FILES);
    assert!(
        issues.iter().all(|i| !i.key.starts_with("robot")),
        "{issues:?}"
    );
    let r = l.config.robot.as_ref().unwrap();
    assert_eq!(r.mode, HandEyeMode::EyeInHand);
    assert_eq!(r.convention, Convention::RotationVector);
    assert_eq!(r.length_unit, LengthUnit::M);
    assert_eq!(r.grasps[0].closing, [1.0, 0.0, 0.0]);
    assert_eq!(r.symmetries[0].fold, 2);
    assert_eq!(r.max_approach_tilt_deg, 90.0);
}

#[test]
fn bad_robot_values_name_key_and_line() {
    let l = loaded(
        r#"
[robot]
convention = "quaternion"
transform = { position = [0.0, 0.0, 0.0], orientation = [0.0, 0.0, 1.0] }
max-approach-tilt-deg = 200.0

[[robot.grasps]]
part = "nut"
position = [0.0, 0.0, 0.0]
approach = [0.0, 0.0, 1.0]
closing = [0.0, 0.0, -3.0]

[[robot.symmetries]]
part = "bracket"
axis = [0.0, 0.0, 0.0]
fold = 1
"#,
    );
    let Err(ConfigError::Invalid { issues, .. }) = l.validate(NO_FILES) else {
        panic!("expected invalid");
    };
    let robot: Vec<(&str, Option<usize>, &str)> = issues
        .iter()
        .filter(|i| i.key.starts_with("robot"))
        .map(|i| (i.key.as_str(), i.line, i.message.as_str()))
        .collect();
    let has = |key: &str, msg: &str| {
        robot
            .iter()
            .any(|(k, l, m)| *k == key && l.is_some() && m.contains(msg))
    };
    assert!(
        has(
            "robot.transform.orientation",
            "convention `quaternion` takes 4"
        ),
        "{robot:?}"
    );
    assert!(
        has("robot.max-approach-tilt-deg", "out of range"),
        "{robot:?}"
    );
    assert!(
        has("robot.grasps[0].part", "`nut` is not a [[parts]] name"),
        "{robot:?}"
    );
    assert!(has("robot.grasps[0].closing", "not parallel"), "{robot:?}");
    assert!(has("robot.symmetries[0].axis", "non-zero"), "{robot:?}");
    assert!(has("robot.symmetries[0].fold", "2..=360"), "{robot:?}");
    assert_eq!(robot.len(), 6, "{robot:?}");
    // An unknown key is a parse error naming it.
    let e = parse_str("[robot]\nmodee = 1\n", Path::new("t.toml")).unwrap_err();
    assert!(e.to_string().contains("modee"), "{e}");
}

//! `dcspose calibrate hand-eye` end to end: synthetic pose pairs of a known cell written
//! as CSV and as JSON (with dcspose result objects), the `[robot]` section it writes read
//! back through the config crate, and a malformed file's error naming the line.

use dcspose_robot::convention::{orientation_of, rotation_from};
use dcspose_robot::{angle_deg, distance_mm, AngleUnit, Cell, Convention, Pose};
use glam::{DMat3, DQuat, DVec3};
use std::fmt::Write as _;
use std::process::Command;

fn rot(axis: DVec3, deg: f64) -> DMat3 {
    DMat3::from_quat(DQuat::from_axis_angle(axis.normalize(), deg.to_radians()))
}

/// Flange position (mm), flange ZYX angles (degrees), the part's camera pose.
type Row = ([f64; 3], [f64; 4], Pose);

/// Eye-to-hand: the camera 1.1 m above the base looking down, the part in the gripper;
/// 8 flange poses tilted about different axes. Returns (base_from_camera, rows) with
/// rows = (flange position mm, flange ZYX degrees, camera_from_target).
fn cell() -> (Pose, Vec<Row>) {
    let x = Pose::new(
        rot(DVec3::X, 180.0) * rot(DVec3::new(0.2, 0.1, 1.0), 20.0),
        DVec3::new(350.0, -120.0, 1100.0),
    );
    let flange_from_target = Pose::new(rot(DVec3::Y, 10.0), DVec3::new(0.0, 5.0, 110.0));
    let axes = [
        DVec3::X,
        DVec3::Y,
        DVec3::new(1.0, 1.0, 0.0),
        DVec3::new(1.0, -1.0, 0.5),
    ];
    let rows = (0..8)
        .map(|k| {
            let tilt =
                rot(axes[k % 4], if k < 4 { 25.0 } else { -20.0 }) * rot(DVec3::Z, 15.0 * k as f64);
            let f = Pose::new(
                rot(DVec3::X, 180.0) * tilt,
                DVec3::new(500.0 + 20.0 * k as f64, -30.0 * k as f64, 400.0),
            );
            let c = x.inverse().compose(&f).compose(&flange_from_target);
            let o = orientation_of(&f.r, Convention::Zyx, AngleUnit::Deg);
            (f.t.to_array(), o, c)
        })
        .collect();
    (x, rows)
}

fn join(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:.9}"))
        .collect::<Vec<_>>()
        .join(",")
}

fn run(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_dcspose"))
        .args(["calibrate", "hand-eye"])
        .args(args)
        .output()
        .unwrap()
}

fn transform_of(section: &str) -> Pose {
    let c = dcspose_config::parse_str(section, std::path::Path::new("robot.toml"))
        .unwrap_or_else(|e| panic!("{e}\n{section}"));
    let r = c.robot.expect("a [robot] section");
    assert!(r.check(&[]).is_empty(), "{:?}", r.check(&[]));
    Cell::from_config(&r).unwrap().transform
}

#[test]
fn csv_and_json_pairs_give_back_the_cell() {
    let dir = tempfile::tempdir().unwrap();
    let (x, rows) = cell();
    let mut csv = String::from("x,y,z,a,b,c,r11,r12,r13,r21,r22,r23,r31,r32,r33,tx,ty,tz\n");
    let mut json = Vec::new();
    for (p, o, c) in &rows {
        let r = c.r_row_major();
        writeln!(
            csv,
            "{},{},{},{}",
            join(p),
            join(&o[..3]),
            join(&r),
            join(&c.t.to_array())
        )
        .unwrap();
        json.push(serde_json::json!({
            "flange": {"position": p, "orientation": &o[..3]},
            "camera": {"seq": 1, "status": "ok", "pose": {"R": r, "t": c.t.to_array()}},
        }));
    }
    let csv_path = dir.path().join("pairs.csv");
    std::fs::write(&csv_path, csv).unwrap();
    let json_path = dir.path().join("pairs.json");
    std::fs::write(&json_path, serde_json::to_string(&json).unwrap()).unwrap();
    for path in [&csv_path, &json_path] {
        let out_path = dir.path().join("robot.toml");
        let out = run(&[
            "--mode",
            "eye-to-hand",
            "--pairs",
            path.to_str().unwrap(),
            "-o",
            out_path.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{err}");
        assert!(err.contains("verdict: good"), "{err}");
        assert_eq!(err.matches("| 0.000 | 0.0000 |").count(), 8, "{err}");
        let got = transform_of(&std::fs::read_to_string(&out_path).unwrap());
        assert!(distance_mm(&got, &x) < 1e-3, "{}", distance_mm(&got, &x));
        assert!(angle_deg(&got, &x) < 1e-4);
    }
    // The same cell in UR numbers (metres, rotation vector in radians), on stdout.
    let mut ur = String::new();
    for (p, o, c) in &rows {
        let r = rotation_from(&o[..3], Convention::Zyx, AngleUnit::Deg).unwrap();
        let v = orientation_of(&r, Convention::RotationVector, AngleUnit::Rad);
        let m: Vec<f64> = p.iter().map(|x| x / 1000.0).collect();
        let t = c.t.to_array();
        writeln!(
            ur,
            "{},{},{},{}",
            join(&m),
            join(&v[..3]),
            join(&c.r_row_major()),
            join(&t)
        )
        .unwrap();
    }
    let ur_path = dir.path().join("ur.csv");
    std::fs::write(&ur_path, ur).unwrap();
    let out = run(&[
        "--mode",
        "eye-to-hand",
        "--pairs",
        ur_path.to_str().unwrap(),
        "--convention",
        "rotation-vector",
        "--length-unit",
        "m",
        "--angle-unit",
        "rad",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("convention = \"rotation-vector\""), "{text}");
    let got = transform_of(&text);
    assert!(
        distance_mm(&got, &x) < 1e-3 && angle_deg(&got, &x) < 1e-4,
        "{text}"
    );
    // Metres in the file: the camera is 1.1 m up.
    assert!(text.contains("1.1"), "{text}");
}

#[test]
fn malformed_files_and_arguments_name_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.csv");
    std::fs::write(&p, "# header\n1,2,3,0,0,0,1,0,0,0,1,0,0,0,1,0,0,oops\n").unwrap();
    let out = run(&["--mode", "eye-in-hand", "--pairs", p.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("bad.csv:2: `oops` is not a finite number"),
        "{err}"
    );
    std::fs::write(&p, "1,2,3,0,0,0,1,0,0,0,1,0,0,0,1,0,0\n").unwrap();
    let out = run(&["--mode", "eye-in-hand", "--pairs", p.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.csv:1: 17 fields; want 18"), "{err}");
    let out = run(&["--mode", "eye-on-hand", "--pairs", p.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--mode `eye-on-hand`: expected one of eye-to-hand, eye-in-hand"),
        "{err}"
    );
}

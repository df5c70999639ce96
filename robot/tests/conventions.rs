//! Conventions against the vendors' definitions: known values, round trips for every
//! convention and unit, the gimbal-lock branch, and the cell's frame arithmetic.

use dcspose_robot::convention::{orientation_of, rotation_from, rx, ry, rz, to_zyx, to_zyz};
use dcspose_robot::{
    angle_deg, distance_mm, AngleUnit, Cell, Convention, HandEyeMode, LengthUnit, Pose,
    RobotConfig, RobotError, RobotPoseConfig,
};
use glam::{DMat3, DQuat, DVec3};
use rand::{Rng, SeedableRng};

const ALL: [Convention; 5] = [
    Convention::Zyx,
    Convention::XyzFixed,
    Convention::Zyz,
    Convention::RotationVector,
    Convention::Quaternion,
];

fn deg(v: f64) -> f64 {
    v.to_radians()
}

fn max_diff(a: &DMat3, b: &DMat3) -> f64 {
    (*a - *b)
        .to_cols_array()
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()))
}

/// Element (row, col).
fn at(r: &DMat3, row: usize, col: usize) -> f64 {
    r.col(col)[row]
}

#[test]
fn zyx_matches_the_kuka_formula_elementwise() {
    // KUKA A, B, C = 30, 45, 60: R = Rz(A) Ry(B) Rx(C), written out.
    let r = rotation_from(&[30.0, 45.0, 60.0], Convention::Zyx, AngleUnit::Deg).unwrap();
    let (sa, ca) = deg(30.0).sin_cos();
    let (sb, cb) = deg(45.0).sin_cos();
    let (sc, cc) = deg(60.0).sin_cos();
    let want = [
        [ca * cb, ca * sb * sc - sa * cc, ca * sb * cc + sa * sc],
        [sa * cb, sa * sb * sc + ca * cc, sa * sb * cc - ca * sc],
        [-sb, cb * sc, cb * cc],
    ];
    for (i, row) in want.iter().enumerate() {
        for (j, w) in row.iter().enumerate() {
            assert!((at(&r, i, j) - w).abs() < 1e-12, "r{i}{j}");
        }
    }
    // The same matrix in FANUC W, P, R is (C, B, A).
    let wpr = orientation_of(&r, Convention::XyzFixed, AngleUnit::Deg);
    for (got, want) in wpr.iter().zip([60.0, 45.0, 30.0]) {
        assert!((got - want).abs() < 1e-9, "{wpr:?}");
    }
}

#[test]
fn tool_down_in_every_vendors_numbers() {
    // Tool z along the base's -z, x along +x: a half turn about x.
    let down = rx(std::f64::consts::PI);
    let cases: [(Convention, AngleUnit, &[f64]); 5] = [
        // KUKA A, B, C = 0, 0, 180.
        (Convention::Zyx, AngleUnit::Deg, &[0.0, 0.0, 180.0]),
        // FANUC W, P, R = 180, 0, 0.
        (Convention::XyzFixed, AngleUnit::Deg, &[180.0, 0.0, 0.0]),
        // ZYZ: Rz(0) Ry(180) Rz(180) is the same half turn about x.
        (Convention::Zyz, AngleUnit::Deg, &[0.0, 180.0, 180.0]),
        // UR: rx, ry, rz = pi, 0, 0 rad.
        (
            Convention::RotationVector,
            AngleUnit::Rad,
            &[std::f64::consts::PI, 0.0, 0.0],
        ),
        // ABB orient [q1, q2, q3, q4] = [0, 1, 0, 0].
        (
            Convention::Quaternion,
            AngleUnit::Deg,
            &[0.0, 1.0, 0.0, 0.0],
        ),
    ];
    for (c, u, v) in cases {
        let r = rotation_from(v, c, u).unwrap();
        assert!(max_diff(&r, &down) < 1e-12, "{c:?}: {r}");
    }
    // KUKA A = 90 turns the tool's x onto the base's y.
    let r = rotation_from(&[90.0, 0.0, 0.0], Convention::Zyx, AngleUnit::Deg).unwrap();
    assert!((r * DVec3::X - DVec3::Y).length() < 1e-12);
    // UR rotation vector (0, 0, pi/2) is the same rotation.
    let u = rotation_from(
        &[0.0, 0.0, std::f64::consts::FRAC_PI_2],
        Convention::RotationVector,
        AngleUnit::Rad,
    )
    .unwrap();
    assert!(max_diff(&r, &u) < 1e-12);
    // ZYZ (90, 90, 0) sends z to y.
    let z = rotation_from(&[90.0, 90.0, 0.0], Convention::Zyz, AngleUnit::Deg).unwrap();
    assert!((z * DVec3::Z - DVec3::Y).length() < 1e-12);
}

fn random_rotation(rng: &mut impl Rng) -> DMat3 {
    let q = DQuat::from_xyzw(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    );
    DMat3::from_quat(q.normalize())
}

#[test]
fn every_convention_round_trips_and_stays_in_its_ranges() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for _ in 0..500 {
        let r = random_rotation(&mut rng);
        for c in ALL {
            for u in [AngleUnit::Deg, AngleUnit::Rad] {
                let v = orientation_of(&r, c, u);
                let back = rotation_from(&v[..c.len()], c, u).unwrap();
                assert!(max_diff(&r, &back) < 1e-9, "{c:?} {u:?} {v:?}");
                let k = if u == AngleUnit::Deg {
                    1.0
                } else {
                    180.0 / std::f64::consts::PI
                };
                let half = 180.0 + 1e-9;
                match c {
                    Convention::Zyx => assert!(v[1].abs() * k <= 90.0 + 1e-9),
                    Convention::XyzFixed => assert!(v[1].abs() * k <= 90.0 + 1e-9),
                    Convention::Zyz => assert!((0.0..=half).contains(&(v[1] * k))),
                    Convention::RotationVector => {
                        assert!(DVec3::new(v[0], v[1], v[2]).length() * k <= half)
                    }
                    Convention::Quaternion => assert!(v[0] >= 0.0),
                }
                assert!(v
                    .iter()
                    .all(|x| x.abs() * k <= half || c == Convention::Quaternion));
            }
        }
    }
}

#[test]
fn gimbal_lock_takes_the_defined_branch() {
    // B = +90: only A - C is defined; the branch returns (A - C, 90, 0).
    let r = rz(deg(30.0)) * ry(deg(90.0)) * rx(deg(20.0));
    let [a, b, c] = to_zyx(&r);
    assert!((a.to_degrees() - 10.0).abs() < 1e-6, "{}", a.to_degrees());
    assert!((b.to_degrees() - 90.0).abs() < 1e-6);
    assert_eq!(c, 0.0);
    // B = -90: A + C.
    let r2 = rz(deg(30.0)) * ry(deg(-90.0)) * rx(deg(20.0));
    let [a, b, c] = to_zyx(&r2);
    assert!((a.to_degrees() - 50.0).abs() < 1e-6, "{}", a.to_degrees());
    assert!((b.to_degrees() + 90.0).abs() < 1e-6);
    assert_eq!(c, 0.0);
    // FANUC: W (the last angle of the matrix product's first) is the one set to 0.
    let wpr = orientation_of(&r, Convention::XyzFixed, AngleUnit::Deg);
    assert_eq!(wpr[0], 0.0);
    // ZYZ at b = 0 (a + c) and b = 180 (a - c).
    let z0 = rz(deg(40.0)) * rz(deg(25.0));
    let [a, b, c] = to_zyz(&z0);
    assert!((a.to_degrees() - 65.0).abs() < 1e-6 && b.abs() < 1e-9 && c == 0.0);
    let z1 = rz(deg(40.0)) * ry(deg(180.0)) * rz(deg(25.0));
    let [a, b, c] = to_zyz(&z1);
    assert!((a.to_degrees() - 15.0).abs() < 1e-6, "{}", a.to_degrees());
    assert!((b.to_degrees() - 180.0).abs() < 1e-6 && c == 0.0);
    // Every branch still gives back the same matrix.
    for m in [r, r2, z0, z1] {
        for conv in ALL {
            let v = orientation_of(&m, conv, AngleUnit::Deg);
            let back = rotation_from(&v[..conv.len()], conv, AngleUnit::Deg).unwrap();
            assert!(max_diff(&m, &back) < 1e-9, "{conv:?}");
        }
    }
}

#[test]
fn bad_orientations_are_errors() {
    assert_eq!(
        rotation_from(&[1.0, 2.0], Convention::Zyx, AngleUnit::Deg),
        Err(RobotError::OrientationLength {
            convention: Convention::Zyx,
            got: 2,
            want: 3
        })
    );
    assert!(matches!(
        rotation_from(
            &[0.5, 0.5, 0.0, 0.0],
            Convention::Quaternion,
            AngleUnit::Deg
        ),
        Err(RobotError::QuaternionNorm(_))
    ));
    assert_eq!(
        rotation_from(&[f64::NAN, 0.0, 0.0], Convention::Zyz, AngleUnit::Deg),
        Err(RobotError::NotFinite("orientation"))
    );
}

fn ur_cell(mode: HandEyeMode) -> Cell {
    Cell::from_config(&RobotConfig {
        mode,
        convention: Convention::RotationVector,
        length_unit: LengthUnit::M,
        angle_unit: AngleUnit::Rad,
        // Camera 1 m above the base origin looking down.
        transform: RobotPoseConfig {
            position: [0.1, 0.2, 1.0],
            orientation: vec![std::f64::consts::PI, 0.0, 0.0],
        },
        ..RobotConfig::default()
    })
    .unwrap()
}

#[test]
fn eye_to_hand_maps_camera_poses_into_the_base_in_robot_units() {
    let cell = ur_cell(HandEyeMode::EyeToHand);
    let b = cell.base_from_camera(None).unwrap();
    // A part 600 mm in front of the camera, 50 mm to its right (camera x).
    let cam_obj = Pose::new(DMat3::IDENTITY, DVec3::new(50.0, 0.0, 600.0));
    let base_obj = b.compose(&cam_obj);
    assert!((base_obj.t - DVec3::new(150.0, 200.0, 400.0)).length() < 1e-9);
    let p = cell.to_robot(&base_obj);
    for (g, w) in p.position.iter().zip([0.15, 0.2, 0.4]) {
        assert!((g - w).abs() < 1e-12, "{p:?}");
    }
    let back = cell.from_robot(p.position, &p.orientation[..3]).unwrap();
    assert!(distance_mm(&back, &base_obj) < 1e-9 && angle_deg(&back, &base_obj) < 1e-9);
}

#[test]
fn eye_in_hand_needs_and_uses_the_flange_pose() {
    let cell = ur_cell(HandEyeMode::EyeInHand);
    assert_eq!(cell.base_from_camera(None), Err(RobotError::NoFlangePose));
    let flange = Pose::new(rz(deg(90.0)), DVec3::new(500.0, 0.0, 300.0));
    let b = cell.base_from_camera(Some(&flange)).unwrap();
    let want = flange.compose(&cell.transform);
    assert!(distance_mm(&b, &want) < 1e-12 && angle_deg(&b, &want) < 1e-12);
    // The camera origin: flange + Rz(90) (100, 200, 1000) mm.
    assert!((b.t - DVec3::new(300.0, 100.0, 1300.0)).length() < 1e-9);
}

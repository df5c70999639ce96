//! Grasp choice: priorities, the tilt limit, and symmetric parts whose tool pose stays
//! near the reference orientation however the part lies.

use dcspose_config::robot::{GraspConfig, SymmetryConfig};
use dcspose_robot::convention::rz;
use dcspose_robot::grasp::{best_per_grasp, choose, Grasp, Symmetries, TOOL_DOWN};
use dcspose_robot::{distance_mm, Pose, RobotError};
use glam::{DMat3, DVec3};

fn grasp(name: &str, priority: u32, position: [f64; 3], approach: [f64; 3]) -> Grasp {
    Grasp::from_config(&GraspConfig {
        part: "p".into(),
        name: name.into(),
        priority,
        position,
        approach,
        closing: if approach[0] == 0.0 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        },
    })
    .unwrap()
}

fn sym(axis: [f64; 3], fold: u32) -> SymmetryConfig {
    SymmetryConfig {
        part: "p".into(),
        axis,
        point: [0.0; 3],
        fold,
    }
}

/// The tool's rotation about the base z relative to the reference, degrees in (-180, 180].
fn tool_yaw(tool: &Pose) -> f64 {
    let x = tool.r.x_axis;
    x.y.atan2(x.x).to_degrees()
}

#[test]
fn symmetric_parts_never_turn_the_wrist_past_half_the_symmetry() {
    // A top grasp: approach down the model's -z, 10 mm above the origin.
    let g = vec![grasp("top", 0, [0.0, 0.0, 10.0], [0.0, 0.0, -1.0])];
    for (fold, limit) in [(2u32, 90.0), (4, 45.0), (6, 30.0)] {
        let s = Symmetries::from_config("p", &[sym([0.0, 0.0, 1.0], fold)]).unwrap();
        assert_eq!(s.0.len(), fold as usize);
        for k in 0..72 {
            let yaw = k as f64 * 5.0;
            let obj = Pose::new(rz(yaw.to_radians()), DVec3::new(300.0, 0.0, 0.0));
            let c = choose(&g, &s, &obj, TOOL_DOWN, 90.0).unwrap();
            let t = tool_yaw(&c.base_from_tool);
            assert!(t.abs() <= limit + 1e-6, "fold {fold} yaw {yaw}: tool {t}");
            assert!((c.angle_to_reference_deg - t.abs()).abs() < 1e-6);
            // The tool is where the grasp is on the equivalent pose.
            let want = c.base_from_object.compose(&g[0].model_from_tool);
            assert!(distance_mm(&want, &c.base_from_tool) < 1e-9);
            assert!((c.base_from_tool.t - DVec3::new(300.0, 0.0, 10.0)).length() < 1e-9);
        }
        // Without the symmetry the wrist follows the part all the way round.
        let none = Symmetries::default();
        let obj = Pose::new(rz(170f64.to_radians()), DVec3::ZERO);
        let c = choose(&g, &none, &obj, TOOL_DOWN, 90.0).unwrap();
        assert!((tool_yaw(&c.base_from_tool) - 170.0).abs() < 1e-6);
    }
}

#[test]
fn continuous_and_dihedral_symmetries() {
    let g = vec![grasp("top", 0, [0.0, 0.0, 10.0], [0.0, 0.0, -1.0])];
    let round = Symmetries::from_config("p", &[sym([0.0, 0.0, 1.0], 0)]).unwrap();
    assert_eq!(round.0.len(), 360);
    let obj = Pose::new(rz(123.4f64.to_radians()), DVec3::ZERO);
    let c = choose(&g, &round, &obj, TOOL_DOWN, 90.0).unwrap();
    assert!(
        c.angle_to_reference_deg <= 0.5 + 1e-9,
        "{}",
        c.angle_to_reference_deg
    );
    // A box (2-fold about z and x): 4 elements; lying upside down, the top grasp of an
    // equivalent pose still approaches from above.
    let boxy =
        Symmetries::from_config("p", &[sym([0.0, 0.0, 1.0], 2), sym([1.0, 0.0, 0.0], 2)]).unwrap();
    assert_eq!(boxy.0.len(), 4);
    let flipped = Pose::new(DMat3::from_rotation_x(std::f64::consts::PI), DVec3::ZERO);
    let c = choose(&g, &boxy, &flipped, TOOL_DOWN, 10.0).unwrap();
    assert!(c.angle_to_reference_deg < 1e-6);
    assert!(choose(&g, &Symmetries::default(), &flipped, TOOL_DOWN, 10.0).is_none());
}

#[test]
fn priorities_and_the_tilt_limit() {
    // Priority 0 approaches along +x (sideways); priority 1 from the top.
    let g = vec![
        grasp("top", 1, [0.0, 0.0, 10.0], [0.0, 0.0, -1.0]),
        grasp("side", 0, [-20.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
    ];
    let s = Symmetries::default();
    let obj = Pose::IDENTITY;
    // Sideways is 90 degrees from the tool-down reference: allowed at 90, not at 45.
    let c = choose(&g, &s, &obj, TOOL_DOWN, 90.0).unwrap();
    assert_eq!(c.grasp, 1);
    let c = choose(&g, &s, &obj, TOOL_DOWN, 45.0).unwrap();
    assert_eq!(c.grasp, 0);
    // Part upside down: the top grasp approaches upwards, the side one still sideways.
    let up = Pose::new(DMat3::from_rotation_x(std::f64::consts::PI), DVec3::ZERO);
    assert!(choose(&g, &s, &up, TOOL_DOWN, 45.0).is_none());
    assert_eq!(choose(&g, &s, &up, TOOL_DOWN, 90.0).unwrap().grasp, 1);
}

#[test]
fn every_grasp_gets_its_own_best_symmetry() {
    // Two top grasps, offset along x, on a 2-fold part turned 170 degrees: each is taken
    // on the flipped equivalent pose (symmetry 1), 10 degrees from the reference.
    let g = vec![
        grasp("a", 1, [15.0, 0.0, 10.0], [0.0, 0.0, -1.0]),
        grasp("b", 0, [-15.0, 0.0, 10.0], [0.0, 0.0, -1.0]),
        grasp("side", 0, [-20.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
    ];
    let s = Symmetries::from_config("p", &[sym([0.0, 0.0, 1.0], 2)]).unwrap();
    let obj = Pose::new(rz(170f64.to_radians()), DVec3::ZERO);
    let all: Vec<_> = best_per_grasp(&g, &s, &obj, TOOL_DOWN, 45.0).collect();
    // The side grasp is 90 degrees off the reference's approach: skipped at 45.
    assert_eq!(all.iter().map(|c| c.grasp).collect::<Vec<_>>(), [0, 1]);
    for c in &all {
        assert_eq!(c.symmetry, 1, "{c:?}");
        assert!((c.angle_to_reference_deg - 10.0).abs() < 1e-6, "{c:?}");
    }
    // `choose` is the best of them by priority: grasp b.
    assert_eq!(choose(&g, &s, &obj, TOOL_DOWN, 45.0).unwrap().grasp, 1);
    // On the flipped pose (turned -10 degrees) grasp a lies at +x, turned with it.
    let want = rz((-10f64).to_radians()) * DVec3::new(15.0, 0.0, 10.0);
    let a_tool = all[0].base_from_tool.t;
    assert!((a_tool - want).length() < 1e-9, "{a_tool} vs {want}");
}

#[test]
fn bad_grasps_and_symmetries_are_errors() {
    let bad = GraspConfig {
        part: "p".into(),
        name: "g".into(),
        priority: 0,
        position: [0.0; 3],
        approach: [0.0, 0.0, 1.0],
        closing: [0.0, 0.0, 2.0],
    };
    assert_eq!(
        Grasp::from_config(&bad),
        Err(RobotError::BadGrasp("g".into()))
    );
    assert_eq!(
        Symmetries::from_config("p", &[sym([0.0; 3], 2)]),
        Err(RobotError::BadSymmetry("p".into()))
    );
    assert!(matches!(
        Symmetries::from_config("p", &[sym([0.0, 0.0, 1.0], 0), sym([1.0, 0.0, 0.0], 0)]),
        Err(RobotError::TooManySymmetries { .. })
    ));
}

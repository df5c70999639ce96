//! Unit tests of the hypothesis pool: plate-like parts, the joint selection's claims, the
//! blobs' votes, the support check, the pose helpers and when the whole area waits.
use super::*;
use dcspose_vision::ppf::{principal_extents, Oriented};
use glam::{DMat3, DVec3};

#[test]
fn a_plate_is_judged_by_a_step_of_half_its_thickness() {
    // Part 7 of the test set, 4.2 mm thick: 2.1 mm.
    assert!((plate_edge_jump(Some(4.2), 0.5, 10.0) - 2.1).abs() < 1e-6);
    // A sheet: the least step, never the sensor's noise.
    assert_eq!(
        plate_edge_jump(Some(0.9), 0.5, 10.0),
        PLATE_MIN_EDGE_JUMP_MM
    );
    // A thick plate, a part that is no plate, the option off: the common step.
    assert_eq!(plate_edge_jump(Some(30.0), 0.5, 10.0), 10.0);
    assert_eq!(plate_edge_jump(None, 0.5, 10.0), 10.0);
    assert_eq!(plate_edge_jump(Some(4.2), 0.0, 10.0), 10.0);
    // Never above the common step, even where it is set below the least.
    assert_eq!(plate_edge_jump(Some(4.2), 0.5, 1.5), 1.5);
}

#[test]
fn plates_are_thin_and_wide_rods_and_blocks_are_not() {
    let grid = |sx: f64, sy: f64, sz: f64| {
        let mut pts = Vec::new();
        for i in 0..=10 {
            for j in 0..=10 {
                for k in 0..=2 {
                    let f = |n: i32, s: f64| s * (n as f64 / 10.0 - 0.5);
                    pts.push(DVec3::new(f(i, sx), f(j, sy), sz * (k as f64 / 2.0 - 0.5)));
                }
            }
        }
        pts
    };
    let d = |sx: f64, sy: f64, sz: f64| (sx * sx + sy * sy + sz * sz).sqrt();
    let plate = |sx, sy, sz| plate_like(principal_extents(&grid(sx, sy, sz)), d(sx, sy, sz));
    assert!(plate(100.0, 70.0, 7.0));
    // A rod is thin twice over, a block nowhere.
    assert!(!plate(100.0, 8.0, 8.0));
    assert!(!plate(100.0, 90.0, 21.0));
}

#[test]
fn a_candidate_explaining_what_a_better_one_took_is_dropped() {
    let mut scratch = Vec::new();
    // 0 and 1 explain the same pixels (one instance twice); 2 overlaps 0 by 20 %.
    let claims = vec![
        (0..100).collect::<Vec<u32>>(),
        (0..100).collect(),
        (80..180).collect(),
        vec![],
    ];
    let kept = select(
        &[0.9, 0.8, 0.7, 0.99],
        &claims,
        200,
        0.3,
        0.05,
        &mut scratch,
    );
    assert_eq!(kept.len(), 2, "{kept:?}");
    assert_eq!(kept[0], (0, 0.9));
    assert_eq!(kept[1].0, 2);
    assert!((kept[1].1 - 0.7 * 0.8).abs() < 1e-6, "{kept:?}");
    // The same with 1 scored above 0: 1 wins, 0 goes.
    let kept = select(&[0.8, 0.9, 0.7, 0.0], &claims, 200, 0.3, 0.05, &mut scratch);
    assert_eq!(kept.iter().map(|k| k.0).collect::<Vec<_>>(), vec![1, 2]);
    // A reduced score under the minimum is dropped too.
    let kept = select(&[0.9, 0.0, 0.1, 0.0], &claims, 200, 0.3, 0.09, &mut scratch);
    assert_eq!(kept.iter().map(|k| k.0).collect::<Vec<_>>(), vec![0]);
}

#[test]
fn the_blobs_vote_with_their_own_counts_and_nothing_else_changes() {
    let mut o = DetectOptions::default();
    o.pool.proposal_hypotheses = 5;
    o.pool.proposal_refine = 3;
    o.top_k = 7;
    let b = o.for_blobs();
    assert_eq!((b.pool.ppf.max_hypotheses, b.pool.refine_per_part), (5, 3));
    let back = DetectOptions {
        pool: PoolOptions {
            ppf: PpfParams {
                max_hypotheses: o.pool.ppf.max_hypotheses,
                ..b.pool.ppf
            },
            refine_per_part: o.pool.refine_per_part,
            ..b.pool
        },
        ..b
    };
    assert_eq!(back, o);
}

#[test]
fn a_part_sunk_into_the_table_is_flagged_and_one_resting_on_it_is_not() {
    use dcspose_vision::mesh::primitives::cuboid;
    use dcspose_vision::render::{render, Light, RenderObject};
    // A table facing the camera at 800 mm and no foreground (an empty table).
    let k = Intrinsics::primesense_vga();
    let table = cuboid(glam::Vec3::new(2000.0, 2000.0, 10.0));
    let out = render(
        &[RenderObject {
            mesh: &table,
            pose: Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 805.0)),
            albedo: 1.0,
        }],
        &k,
        &Light::default(),
    );
    let fg = MaskImage::new(k.width, k.height);
    // A 40 mm cube's corners and face centres (model frame).
    let mut surface = Vec::new();
    for x in [-20.0, 0.0, 20.0] {
        for y in [-20.0, 0.0, 20.0] {
            for z in [-20.0, 0.0, 20.0] {
                surface.push(DVec3::new(x, y, z));
            }
        }
    }
    let at = |z: f64| Pose::new(DMat3::IDENTITY, DVec3::new(30.0, -10.0, z));
    let po = PoolOptions::default();
    // Resting on the table (its far face on the table's surface at 800 mm)...
    assert!(!sunk(&surface, &at(780.0), &out.depth, &fg, &k, &po));
    // ...half inside it...
    assert!(sunk(&surface, &at(800.0), &out.depth, &fg, &k, &po));
    // ...but never with the check off, and within a tolerance that holds it.
    let off = PoolOptions {
        max_behind: 1.0,
        ..po
    };
    assert!(!sunk(&surface, &at(800.0), &out.depth, &fg, &k, &off));
    let loose = PoolOptions {
        behind_tol_mm: 25.0,
        ..po
    };
    assert!(!sunk(&surface, &at(800.0), &out.depth, &fg, &k, &loose));
}

#[test]
fn the_union_holds_both_boxes() {
    let a = BBox {
        x: 10,
        y: 20,
        w: 5,
        h: 5,
    };
    let b = BBox {
        x: 12,
        y: 5,
        w: 30,
        h: 10,
    };
    let u = union(&a, &b);
    assert_eq!((u.x, u.y, u.w, u.h), (10, 5, 32, 20));
    assert_eq!(union(&a, &a), a);
}

#[test]
fn one_pose_is_within_the_clusterings_distance_and_angle() {
    let a = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 600.0));
    let turned = |deg: f64, dx: f64| {
        Pose::new(
            DMat3::from_rotation_z(deg.to_radians()),
            DVec3::new(dx, 0.0, 600.0),
        )
    };
    assert!(same_pose(&a, &turned(29.0, 9.0), 10.0, 30.0));
    assert!(!same_pose(&a, &turned(31.0, 0.0), 10.0, 30.0));
    assert!(!same_pose(&a, &turned(0.0, 11.0), 10.0, 30.0));
}

#[test]
fn a_blob_votes_for_the_parts_its_templates_matched_best() {
    let mut out = vec![99];
    let best = [Some(0.2), None, Some(0.7), Some(0.5), Some(0.7)];
    best_matched(&[1, 2, 3, 4, 5], best.into_iter(), 3, &mut out);
    assert_eq!(out, [3, 5, 4]);
    best_matched(&[1, 2], [None, Some(-0.1)].into_iter(), 5, &mut out);
    assert_eq!(out, [2, 1]);
}

#[test]
fn the_projected_box_covers_the_points_and_is_clamped() {
    let k = Intrinsics::primesense_vga();
    let pts: Vec<Oriented> = [(-50.0, -20.0, 0.0), (50.0, 20.0, 0.0)]
        .iter()
        .map(|&(x, y, z)| Oriented {
            p: DVec3::new(x, y, z),
            n: DVec3::Z,
        })
        .collect();
    let pose = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 570.0));
    let b = projected_box(&pts, &pose, &k).unwrap();
    assert_eq!((b.x, b.y, b.w, b.h), (270, 220, 100, 40));
    let off = Pose::new(DMat3::IDENTITY, DVec3::new(-300.0, 0.0, 570.0));
    let b = projected_box(&pts, &off, &k).unwrap();
    assert_eq!((b.x, b.w), (0, 70));
    let behind = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, -570.0));
    assert!(projected_box(&pts, &behind, &k).is_none());
}

#[test]
fn explaining_away_clears_each_claimed_cell_and_its_rim_only() {
    // A 20 x 10 foreground, all set; one claim at (8, 4) on the step-2 grid.
    let fg = MaskImage {
        width: 20,
        height: 10,
        data: vec![1; 200],
    };
    let mut explained = vec![0u8; 200];
    explained[4 * 20 + 8] = 1;
    let mut rest = MaskImage::new(1, 1);
    explain_away(&fg, &explained, 2, 1, &mut rest);
    assert_eq!((rest.width, rest.height), (20, 10));
    // The cell (8..10, 4..6) grown by one pixel: 7..11 x 3..7 is cleared, 16 pixels.
    let cleared: Vec<(usize, usize)> = (0..200)
        .filter(|&i| rest.data[i] == 0)
        .map(|i| (i % 20, i / 20))
        .collect();
    assert_eq!(cleared.len(), 16);
    assert!(cleared
        .iter()
        .all(|&(x, y)| (7..11).contains(&x) && (3..7).contains(&y)));
    // A claim at the image's corner is clipped, not wrapped to the next row.
    let mut corner = vec![0u8; 200];
    corner[19] = 1;
    explain_away(&fg, &corner, 2, 1, &mut rest);
    assert_eq!(rest.data.iter().filter(|&&f| f == 0).count(), 6);
    assert_eq!(rest.data[20], 1);
}

#[test]
fn the_pieces_left_are_the_four_connected_components_of_their_least_area() {
    // Two 3 x 3 squares and a lone pixel, touching the squares only diagonally.
    let mut m = MaskImage::new(10, 6);
    for (x0, y0) in [(0, 0), (5, 2)] {
        for y in y0..y0 + 3 {
            for x in x0..x0 + 3 {
                m.data[y * 10 + x] = 1;
            }
        }
    }
    m.data[3 * 10 + 3] = 1;
    let pieces = components(&m, 2);
    assert_eq!(pieces.len(), 2, "the lone pixel is below the least area");
    assert_eq!(
        pieces[0].0,
        BBox {
            x: 0,
            y: 0,
            w: 3,
            h: 3
        }
    );
    assert_eq!(
        pieces[1].0,
        BBox {
            x: 5,
            y: 2,
            w: 3,
            h: 3
        }
    );
    assert!(pieces.iter().all(|(_, px)| px.len() == 9));
    assert_eq!(components(&m, 1).len(), 3);
}

#[test]
fn only_the_pieces_bordering_what_was_explained_are_voted_on_again() {
    // The foreground: a 6 x 3 bar (an instance explained away on its left half, its right
    // half left) and a separate 3 x 3 square no instance touched.
    let mut fg = MaskImage::new(12, 4);
    for y in 0..3 {
        for x in 0..6 {
            fg.data[y * 12 + x] = 1;
        }
        for x in 9..12 {
            fg.data[y * 12 + x] = 1;
        }
    }
    let mut rest = fg.clone();
    for y in 0..3 {
        for x in 0..3 {
            rest.data[y * 12 + x] = 0;
        }
    }
    let pieces = touched_pieces(&fg, &mut rest, 2);
    assert_eq!(pieces.len(), 1);
    assert_eq!(
        pieces[0].0,
        BBox {
            x: 3,
            y: 0,
            w: 3,
            h: 3
        }
    );
    // The untouched square is no longer in the rest; the bar's right half is.
    assert!((0..3).all(|y| (9..12).all(|x| rest.data[y * 12 + x] == 0)));
    assert_eq!(rest.data.iter().filter(|&&f| f != 0).count(), 9);
}

/// `mesh` at `pose` rendered by `k` on a table whose top lies 800 mm from the camera,
/// square to its axis.
pub(super) fn on_table(
    mesh: &Mesh,
    pose: Pose,
    k: &Intrinsics,
) -> dcspose_vision::render::RenderOutput {
    use dcspose_vision::render::{render, Light, RenderObject};
    let table = dcspose_vision::mesh::primitives::cuboid(glam::Vec3::new(2000.0, 2000.0, 10.0));
    let table_pose = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 805.0));
    let objects = [(mesh, pose), (&table, table_pose)].map(|(mesh, pose)| RenderObject {
        mesh,
        pose,
        albedo: 1.0,
    });
    render(&objects, k, &Light::default())
}

#[test]
fn a_shifted_pose_judged_in_its_own_box_loses_what_a_small_box_hides() {
    use dcspose_vision::mesh::primitives::cuboid;
    use dcspose_vision::verify::{Verifier, VerifyParams};
    // A 100 x 70 x 30 mm block resting on a table at 800 mm, seen from above.
    let k = Intrinsics::primesense_vga();
    let block = cuboid(glam::Vec3::new(100.0, 70.0, 30.0));
    let truth = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 785.0));
    let out = on_table(&block, truth, &k);
    // A hypothesis 40 mm along x, its proposal's box well inside where it overlaps the
    // block (a template hypothesis from a small proposal).
    let shifted = Pose::new(DMat3::IDENTITY, DVec3::new(40.0, 0.0, 785.0));
    let small = BBox {
        x: 330,
        y: 230,
        w: 20,
        h: 20,
    };
    let mut corners = Vec::new();
    for x in [-50.0, 50.0] {
        for y in [-35.0, 35.0] {
            for z in [-15.0, 15.0] {
                corners.push(Oriented {
                    p: DVec3::new(x, y, z),
                    n: DVec3::Z,
                });
            }
        }
    }
    // Off: the window is the box it came with; on: it holds the part at its pose too.
    assert_eq!(judging_window(&small, None, &shifted, &k), small);
    let own = judging_window(&small, Some(&corners), &shifted, &k);
    let part = projected_box(&corners, &shifted, &k).unwrap();
    assert_eq!(own, union(&part, &small));
    assert!(own.w > 3 * small.w && own.h > 2 * small.h, "{own:?}");
    let mut v = Verifier::new(VerifyParams::default());
    let hidden = v.verify(&block, &shifted, &out.depth, &k, &small, None);
    let judged = v.verify(&block, &shifted, &out.depth, &k, &own, None);
    let right = v.verify(&block, &truth, &out.depth, &k, &own, None);
    // In the small box the shifted block agrees everywhere; in its own box the part
    // that overhangs the block floats 30 mm in front of the table.
    assert!(hidden.score > 0.85, "{hidden:?}");
    assert!(
        judged.in_front > 0 && judged.score < hidden.score - 0.25,
        "{judged:?}"
    );
    assert!(right.score > 0.9, "{right:?}");
}

#[test]
fn the_whole_area_waits_only_where_a_second_round_and_the_joint_selection_run() {
    let on = PoolOptions {
        defer_whole_area: true,
        ..PoolOptions::default()
    };
    assert!(on.rounds >= 2 && on.defers_whole_area());
    assert!(
        !PoolOptions::default().defers_whole_area(),
        "off by default"
    );
    let one_round = PoolOptions { rounds: 1, ..on };
    let no_joint = PoolOptions { joint: false, ..on };
    let no_whole = PoolOptions {
        sources: Sources {
            ppf: false,
            ..on.sources
        },
        ..on
    };
    let off = PoolOptions {
        defer_whole_area: false,
        ..on
    };
    for o in [one_round, no_joint, no_whole, off] {
        assert!(!o.defers_whole_area(), "{o:?}");
    }
}

#[test]
fn a_turned_pose_replaces_its_instance_only_when_it_scores_clearly_more() {
    // 0 and 1 are instances; 2, 3 turn 0, and 4 turns 1.
    let turned = [(2, 0), (3, 0), (4, 1)];
    let mut s = [0.80, 0.60, 0.82, 0.90, 0.62];
    one_of_each_turn(&mut s, &turned, 0.03);
    // 3 beats 0 by 0.10 and stays alone; 4 beats 1 by only 0.02: 1 stays.
    assert_eq!(s, [0.0, 0.60, 0.0, 0.90, 0.0]);
    // Without a margin the better-scoring turn wins.
    let mut s = [0.80, 0.60, 0.82, 0.70, 0.62];
    one_of_each_turn(&mut s, &turned, 0.0);
    assert_eq!(s, [0.0, 0.0, 0.82, 0.0, 0.62]);
    // Nothing turned: the scores as they were.
    let mut s = [0.5, 0.4];
    one_of_each_turn(&mut s, &[], 0.03);
    assert_eq!(s, [0.5, 0.4]);
}

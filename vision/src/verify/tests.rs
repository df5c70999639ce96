//! The verifier on rendered frames: true and wrong poses, coverage, the outline's
//! evidence (depth steps, the work area's edge, intensity edges).

use super::*;
use crate::geometry::look_at;
use crate::mesh::primitives::cuboid;
use crate::render::{render, Light};
use glam::{DMat3, DQuat, DVec3, Vec3};

fn frame() -> (Mesh, Pose, DepthImage, MaskImage, Intrinsics) {
    let k = Intrinsics::primesense_vga();
    let mesh = cuboid(Vec3::new(80.0, 50.0, 35.0));
    let r = look_at(DVec3::new(300.0, -250.0, 400.0), DVec3::ZERO, DVec3::Z);
    let pose = Pose::new(r, DVec3::new(20.0, -10.0, 650.0));
    let wall = cuboid(Vec3::new(2000.0, 2000.0, 1.0));
    let out = render(
        &[
            RenderObject {
                mesh: &mesh,
                pose,
                albedo: 1.0,
            },
            RenderObject {
                mesh: &wall,
                pose: Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 800.0)),
                albedo: 1.0,
            },
        ],
        &k,
        &Light::default(),
    );
    (mesh, pose, out.depth.clone(), out.mask_of(0), k)
}

#[test]
fn the_true_pose_scores_high_and_wrong_ones_low() {
    let (mesh, truth, depth, mask, k) = frame();
    let bbox = BBox::of_mask(&mask).unwrap();
    let mut v = Verifier::new(VerifyParams::default());
    let good = v.verify(&mesh, &truth, &depth, &k, &bbox, Some(&mask));
    assert!(good.score > 0.97, "{good:?}");
    // 30 degrees off: part of the model lies in front of the wall or misses the part.
    let turn = DMat3::from_quat(DQuat::from_axis_angle(DVec3::Y, 30f64.to_radians()));
    let turned = Pose::new(turn * truth.r, truth.t);
    let bad = v.verify(&mesh, &turned, &depth, &k, &bbox, Some(&mask));
    assert!(bad.score < 0.75, "{bad:?}");
    // 40 mm nearer: everything in front of the measurement.
    let near = Pose::new(truth.r, truth.t - DVec3::Z * 40.0);
    let n = v.verify(&mesh, &near, &depth, &k, &bbox, Some(&mask));
    assert!(n.score < 0.05 && n.in_front > n.inliers, "{n:?}");
    // Pushed behind the wall: occluded, nothing explained.
    let far = Pose::new(truth.r, truth.t + DVec3::Z * 300.0);
    let f = v.verify(&mesh, &far, &depth, &k, &bbox, Some(&mask));
    assert!(f.score < 0.05, "{f:?}");
}

#[test]
fn a_mostly_hidden_hypothesis_loses_its_score_to_coverage() {
    let (mesh, truth, mut depth, mask, k) = frame();
    let bbox = BBox::of_mask(&mask).unwrap();
    // Something 30 mm nearer covers the left 70 % of the part: the model's surface
    // there is behind the measurement (occluded, neutral in the depth score).
    let cut = bbox.x + (bbox.w * 7) / 10;
    for y in bbox.y..=bbox.y + bbox.h {
        for x in bbox.x..=cut {
            let i = y as usize * 640 + x as usize;
            depth.data[i] -= 30.0;
        }
    }
    let mut v = Verifier::new(VerifyParams {
        coverage_exp: 0.0,
        ..VerifyParams::default()
    });
    let off = v.verify(&mesh, &truth, &depth, &k, &bbox, None);
    v.params.coverage_exp = 1.0;
    let on = v.verify(&mesh, &truth, &depth, &k, &bbox, None);
    assert!(off.occluded > off.inliers && off.score > 0.8, "{off:?}");
    assert!(on.score < 0.5 * off.score, "{on:?} vs {off:?}");
}

#[test]
fn unexplained_foreground_lowers_the_score() {
    let (mesh, truth, depth, mask, k) = frame();
    let bbox = BBox::of_mask(&mask).unwrap();
    // A mask twice as wide as the part: the right half is foreground the model lacks.
    let mut wide = mask.clone();
    for y in bbox.y..=bbox.y + bbox.h {
        for x in bbox.x..=(bbox.x + 2 * bbox.w).min(639) {
            wide.data[y as usize * 640 + x as usize] = 1;
        }
    }
    let mut v = Verifier::new(VerifyParams::default());
    let exact = v.verify(&mesh, &truth, &depth, &k, &bbox, Some(&mask));
    let partial = v.verify(&mesh, &truth, &depth, &k, &bbox, Some(&wide));
    assert!(
        partial.unexplained > exact.unexplained + 100,
        "{partial:?} vs {exact:?}"
    );
    assert!(
        partial.score < exact.score - 0.2,
        "{partial:?} vs {exact:?}"
    );
}

#[test]
fn an_outline_inside_a_smooth_surface_is_unsupported() {
    let (mesh, truth, depth, _mask, k) = frame();
    let params = VerifyParams {
        edge_weight: 1.0,
        ..VerifyParams::default()
    };
    let mut v = Verifier::new(params);
    let bbox_of = |v: &mut Verifier, m: &Mesh, pose: &Pose| {
        let r = crate::render::render(
            &[RenderObject {
                mesh: m,
                pose: *pose,
                albedo: 1.0,
            }],
            &k,
            &crate::render::Light::default(),
        );
        let b = BBox::of_mask(&r.mask_of(0)).unwrap();
        v.verify(m, pose, &depth, &k, &b, None)
    };
    // The true pose: its outline is the measured depth's outline.
    let good = bbox_of(&mut v, &mesh, &truth);
    assert!(
        good.edge_supported > 4 * good.edge_unsupported && good.score > 0.8,
        "{good:?}"
    );
    // A thin plate lying flush on the wall: every pixel agrees in depth, but the
    // wall runs on past the plate's outline.
    let plate = cuboid(Vec3::new(80.0, 50.0, 2.0));
    let flush = Pose::new(DMat3::IDENTITY, DVec3::new(-150.0, 100.0, 798.0));
    let bad = bbox_of(&mut v, &plate, &flush);
    assert!(bad.inliers > 100 && bad.in_front == 0, "{bad:?}");
    assert!(
        bad.edge_unsupported > 4 * bad.edge_supported && bad.score < 0.3,
        "{bad:?}"
    );
    // Without the outline term the depth alone cannot tell (and the outline gate is
    // off with it).
    v.params.edge_weight = 0.0;
    let blind = bbox_of(&mut v, &plate, &flush);
    assert!(blind.score > 0.9 && blind.plausible, "{blind:?}");
}

/// The work area's outline: with depth steps not counted (a part resting on a surface
/// that runs on in depth), an outline is supported where the foreground ends, and not
/// where the hypothesis sits inside a larger foreground (a part fitted into another).
#[test]
fn the_foreground_edge_supports_an_outline_only_where_the_foreground_ends() {
    let (mesh, truth, depth, mask, k) = frame();
    let bbox = BBox::of_mask(&mask).unwrap();
    let mut v = Verifier::new(VerifyParams {
        edge_jump_mm: 1e6,
        ..VerifyParams::default()
    });
    let fg = |m| OutlineEvidence {
        foreground: Some(m),
        edges: None,
    };
    let none = v.verify(&mesh, &truth, &depth, &k, &bbox, None);
    assert!(
        none.edge_supported == 0 && none.edge_unsupported > 20,
        "{none:?}"
    );
    let own = v.verify_claiming(&mesh, &truth, &depth, &k, &bbox, None, fg(&mask), None);
    assert!(own.edge_unsupported * 10 < own.edge_supported, "{own:?}");
    assert!(own.score > none.score, "{own:?} vs {none:?}");
    let mut all = mask.clone();
    all.data.iter_mut().for_each(|m| *m = 1);
    let inside = v.verify_claiming(&mesh, &truth, &depth, &k, &bbox, None, fg(&all), None);
    assert_eq!(inside.edge_supported, 0, "{inside:?}");
    // A foreground of another size is ignored.
    let small = MaskImage::new(4, 4);
    let other = v.verify_claiming(&mesh, &truth, &depth, &k, &bbox, None, fg(&small), None);
    assert_eq!(other, none);
}

/// A thin part's lower rim lies below the foreground's least height: with the
/// foreground shrunk by 2 pixels, the outline is supported where the foreground
/// begins a few pixels inwards, and not when only the sample itself may count.
#[test]
fn the_foreground_edge_reaches_a_rim_below_the_foreground() {
    let (mesh, truth, depth, mask, k) = frame();
    let bbox = BBox::of_mask(&mask).unwrap();
    let w = k.width as usize;
    let mut shrunk = mask.clone();
    for _ in 0..2 {
        let prev = shrunk.clone();
        for y in 1..k.height as usize - 1 {
            for x in 1..w - 1 {
                let i = y * w + x;
                if [i - 1, i + 1, i - w, i + w]
                    .into_iter()
                    .any(|j| prev.data[j] == 0)
                {
                    shrunk.data[i] = 0;
                }
            }
        }
    }
    let ev = OutlineEvidence {
        foreground: Some(&shrunk),
        edges: None,
    };
    let share = |p: VerifyParams| {
        let mut v = Verifier::new(p);
        let r = v.verify_claiming(&mesh, &truth, &depth, &k, &bbox, None, ev, None);
        r.edge_supported as f32 / (r.edge_supported + r.edge_unsupported).max(1) as f32
    };
    let base = VerifyParams {
        edge_jump_mm: 1e6,
        ..VerifyParams::default()
    };
    let sample_only = share(VerifyParams {
        fg_inward: 0,
        ..base
    });
    let reaching = share(VerifyParams {
        fg_inward: 4,
        ..base
    });
    assert!(sample_only < 0.1, "{sample_only}");
    assert!(reaching > 0.9, "{reaching}");
}

/// Intensity edges: with depth steps not counted, an outline is supported where the
/// colour frame has an edge on it, and edges elsewhere change nothing.
#[test]
fn an_intensity_edge_on_the_outline_supports_it_and_one_elsewhere_does_not() {
    let (mesh, truth, depth, mask, k) = frame();
    let bbox = BBox::of_mask(&mask).unwrap();
    let mut v = Verifier::new(VerifyParams {
        edge_jump_mm: 1e6,
        edge_slope_tol: 0.0,
        ..VerifyParams::default()
    });
    let none = v.verify(&mesh, &truth, &depth, &k, &bbox, None);
    let w = k.width as usize;
    let outline = boundary(&mask);
    let ev = |m| OutlineEvidence {
        foreground: None,
        edges: Some(m),
    };
    let on = v.verify_claiming(&mesh, &truth, &depth, &k, &bbox, None, ev(&outline), None);
    assert!(on.edge_unsupported * 10 < on.edge_supported, "{on:?}");
    assert!(on.score > none.score, "{on:?} vs {none:?}");
    // A column of edges well left of the part.
    let mut far = MaskImage::new(k.width, k.height);
    let x = (bbox.x - 40).max(0) as usize;
    for y in 0..k.height as usize {
        far.data[y * w + x] = 1;
    }
    let off = v.verify_claiming(&mesh, &truth, &depth, &k, &bbox, None, ev(&far), None);
    assert_eq!(off, none);
}

/// The boundary of `mask` (a pixel with a 4-neighbour outside), grown by one.
fn boundary(mask: &MaskImage) -> MaskImage {
    let w = mask.width as usize;
    let mut out = MaskImage::new(mask.width, mask.height);
    for y in 1..mask.height as usize - 1 {
        for x in 1..w - 1 {
            let inside = |i: usize| mask.data[i] != 0;
            let i = y * w + x;
            if inside(i) && [i - 1, i + 1, i - w, i + w].into_iter().any(|j| !inside(j)) {
                for j in [i, i - 1, i + 1, i - w, i + w] {
                    out.data[j] = 1;
                }
            }
        }
    }
    out
}

/// The parallel-surface rule: an intensity edge on a thin plate's outline is support
/// where the plate lies on a table (the same slope outside), not where the same
/// plate is hypothesised on top of a box of its footprint, whose near outline runs
/// over the box's crease onto its side.
#[test]
fn an_intensity_edge_supports_a_plate_on_a_table_more_than_one_on_a_box() {
    let k = Intrinsics::primesense_vga();
    let eye = DVec3::new(300.0, -250.0, 450.0);
    let r = look_at(eye, DVec3::ZERO, DVec3::Z);
    let at = |p: DVec3| Pose::new(r, r * p - r * eye);
    let plate = cuboid(Vec3::new(80.0, 50.0, 4.0));
    let block = cuboid(Vec3::new(80.0, 50.0, 40.0));
    let table = cuboid(Vec3::new(2000.0, 2000.0, 10.0));
    let obj = |mesh, p| RenderObject {
        mesh,
        pose: at(p),
        albedo: 1.0,
    };
    let table_o = obj(&table, DVec3::new(0.0, 0.0, -5.0));
    let light = Light::default();
    let on_table = at(DVec3::new(0.0, 0.0, 2.0));
    let on_box = at(DVec3::new(0.0, 0.0, 38.0));
    let scene_a = render(
        &[obj(&plate, DVec3::new(0.0, 0.0, 2.0)), table_o],
        &k,
        &light,
    );
    let scene_b = render(
        &[obj(&block, DVec3::new(0.0, 0.0, 20.0)), table_o],
        &k,
        &light,
    );
    let hyp_mask = |pose| {
        render(
            &[RenderObject {
                mesh: &plate,
                pose,
                albedo: 1.0,
            }],
            &k,
            &light,
        )
        .mask_of(0)
    };
    let mut v = Verifier::new(VerifyParams {
        edge_jump_mm: 1e6,
        ..VerifyParams::default()
    });
    let share = |v: &mut Verifier, pose: Pose, depth: &DepthImage| {
        let m = hyp_mask(pose);
        let e = boundary(&m);
        let ev = OutlineEvidence {
            foreground: None,
            edges: Some(&e),
        };
        let bbox = BBox::of_mask(&m).unwrap();
        let r = v.verify_claiming(&plate, &pose, depth, &k, &bbox, None, ev, None);
        r.edge_supported as f32 / (r.edge_supported + r.edge_unsupported).max(1) as f32
    };
    let table_share = share(&mut v, on_table, &scene_a.depth);
    let box_share = share(&mut v, on_box, &scene_b.depth);
    assert!(table_share > 0.9, "plate on the table: {table_share}");
    assert!(
        box_share < table_share - 0.2,
        "on the box {box_share}, table {table_share}"
    );
    // Any edge (the rule off) supports both alike.
    v.params.edge_slope_tol = 0.0;
    assert!(share(&mut v, on_box, &scene_b.depth) > 0.9);
}

#[test]
fn an_implausible_hypothesis_keeps_a_fraction_of_its_score() {
    let (mesh, truth, depth, mask, k) = frame();
    let bbox = BBox::of_mask(&mask).unwrap();
    let mut v = Verifier::new(VerifyParams {
        implausible_factor: 0.5,
        ..VerifyParams::default()
    });
    let good = v.verify(&mesh, &truth, &depth, &k, &bbox, Some(&mask));
    assert!(good.plausible, "{good:?}");
    // The plate flush on the wall: its outline is unsupported, so the gate halves its
    // score; with the factor at 1 the gate changes nothing but the flag.
    let plate = cuboid(Vec3::new(80.0, 50.0, 2.0));
    let flush = Pose::new(DMat3::IDENTITY, DVec3::new(-150.0, 100.0, 798.0));
    let pb = BBox {
        x: 150,
        y: 280,
        w: 70,
        h: 45,
    };
    let gated = v.verify(&plate, &flush, &depth, &k, &pb, None);
    v.params.implausible_factor = 1.0;
    let open = v.verify(&plate, &flush, &depth, &k, &pb, None);
    assert!(!gated.plausible && !open.plausible, "{gated:?}");
    assert!(
        open.score > 0.0 && (gated.score - 0.5 * open.score).abs() < 1e-6,
        "{gated:?} {open:?}"
    );
    // Coverage: pushed behind the wall, no rendered pixel is an inlier.
    v.params.implausible_factor = 0.5;
    let far = Pose::new(truth.r, truth.t + DVec3::Z * 300.0);
    assert!(
        !v.verify(&mesh, &far, &depth, &k, &bbox, Some(&mask))
            .plausible
    );
}

/// A silhouette a pixel or two off the measured edge: the measurement runs on past the
/// outline at the part's depth for `halo` pixels, then steps to the wall. The outside
/// neighbour alone (reach 1) finds no step; reaching two samples out finds it when the
/// halo is 2 pixels, and not when it is 6 (a surface that runs on is still unsupported).
#[test]
fn the_outline_finds_a_step_a_sample_farther_out_within_its_reach() {
    let (mesh, truth, depth, mask, k) = frame();
    let bbox = BBox::of_mask(&mask).unwrap();
    let w = k.width as usize;
    let haloed = |halo: usize| {
        let (mut d, mut m) = (depth.clone(), mask.clone());
        for _ in 0..halo {
            let (pd, pm) = (d.clone(), m.clone());
            for y in 1..k.height as usize - 1 {
                for x in 1..w - 1 {
                    let i = y * w + x;
                    if pm.data[i] != 0 {
                        continue;
                    }
                    if let Some(j) = [i - 1, i + 1, i - w, i + w]
                        .into_iter()
                        .find(|&j| pm.data[j] != 0)
                    {
                        d.data[i] = pd.data[j];
                        m.data[i] = 1;
                    }
                }
            }
        }
        d
    };
    let share = |depth: &DepthImage, reach: u32| {
        let mut v = Verifier::new(VerifyParams {
            edge_reach: reach,
            ..VerifyParams::default()
        });
        let r = v.verify(&mesh, &truth, depth, &k, &bbox, None);
        r.edge_supported as f32 / (r.edge_supported + r.edge_unsupported).max(1) as f32
    };
    let near = haloed(2);
    assert!(share(&depth, 1) > 0.9, "{}", share(&depth, 1));
    assert!(share(&near, 1) < 0.2, "{}", share(&near, 1));
    assert!(share(&near, 2) > 0.9, "{}", share(&near, 2));
    let far = haloed(6);
    assert!(share(&far, 2) < 0.2, "{}", share(&far, 2));
}

/// A rod 8 mm thick and 100 mm long in front of the wall, at its true pose: near, it covers
/// enough pixels to be judged and scores high; at 2 m it covers fewer than
/// `min_rendered_px` and scores 0, implausible; with no least area it scores high there
/// too (the evidence a two-pixel strip gives is all outline).
#[test]
fn a_hypothesis_smaller_than_the_least_area_scores_zero() {
    let k = Intrinsics::primesense_vga();
    let rod = cuboid(Vec3::new(100.0, 8.0, 8.0));
    let judge = |z: f64, min_rendered_px: u32| {
        let pose = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, z));
        let wall = cuboid(Vec3::new(4000.0, 4000.0, 1.0));
        let out = render(
            &[
                RenderObject {
                    mesh: &rod,
                    pose,
                    albedo: 1.0,
                },
                RenderObject {
                    mesh: &wall,
                    pose: Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, z + 150.0)),
                    albedo: 1.0,
                },
            ],
            &k,
            &Light::default(),
        );
        let mask = out.mask_of(0);
        let bbox = BBox::of_mask(&mask).unwrap();
        let mut v = Verifier::new(VerifyParams {
            min_rendered_px,
            ..VerifyParams::default()
        });
        v.verify(&rod, &pose, &out.depth, &k, &bbox, Some(&mask))
    };
    let least = VerifyParams::default().min_rendered_px;
    let near = judge(650.0, least);
    assert!(near.score > 0.9 && near.plausible, "{near:?}");
    let far = judge(2000.0, least);
    assert!(far.rendered > 0, "{far:?}");
    assert!(far.rendered * 4 < least, "{far:?}");
    assert!(far.score == 0.0 && !far.plausible, "{far:?}");
    let open = judge(2000.0, 0);
    assert!(open.score > 0.9 && open.plausible, "{open:?}");
}

/// Concave creases (`crease_mm`): a box resting on a wall, its outline where its sides meet
/// the wall or step down to it, is supported by the creases there with depth steps not
/// counted; a plate fitted flush into the flat wall finds none.
#[test]
fn a_concave_crease_supports_the_outline_of_a_part_resting_on_a_surface() {
    let k = Intrinsics::primesense_vga();
    let block = cuboid(Vec3::new(80.0, 50.0, 35.0));
    let plate = cuboid(Vec3::new(80.0, 50.0, 2.0));
    let wall = cuboid(Vec3::new(2000.0, 2000.0, 1.0));
    let on_wall = Pose::new(DMat3::IDENTITY, DVec3::new(-150.0, 100.0, 800.0 - 18.0));
    let flush = Pose::new(DMat3::IDENTITY, DVec3::new(150.0, -100.0, 798.0));
    let out = render(
        &[
            RenderObject {
                mesh: &block,
                pose: on_wall,
                albedo: 1.0,
            },
            RenderObject {
                mesh: &wall,
                pose: Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 800.5)),
                albedo: 1.0,
            },
        ],
        &k,
        &Light::default(),
    );
    let depth = out.depth.clone();
    let share = |m: &Mesh, pose: &Pose, crease_mm: f32| {
        let mut v = Verifier::new(VerifyParams {
            edge_jump_mm: 1e6,
            crease_mm,
            ..VerifyParams::default()
        });
        let seen = render(
            &[RenderObject {
                mesh: m,
                pose: *pose,
                albedo: 1.0,
            }],
            &k,
            &Light::default(),
        );
        let b = BBox::of_mask(&seen.mask_of(0)).unwrap();
        let r = v.verify(m, pose, &depth, &k, &b, None);
        assert!(r.edge_supported + r.edge_unsupported > 20, "{r:?}");
        r.edge_supported as f32 / (r.edge_supported + r.edge_unsupported) as f32
    };
    assert_eq!(share(&block, &on_wall, 0.0), 0.0);
    let resting = share(&block, &on_wall, 5.0);
    assert!(resting > 0.6, "{resting}");
    let fitted = share(&plate, &flush, 5.0);
    assert!(fitted < 0.1, "{fitted}");
}

#[test]
fn a_cached_render_scores_as_rendering_does_and_only_the_cache_step_is_kept() {
    let (mesh, truth, depth, mask, k) = frame();
    let bbox = BBox::of_mask(&mask).unwrap();
    let near = Pose::new(truth.r, truth.t + DVec3::new(4.0, -3.0, 6.0));
    let mut plain = Verifier::new(VerifyParams::default());
    let want: Vec<Verification> = [truth, near]
        .iter()
        .map(|p| plain.verify(&mesh, p, &depth, &k, &bbox, Some(&mask)))
        .collect();
    let cache = Arc::new(RenderCache::new());
    cache.reset(VerifyParams::default().step);
    let mut a = Verifier::new(VerifyParams::default());
    let mut b = Verifier::new(VerifyParams::default());
    a.set_cache(Some(Arc::clone(&cache)));
    b.set_cache(Some(Arc::clone(&cache)));
    // The first verifier renders and keeps; the second finds both renders, in either
    // order, and scores with them as a verifier without a cache does.
    for (p, w) in [truth, near].iter().zip(&want) {
        assert_eq!(a.verify(&mesh, p, &depth, &k, &bbox, Some(&mask)), *w);
    }
    assert_eq!(cache.len(), 2);
    for (p, w) in [near, truth].iter().zip(want.iter().rev()) {
        assert_eq!(b.verify(&mesh, p, &depth, &k, &bbox, Some(&mask)), *w);
    }
    assert_eq!(cache.len(), 2, "found, not rendered again");
    // Another window is another render; another step is not kept; a reset forgets.
    let wider = BBox {
        x: bbox.x - 10,
        ..bbox
    };
    b.verify(&mesh, &truth, &depth, &k, &wider, Some(&mask));
    assert_eq!(cache.len(), 3);
    b.params.step = 4;
    b.verify(&mesh, &truth, &depth, &k, &bbox, Some(&mask));
    assert_eq!(cache.len(), 3);
    cache.reset(0);
    assert!(cache.is_empty());
    b.params.step = 2;
    assert_eq!(
        b.verify(&mesh, &truth, &depth, &k, &bbox, Some(&mask)),
        want[0]
    );
    assert!(cache.is_empty(), "step 0 keeps nothing");
}

#[test]
fn a_round_part_fitted_onto_a_flat_face_disagrees_in_its_normals() {
    use crate::mesh::primitives::cylinder;
    let k = Intrinsics::primesense_vga();
    let table = cuboid(Vec3::new(2000.0, 2000.0, 10.0));
    let on_table = |mesh: &Mesh, pose: Pose| {
        render(
            &[
                RenderObject {
                    mesh,
                    pose,
                    albedo: 1.0,
                },
                RenderObject {
                    mesh: &table,
                    pose: Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 805.0)),
                    albedo: 1.0,
                },
            ],
            &k,
            &Light::default(),
        )
    };
    // A rod of 15 mm radius, its axis along x, its top 700 mm from the camera...
    let rod = cylinder(15.0, 150.0, 48);
    let along_x = DMat3::from_quat(DQuat::from_axis_angle(DVec3::Y, 90f64.to_radians()));
    let pose = Pose::new(along_x, DVec3::new(0.0, 0.0, 715.0));
    // ...fitted onto a block's flat top at 700 mm, or lying there itself.
    let block = cuboid(Vec3::new(200.0, 40.0, 30.0));
    let flat = on_table(
        &block,
        Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 715.0)),
    );
    let round = on_table(&rod, pose);
    let bbox = BBox::of_mask(&round.mask_of(0)).unwrap();
    let params = VerifyParams {
        normal_weight: 0.5,
        ..VerifyParams::default()
    };
    let mut v = Verifier::new(params);
    let wrong = v.verify(&rod, &pose, &flat.depth, &k, &bbox, None);
    let right = v.verify(&rod, &pose, &round.depth, &k, &bbox, None);
    let share = |x: &Verification| x.normal_off as f32 / x.normal_checked.max(1) as f32;
    assert!(
        wrong.normal_checked > 20 && share(&wrong) > 0.1,
        "{wrong:?}"
    );
    assert!(
        right.normal_checked > 20 && share(&right) < 0.05,
        "{right:?}"
    );
    // Off, the term counts nothing and the score is the depth's and the outline's.
    let mut off = Verifier::new(VerifyParams::default());
    let plain = off.verify(&rod, &pose, &flat.depth, &k, &bbox, None);
    assert_eq!((plain.normal_checked, plain.normal_off), (0, 0));
    // On, the score is multiplied by 1 - weight x the disagreeing share; the rod lying
    // there keeps its score.
    let expect = plain.score * (1.0 - 0.5 * share(&wrong));
    assert!(
        (wrong.score - expect).abs() < 1e-5,
        "{wrong:?} against {plain:?}"
    );
    assert!(right.score > 0.99, "{right:?}");
}

#[test]
fn a_prior_on_the_outline_weighs_on_few_samples_only() {
    // Off: the share as before, and none with no samples.
    assert_eq!(outline_unsupported(3, 1, 0), 0.25);
    assert_eq!(outline_unsupported(0, 0, 0), 0.0);
    // Three supported samples in view (a pose cut by the frame's border) no longer pass
    // the outline term untouched...
    let few = outline_unsupported(3, 0, 10);
    assert!((few - 5.0 / 13.0).abs() < 1e-6, "{few}");
    // ...while a whole outline barely moves.
    let many = outline_unsupported(200, 20, 10);
    assert!((many - 0.1).abs() < 0.02, "{many}");
}

//! Point-pair voting on rendered scenes: the true pose is among the hypotheses, with the
//! part alone, beside a second part and on a table; the helpers' geometry.

use glam::{DMat3, DQuat, DVec3, Vec3};

use super::accumulator::cell;
use super::*;
use crate::geometry::{look_at, rotation_angle_deg, Intrinsics};
use crate::mesh::info::mesh_info;
use crate::mesh::primitives::cuboid;
use crate::parts::l_bracket;
use crate::render::{render, Light, RenderObject};

fn close(a: &Pose, b: &Pose, mm: f64, deg: f64) -> bool {
    (a.t - b.t).length() <= mm && rotation_angle_deg(&a.r, &b.r) <= deg
}

/// `part` at `pose` and `table` at `table_pose`, to render.
fn on_table<'a>(
    part: &'a Mesh,
    pose: Pose,
    table: &'a Mesh,
    table_pose: Pose,
) -> [RenderObject<'a>; 2] {
    [
        RenderObject {
            mesh: part,
            pose,
            albedo: 1.0,
        },
        RenderObject {
            mesh: table,
            pose: table_pose,
            albedo: 1.0,
        },
    ]
}

/// A bracket on a table seen from above at 700 mm, and (optionally) a box beside it.
fn scene(with_box: bool) -> (Mesh, Pose, Vec<u8>, crate::image::DepthImage, Intrinsics) {
    let k = Intrinsics::primesense_vga();
    let part = l_bracket(70.0, 50.0, 8.0, 40.0);
    let r = look_at(DVec3::new(200.0, -300.0, 500.0), DVec3::ZERO, DVec3::Z);
    let pose = Pose::new(r, DVec3::new(-30.0, 10.0, 700.0));
    let table = cuboid(Vec3::new(3000.0, 3000.0, 2.0));
    let other = cuboid(Vec3::new(60.0, 40.0, 30.0));
    let table_pose = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 760.0));
    let mut objs = on_table(&part, pose, &table, table_pose).to_vec();
    if with_box {
        objs.push(RenderObject {
            mesh: &other,
            pose: Pose::new(DMat3::from_rotation_z(0.4), DVec3::new(60.0, 20.0, 740.0)),
            albedo: 1.0,
        });
    }
    let out = render(&objs, &k, &Light::default());
    // Foreground: everything nearer than the table.
    let fg: Vec<u8> = out
        .depth
        .data
        .iter()
        .map(|&d| u8::from(d > 0.0 && d < 755.0))
        .collect();
    (part, pose, fg, out.depth.clone(), k)
}

#[test]
fn the_true_pose_is_found_alone_and_in_clutter() {
    // With and without the per-key cap, repeated (key, angle) votes cast or skipped, one
    // pose per reference or its best five.
    let cases = [
        (false, 0, true, 1),
        (true, 0, true, 1),
        (false, 24, true, 1),
        (true, 24, true, 1),
        (false, 0, false, 1),
        (true, 0, false, 1),
        (false, 0, false, 5),
        (true, 0, false, 5),
    ];
    for (with_box, max_per_key, skip_repeats, peaks_per_ref) in cases {
        let (part, truth, fg, depth, k) = scene(with_box);
        let d = mesh_info(&part).unwrap().diameter;
        let params = PpfParams {
            max_per_key,
            skip_repeats,
            peaks_per_ref,
            ..PpfParams::default()
        };
        let model = PpfModel::build(&part, d, params).unwrap();
        assert!(model.points().len() > 50 && model.pairs() > 1000);
        let params = SceneCloudParams {
            step: model.sample_step(),
            ..SceneCloudParams::default()
        };
        let (cloud, pix) = scene_cloud(&depth, &k, &fg, None, &params);
        assert_eq!(cloud.len(), pix.len());
        assert!(cloud.len() > 30, "{}", cloud.len());
        let hyps = model.vote(&cloud);
        assert!(!hyps.is_empty());
        // The bracket has a mirror-like near symmetry: the truth is among the best few.
        let rank = hyps.iter().position(|h| close(&h.pose, &truth, 10.0, 15.0));
        assert!(
            rank.is_some_and(|r| r < 4),
            "with_box {with_box}, cap {max_per_key}, skip {skip_repeats}, peaks \
             {peaks_per_ref}: {:?} {:?}",
            rank,
            hyps.iter()
                .map(|h| (
                    h.votes,
                    (h.pose.t - truth.t).length(),
                    rotation_angle_deg(&h.pose.r, &truth.r)
                ))
                .collect::<Vec<_>>()
        );
    }
}

#[test]
fn a_mesh_wound_at_random_is_sampled_two_sided_seen_outward_and_found() {
    let (part, truth, fg, depth, k) = scene(false);
    assert_eq!(open_share(&part), 0.0);
    // The same bracket with every other face wound the other way (a triangle soup's
    // winding): the faces' normals no longer say which side is out.
    let mut soup = part.clone();
    for f in soup.faces.iter_mut().step_by(2) {
        f.swap(1, 2);
    }
    assert!(open_share(&soup) > TWO_SIDED_SHARE, "{}", open_share(&soup));
    let d = mesh_info(&soup).unwrap().diameter;
    let step = PpfParams::default().sample_step_rel * d;
    // Every sample has its opposite at the same place.
    let samples = sample_mesh(&soup, step);
    let one_sided = sample_mesh(&part, step);
    assert!(samples.len() > one_sided.len());
    assert!(samples.iter().all(|a| samples
        .iter()
        .any(|b| b.p.distance(a.p) < 1e-9 && b.n.dot(a.n) < -0.999)));
    let model = PpfModel::build(&soup, d, PpfParams::default()).unwrap();
    // Seen from outside (session 23): the inward copies are gone, and what is left has
    // the closed bracket's outward normals, however its faces were wound.
    let closed = PpfModel::build(&part, d, PpfParams::default()).unwrap();
    assert!(
        model.points().len() * 10 < samples.len() * 6,
        "{} of {}",
        model.points().len(),
        samples.len()
    );
    let outward = model
        .points()
        .iter()
        .filter(|q| {
            closed
                .points()
                .iter()
                .any(|c| c.p.distance(q.p) < step && c.n.dot(q.n) > 0.9)
        })
        .count();
    assert!(
        outward * 20 >= model.points().len() * 19,
        "{outward} of {}",
        model.points().len()
    );
    let all = PpfModel::build(
        &soup,
        d,
        PpfParams {
            visible_only: false,
            ..PpfParams::default()
        },
    )
    .unwrap();
    assert_eq!(all.points().len(), samples.len());
    let params = SceneCloudParams {
        step: model.sample_step(),
        ..SceneCloudParams::default()
    };
    let (cloud, _) = scene_cloud(&depth, &k, &fg, None, &params);
    let hyps = model.vote(&cloud);
    let rank = hyps.iter().position(|h| close(&h.pose, &truth, 10.0, 15.0));
    assert!(rank.is_some_and(|r| r < 4), "{rank:?}");
}

#[test]
fn nothing_strong_is_found_in_an_empty_scene() {
    let (part, _, _, depth, k) = scene(false);
    let d = mesh_info(&part).unwrap().diameter;
    let model = PpfModel::build(&part, d, PpfParams::default()).unwrap();
    let fg = vec![0u8; depth.data.len()];
    let (cloud, _) = scene_cloud(&depth, &k, &fg, None, &SceneCloudParams::default());
    assert!(cloud.is_empty());
    assert!(model.vote(&cloud).is_empty());
}

#[test]
fn mesh_samples_lie_on_the_surface_with_outward_normals() {
    let m = cuboid(Vec3::new(40.0, 20.0, 10.0));
    let s = sample_mesh(&m, 2.0);
    // Area 2 (800 + 400 + 200) = 2800 mm^2 at 2 mm: about 700, plus edge doubles.
    assert!((500..1400).contains(&s.len()), "{}", s.len());
    for q in &s {
        let on_face = (q.p.x.abs() - 20.0).abs() < 1e-6
            || (q.p.y.abs() - 10.0).abs() < 1e-6
            || (q.p.z.abs() - 5.0).abs() < 1e-6;
        assert!(on_face, "{q:?}");
        // Outward: the normal points away from the centre.
        assert!(q.n.dot(q.p) > 0.0, "{q:?}");
    }
}

#[test]
fn the_least_axis_of_a_flat_spread_is_its_normal() {
    let n = DVec3::new(0.3, -0.5, 0.8).normalize();
    let q = DQuat::from_rotation_arc(DVec3::Z, n);
    let mut cov = DMat3::ZERO;
    for (x, y) in [(1.0, 0.0), (-1.0, 0.0), (0.0, 2.0), (0.0, -2.0), (0.7, 0.7)] {
        let p = q * DVec3::new(x, y, 0.01 * x);
        cov += DMat3::from_cols(p * p.x, p * p.y, p * p.z);
    }
    let a = least_axis(&cov).unwrap();
    assert!(a.dot(n).abs() > 0.999, "{a} vs {n}");
}

#[test]
fn principal_extents_of_a_turned_plate_are_its_sizes() {
    let q = DQuat::from_euler(glam::EulerRot::XYZ, 0.4, -0.7, 1.1);
    let pts: Vec<DVec3> = cuboid(Vec3::new(100.0, 60.0, 4.0))
        .vertices
        .iter()
        .map(|v| q * v.as_dvec3() + DVec3::new(5.0, -3.0, 700.0))
        .collect();
    let e = principal_extents(&pts);
    for (got, want) in e.iter().zip([4.0, 60.0, 100.0]) {
        assert!((got - want).abs() < 1e-6, "{e:?}");
    }
    assert_eq!(principal_extents(&pts[..1]), [0.0; 3]);
}

#[test]
fn settings_out_of_range_are_refused() {
    let m = cuboid(Vec3::new(40.0, 20.0, 10.0));
    let bad = PpfParams {
        sample_step_rel: 0.0,
        ..PpfParams::default()
    };
    assert!(matches!(
        PpfModel::build(&m, 45.0, bad),
        Err(PpfError::Params(_))
    ));
    assert!(matches!(
        PpfModel::build(&m, f64::NAN, PpfParams::default()),
        Err(PpfError::Params(_))
    ));
}

#[test]
fn the_per_key_cap_keeps_an_even_subset_and_the_pose() {
    let mesh = l_bracket(70.0, 50.0, 8.0, 40.0);
    let d = mesh_info(&mesh).unwrap().diameter;
    let full = PpfModel::build(&mesh, d, PpfParams::default()).unwrap();
    let cap = 16;
    let capped = PpfModel::build(
        &mesh,
        d,
        PpfParams {
            max_per_key: cap,
            ..PpfParams::default()
        },
    )
    .unwrap();
    assert!(
        capped.pairs() < full.pairs(),
        "{} !< {}",
        capped.pairs(),
        full.pairs()
    );
    assert!(capped.offsets.windows(2).all(|w| w[1] - w[0] <= cap));
    // Keys under the cap keep every entry.
    for (a, b) in full.offsets.windows(2).zip(capped.offsets.windows(2)) {
        if a[1] - a[0] <= cap {
            assert_eq!(
                full.entries[a[0] as usize..a[1] as usize],
                capped.entries[b[0] as usize..b[1] as usize]
            );
        }
    }
}

#[test]
fn a_reference_casts_each_key_and_angle_once() {
    let mut seen = Seen::new(8);
    seen.next_reference();
    assert!(seen.first(3, 5));
    assert!(!seen.first(3, 5), "a repeat of the same reference");
    assert!(
        seen.first(3, 6) && seen.first(4, 5),
        "another angle, another key"
    );
    seen.next_reference();
    assert!(seen.first(3, 5), "a new reference starts afresh");
}

#[test]
fn accumulator_votes_once_per_pair_and_cell_across_stamp_wraps() {
    // With one angle bin a model pair at angle 0 votes for the cell of its point.
    let at = |cells: &[u16]| -> Vec<Entry> {
        cells
            .iter()
            .map(|&point| Entry { point, alpha: 0 })
            .collect()
    };
    let mut acc = Accumulator::new(4);
    acc.next_reference();
    // 70,000 pairs (past the 16-bit stamp) each reach cell 1 twice and cell 2 once.
    for _ in 0..70_000 {
        acc.next_pair();
        acc.cast_once(&at(&[1, 1]), 0, 1);
        acc.cast_once(&at(&[2]), 0, 1);
    }
    // Cell 1 saturates at u16::MAX; cell 2 too; the peak is the last of equals.
    assert_eq!(acc.peaks(1, 0.9, 0), vec![(2, 0xFFFF)]);
    acc.next_reference();
    acc.next_pair();
    acc.cast_once(&at(&[3]), 0, 1);
    acc.cast(&at(&[3]), 0, 1);
    acc.cast_once(&at(&[3]), 0, 1);
    acc.next_pair();
    acc.cast_once(&at(&[3, 0]), 0, 1);
    assert_eq!(acc.peaks(1, 0.9, 0), vec![(3, 3)]);
    // `cast` votes for every entry, repeats too, and saturates.
    acc.next_reference();
    acc.cast(&at(&[2, 2, 1]), 0, 1);
    assert_eq!(acc.peaks(1, 0.9, 0), vec![(2, 2)]);
    acc.cast(&vec![Entry { point: 1, alpha: 0 }; 70_000], 0, 1);
    assert_eq!(acc.peaks(1, 0.9, 0), vec![(1, 0xFFFF)]);
    // The angle: a pair at alpha_m votes in bin (alpha_s - alpha_m) of its point's row.
    let mut acc = Accumulator::new(8);
    acc.next_reference();
    acc.next_pair();
    acc.cast_once(
        &[Entry {
            point: 1,
            alpha: 0x4000,
        }],
        0xC000,
        4,
    );
    assert_eq!(acc.peaks(1, 0.9, 0), vec![(6, 1)], "point 1, bin 2 of 4");
    // Several peaks: best first, within the ratio of the best, above the least votes.
    acc.next_reference();
    for (cell, votes) in [(0, 10), (1, 4), (2, 9), (3, 8)] {
        for _ in 0..votes {
            acc.next_pair();
            acc.cast_once(&at(&[cell]), 0, 1);
        }
    }
    assert_eq!(acc.peaks(3, 0.85, 3), vec![(0, 10), (2, 9)]);
    assert_eq!(acc.peaks(4, 0.3, 3), vec![(0, 10), (2, 9), (3, 8), (1, 4)]);
    assert_eq!(acc.peaks(4, 0.3, 5), vec![(0, 10), (2, 9), (3, 8)]);
    assert_eq!(acc.peaks(1, 0.9, 11), vec![]);
}

/// A plate `size` on a table seen obliquely at 700 mm: its pose, the foreground and the
/// depth.
fn plate_scene(size: Vec3) -> (Mesh, Pose, Vec<u8>, crate::image::DepthImage, Intrinsics) {
    let k = Intrinsics::primesense_vga();
    let part = cuboid(size);
    let r = look_at(DVec3::new(150.0, -350.0, 450.0), DVec3::ZERO, DVec3::Z);
    // The plate lies on the table (its lower face on z = 0 of the table's frame).
    let table_r = r;
    let centre = DVec3::new(-20.0, 15.0, 700.0);
    let up = table_r * DVec3::Z;
    let pose = Pose::new(
        table_r * DMat3::from_rotation_z(0.5),
        centre + up * (size.z as f64 * 0.5),
    );
    let table = cuboid(Vec3::new(3000.0, 3000.0, 2.0));
    let objs = on_table(&part, pose, &table, Pose::new(table_r, centre - up * 1.0));
    let out = render(&objs, &k, &Light::default());
    // Foreground: the plate's pixels (nearer than the table by more than 2 mm).
    let bare = render(&objs[1..], &k, &Light::default());
    let fg: Vec<u8> = out
        .depth
        .data
        .iter()
        .zip(&bare.depth.data)
        .map(|(&d, &t)| u8::from(d > 0.0 && d < t - 2.0))
        .collect();
    (part, pose, fg, out.depth.clone(), k)
}

#[test]
fn creases_of_a_box_are_its_twelve_edges() {
    let m = cuboid(Vec3::new(80.0, 50.0, 6.0));
    let pts = sample_creases(&m, 5.0, 60.0);
    assert!(pts.len() > 40, "{}", pts.len());
    for q in &pts {
        // On an edge: two of the three coordinates at the box's faces.
        let on = [(q.p.x, 40.0), (q.p.y, 25.0), (q.p.z, 3.0)]
            .iter()
            .filter(|(c, h)| (c.abs() - h).abs() < 1e-6)
            .count();
        assert!(on >= 2, "{:?}", q.p);
        // The direction along an axis, sign canonical.
        let a = q.n.abs();
        assert!(
            a.max_element() > 0.999 && q.n.max_element() > 0.999,
            "{:?}",
            q.n
        );
    }
}

#[test]
fn the_scene_outline_lies_on_the_plate_rim() {
    let size = Vec3::new(90.0, 60.0, 6.0);
    let (_, pose, fg, depth, k) = plate_scene(size);
    let pts = scene_boundary(&depth, &k, &fg, None, 6.0, &BoundaryParams::default());
    assert!(pts.len() > 20, "{}", pts.len());
    let inv = pose.inverse();
    let h = size.as_dvec3() * 0.5;
    let mut on_rim = 0;
    for q in &pts {
        let m = inv.transform(q.p);
        // Near the plate's outline in its plane.
        let edge = (m.x.abs() - h.x).abs().min((m.y.abs() - h.y).abs());
        if edge < 4.0 && m.x.abs() < h.x + 4.0 && m.y.abs() < h.y + 4.0 {
            on_rim += 1;
            // The direction lies in the plate's plane.
            assert!((inv.r * q.n).z.abs() < 0.5, "{:?}", inv.r * q.n);
        }
    }
    assert!(on_rim * 10 >= pts.len() * 9, "{on_rim} of {}", pts.len());
}

#[test]
fn boundary_pairs_find_a_thin_plate_on_a_table() {
    let size = Vec3::new(90.0, 60.0, 6.0);
    let (part, truth, fg, depth, k) = plate_scene(size);
    let d = mesh_info(&part).unwrap().diameter;
    let params = PpfParams {
        boundary: true,
        ..PpfParams::default()
    };
    let model = PpfModel::build(&part, d, params).unwrap();
    assert!(!model.edges().is_empty());
    let cp = SceneCloudParams {
        step: model.sample_step(),
        ..SceneCloudParams::default()
    };
    let (cloud, _) = scene_cloud(&depth, &k, &fg, None, &cp);
    let edges = scene_boundary(
        &depth,
        &k,
        &fg,
        None,
        model.sample_step(),
        &BoundaryParams::default(),
    );
    let hyps = model.vote_with_edges(&cloud, &edges, &params);
    // The box has four symmetric poses on its resting face: any is the truth.
    let flips = [
        DMat3::IDENTITY,
        DMat3::from_rotation_z(std::f64::consts::PI),
        DMat3::from_rotation_x(std::f64::consts::PI),
        DMat3::from_rotation_y(std::f64::consts::PI),
    ];
    let rank = hyps.iter().position(|h| {
        flips
            .iter()
            .any(|f| close(&h.pose, &Pose::new(truth.r * *f, truth.t), 10.0, 15.0))
    });
    assert!(rank.is_some_and(|r| r < 4), "{rank:?}");
}

#[test]
fn the_spread_visits_every_neighbour_combination_once_in_mask_order() {
    let q = Quant::new(&PpfParams::default(), 100.0);
    // The keys one feature visits, in order.
    let visited = |f: &(f64, f64, f64, f64)| -> Vec<usize> {
        let bins = q.bins(f);
        let mut alt = Vec::new();
        q.spread(f, bins, &mut |k| alt.push(k));
        alt
    };
    let mut seed = 7u64;
    let mut next = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut counts = [0usize; 17];
    for _ in 0..2000 {
        let f = (
            next() * 100.0,
            next() * std::f64::consts::PI,
            next() * std::f64::consts::PI,
            next() * std::f64::consts::PI,
        );
        let keys = visited(&f);
        // The first key is the feature's own; all differ; their number is a power of two
        // (2^n for n dimensions near a boundary).
        assert_eq!(keys[0], q.key(q.bins(&f)));
        let mut sorted = keys.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), keys.len(), "{f:?}: {keys:?}");
        assert!(keys.len().is_power_of_two() && keys.len() <= 16, "{keys:?}");
        counts[keys.len()] += 1;
        // Each key differs from the own one in the bins of its mask, in mask order.
        let bins = q.bins(&f);
        let decode = |k: usize| {
            let (n, mut k) = (q.n_ang as usize, k);
            let mut b = [0u32; 4];
            for d in (1..4).rev() {
                b[d] = (k % n) as u32;
                k /= n;
            }
            b[0] = k as u32;
            b
        };
        let masks: Vec<u32> = keys
            .iter()
            .map(|&k| {
                let b = decode(k);
                (0..4)
                    .filter(|&d| b[d] != bins[d])
                    .fold(0, |m, d| m | 1 << d)
            })
            .collect();
        assert!(masks.windows(2).all(|w| w[0] < w[1]), "{masks:?}");
    }
    // Half the values lie within a quarter bin of a boundary: about 5 keys a pair.
    assert!(
        counts[1] > 0 && counts[2] > 0 && counts[4] > 0 && counts[8] > 0,
        "{counts:?}"
    );
}

#[test]
fn the_peaks_are_those_of_a_plain_count_of_the_votes() {
    // Pseudo-random votes over 300 cells (of 6 angle bins), with repeats within a pair,
    // against a plain count of the same votes.
    let (points, n_alpha) = (50usize, 6usize);
    let mut acc = Accumulator::new(points * n_alpha);
    let mut seed = 12_345u64;
    let mut next = move || {
        seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (seed >> 33) as u32
    };
    for round in 0..3 {
        acc.next_reference();
        let mut plain = vec![0u32; points * n_alpha];
        for _ in 0..40 + 30 * round {
            acc.next_pair();
            let alpha_s = next() as u16;
            let entries: Vec<Entry> = (0..1 + next() % 6)
                .map(|_| Entry {
                    point: (next() % points as u32) as u16,
                    alpha: next() as u16,
                })
                .collect();
            acc.cast_once(&entries, alpha_s, n_alpha);
            let mut cells: Vec<usize> = entries.iter().map(|e| cell(e, alpha_s, n_alpha)).collect();
            cells.sort_unstable();
            cells.dedup();
            cells.iter().for_each(|&c| plain[c] += 1);
        }
        for (n, ratio, least) in [(1, 0.8, 1), (1, 0.8, 3), (5, 0.5, 1), (8, 0.7, 2)] {
            // Sorted by votes, of equals the later cell first; the best n within the ratio.
            let mut want: Vec<(usize, u32)> = plain
                .iter()
                .copied()
                .enumerate()
                .filter(|&(_, v)| v >= least)
                .collect();
            want.sort_by(|a, b| b.1.cmp(&a.1).then(b.0.cmp(&a.0)));
            want.truncate(n);
            if let Some(&(_, best)) = want.first() {
                want.retain(|t| t.1 as f32 >= (best as f32 * ratio).ceil());
            }
            assert_eq!(
                acc.peaks(n, ratio, least),
                want,
                "round {round}, n {n}, least {least}"
            );
        }
    }
}

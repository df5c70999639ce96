//! Renderer accuracy against analytic geometry: ray-box and ray-sphere depth, exact box
//! silhouettes at pixel centres, the pose convention, occlusion, crops, near-plane
//! clipping, shading, and the batch / reuse APIs.

use dcspose_vision::geometry::{Intrinsics, Pose};
use dcspose_vision::mesh::primitives::{cuboid, uv_sphere};
use dcspose_vision::mesh::Mesh;
use dcspose_vision::render::{
    render, render_batch, render_depth, Culling, Light, RenderJob, RenderObject, RenderOptions,
    RenderOutput, Renderer,
};
use glam::{DMat3, DVec2, DVec3, Vec3};

/// LineMOD/T-LESS-like intrinsics with unequal focal lengths and an off-centre
/// principal point, so x/y or cx/cy mix-ups show.
fn cam() -> Intrinsics {
    Intrinsics::new(572.4, 573.6, 325.3, 242.0, 640, 480)
}

fn rot(axis: DVec3, angle: f64) -> DMat3 {
    DMat3::from_axis_angle(axis.normalize(), angle)
}

/// The viewing ray of pixel centre `(x, y)`, scaled so its z is 1 (the ray parameter is
/// then the camera-frame depth).
fn ray(k: &Intrinsics, x: u32, y: u32) -> DVec3 {
    DVec3::new((x as f64 - k.cx) / k.fx, (y as f64 - k.cy) / k.fy, 1.0)
}

/// Ray-box (slab) intersection in the model frame: the entry depth and the model axis of
/// the entered face, plus the gap to the second-latest slab entry (face ambiguity).
fn ray_box(pose: &Pose, half: DVec3, d: DVec3) -> Option<(f64, usize, f64)> {
    let rt = pose.r.transpose();
    let o = rt * (-pose.t);
    let dm = rt * d;
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut enters = [f64::NEG_INFINITY; 3];
    for a in 0..3 {
        let (oa, da, ha) = (o[a], dm[a], half[a]);
        if da == 0.0 {
            if oa.abs() > ha {
                return None;
            }
            continue;
        }
        let (mut lo, mut hi) = ((-ha - oa) / da, (ha - oa) / da);
        if lo > hi {
            std::mem::swap(&mut lo, &mut hi);
        }
        enters[a] = lo;
        t0 = t0.max(lo);
        t1 = t1.min(hi);
    }
    if t0 > t1 || t0 <= 0.0 {
        return None;
    }
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| enters[b].total_cmp(&enters[a]));
    Some((t0, order[0], enters[order[0]] - enters[order[1]]))
}

/// Convex hull (counter-clockwise in image coordinates) by the monotone chain.
fn hull(mut pts: Vec<DVec2>) -> Vec<DVec2> {
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    let cross = |o: DVec2, a: DVec2, b: DVec2| (a - o).perp_dot(b - o);
    let mut lower: Vec<DVec2> = Vec::new();
    for &p in &pts {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], p) <= 0.0 {
            lower.pop();
        }
        lower.push(p);
    }
    let mut upper: Vec<DVec2> = Vec::new();
    for &p in pts.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], p) <= 0.0 {
            upper.pop();
        }
        upper.push(p);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

/// Signed distance (px) of `p` to the convex polygon's boundary: positive inside.
fn hull_signed_distance(h: &[DVec2], p: DVec2) -> f64 {
    (0..h.len())
        .map(|i| {
            let (a, b) = (h[i], h[(i + 1) % h.len()]);
            (b - a).perp_dot(p - a) / (b - a).length()
        })
        .fold(f64::INFINITY, f64::min)
}

fn projected_hull(mesh: &Mesh, pose: &Pose, k: &Intrinsics) -> Vec<DVec2> {
    hull(
        mesh.vertices
            .iter()
            .map(|v| k.project(pose.transform(v.as_dvec3())))
            .collect(),
    )
}

fn obj(mesh: &Mesh, pose: Pose, albedo: f32) -> RenderObject<'_> {
    RenderObject { mesh, pose, albedo }
}

#[test]
fn box_depth_silhouette_and_normals_match_ray_casting() {
    let k = cam();
    let size = DVec3::new(80.0, 50.0, 30.0);
    let mesh = cuboid(size.as_vec3());
    let poses = [
        Pose::new(
            rot(DVec3::new(1.0, 2.0, 0.5), 0.7),
            DVec3::new(10.0, -20.0, 600.0),
        ),
        Pose::new(
            rot(DVec3::new(-0.3, 0.2, 1.0), 2.1),
            DVec3::new(-60.0, 35.0, 420.0),
        ),
    ];
    for pose in poses {
        let out = render(&[obj(&mesh, pose, 0.8)], &k, &Light::default());
        let h = projected_hull(&mesh, &pose, &k);
        let (mut inside, mut max_err, mut normal_checked) = (0usize, 0.0f64, 0usize);
        for y in 0..k.height {
            for x in 0..k.width {
                let i = (y * k.width + x) as usize;
                let sd = hull_signed_distance(&h, DVec2::new(x as f64, y as f64));
                let label = out.labels.data[i];
                let depth = out.depth.data[i];
                if sd.abs() <= 1e-6 {
                    continue;
                }
                if sd < 0.0 {
                    assert_eq!(label, 0, "({x}, {y}) outside the box silhouette by {sd}");
                    assert_eq!(depth, 0.0);
                    continue;
                }
                assert_eq!(label, 1, "({x}, {y}) inside the box silhouette by {sd}");
                inside += 1;
                let d = ray(&k, x, y);
                let (z, axis, gap) = ray_box(&pose, size * 0.5, d).expect("ray hits the box");
                let err = (depth as f64 - z).abs();
                max_err = max_err.max(err);
                assert!(err < 0.1, "({x}, {y}) depth {depth} vs analytic {z}");
                if gap > 1e-3 {
                    let mut n = pose.r * DVec3::AXES[axis];
                    if n.dot(d) > 0.0 {
                        n = -n;
                    }
                    let got = out.normals.data[i].as_dvec3();
                    assert!(
                        got.dot(n) > 1.0 - 1e-6,
                        "({x}, {y}) normal {got} vs analytic {n}"
                    );
                    normal_checked += 1;
                }
            }
        }
        assert!(inside > 3000, "box covers {inside} pixels");
        assert!(normal_checked > inside / 2);
        assert!(max_err < 1e-3, "box max depth error {max_err} mm");
    }
}

#[test]
fn sphere_depth_is_bounded_by_the_analytic_spheres() {
    let k = cam();
    let radius = 50.0;
    let mesh = uv_sphere(radius as f32, 128, 256);
    // The tessellation lies between the true sphere and the inner sphere tangent to the
    // nearest face plane: every rendered ray hit must lie between the two.
    let r_in = mesh
        .faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| mesh.vertices[i as usize].as_dvec3());
            let n = (b - a).cross(c - a).normalize();
            n.dot(a).abs()
        })
        .fold(f64::INFINITY, f64::min);
    assert!(radius - r_in < 0.02, "sagitta {}", radius - r_in);
    let pose = Pose::new(
        rot(DVec3::new(0.4, -1.0, 0.3), 1.1),
        DVec3::new(15.0, 10.0, 500.0),
    );
    let out = render(&[obj(&mesh, pose, 0.8)], &k, &Light::default());
    let c = pose.t;
    let hit = |d: DVec3, r: f64| {
        let (a, b, cc) = (d.length_squared(), d.dot(c), c.length_squared() - r * r);
        let disc = b * b - a * cc;
        (disc > 0.0).then(|| ((b - disc.sqrt()) / a, disc))
    };
    let (mut checked, mut max_err) = (0usize, 0.0f64);
    for y in 0..k.height {
        for x in 0..k.width {
            let i = (y * k.width + x) as usize;
            let d = ray(&k, x, y);
            let depth = out.depth.data[i] as f64;
            match (hit(d, radius), hit(d, r_in)) {
                (None, _) => assert_eq!(out.labels.data[i], 0, "({x}, {y}) misses the sphere"),
                (Some(_), None) => {} // between the spheres: either is right
                (Some((z_out, _)), Some((z_in, _))) => {
                    assert_eq!(out.labels.data[i], 1, "({x}, {y}) hits the inner sphere");
                    assert!(
                        depth >= z_out - 1e-3 && depth <= z_in + 1e-3,
                        "({x}, {y}) depth {depth} outside [{z_out}, {z_in}]"
                    );
                    let p = d * z_out;
                    let n = (p - c) / radius;
                    let cos = -n.dot(d.normalize());
                    if cos > 0.5 {
                        let err = (depth - z_out).abs();
                        max_err = max_err.max(err);
                        assert!(err < 0.1, "({x}, {y}) depth {depth} vs {z_out}");
                        let got = out.normals.data[i].as_dvec3();
                        assert!(got.dot(n) > 0.9998, "({x}, {y}) normal {got} vs {n}");
                        checked += 1;
                    }
                }
            }
        }
    }
    assert!(checked > 5000, "checked {checked} pixels");
    assert!(max_err < 0.05, "sphere max depth error {max_err} mm");
}

#[test]
fn model_vertex_lands_where_k_r_t_puts_it() {
    let k = cam();
    // A fan of four triangles around a hub vertex (an asymmetric plane patch).
    let hub = Vec3::new(3.0, -4.0, 5.0);
    let rim = [
        Vec3::new(-25.0, -15.0, 0.0),
        Vec3::new(30.0, -20.0, 2.0),
        Vec3::new(22.0, 28.0, 4.0),
        Vec3::new(-18.0, 24.0, 1.0),
    ];
    let mut vertices = vec![hub];
    vertices.extend(rim.iter().map(|r| hub + *r));
    let mesh = Mesh {
        vertices,
        faces: vec![[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]],
        normals: None,
        colors: None,
    };
    let r = rot(DVec3::new(0.7, -0.2, 0.4), 0.9);
    let (u0, v0, z0) = (200u32, 150u32, 450.0);
    let hub_cam = ray(&k, u0, v0) * z0;
    let pose = Pose::new(r, hub_cam - r * hub.as_dvec3());
    // The convention itself: K [R|t] maps the hub onto that pixel centre.
    let uv = k.project(pose.transform(hub.as_dvec3()));
    assert!((uv - DVec2::new(u0 as f64, v0 as f64)).length() < 1e-9);
    let out = render(&[obj(&mesh, pose, 1.0)], &k, &Light::default());
    let i = (v0 * k.width + u0) as usize;
    assert_eq!(
        out.labels.data[i], 1,
        "hub pixel covered (exactly one fan triangle)"
    );
    assert!(
        (out.depth.data[i] as f64 - z0).abs() < 1e-3,
        "hub depth {} vs {z0}",
        out.depth.data[i]
    );
    // Every rim vertex, projected by K [R|t], has the depth z of R v + t along its ray
    // (pixels next to a rim vertex lie on the same planar patch up to the slope).
    for v in &mesh.vertices[1..] {
        let p = pose.transform(v.as_dvec3());
        let uv = k.project(p);
        // Step a little towards the hub so the pixel is inside the patch.
        let towards = (DVec2::new(u0 as f64, v0 as f64) - uv).normalize() * 3.0;
        let (x, y) = (
            (uv.x + towards.x).round() as u32,
            (uv.y + towards.y).round() as u32,
        );
        let j = (y * k.width + x) as usize;
        assert_eq!(out.labels.data[j], 1);
        let dz = (out.depth.data[j] as f64 - p.z).abs();
        assert!(
            dz < 10.0,
            "near rim vertex depth {} vs {}",
            out.depth.data[j],
            p.z
        );
    }
}

#[test]
fn overlapping_objects_occlude_each_other() {
    let k = cam();
    let big = cuboid(Vec3::splat(60.0));
    let small = cuboid(Vec3::splat(40.0));
    let pa = Pose::new(
        rot(DVec3::new(1.0, 1.0, 0.0), 0.5),
        DVec3::new(0.0, 0.0, 600.0),
    );
    let pb = Pose::new(
        rot(DVec3::new(0.0, 1.0, 1.0), 0.8),
        DVec3::new(25.0, 10.0, 520.0),
    );
    let light = Light::default();
    let ab = render(&[obj(&big, pa, 0.5), obj(&small, pb, 0.9)], &k, &light);
    let ba = render(&[obj(&small, pb, 0.9), obj(&big, pa, 0.5)], &k, &light);
    let (ha, hb) = (
        projected_hull(&big, &pa, &k),
        projected_hull(&small, &pb, &k),
    );
    let mut overlap_front = 0;
    for y in 0..k.height {
        for x in 0..k.width {
            let p = DVec2::new(x as f64, y as f64);
            let (sa, sb) = (hull_signed_distance(&ha, p), hull_signed_distance(&hb, p));
            if sa.abs() <= 1e-6 || sb.abs() <= 1e-6 {
                continue;
            }
            let i = (y * k.width + x) as usize;
            let d = ray(&k, x, y);
            let za = (sa > 0.0).then(|| ray_box(&pa, DVec3::splat(30.0), d).unwrap().0);
            let zb = (sb > 0.0).then(|| ray_box(&pb, DVec3::splat(20.0), d).unwrap().0);
            let (label, z) = match (za, zb) {
                (None, None) => (0, 0.0),
                (Some(a), None) => (1, a),
                (None, Some(b)) => (2, b),
                (Some(a), Some(b)) => {
                    assert!(b < a - 1.0, "the small box is in front");
                    overlap_front += 1;
                    (2, b)
                }
            };
            assert_eq!(ab.labels.data[i], label, "({x}, {y})");
            assert!((ab.depth.data[i] as f64 - z).abs() < 0.1);
            // Order of the inputs changes only the label numbering.
            let swapped = [0u16, 2, 1][label as usize];
            assert_eq!(ba.labels.data[i], swapped);
            assert_eq!(ab.depth.data[i], ba.depth.data[i]);
            assert_eq!(ab.grey.data[i], ba.grey.data[i]);
        }
    }
    assert!(overlap_front > 1000, "overlap {overlap_front} px");
    // Visible masks: the occluded one has fewer pixels than its full silhouette.
    let full_a = render(&[obj(&big, pa, 0.5)], &k, &light).mask_of(0);
    let vis_a = ab.mask_of(0);
    let (nf, nv) = (
        full_a.data.iter().filter(|&&m| m != 0).count(),
        vis_a.data.iter().filter(|&&m| m != 0).count(),
    );
    assert!(nv + overlap_front <= nf + 10 && nv < nf);
}

fn scene_objects<'a>(b: &'a Mesh, s: &'a Mesh) -> [RenderObject<'a>; 2] {
    [
        obj(
            b,
            Pose::new(
                rot(DVec3::new(1.0, 2.0, 3.0), 0.6),
                DVec3::new(-20.0, 5.0, 550.0),
            ),
            0.7,
        ),
        obj(
            s,
            Pose::new(
                rot(DVec3::new(0.0, 1.0, 0.0), 0.3),
                DVec3::new(35.0, -10.0, 500.0),
            ),
            0.9,
        ),
    ]
}

#[test]
fn shifted_principal_point_renders_the_crop() {
    let k = cam();
    let (b, s) = (cuboid(Vec3::new(70.0, 40.0, 50.0)), uv_sphere(30.0, 24, 48));
    let objs = scene_objects(&b, &s);
    let light = Light::default();
    let full = render(&objs, &k, &light);
    let (x0, y0, w, h) = (230u32, 150u32, 224u32, 200u32);
    let kc = Intrinsics::new(k.fx, k.fy, k.cx - x0 as f64, k.cy - y0 as f64, w, h);
    let crop = render(&objs, &kc, &light);
    let mut label_diff = 0;
    let mut covered = 0;
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            let j = ((y + y0) * k.width + x + x0) as usize;
            label_diff += usize::from(crop.labels.data[i] != full.labels.data[j]);
            covered += usize::from(crop.labels.data[i] != 0);
            assert!((crop.depth.data[i] - full.depth.data[j]).abs() < 1e-3);
            assert!(crop.grey.data[i].abs_diff(full.grey.data[j]) <= 1);
        }
    }
    assert_eq!(label_diff, 0);
    assert!(covered > 5000, "crop covers {covered} px");
}

/// A floor quad `y = 100` mm (camera frame) from z = -500 (behind the camera) to 2000.
fn floor() -> Mesh {
    Mesh {
        vertices: vec![
            Vec3::new(-1000.0, 100.0, -500.0),
            Vec3::new(1000.0, 100.0, -500.0),
            Vec3::new(1000.0, 100.0, 2000.0),
            Vec3::new(-1000.0, 100.0, 2000.0),
        ],
        faces: vec![[0, 1, 2], [0, 2, 3]],
        normals: None,
        colors: None,
    }
}

#[test]
fn triangles_crossing_the_near_plane_are_clipped_not_dropped() {
    let k = cam();
    let mesh = floor();
    for near in [1.0, 300.0] {
        let mut r = Renderer::with_options(RenderOptions {
            near_mm: near,
            ..RenderOptions::default()
        });
        let out = r.render(&[obj(&mesh, Pose::IDENTITY, 1.0)], &k, &Light::default());
        let mut seen = 0;
        for y in 0..k.height {
            for x in 0..k.width {
                let d = ray(&k, x, y);
                let i = (y * k.width + x) as usize;
                // Ray-plane: z * d.y = 100.
                let z = if d.y > 0.0 {
                    100.0 / d.y
                } else {
                    f64::INFINITY
                };
                let xm = z * d.x;
                let margin = 1e-6 * z;
                if (z - near).abs() < margin
                    || (z - 2000.0).abs() < 1.0
                    || (xm.abs() - 1000.0).abs() < 1.0
                {
                    continue;
                }
                let visible = z >= near && z < 2000.0 && xm.abs() < 1000.0;
                assert_eq!(
                    out.labels.data[i] == 1,
                    visible,
                    "near {near}: ({x}, {y}) z {z}"
                );
                if visible {
                    seen += 1;
                    assert!((out.depth.data[i] as f64 - z).abs() < 0.1 + 1e-6 * z);
                    let n = out.normals.data[i];
                    assert!(
                        (n - Vec3::new(0.0, -1.0, 0.0)).length() < 1e-5,
                        "normal {n}"
                    );
                }
            }
        }
        assert!(seen > 20_000, "near {near}: floor covers {seen} px");
    }
}

#[test]
fn phong_shading_matches_the_formula() {
    let k = cam();
    // A square facing the camera at z = 500.
    let mesh = cuboid(Vec3::new(200.0, 200.0, 1.0));
    let pose = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 500.5));
    let (cx, cy) = (k.cx.round() as u32, k.cy.round() as u32);
    let centre = (cy * k.width + cx) as usize;
    let head_on = Light {
        direction: Vec3::new(0.0, 0.0, -1.0),
        ambient: 0.2,
        diffuse: 0.6,
        specular: 0.1,
        shininess: 10.0,
    };
    let out = render(&[obj(&mesh, pose, 0.6)], &k, &head_on);
    assert!((out.depth.data[centre] - 500.0).abs() < 1e-3);
    assert_eq!(out.normals.data[centre], Vec3::new(0.0, 0.0, -1.0));
    // The view ray at the centre pixel is within 0.1 deg of the axis: r.v ~ 1.
    assert_eq!(out.grey.data[centre], 148, "0.6 * 0.8 + 0.1 = 0.58 -> 148");
    let a = 30f32.to_radians();
    let tilted = Light {
        direction: Vec3::new(0.0, a.sin(), -a.cos()),
        specular: 0.0,
        ..head_on
    };
    let out = render(&[obj(&mesh, pose, 0.6)], &k, &tilted);
    let expect = (0.6 * (0.2 + 0.6 * a.cos()) * 255.0).round() as u8;
    assert_eq!(out.grey.data[centre], expect);
    // Albedo 0 leaves only the specular term; empty pixels are 0.
    assert_eq!(out.grey.data[0], 0);
    assert_eq!(out.depth.data[0], 0.0);
}

#[test]
fn winding_does_not_matter_and_culling_agrees() {
    let k = cam();
    let good = cuboid(Vec3::new(60.0, 40.0, 50.0));
    let mut bad = good.clone();
    for f in bad.faces.iter_mut().step_by(3) {
        f.swap(1, 2);
    }
    let pose = Pose::new(
        rot(DVec3::new(2.0, -1.0, 0.5), 1.3),
        DVec3::new(5.0, 5.0, 450.0),
    );
    let reference = render_depth(&good, &pose, &k);
    assert_eq!(render_depth(&bad, &pose, &k), reference);
    for culling in [Culling::None, Culling::Back, Culling::Auto] {
        let mut r = Renderer::with_options(RenderOptions {
            culling,
            ..RenderOptions::default()
        });
        let out = r.render(&[obj(&good, pose, 1.0)], &k, &Light::default());
        assert_eq!(out.depth, reference, "{culling:?}");
    }
    // A sphere with vertex normals but scrambled winding still culls correctly (Auto).
    let mut s = uv_sphere(40.0, 16, 32);
    for f in s.faces.iter_mut().step_by(2) {
        f.swap(0, 1);
    }
    let sp = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 400.0));
    let auto = render(&[obj(&s, sp, 1.0)], &k, &Light::default());
    let mut none = Renderer::with_options(RenderOptions {
        culling: Culling::None,
        ..RenderOptions::default()
    });
    let two_sided = none.render(&[obj(&s, sp, 1.0)], &k, &Light::default());
    assert_eq!(auto.depth, two_sided.depth);
    assert_eq!(auto.normals, two_sided.normals);
}

#[test]
fn batch_and_reuse_equal_single_renders() {
    let (b, s) = (cuboid(Vec3::new(70.0, 40.0, 50.0)), uv_sphere(30.0, 24, 48));
    let objs = scene_objects(&b, &s);
    let one = [objs[0]];
    let k = cam();
    let small = Intrinsics::new(500.0, 500.0, 111.5, 111.5, 224, 224);
    let light = Light::default();
    let jobs = [
        RenderJob {
            objects: &objs,
            k,
            light,
        },
        RenderJob {
            objects: &one,
            k: small,
            light,
        },
        RenderJob {
            objects: &objs[1..],
            k: small,
            light,
        },
    ];
    let batch = render_batch(&jobs, &RenderOptions::default());
    let mut r = Renderer::new();
    let mut out = RenderOutput::new(1, 1);
    for (job, got) in jobs.iter().zip(&batch) {
        let single = render(job.objects, &job.k, &job.light);
        r.render_into(job.objects, &job.k, &job.light, &mut out);
        for o in [got, &out] {
            assert_eq!(o.depth, single.depth);
            assert_eq!(o.labels, single.labels);
            assert_eq!(o.normals, single.normals);
            assert_eq!(o.grey, single.grey);
        }
    }
    let d = render_depth(objs[1].mesh, &objs[1].pose, &k);
    assert_eq!(d, render(&objs[1..], &k, &light).depth);
}

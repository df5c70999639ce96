//! Renderer throughput: a 224x224 template (object ~400 mm away filling the crop), a
//! 640x480 scene (object at ~700 mm), depth-only, verification's half-resolution window
//! around the scene's object, and a batch of templates on 2 threads.
//!
//! Uses T-LESS `obj_05` from the shared data folder when present, else a UV sphere with
//! a similar triangle count (a note says which). Run:
//! `cargo bench -p dcspose-vision --bench render`.

use criterion::{criterion_main, Criterion, Throughput};
use dcspose_vision::geometry::{look_at, Intrinsics, Pose};
use dcspose_vision::mesh::primitives::uv_sphere;
use dcspose_vision::mesh::{Mesh, Units};
use dcspose_vision::render::{
    can_cull_back_faces, render_batch_into, Culling, Light, RenderJob, RenderObject, RenderOptions,
    RenderOutput, Renderer,
};
use glam::DVec3;
use std::time::Duration;

/// The benchmark mesh and a label for it.
fn bench_mesh() -> (Mesh, String) {
    if let Some(m) = load_tless() {
        return m;
    }
    let m = uv_sphere(55.0, 80, 160);
    let label = format!("uv_sphere r=55 mm, {} triangles", m.faces.len());
    eprintln!("note: T-LESS obj_05 not available; benchmarking a {label}");
    (m, label)
}

fn load_tless() -> Option<(Mesh, String)> {
    let dir = dcspose_bop::data::shared_data_dir()?;
    let path = dir.join("tless/models_stl/obj_05.stl");
    if !path.is_file() {
        return None;
    }
    load_mesh_file(&path).map(|m| {
        let label = format!("T-LESS obj_05, {} triangles", m.faces.len());
        (m, label)
    })
}

/// Loads a mesh file with the `dcspose-bop` loader, printing why when it fails.
fn load_mesh_file(path: &std::path::Path) -> Option<Mesh> {
    match dcspose_bop::mesh_file::load_mesh(path, Units::Millimetre) {
        Ok(m) => Some(m),
        Err(e) => {
            eprintln!("note: {e:#}");
            None
        }
    }
}

/// A pose looking at the mesh's bounding-box centre from `dist` mm along direction `dir`.
fn view(mesh: &Mesh, dir: DVec3, dist: f64) -> Pose {
    let (lo, hi) = mesh.bounds().expect("non-empty mesh");
    let centre = ((lo + hi) * 0.5).as_dvec3();
    let eye = centre + dir.normalize() * dist;
    let up = if dir.normalize().z.abs() > 0.9 {
        DVec3::Y
    } else {
        DVec3::Z
    };
    let r = look_at(eye, centre, up);
    Pose::new(r, -(r * eye))
}

/// Focal length so the mesh's diameter spans ~90% of `size` pixels at `dist` mm.
fn template_k(mesh: &Mesh, dist: f64, size: u32) -> Intrinsics {
    let (lo, hi) = mesh.bounds().expect("non-empty mesh");
    let diameter = (hi - lo).length() as f64;
    let f = 0.9 * size as f64 * dist / diameter;
    let c = (size as f64 - 1.0) * 0.5;
    Intrinsics::new(f, f, c, c, size, size)
}

fn bench(c: &mut Criterion) {
    let (mesh, label) = bench_mesh();
    // Back-face culling is safe for closed, consistently wound meshes; else two-sided.
    let culling = if can_cull_back_faces(&mesh) {
        Culling::Back
    } else {
        Culling::Auto
    };
    eprintln!(
        "mesh: {label}; vertex normals: {}; culling: {culling:?}",
        mesh.normals.is_some()
    );
    let opts = RenderOptions {
        culling,
        ..RenderOptions::default()
    };
    let light = Light::default();
    let mut g = c.benchmark_group("render");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));

    let kt = template_k(&mesh, 400.0, 224);
    let pose_t = view(&mesh, DVec3::new(0.3, -0.5, 0.8), 400.0);
    let objs_t = [RenderObject {
        mesh: &mesh,
        pose: pose_t,
        albedo: 0.8,
    }];
    let mut r = Renderer::with_options(opts);
    let mut out = RenderOutput::new(224, 224);
    g.throughput(Throughput::Elements(1));
    g.bench_function("template_224", |b| {
        b.iter(|| r.render_into(&objs_t, &kt, &light, &mut out))
    });

    let ks = Intrinsics::primesense_vga();
    let pose_s = view(&mesh, DVec3::new(-0.2, 0.4, 1.0), 700.0);
    let objs_s = [RenderObject {
        mesh: &mesh,
        pose: pose_s,
        albedo: 0.8,
    }];
    let mut out_s = RenderOutput::new(640, 480);
    g.bench_function("scene_640x480", |b| {
        b.iter(|| r.render_into(&objs_s, &ks, &light, &mut out_s))
    });

    let mut rd = Renderer::with_options(RenderOptions {
        shading: false,
        ..opts
    });
    let mut depth = dcspose_vision::DepthImage::new(224, 224);
    g.bench_function("template_224_depth_only", |b| {
        b.iter(|| rd.render_depth_into(&objs_t, &kt, &mut depth))
    });

    // Verification's render: depth only, at half resolution, in a 160 x 160 pixel window
    // around the object of the 640 x 480 scene (an 80 x 80 image; `verify::Verifier`).
    let centre = ks.project(pose_s.t);
    let (x0, y0) = ((centre.x - 80.0).round(), (centre.y - 80.0).round());
    let kw = Intrinsics::new(
        ks.fx / 2.0,
        ks.fy / 2.0,
        (ks.cx - x0) / 2.0,
        (ks.cy - y0) / 2.0,
        80,
        80,
    );
    let mut depth_w = dcspose_vision::DepthImage::new(80, 80);
    g.bench_function("verify_window_80_depth_only", |b| {
        b.iter(|| rd.render_depth_into(&objs_s, &kw, &mut depth_w))
    });

    // A batch of 64 templates from different viewpoints on a 2-thread pool.
    let n = 64;
    let objs: Vec<[RenderObject<'_>; 1]> = (0..n)
        .map(|i| {
            let a = i as f64 * 2.399963; // golden angle
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let s = (1.0 - z * z).sqrt();
            [RenderObject {
                mesh: &mesh,
                pose: view(&mesh, DVec3::new(s * a.cos(), s * a.sin(), z), 400.0),
                albedo: 0.8,
            }]
        })
        .collect();
    let jobs: Vec<RenderJob<'_>> = objs
        .iter()
        .map(|o| RenderJob {
            objects: o,
            k: kt,
            light,
        })
        .collect();
    let mut outs: Vec<RenderOutput> = (0..n).map(|_| RenderOutput::new(224, 224)).collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("thread pool");
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function("batch64_template_224_2threads", |b| {
        b.iter(|| pool.install(|| render_batch_into(&jobs, &opts, &mut outs)))
    });
    g.finish();
}

/// The criterion group (a module so its generated function needs no doc comment).
mod group {
    #![allow(missing_docs)]
    criterion::criterion_group!(benches, super::bench);
}
criterion_main!(group::benches);

//! Point-pair voting: one part's vote over a tabletop scene (the part at 700 mm beside a
//! box, on a table, everything nearer than the table as foreground), and the model
//! description's build.
//!
//! Uses T-LESS `obj_05` from the shared data folder when present, else an L-bracket (a
//! note says which). Run: `cargo bench -p dcspose-vision --bench ppf`.

use criterion::{criterion_main, Criterion};
use dcspose_vision::geometry::{look_at, Intrinsics, Pose};
use dcspose_vision::mesh::info::mesh_info;
use dcspose_vision::mesh::primitives::cuboid;
use dcspose_vision::mesh::{Mesh, Units};
use dcspose_vision::parts::l_bracket;
use dcspose_vision::ppf::{scene_cloud, PpfModel, PpfParams, SceneCloudParams};
use dcspose_vision::render::{render, Light, RenderObject};
use glam::{DMat3, DVec3, Vec3};
use std::time::Duration;

/// The benchmark mesh and a label for it.
fn bench_mesh() -> (Mesh, String) {
    let tless = dcspose_bop::data::shared_data_dir()
        .map(|d| d.join("tless/models_stl/obj_05.stl"))
        .filter(|p| p.is_file())
        .and_then(|p| dcspose_bop::mesh_file::load_mesh(&p, Units::Millimetre).ok());
    match tless {
        Some(m) => {
            let label = format!("T-LESS obj_05, {} triangles", m.faces.len());
            (m, label)
        }
        None => {
            eprintln!("note: T-LESS obj_05 not available; benchmarking an L-bracket");
            (
                l_bracket(70.0, 50.0, 8.0, 40.0),
                "L-bracket 70x50x40".into(),
            )
        }
    }
}

fn bench(c: &mut Criterion) {
    let (part, label) = bench_mesh();
    let diameter = mesh_info(&part).expect("non-empty mesh").diameter;
    let k = Intrinsics::primesense_vga();
    let (lo, hi) = part.bounds().expect("non-empty mesh");
    let centre = ((lo + hi) * 0.5).as_dvec3();
    let r = look_at(DVec3::new(200.0, -300.0, 500.0), DVec3::ZERO, DVec3::Z);
    let pose = Pose::new(r, DVec3::new(-30.0, 10.0, 700.0) - r * centre);
    let table = cuboid(Vec3::new(3000.0, 3000.0, 2.0));
    let other = cuboid(Vec3::new(60.0, 40.0, 30.0));
    let place = |mesh, r: DMat3, t: [f64; 3]| RenderObject {
        mesh,
        pose: Pose::new(r, DVec3::from(t)),
        albedo: 1.0,
    };
    let objs = [
        RenderObject {
            mesh: &part,
            pose,
            albedo: 1.0,
        },
        place(&table, DMat3::IDENTITY, [0.0, 0.0, 760.0]),
        place(&other, DMat3::from_rotation_z(0.4), [90.0, 30.0, 740.0]),
    ];
    let out = render(&objs, &k, &Light::default());
    // Foreground: nearer than the table.
    let near = |d: &f32| u8::from((1.0..755.0).contains(d));
    let fg: Vec<u8> = out.depth.data.iter().map(near).collect();
    let mut g = c.benchmark_group("ppf");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    let params = PpfParams::default();
    g.bench_function("model_build", |b| {
        b.iter(|| PpfModel::build(&part, diameter, params).expect("model"))
    });
    let model = PpfModel::build(&part, diameter, params).expect("model");
    let cloud_params = SceneCloudParams {
        step: model.sample_step(),
        ..SceneCloudParams::default()
    };
    let (cloud, _) = scene_cloud(&out.depth, &k, &fg, None, &cloud_params);
    eprintln!(
        "part: {label}, diameter {diameter:.1} mm; model: {} points, {} pairs; scene: {} points",
        model.points().len(),
        model.pairs(),
        cloud.len()
    );
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("thread pool");
    g.bench_function("vote_tabletop_2threads", |b| {
        b.iter(|| pool.install(|| model.vote(&cloud)))
    });
    // Five poses per reference (`--ppf-peaks 5`; the default gives one).
    let five_peaks = PpfParams {
        peaks_per_ref: 5,
        ..params
    };
    g.bench_function("vote_tabletop_2threads_five_peaks", |b| {
        b.iter(|| pool.install(|| model.vote_with(&cloud, &five_peaks)))
    });
    g.finish();
}

/// The criterion group (a module so its generated function needs no doc comment).
mod group {
    #![allow(missing_docs)]
    criterion::criterion_group!(benches, super::bench);
}
criterion_main!(group::benches);

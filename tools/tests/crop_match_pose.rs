//! Crop-match-pose end to end on a project-made part (the L bracket of `vision::parts`):
//! `dcspose bank build` (coarse grid, the tiny fixture extractor), then the engine's
//! `Engine` on clean synthetic frames whose poses lie on the grid, then `dcspose
//! estimate` + `dcspose eval` on the same frames written as a BOP dataset.
//!
//! What this proves: rendering, preprocessing, extraction, bank writing and reading,
//! matching and the pose estimate agree with each other. The tiny fixture model (8x8
//! average pooling and a fixed 1x1 convolution, docs/engine.md) is not a trained network;
//! on these clutter-free frames, rendered with the template light and albedo, its features
//! are informative enough that the best match is the grid's own template (the "oracle":
//! the ground-truth template, checked explicitly). It says nothing about accuracy on real
//! or cluttered data (docs/estimate.md has those numbers). A sheet 1 mm thick on a table
//! is found through the flat parts' source alone (docs/ppf.md "Session 15").
//!
//! Needs the ONNX Runtime library (`ORT_DYLIB_PATH`, or the onnxruntime wheel in the
//! repository's `.venv`); without it the tests fail, or with `DCSPOSE_SKIP_ORT=1` print
//! "skipped" and pass (the one gate, `dcspose_engine::testing::ort_or_skip`).

use std::path::{Path, PathBuf};
use std::process::Command;

use dcspose_bop::images::{write_depth, write_mask, write_rgb};
use dcspose_bop::mesh_file::{write_models_info, write_ply};
use dcspose_bop::scene::{
    write_json, CameraEntry, GtEntry, GtInfoEntry, SceneCamera, SceneGt, SceneGtInfo, TestTarget,
};
use dcspose_engine::estimate::{
    Engine, EstimateError, EstimateOptions, MatchedPose, Refine, Search, ICP_MAX_TURN_DEG,
};
use dcspose_engine::extractor::{Extractor, ExtractorConfig, ModelContract};
use dcspose_engine::testing::ort_or_skip;
use dcspose_vision::geometry::rotation_angle_deg;
use dcspose_vision::image::{BBox, MaskImage};
use dcspose_vision::pose::{ray_rotation, TranslationMode};
use dcspose_vision::refine::IcpParams;
use dcspose_vision::render::{render, RenderObject};
use dcspose_vision::segment::{Background, SegmentParams};
use dcspose_vision::template::TemplateParams;
use dcspose_vision::viewpoints::TemplateGrid;
use dcspose_vision::{DepthImage, Intrinsics, Mesh, Pose, RgbImage};
use glam::DVec3;

const OBJ: u32 = 5;
const LEVEL: u32 = 0;
const INPLANE: u32 = 6;

fn model() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/data/models/tiny_extractor.onnx")
}

fn part() -> Mesh {
    dcspose_vision::parts::catalogue()
        .into_iter()
        .find(|p| p.obj_id == OBJ)
        .map(|p| p.mesh)
        .unwrap()
}

struct Frame {
    rgb: RgbImage,
    depth: DepthImage,
    mask: MaskImage,
    bbox: BBox,
    truth: Pose,
    template: usize,
}

impl Frame {
    /// The pipeline on this frame with its true box and mask.
    fn estimate(&self, est: &mut Engine, k: &Intrinsics, opts: &EstimateOptions) -> MatchedPose {
        est.estimate(
            &self.rgb,
            &self.depth,
            k,
            OBJ,
            Some(self.bbox),
            Some(&self.mask),
            opts,
        )
        .unwrap()
    }
}

/// The part alone (no table, no clutter) at grid template `template` seen along the ray
/// through `t`, rendered with the template light and albedo.
fn frame(mesh: &Mesh, grid: &TemplateGrid, template: usize, t: DVec3, k: &Intrinsics) -> Frame {
    let tp = TemplateParams::default();
    let truth = Pose::new(ray_rotation(t) * grid.rotation(template), t);
    let out = render(
        &[RenderObject {
            mesh,
            pose: truth,
            albedo: tp.albedo,
        }],
        k,
        &tp.light,
    );
    let mask = out.mask_of(0);
    let bbox = BBox::of_mask(&mask).unwrap();
    let rgb = grey_rgb(&out.grey);
    Frame {
        rgb,
        depth: out.depth,
        mask,
        bbox,
        truth,
        template,
    }
}

fn frames(mesh: &Mesh, grid: &TemplateGrid, k: &Intrinsics) -> Vec<Frame> {
    [
        (37, DVec3::new(40.0, -30.0, 650.0)),
        (100, DVec3::new(-120.0, 60.0, 720.0)),
        (151, DVec3::new(90.0, 80.0, 600.0)),
    ]
    .into_iter()
    .map(|(i, t)| frame(mesh, grid, i, t, k))
    .collect()
}

fn dcspose(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_dcspose"))
        .args(args)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "dcspose {args:?} failed:\n{text}");
    text
}

fn build_bank(dir: &Path, lib: &Path, level: u32, inplane: u32) -> PathBuf {
    build_bank_of(dir, lib, OBJ, &part(), level, inplane)
}

/// `dcspose bank build` of part `obj` (`mesh`) into `dir/banks`, its mesh and models
/// info into `dir/models`.
fn build_bank_of(
    dir: &Path,
    lib: &Path,
    obj: u32,
    mesh: &Mesh,
    level: u32,
    inplane: u32,
) -> PathBuf {
    let mesh_path = dir.join("models").join(format!("obj_{obj:06}.ply"));
    std::fs::create_dir_all(mesh_path.parent().unwrap()).unwrap();
    write_ply(&mesh_path, mesh).unwrap();
    write_models_info(&dir.join("models/models_info.json"), [(obj, mesh)]).unwrap();
    let bank = dir.join("banks").join(format!("obj_{obj:06}.bank"));
    let text = dcspose(&[
        "bank",
        "build",
        "--mesh",
        mesh_path.to_str().unwrap(),
        "--obj-id",
        &obj.to_string(),
        "--out",
        bank.to_str().unwrap(),
        "--model",
        model().to_str().unwrap(),
        "--level",
        &level.to_string(),
        "--inplane",
        &inplane.to_string(),
        "--ort-lib",
        lib.to_str().unwrap(),
        "--quiet",
    ]);
    let n = TemplateGrid::new(level, inplane).unwrap().num_poses();
    assert!(text.contains(&format!("{n} templates")), "{text}");
    bank
}

fn estimator(lib: &Path, bank: &Path, mesh: Option<Mesh>, grid: (u32, u32)) -> Engine {
    let mut est = Engine::new(
        extractor(lib),
        SegmentParams::default(),
        Background::FittedPlane,
    );
    assert_eq!(est.add_bank(bank, mesh).unwrap(), OBJ);
    assert_eq!(est.grid(OBJ), Some(grid));
    est
}

/// A grey render as the colour frame (the same grey in R, G and B).
fn grey_rgb(grey: &dcspose_vision::GreyImage) -> RgbImage {
    RgbImage {
        width: grey.width,
        height: grey.height,
        data: grey.data.iter().map(|&g| [g, g, g]).collect(),
    }
}

/// The tiny test extractor through ONNX Runtime at `lib`.
fn extractor(lib: &Path) -> Extractor {
    Extractor::load(&ExtractorConfig {
        library: lib.to_path_buf(),
        model: model(),
        intra_threads: 1,
        spinning: true,
        contract: ModelContract::default(),
    })
    .unwrap()
}

#[test]
fn recovers_grid_poses_through_the_whole_pipeline() {
    let Some(lib) = ort_or_skip("recovers_grid_poses_through_the_whole_pipeline") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let bank = build_bank(dir.path(), &lib, LEVEL, INPLANE);
    let mut est = estimator(&lib, &bank, None, (LEVEL, INPLANE));
    let grid = TemplateGrid::new(LEVEL, INPLANE).unwrap();
    let k = Intrinsics::primesense_vga();
    let mesh = part();
    for f in frames(&mesh, &grid, &k) {
        for masked in [true, false] {
            let opts = EstimateOptions {
                variant: if masked {
                    dcspose_engine::bank::DepthVariant::Masked
                } else {
                    dcspose_engine::bank::DepthVariant::Basic
                },
                ..EstimateOptions::default()
            };
            let mask = masked.then_some(&f.mask);
            let e = est
                .estimate(&f.rgb, &f.depth, &k, OBJ, Some(f.bbox), mask, &opts)
                .unwrap();
            // The oracle: the best match is the ground truth's own grid template.
            assert_eq!(
                e.template as usize, f.template,
                "masked {masked}: top {:?}",
                e.top
            );
            let rot = rotation_angle_deg(&e.pose.r, &f.truth.r);
            assert!(rot < 1.0, "rotation off by {rot} deg");
            let dt = (e.pose.t - f.truth.t).length();
            assert!(dt < 5.0, "masked {masked}: translation off by {dt} mm");
            assert!(e.used_depth);
        }
        // Projective distance: the box-size estimate, looser (about 2% of the distance).
        let opts = EstimateOptions {
            translation: TranslationMode::ProjectiveDistance,
            ..EstimateOptions::default()
        };
        let e = f.estimate(&mut est, &k, &opts);
        let dt = (e.pose.t - f.truth.t).length();
        assert!(
            !e.used_depth && dt < 0.03 * f.truth.t.z,
            "projective t off by {dt} mm"
        );
    }
    // Errors name what failed.
    let f = &frames(&mesh, &grid, &k)[0];
    let err = est
        .estimate(
            &f.rgb,
            &f.depth,
            &k,
            99,
            Some(f.bbox),
            None,
            &EstimateOptions::default(),
        )
        .unwrap_err();
    assert!(
        matches!(err, EstimateError::UnknownPart { obj_id: 99, .. })
            && err.to_string().contains("unknown part id 99"),
        "{err}"
    );
    let c2f = EstimateOptions {
        search: Search::CoarseToFine { k_coarse: 4 },
        ..EstimateOptions::default()
    };
    let err = est
        .estimate(&f.rgb, &f.depth, &k, OBJ, Some(f.bbox), Some(&f.mask), &c2f)
        .unwrap_err();
    assert!(err.to_string().contains("grid level >= 1"), "{err}");
    // Segmentation of a frame without depth: no support plane, so no part.
    let empty = DepthImage::new(k.width, k.height);
    let err = est
        .estimate(
            &f.rgb,
            &empty,
            &k,
            OBJ,
            None,
            None,
            &EstimateOptions::default(),
        )
        .unwrap_err();
    assert!(err.to_string().starts_with("no part found"), "{err}");
    let opts = EstimateOptions {
        refine: Refine::Icp(Default::default()),
        ..EstimateOptions::default()
    };
    let err = est
        .estimate(&f.rgb, &empty, &k, OBJ, Some(f.bbox), Some(&f.mask), &opts)
        .unwrap_err();
    assert!(err.to_string().contains("needs the part's mesh"), "{err}");
}

#[test]
fn coarse_to_fine_finds_the_exact_best_on_a_level_1_bank() {
    let Some(lib) = ort_or_skip("coarse_to_fine_finds_the_exact_best_on_a_level_1_bank") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // 142 views x 2 rolls: the coarse level is level 0's 32 views at both rolls, 64
    // candidates. Expanding all 64 must reach every template, so the plan and the exact
    // search agree whatever the features; with fewer (8) it is approximate: with the tiny
    // untrained extractor it found template 41 but not 200 (whose coarse parent scored low).
    let bank = build_bank(dir.path(), &lib, 1, 2);
    let mut est = estimator(&lib, &bank, None, (1, 2));
    let grid = TemplateGrid::new(1, 2).unwrap();
    let k = Intrinsics::primesense_vga();
    let mesh = part();
    for (i, t) in [
        (41, DVec3::new(30.0, 20.0, 640.0)),
        (200, DVec3::new(-60.0, -40.0, 700.0)),
    ] {
        let f = frame(&mesh, &grid, i, t, &k);
        let mut best = Vec::new();
        for search in [Search::Exact, Search::CoarseToFine { k_coarse: 64 }] {
            let opts = EstimateOptions {
                search,
                ..EstimateOptions::default()
            };
            let e = f.estimate(&mut est, &k, &opts);
            best.push((e.template, e.score));
        }
        assert_eq!(best[0], best[1], "exact vs coarse-to-fine for template {i}");
        assert_eq!(best[0].0 as usize, i, "{best:?}");
    }
    // ICP and its guard: from the right template ICP converges and is kept; from a wrong
    // one (forced), its result is either kept within the guard's bounds or dropped, leaving
    // exactly the template pose.
    let mut est = estimator(&lib, &bank, Some(mesh.clone()), (1, 2));
    let f = frame(&mesh, &grid, 41, DVec3::new(30.0, 20.0, 640.0), &k);
    let icp = EstimateOptions {
        refine: Refine::Icp(IcpParams::default()),
        ..EstimateOptions::default()
    };
    let e = f.estimate(&mut est, &k, &icp);
    let o = e.icp.unwrap();
    assert!(o.accepted && o.stats.pairs >= 60, "{o:?}");
    assert!(rotation_angle_deg(&e.pose.r, &f.truth.r) < 1.0);
    assert!((e.pose.t - f.truth.t).length() < 2.0, "{:?}", e.pose.t);
    for wrong in [0u32, 100, 250] {
        let forced = |refine| EstimateOptions {
            refine,
            forced_template: Some(wrong),
            ..EstimateOptions::default()
        };
        let base = f.estimate(&mut est, &k, &forced(Refine::None));
        assert_eq!(base.template, wrong);
        let e = f.estimate(&mut est, &k, &forced(Refine::Icp(IcpParams::default())));
        if e.icp.unwrap().accepted {
            assert!((e.pose.t - base.pose.t).length() <= 30.0);
            assert!(rotation_angle_deg(&e.pose.r, &base.pose.r) <= ICP_MAX_TURN_DEG);
        } else {
            assert_eq!(e.pose, base.pose);
        }
    }
}

/// Writes the frames as a one-scene BOP dataset under `root` (models/ already there).
fn write_dataset(root: &Path, frames: &[Frame], k: &Intrinsics) {
    let scene = root.join("test/000001");
    for sub in ["rgb", "depth", "mask", "mask_visib"] {
        std::fs::create_dir_all(scene.join(sub)).unwrap();
    }
    let (mut cams, mut gt, mut info, mut targets) = (
        SceneCamera::new(),
        SceneGt::new(),
        SceneGtInfo::new(),
        Vec::new(),
    );
    for (i, f) in frames.iter().enumerate() {
        let im = i as u32;
        write_rgb(&scene.join(format!("rgb/{im:06}.png")), &f.rgb).unwrap();
        write_depth(&scene.join(format!("depth/{im:06}.png")), &f.depth, 0.1).unwrap();
        write_mask(&scene.join(format!("mask/{im:06}_000000.png")), &f.mask).unwrap();
        write_mask(
            &scene.join(format!("mask_visib/{im:06}_000000.png")),
            &f.mask,
        )
        .unwrap();
        cams.insert(
            im,
            CameraEntry {
                cam_k: k.to_cam_k(),
                depth_scale: 0.1,
                cam_r_w2c: None,
                cam_t_w2c: None,
            },
        );
        gt.insert(im, vec![GtEntry::new(OBJ, &f.truth)]);
        let n = f.mask.data.iter().filter(|&&m| m != 0).count() as u64;
        info.insert(
            im,
            vec![GtInfoEntry {
                bbox_obj: f.bbox.to_array(),
                bbox_visib: f.bbox.to_array(),
                px_count_all: n,
                px_count_valid: n,
                px_count_visib: n,
                visib_fract: 1.0,
            }],
        );
        targets.push(TestTarget {
            scene_id: 1,
            im_id: im,
            obj_id: OBJ,
            inst_count: 1,
        });
    }
    write_json(&scene.join("scene_camera.json"), &cams).unwrap();
    write_json(&scene.join("scene_gt.json"), &gt).unwrap();
    write_json(&scene.join("scene_gt_info.json"), &info).unwrap();
    write_json(&root.join("test_targets_bop19.json"), &targets).unwrap();
}

/// `dcspose estimate` on the dataset at `root` with its banks, writing `out`, plus `extra`.
fn estimate(root: &Path, lib: &Path, out: &Path, extra: &[&str]) -> String {
    let (dataset, banks) = (root.to_str().unwrap(), root.join("banks"));
    let (model, lib) = (model(), lib.to_str().unwrap());
    let mut args = vec![
        "estimate",
        "--dataset",
        dataset,
        "--banks",
        banks.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "--ort-lib",
        lib,
    ];
    args.extend_from_slice(extra);
    dcspose(&args)
}

#[test]
fn bank_build_then_estimate_gives_a_csv_that_eval_scores() {
    let Some(lib) = ort_or_skip("bank_build_then_estimate_gives_a_csv_that_eval_scores") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    build_bank(root, &lib, LEVEL, INPLANE);
    let grid = TemplateGrid::new(LEVEL, INPLANE).unwrap();
    let k = Intrinsics::primesense_vga();
    let fr = frames(&part(), &grid, &k);
    write_dataset(root, &fr, &k);
    let csv = root.join("results.csv");
    let overlay = root.join("overlay");
    let text = estimate(
        root,
        &lib,
        &csv,
        &["--refine", "icp", "--overlay", overlay.to_str().unwrap()],
    );
    assert!(text.contains("3 estimates of 3 queries"), "{text}");
    let rows = dcspose_bop::results::read_results(&csv).unwrap();
    assert_eq!(rows.len(), 3);
    for (r, f) in rows.iter().zip(&fr) {
        assert!(rotation_angle_deg(&r.pose.r, &f.truth.r) < 2.0);
        assert!((r.pose.t - f.truth.t).length() < 5.0, "{:?}", r.pose.t);
        assert!(r.time > 0.0);
    }
    // The oracle (ground-truth template) run gives the same poses on these grid poses.
    let oracle = root.join("oracle.csv");
    let text = estimate(root, &lib, &oracle, &["--oracle"]);
    let orows = dcspose_bop::results::read_results(&oracle).unwrap();
    assert_eq!(orows.len(), 3, "{text}");
    for (r, f) in orows.iter().zip(&fr) {
        assert!(rotation_angle_deg(&r.pose.r, &f.truth.r) < 1.0);
    }
    let png = overlay.join("000001_000000.png");
    let img = dcspose_bop::images::read_rgb(&png).unwrap();
    assert!(
        img.data.contains(&dcspose_vision::overlay::GREEN),
        "no contour in {}",
        png.display()
    );
    let json = root.join("eval.json");
    let text = dcspose(&[
        "eval",
        "--dataset",
        root.to_str().unwrap(),
        "--results",
        csv.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
        "--unseen",
        "5",
    ]);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(report.is_object(), "{text}");
    assert!(text.contains('5'), "{text}");
}

/// `Engine::detect` with no box: two brackets (grid poses) in front of a dark backdrop
/// plane are proposed, verified and returned as two instances at their true poses, with
/// high verification scores, ranked nearest first on request; the backdrop alone gives
/// no instance. The same verification in the ground-truth-box mode picks the true
/// template. Point-pair voting within each proposal's blob finds both where voting over
/// the whole frame, held to one cluster, finds one; the whole frame's vote deferred to
/// what the first joint selection leaves finds the same over fewer points.
#[test]
fn detect_finds_every_bracket_without_a_box() {
    use dcspose_engine::detect::DetectOptions;
    use dcspose_engine::pool::{PoolOptions, Sources};
    use dcspose_vision::ppf::PpfParams;
    use dcspose_vision::rank::Strategy;
    let Some(lib) = ort_or_skip("detect_finds_every_bracket_without_a_box") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let bank = build_bank(dir.path(), &lib, LEVEL, INPLANE);
    let mesh = part();
    let mut est = estimator(&lib, &bank, Some(mesh.clone()), (LEVEL, INPLANE));
    let grid = TemplateGrid::new(LEVEL, INPLANE).unwrap();
    let k = Intrinsics::primesense_vga();
    let tp = TemplateParams::default();
    let backdrop = dcspose_vision::mesh::primitives::cuboid(glam::Vec3::new(3000.0, 3000.0, 2.0));
    let wall = Pose::new(glam::DMat3::IDENTITY, DVec3::new(0.0, 0.0, 1000.0));
    let truths: Vec<Pose> = [
        (37, DVec3::new(-90.0, -20.0, 650.0)),
        (100, DVec3::new(110.0, 40.0, 720.0)),
    ]
    .iter()
    .map(|&(i, t)| Pose::new(ray_rotation(t) * grid.rotation(i), t))
    .collect();
    let scene = |with_parts: bool| {
        let mut objs = vec![RenderObject {
            mesh: &backdrop,
            pose: wall,
            albedo: 0.0,
        }];
        if with_parts {
            objs.extend(truths.iter().map(|&pose| RenderObject {
                mesh: &mesh,
                pose,
                albedo: tp.albedo,
            }));
        }
        let out = render(&objs, &k, &tp.light);
        let rgb = grey_rgb(&out.grey);
        let m = out.mask_of(1);
        (rgb, out.depth, m)
    };
    let (rgb, depth, mask0) = scene(true);
    let opts = DetectOptions {
        top_k: 5,
        strategy: Strategy::Nearest,
        ..DetectOptions::default()
    };
    let det = est.detect(&rgb, &depth, &k, None, &[], &opts).unwrap();
    assert_eq!(det.instances.len(), 2, "{:?}", det.instances);
    // Nearest first: the bracket at 650 mm.
    for (inst, truth) in det.instances.iter().zip(&truths) {
        assert_eq!(inst.obj_id, OBJ);
        assert!(inst.score > 0.8, "{inst:?}");
        let (dr, dt) = (
            rotation_angle_deg(&inst.pose.r, &truth.r),
            (inst.pose.t - truth.t).length(),
        );
        assert!(
            dr < 1.0 && dt < 5.0,
            "rotation {dr} deg, translation {dt} mm: {inst:?}"
        );
    }
    // The screened search (every template pooled, 8 rescored exactly) finds the same
    // instances.
    let found = |d: &dcspose_engine::detect::Detection| -> Vec<(u32, u32)> {
        d.instances.iter().map(|i| (i.obj_id, i.template)).collect()
    };
    let o = DetectOptions {
        estimate: EstimateOptions {
            search: Search::Screen { n: 8 },
            ..opts.estimate
        },
        ..opts.clone()
    };
    let d = est.detect(&rgb, &depth, &k, None, &[], &o).unwrap();
    assert_eq!(found(&d), found(&det));
    // With `defer_whole_area` the whole area votes after the first joint selection, on
    // what its instances leave (docs/ppf.md "Session 21"): the same two instances as when
    // it votes first (the default), over fewer scene points, as the two brackets the
    // blobs found are explained.
    let later = DetectOptions {
        pool: PoolOptions {
            defer_whole_area: true,
            ..opts.pool
        },
        ..opts.clone()
    };
    let deferred = est.detect(&rgb, &depth, &k, None, &[], &later).unwrap();
    assert_eq!(found(&deferred), found(&det));
    for (a, b) in deferred.instances.iter().zip(&det.instances) {
        assert!((a.pose.t - b.pose.t).length() < 2.0, "{a:?} {b:?}");
    }
    // The blobs' votes alone, to tell the whole area's share of each count.
    let blobs_only = DetectOptions {
        pool: PoolOptions {
            sources: Sources {
                ppf: false,
                ..opts.pool.sources
            },
            ..opts.pool
        },
        ..opts.clone()
    };
    let b = est
        .detect(&rgb, &depth, &k, None, &[], &blobs_only)
        .unwrap();
    let blob_points = b.timings.ppf_points as i64;
    let whole_first = det.timings.ppf_points as i64 - blob_points;
    let whole_deferred = deferred.timings.ppf_points as i64 - blob_points;
    assert!(
        whole_first > 0 && (0..whole_first / 4).contains(&whole_deferred),
        "whole-area points: deferred {whole_deferred}, first {whole_first} (blobs {blob_points})"
    );
    // The ground-truth-box mode with the same verification.
    let bbox = BBox::of_mask(&mask0).unwrap();
    let (inst, _) = est
        .estimate_verified(&rgb, &depth, &k, &[OBJ], bbox, &mask0, &opts)
        .unwrap()
        .unwrap();
    assert_eq!(inst.template, 37);
    assert!(inst.score > 0.8, "{inst:?}");
    // Point pairs alone, one cluster and one refinement per part and vote: over the whole
    // frame the two brackets' votes compete and one instance comes out. A second round
    // votes only on pieces that border what the first one explained (docs/ppf.md
    // "Session 18"): the other bracket stands apart, so it changes nothing. Within each
    // proposal's blob each bracket keeps its own peak, and both are found.
    let ppf_only = |scene: bool, blobs: bool, rounds: u32| DetectOptions {
        pool: PoolOptions {
            sources: Sources {
                templates: false,
                ppf: scene,
                ppf_proposals: blobs,
                flat: false,
            },
            ppf: PpfParams {
                max_hypotheses: 1,
                ..PpfParams::default()
            },
            refine_per_part: 1,
            proposal_hypotheses: 1,
            proposal_refine: 1,
            rounds,
            ..PoolOptions::default()
        },
        estimate: EstimateOptions {
            refine: Refine::Icp(IcpParams::default()),
            ..opts.estimate
        },
        ..opts.clone()
    };
    let whole = est
        .detect(&rgb, &depth, &k, None, &[], &ppf_only(true, false, 1))
        .unwrap();
    assert_eq!(whole.instances.len(), 1, "{:?}", whole.instances);
    let twice = est
        .detect(&rgb, &depth, &k, None, &[], &ppf_only(true, false, 2))
        .unwrap();
    assert_eq!(twice.instances.len(), 1, "{:?}", twice.instances);
    assert_eq!(twice.instances[0].pose, whole.instances[0].pose);
    let blobs = est
        .detect(&rgb, &depth, &k, None, &[], &ppf_only(false, true, 1))
        .unwrap();
    assert_eq!(blobs.instances.len(), 2, "{:?}", blobs.instances);
    for (inst, truth) in blobs.instances.iter().zip(&truths) {
        let dr = rotation_angle_deg(&inst.pose.r, &truth.r);
        let dt = (inst.pose.t - truth.t).length();
        assert!(dr < 2.0 && dt < 5.0, "{dr} deg, {dt} mm: {inst:?}");
    }
    let (rgb, depth, _) = scene(false);
    let det = est.detect(&rgb, &depth, &k, None, &[], &opts).unwrap();
    assert!(det.instances.is_empty(), "{:?}", det.instances);
    assert_eq!(det.proposals, 0);
}

/// The flat parts' source (docs/ppf.md "Session 15"): a 1 mm sheet on a table, below the
/// foreground's least height, is found by the flat source alone, at its pose (the outline fit
/// turns it within the table's plane to well under half the bank's 30-degree in-plane
/// step, where the nearest template is 10 degrees off); without
/// that source nothing is found, and the bare table gives nothing either way.
#[test]
fn a_sheet_the_depth_cannot_see_is_found_by_its_colour_region() {
    let Some(lib) = ort_or_skip("a_sheet_the_depth_cannot_see_is_found_by_its_colour_region")
    else {
        return;
    };
    use dcspose_engine::detect::DetectOptions;
    use dcspose_engine::pool::{PoolOptions, Sources};
    use dcspose_vision::mesh::primitives::cuboid;
    use glam::{DMat3, Vec3};
    const SHEET: u32 = 7;
    let dir = tempfile::tempdir().unwrap();
    let sheet = cuboid(Vec3::new(90.0, 60.0, 1.0));
    let bank = build_bank_of(dir.path(), &lib, SHEET, &sheet, 0, 12);
    let mut est = Engine::new(
        extractor(&lib),
        SegmentParams::default(),
        Background::FittedPlane,
    );
    assert_eq!(est.add_bank(&bank, Some(sheet.clone())).unwrap(), SHEET);
    let k = Intrinsics::primesense_vga();
    let tp = TemplateParams::default();
    // The table's top face at 700 mm, facing the camera; the sheet on it, turned 20
    // degrees about the table's normal (between two of the bank's 30-degree turns).
    let table = cuboid(Vec3::new(3000.0, 3000.0, 2.0));
    let table_pose = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 701.0));
    let truth = Pose::new(
        DMat3::from_rotation_z(20f64.to_radians()),
        DVec3::new(30.0, -20.0, 699.5),
    );
    let scene = |with_sheet: bool| {
        let mut objs = vec![RenderObject {
            mesh: &table,
            pose: table_pose,
            albedo: 0.35,
        }];
        if with_sheet {
            objs.push(RenderObject {
                mesh: &sheet,
                pose: truth,
                albedo: tp.albedo,
            });
        }
        let out = render(&objs, &k, &tp.light);
        let rgb = grey_rgb(&out.grey);
        (rgb, out.depth)
    };
    let (rgb, depth) = scene(true);
    let opts = DetectOptions::default();
    assert!(opts.pool.sources.flat, "the flat source is on by default");
    let det = est.detect(&rgb, &depth, &k, None, &[], &opts).unwrap();
    assert_eq!(det.proposals, 0, "the depth proposes nothing");
    let inst = det
        .instances
        .iter()
        .find(|i| i.obj_id == SHEET)
        .unwrap_or_else(|| panic!("the sheet is not found: {:?}", det.instances));
    assert!(inst.flat, "{inst:?}");
    assert!(inst.score > 0.8, "{inst:?}");
    // A rectangle: its pose is known up to a half turn about its normal (and a flip).
    let r = truth.r.transpose() * inst.pose.r;
    let normal_tilt = r.z_axis.z.abs().acos().to_degrees();
    let turn = r.x_axis.y.atan2(r.x_axis.x).to_degrees().rem_euclid(180.0);
    let turn = turn.min(180.0 - turn);
    let dt = (inst.pose.t - truth.t).length();
    assert!(
        normal_tilt < 5.0 && turn < 8.0 && dt < 5.0,
        "tilt {normal_tilt}, turn {turn}, {dt} mm: {inst:?}"
    );
    // Without the flat source the sheet is not found.
    let mut off = opts.clone();
    off.pool = PoolOptions {
        sources: Sources {
            flat: false,
            ..opts.pool.sources
        },
        ..opts.pool
    };
    let det = est.detect(&rgb, &depth, &k, None, &[], &off).unwrap();
    assert!(
        det.instances.iter().all(|i| i.obj_id != SHEET),
        "{:?}",
        det.instances
    );
    // The bare table: nothing.
    let (rgb, depth) = scene(false);
    let det = est.detect(&rgb, &depth, &k, None, &[], &opts).unwrap();
    assert!(det.instances.is_empty(), "{:?}", det.instances);
}

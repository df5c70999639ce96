//! End to end through the daemon on a tray (issue 18, "what it must show"): a recorded
//! three-frame scene of a tray on a table (walls 100 mm high) replayed by the hal replay
//! camera, the daemon core with the real engine in its default locate mode (`auto`: every
//! part has its mesh, so `detect`), the tray taught as the reference background
//! (`[pipeline.segmentation] background = "reference"`, the empty tray's depth PNG), hal's
//! simulated GPIO and the PLC socket:
//! - the empty tray gives `failed`/`empty` and GPIO ng (its walls are background);
//! - a pile of three brackets, touching and overlapping in the image, gives `ok` with the
//!   instances ranked nearest first, each accepted instance within 3 degrees and 8 mm of a
//!   different bracket, the top-level pose the first's, and GPIO ok;
//! - parts that are not configured (a shaft and a corner plate) in the tray give no `ok`
//!   and GPIO ng;
//! - in segment mode (verified: the part has its mesh) no frame gives a wrong `ok`;
//! - with the part's acceptance calibration beside its bank the instances are the same
//!   and their scores are the calibration's confidences of the raw scores.

use std::path::Path;

use dcspose_bop::images::{write_depth, write_rgb};
use dcspose_bop::mesh_file::write_ply;
use dcspose_bop::scene::{write_json, CameraEntry, SceneCamera};
use dcspose_engine::bank::Bank;
use dcspose_engine::calibration::{confidence, path_beside, Calibration, Evidence, FORMAT};
use dcspose_tests::{
    checked_config, fast_settings, make_bank, ort_library, part_mesh, pose_of, replay_scene, start,
    tiny_model, Client,
};
use dcspose_tests::{OBJ, PART};
use dcspose_vision::geometry::rotation_angle_deg;
use dcspose_vision::mesh::primitives::cuboid;
use dcspose_vision::mesh::Mesh;
use dcspose_vision::pose::ray_rotation;
use dcspose_vision::render::{render, RenderObject};
use dcspose_vision::template::TemplateParams;
use dcspose_vision::viewpoints::TemplateGrid;
use dcspose_vision::{Intrinsics, Pose, RgbImage};
use glam::{DMat3, DVec3, Vec3};
use serde_json::Value;

/// The pile: (grid template, position in mm), brackets close enough to touch in the image.
const PILE: [(usize, [f64; 3]); 3] = [
    (37, [-45.0, -10.0, 905.0]),
    (100, [30.0, 15.0, 930.0]),
    (12, [-5.0, 70.0, 915.0]),
];

/// Depth scale of the recording's PNGs (0.1 mm a count, as BOP's PrimeSense scenes).
const DEPTH_SCALE: f64 = 0.1;

/// A mesh at a position, not turned.
fn placed(mesh: &Mesh, t: [f64; 3]) -> RenderObject<'_> {
    RenderObject {
        mesh,
        pose: Pose::new(DMat3::IDENTITY, DVec3::from(t)),
        albedo: 0.3,
    }
}

/// Writes `dir/scene` (frame 0: the empty tray; 1: the pile; 2: parts that are not
/// configured) and `dir/part.ply`; returns the pile's true poses.
fn record(dir: &Path, grid: &TemplateGrid) -> Vec<Pose> {
    let k = Intrinsics::primesense_vga();
    let bracket = part_mesh();
    write_ply(&dir.join("part.ply"), &bracket).unwrap();
    let truths: Vec<Pose> = PILE
        .iter()
        .map(|&(i, t)| {
            let t = DVec3::from(t);
            Pose::new(ray_rotation(t) * grid.rotation(i), t)
        })
        .collect();
    let catalogue = dcspose_vision::parts::catalogue();
    let other = |id: u32| {
        catalogue
            .iter()
            .find(|p| p.obj_id == id)
            .expect("catalogue part")
            .mesh
            .clone()
    };
    let (shaft, plate) = (other(4), other(6));
    // A table at 1 m and a 300 x 240 mm tray on it, its walls 100 mm high and 10 thick.
    let table = cuboid(Vec3::new(3000.0, 3000.0, 10.0));
    let side = cuboid(Vec3::new(10.0, 250.0, 100.0));
    let end = cuboid(Vec3::new(310.0, 10.0, 100.0));
    let tray = [
        placed(&table, [0.0, 0.0, 1005.0]),
        placed(&side, [-150.0, 0.0, 950.0]),
        placed(&side, [150.0, 0.0, 950.0]),
        placed(&end, [0.0, -120.0, 950.0]),
        placed(&end, [0.0, 120.0, 950.0]),
    ];
    let tp = TemplateParams::default();
    let turned = |mesh, r: DMat3, t: [f64; 3]| RenderObject {
        mesh,
        pose: Pose::new(r, DVec3::from(t)),
        albedo: tp.albedo,
    };
    let frames: [Vec<RenderObject>; 3] = [
        vec![],
        truths
            .iter()
            .map(|&pose| RenderObject {
                mesh: &bracket,
                pose,
                albedo: tp.albedo,
            })
            .collect(),
        vec![
            turned(
                &shaft,
                DMat3::from_rotation_y(std::f64::consts::FRAC_PI_2),
                [-40.0, 0.0, 975.0],
            ),
            turned(&plate, DMat3::from_rotation_z(0.4), [60.0, 40.0, 990.0]),
        ],
    ];
    let scene = dir.join("scene");
    let mut cam = SceneCamera::new();
    for (im, parts) in frames.into_iter().enumerate() {
        let mut objs = tray.to_vec();
        objs.extend(parts);
        let out = render(&objs, &k, &tp.light);
        let rgb = RgbImage {
            width: k.width,
            height: k.height,
            data: out.grey.data.iter().map(|&g| [g, g, g]).collect(),
        };
        write_rgb(&scene.join(format!("rgb/{im:06}.png")), &rgb).unwrap();
        write_depth(
            &scene.join(format!("depth/{im:06}.png")),
            &out.depth,
            DEPTH_SCALE,
        )
        .unwrap();
        let entry = CameraEntry {
            cam_k: k.to_cam_k(),
            depth_scale: DEPTH_SCALE,
            cam_r_w2c: None,
            cam_t_w2c: None,
        };
        cam.insert(im as u32, entry);
    }
    write_json(&scene.join("scene_camera.json"), &cam).unwrap();
    truths
}

/// The config of a daemon on the recording in `dir`, in the default locate mode, with the
/// empty tray (frame 0) as the reference background.
fn config(dir: &Path, lib: &Path, bank: &Path, pipeline: &str) -> dcspose_config::Config {
    let text = format!(
        "[camera]\nbackend = \"replay\"\npath = \"{scene}\"\n\
         [model]\npath = \"{model}\"\nonnxruntime = \"{lib}\"\nthreads = 1\n\
         [socket]\npath = \"{socket}\"\n\
         [journal]\npath = \"{journal}\"\n\
         [pipeline]\nrank = \"nearest\"\ntop-k = 5\n{pipeline}\n\
         [pipeline.segmentation]\nbackground = \"reference\"\nreference = \"{reference}\"\n\
         reference-depth-scale = {DEPTH_SCALE}\n\
         [[parts]]\nname = \"{PART}\"\nobj-id = {OBJ}\nbank = \"{bank}\"\nmesh = \"{mesh}\"\n",
        scene = dir.join("scene").display(),
        model = tiny_model().display(),
        lib = lib.display(),
        socket = dir.join("dcsposed.sock").display(),
        journal = dir.join("journal.bin").display(),
        reference = dir.join("scene/depth/000000.png").display(),
        bank = bank.display(),
        mesh = dir.join("part.ply").display(),
    );
    checked_config(dir, &text)
}

/// Writes the acceptance calibration of `bank` (its part, its fingerprint) at `threshold`.
fn write_calibration(bank: &Path, threshold: f32) {
    let b = Bank::open(bank, None).unwrap();
    Calibration {
        format: FORMAT,
        obj_id: OBJ,
        bank_fingerprint: b.fingerprint(),
        threshold,
        target_precision: 0.995,
        ppf_max_points: None,
        evidence: Evidence {
            images: 0,
            positives: 0,
            negatives: 0,
            positives_accepted: 0,
            negatives_accepted: 0,
            highest_negative: 0.0,
            seed: 0,
            rule: "fixed by tests/tests/pile.rs".into(),
            highest_negative_at: None,
            ppf_cap: None,
        },
    }
    .write(&path_beside(bank))
    .unwrap();
}

/// The pile's instances: every one at or above the threshold is a different bracket
/// (within 3 degrees and 8 mm), at least two are, they come nearest first, the
/// top-level pose is the first's, and at least one is pickable (each pickable one
/// accepted and at least 80 % visible).
fn assert_pile(res: &Value, truths: &[Pose], accept: f64) {
    let inst = res["instances"]
        .as_array()
        .unwrap_or_else(|| panic!("{res}"));
    let mut found = vec![false; truths.len()];
    let mut last_z = f64::NEG_INFINITY;
    for i in inst {
        assert_eq!(i["part"], PART, "{i}");
        let p = pose_of(i);
        assert!(p.t.z >= last_z - 1e-6, "not nearest first: {res}");
        last_z = p.t.z;
        if i["score"].as_f64().unwrap() < accept {
            continue;
        }
        let hit = truths
            .iter()
            .position(|t| rotation_angle_deg(&p.r, &t.r) < 3.0 && (p.t - t.t).length() < 8.0);
        let Some(j) = hit else {
            panic!("an accepted instance is no bracket of the pile: {i}\n{res}");
        };
        assert!(!found[j], "bracket {j} reported twice: {res}");
        found[j] = true;
    }
    let n = found.iter().filter(|&&f| f).count();
    assert!(n >= 2, "{n} of 3 brackets accepted: {res}");
    // Picks: a pickable instance is accepted and mostly visible; the pile has one.
    let mut picks = 0;
    for i in inst.iter().filter(|i| i["pickable"] == true) {
        picks += 1;
        assert!(i["score"].as_f64().unwrap() >= accept, "{i}");
        assert!(i["visible"].as_f64().unwrap() >= 0.8, "{i}");
    }
    assert!(picks >= 1, "no pickable instance: {res}");
    assert_eq!(res["pose"], inst[0]["pose"], "{res}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_pile_in_a_taught_tray_gives_verified_ranked_instances_an_empty_tray_empty() {
    let Some(lib) = ort_library() else { return };
    let dir = tempfile::tempdir().unwrap();
    let grid = TemplateGrid::new(0, 6).unwrap();
    let truths = record(dir.path(), &grid);
    let bank = make_bank(dir.path(), &grid, &lib);
    let cfg = config(dir.path(), &lib, &bank, "");
    let settings = fast_settings(&cfg);

    // Without a calibration the pile's instances carry their raw verification scores.
    let h = start(&settings, replay_scene(dir.path()), &cfg).await;
    let mut c = Client::subscriber(&h.socket).await;
    c.trigger(1).await; // the replay's first frame: the empty tray
    let raw = c.trigger(2).await;
    h.running.stop().await;

    // The installation's acceptance calibration beside the bank (a fixed threshold here:
    // `dcspose calibrate accept` needs the full extractor; docs/calibration.md): the
    // daemon reports each instance's confidence, the threshold mapped to the accept value.
    let threshold = 0.6;
    write_calibration(&bank, threshold);
    let h = start(&settings, replay_scene(dir.path()), &cfg).await;
    let mut c = Client::subscriber(&h.socket).await;

    // The empty tray: its walls are the taught background, nothing is proposed.
    let res = c.trigger(1).await;
    assert_eq!(
        (&res["status"], &res["reason"]),
        (&"failed".into(), &"empty".into()),
        "{res}"
    );
    let (ok, ng, n) = h.lines_since(0);
    assert!(ng && !ok, "{:?}", h.gpio.log());

    // The pile: ok from the best, ranked, verified.
    let res = c.trigger(2).await;
    assert_eq!(res["status"], "ok", "{res}");
    assert_pile(&res, &truths, cfg.pipeline.accept_score.value());
    let (cal, raw) = (
        res["instances"].as_array().unwrap(),
        raw["instances"].as_array().unwrap(),
    );
    assert_eq!(cal.len(), raw.len(), "{res}\n{raw:?}");
    for (c, r) in cal.iter().zip(raw) {
        assert_eq!(
            c["pose"], r["pose"],
            "the same instances, in the same order"
        );
        let want = confidence(r["score"].as_f64().unwrap() as f32, threshold);
        let got = c["score"].as_f64().unwrap() as f32;
        assert!(
            (got - want).abs() < 1e-3,
            "confidence {got}, want {want}: {c}"
        );
    }
    let (ok, ng, n) = h.lines_since(n);
    assert!(ok && !ng, "{:?}", h.gpio.log());

    // Parts that are not configured: never ok.
    let res = c.trigger(3).await;
    assert_ne!(res["status"], "ok", "{res}");
    let (ok, ng, _) = h.lines_since(n);
    assert!(ng && !ok, "{:?}", h.gpio.log());
    h.running.stop().await;

    // Segment mode, verified (the part has its mesh): one pose from the largest blob,
    // refined and judged by the verification; whatever the blob, never a wrong ok.
    let cfg = config(dir.path(), &lib, &bank, "locate = \"segment\"");
    let h = start(&settings, replay_scene(dir.path()), &cfg).await;
    let mut c = Client::subscriber(&h.socket).await;
    for id in 4..7 {
        let res = c.trigger(id).await;
        if res["status"] == "ok" {
            let p = pose_of(&res);
            let right = truths
                .iter()
                .any(|t| rotation_angle_deg(&p.r, &t.r) < 3.0 && (p.t - t.t).length() < 8.0);
            assert!(right && id == 5, "segment mode: a wrong ok: {res}");
        }
    }
    h.running.stop().await;
}

//! End to end through the daemon in detect mode (issue 11, item 5): a recorded two-frame
//! scene (two brackets at grid poses in front of a dark board, then the board alone)
//! replayed by the hal replay camera, the daemon core with the real engine
//! (`[pipeline] locate = "detect"`), hal's simulated GPIO and the PLC socket: the first
//! trigger gives both instances ranked as configured, the top-level pose being the
//! best's, and GPIO ok (or ng with a threshold above the best's score); the empty board
//! gives `failed`/`empty` and ng. Both the `empty` and the `ng` trigger are captured, the
//! `ng` one with a BOP results row per instance. `rank-frame = "base"` with an
//! eye-to-hand `[robot]` cell ranks along the base's up, the opposite order of the same
//! direction read in the camera frame; with the cell every instance carries its own base
//! pose (issue 18, item 5).

use std::path::Path;

use dcspose_bop::mesh_file::write_ply;
use dcspose_bop::scene::{write_json, SceneCamera};
use dcspose_tests::{
    checked_config, fast_settings, make_bank, ort_library, part_mesh, pose_of, replay_scene, start,
    tiny_model, write_frame, Client, OBJ, PART,
};
use dcspose_vision::geometry::rotation_angle_deg;
use dcspose_vision::mesh::primitives::cuboid;
use dcspose_vision::pose::ray_rotation;
use dcspose_vision::render::{render, RenderObject};
use dcspose_vision::template::TemplateParams;
use dcspose_vision::viewpoints::TemplateGrid;
use dcspose_vision::{Intrinsics, Pose, RgbImage};
use glam::{DMat3, DVec3, Vec3};
use serde_json::Value;

/// The two brackets: (grid template, position in mm); the first is the nearer.
const PLACED: [(usize, [f64; 3]); 2] = [(37, [-90.0, -20.0, 650.0]), (100, [110.0, 40.0, 720.0])];

/// Writes `dir/scene` (frame 0: both brackets and the board; frame 1: the board only) and
/// `dir/part.ply`; returns the true poses in [`PLACED`] order.
fn record(dir: &Path, grid: &TemplateGrid) -> Vec<Pose> {
    let k = Intrinsics::primesense_vga();
    let mesh = part_mesh();
    write_ply(&dir.join("part.ply"), &mesh).unwrap();
    let truths: Vec<Pose> = PLACED
        .iter()
        .map(|&(i, t)| {
            let t = DVec3::from(t);
            Pose::new(ray_rotation(t) * grid.rotation(i), t)
        })
        .collect();
    let board = cuboid(Vec3::new(3000.0, 3000.0, 2.0));
    let tp = TemplateParams::default();
    let scene = dir.join("scene");
    let mut cam = SceneCamera::new();
    for (im, with_parts) in [(0u32, true), (1, false)] {
        let mut objs = vec![RenderObject {
            mesh: &board,
            pose: Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 1000.0)),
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
        let rgb = RgbImage {
            width: k.width,
            height: k.height,
            data: out.grey.data.iter().map(|&g| [g, g, g]).collect(),
        };
        write_frame(&scene, im, &rgb, &out.depth, &k, &mut cam);
    }
    write_json(&scene.join("scene_camera.json"), &cam).unwrap();
    truths
}

/// The config text of a detect-mode daemon on the recording in `dir`.
fn config(dir: &Path, lib: &Path, bank: &Path, pipeline: &str) -> dcspose_config::Config {
    let text = format!(
        "[camera]\nbackend = \"replay\"\npath = \"{scene}\"\n\
         [model]\npath = \"{model}\"\nonnxruntime = \"{lib}\"\nthreads = 1\n\
         [socket]\npath = \"{socket}\"\n\
         [journal]\npath = \"{journal}\"\n\
         [capture]\nenabled = true\ndir = \"{captures}\"\n\
         [pipeline]\nlocate = \"detect\"\ntop-k = 5\n{pipeline}\n\
         [[parts]]\nname = \"{PART}\"\nobj-id = {OBJ}\nbank = \"{bank}\"\nmesh = \"{mesh}\"\n",
        scene = dir.join("scene").display(),
        model = tiny_model().display(),
        lib = lib.display(),
        socket = dir.join("dcsposed.sock").display(),
        journal = dir.join("journal.bin").display(),
        captures = dir.join("captures").display(),
        bank = bank.display(),
        mesh = dir.join("part.ply").display(),
    );
    checked_config(dir, &text)
}

/// Asserts that the instances of `res` are the brackets of `order` (indices into
/// `truths`), within 2 degrees and 6 mm, and that the top-level pose is the first's.
fn assert_instances(res: &Value, truths: &[Pose], order: [usize; 2]) {
    let inst = res["instances"]
        .as_array()
        .unwrap_or_else(|| panic!("{res}"));
    assert_eq!(inst.len(), 2, "{res}");
    for (i, &want) in inst.iter().zip(&order) {
        assert_eq!(i["part"], PART, "{i}");
        let p = pose_of(i);
        let (dr, dt) = (
            rotation_angle_deg(&p.r, &truths[want].r),
            (p.t - truths[want].t).length(),
        );
        assert!(
            dr < 2.0 && dt < 6.0,
            "bracket {want}: {dr} deg, {dt} mm: {i}"
        );
        let b = i["box"].as_array().unwrap();
        assert!(
            b[2].as_i64().unwrap() > 10 && b[3].as_i64().unwrap() > 10,
            "{i}"
        );
        assert!(i["match_score"].as_f64().unwrap() > 0.0, "{i}");
    }
    assert_eq!(res["pose"], inst[0]["pose"], "{res}");
    assert_eq!(res["score"], inst[0]["score"], "{res}");
    assert_eq!(res["part"], PART);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn detect_mode_ranks_instances_and_drives_gpio_from_the_best() {
    let Some(lib) = ort_library() else { return };
    let dir = tempfile::tempdir().unwrap();
    let grid = TemplateGrid::new(0, 6).unwrap();
    let truths = record(dir.path(), &grid);
    let bank = make_bank(dir.path(), &grid, &lib);

    // Nearest first: the bracket at 650 mm, then the one at 720 mm; ok on the GPIO.
    let cfg = config(dir.path(), &lib, &bank, "rank = \"nearest\"");
    let settings = fast_settings(&cfg);
    let h = start(&settings, replay_scene(dir.path()), &cfg).await;
    let mut c = Client::subscriber(&h.socket).await;
    let res = c.trigger(1).await;
    assert_eq!(res["status"], "ok", "{res}");
    assert_instances(&res, &truths, [0, 1]);
    assert!(res["score"].as_f64().unwrap() >= 0.6, "{res}");
    // The best score of any instance (the nearest is not always the best scored).
    let best = res["instances"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["score"].as_f64().unwrap())
        .fold(0.0, f64::max);
    let (ok, ng, n) = h.lines_since(0);
    assert!(ok && !ng, "{:?}", h.gpio.log());
    // The board alone: nothing proposed, `empty`, ng.
    let res = c.trigger(2).await;
    assert_eq!(
        (&res["status"], &res["reason"]),
        (&"failed".into(), &"empty".into()),
        "{res}"
    );
    assert!(res.get("instances").is_none(), "{res}");
    let (ok, ng, _) = h.lines_since(n);
    assert!(ng && !ok, "{:?}", h.gpio.log());
    h.running.stop().await;

    // Highest along +x first (the farther bracket, at x = 110), and a threshold above
    // every instance's score: ng with the instances listed. The point pairs find these
    // noise-free brackets exactly (score 1.0, the scale's top, which no threshold
    // exceeds), so this run takes the templates' poses alone, a hair below it.
    assert!(best > 0.6, "{best}");
    let pipeline = "rank = \"highest\"\nrank-direction = [1.0, 0.0, 0.0]\n\
                    hypotheses = [\"templates\"]\naccept-score = 1.0";
    let cfg = config(dir.path(), &lib, &bank, pipeline);
    let settings = dcspose_daemon::settings::Settings::from_config(&cfg);
    let h = start(&settings, replay_scene(dir.path()), &cfg).await;
    let mut c = Client::subscriber(&h.socket).await;
    let res = c.trigger(3).await;
    assert_eq!(res["status"], "ng", "{res}");
    assert!(
        res["instances"]
            .as_array()
            .unwrap()
            .iter()
            .all(|i| i["score"].as_f64().unwrap() < 1.0),
        "{res}"
    );
    assert_instances(&res, &truths, [1, 0]);
    let (ok, ng, _) = h.lines_since(0);
    assert!(ng && !ok, "{:?}", h.gpio.log());
    h.running.stop().await;

    // Captures: one scene folder per start (im_id = seq); the first holds the `empty`
    // frame (no estimate), the second the `ng` one with both instances as rows.
    let caps = dir.path().join("captures");
    // A stop gives the capture writer 3 s to finish what is queued and then leaves it
    // running (docs/captures.md); on a loaded machine it may still be writing here.
    let written = |p: &Path| {
        let until = std::time::Instant::now() + std::time::Duration::from_secs(30);
        while !p.is_file() && std::time::Instant::now() < until {
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        assert!(p.is_file(), "{} was not written", p.display());
    };
    written(&caps.join("000001/depth/000001.png"));
    written(&caps.join("000002/captures.jsonl"));
    let read = |scene: &str| {
        dcspose_bop::results::read_results(&caps.join(scene).join("estimates.csv")).unwrap()
    };
    assert!(read("000001").is_empty());
    let rows = read("000002");
    assert_eq!(rows.len(), 2, "{rows:?}");
    for (row, want) in rows.iter().zip([1, 0]) {
        // The second start continues the journal's numbering: seq 2.
        assert_eq!((row.im_id, row.obj_id), (2, OBJ));
        assert!((row.pose.t - truths[want].t).length() < 6.0, "{row:?}");
    }

    // rank-frame = "base": the base's up [0, 0, 1] with a camera turned about its y axis
    // (ZYX 0, 90, 0: base z = camera -x) ranks the bracket at the smaller camera x first;
    // the same direction read in the camera frame ranks the farther one (720 mm) first.
    for (frame, want) in [("camera", [1, 0]), ("base", [0, 1])] {
        let pipeline = format!(
            "rank = \"highest\"\nrank-direction = [0.0, 0.0, 1.0]\nrank-frame = \"{frame}\"\n\
             [robot]\nmode = \"eye-to-hand\"\n\
             transform = {{ position = [500.0, 0.0, 800.0], orientation = [0.0, 90.0, 0.0] }}"
        );
        let cfg = config(dir.path(), &lib, &bank, &pipeline);
        let settings = dcspose_daemon::settings::Settings::from_config(&cfg);
        let h = start(&settings, replay_scene(dir.path()), &cfg).await;
        let mut c = Client::subscriber(&h.socket).await;
        let res = c.trigger(4).await;
        assert_ne!(res["status"], "failed", "{frame}: {res}");
        assert_instances(&res, &truths, want);
        // Every instance has its own base pose (base z = 800 - camera x), the top-level
        // one being the first instance's.
        for (k, &truth) in want.iter().enumerate() {
            let inst = &res["instances"][k];
            let z = inst["base"]["t"][2]
                .as_f64()
                .unwrap_or_else(|| panic!("{res}"));
            let want_z = 800.0 - truths[truth].t.x;
            assert!(
                (z - want_z).abs() < 6.0,
                "{frame}: instance {k} base z {z}, want {want_z}: {res}"
            );
        }
        assert_eq!(res["base"], res["instances"][0]["base"], "{frame}: {res}");
        h.running.stop().await;
    }
}

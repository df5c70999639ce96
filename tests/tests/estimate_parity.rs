//! `dcspose estimate --search auto` and the daemon give byte-identical poses on a
//! recorded set (issue 22): a BOP dataset of five frames of the part on the board (grid
//! poses, the tiny fixture model), replayed through the real `dcsposed` (segment mode,
//! the default `[pipeline]`: auto search, no refinement), one socket trigger per frame
//! naming the part and no box; then `dcspose estimate --config` on the same config and
//! dataset (`--boxes segment --search auto`, one intra-op thread without spinning, as the
//! daemon's `[model]`). Each frame's rotation, translation and score agree to the bit
//! (the wire's `f32`s against the CSV's numbers rounded to `f32`), and the bank is
//! screened by `auto` (`screen-n` below its size) so both take the same non-trivial rule.
//! A sixth trigger, the first frame again after the others (the replay loops), gives the
//! first trigger's result to the bit: no state of one trigger reaches the next. (These
//! frames' board is an exact plane, which every RANSAC draw fits alike; that the plane
//! fit's draws start afresh on every frame is `vision/src/segment.rs`'s unit test.)
//!
//! Needs ONNX Runtime (the one gate, `dcspose_engine::testing::ort_or_skip`) and the
//! `dcspose` binary beside `dcsposed` (`cargo build --workspace --bins`; scripts/test.sh).

use std::path::PathBuf;
use std::process::Command;

use dcspose_protocol::result::part_name;
use dcspose_protocol::{Outcome, TriggerRequest};
use dcspose_tests::{
    connect_blocking, dcsposed_binary, ort_library, record_frames, tiny_model, wait_idle_blocking,
    Process, OBJ, PART,
};
use dcspose_vision::viewpoints::TemplateGrid;
use glam::DVec3;

/// The `dcspose` binary of this build, beside `dcsposed`.
fn dcspose_binary() -> PathBuf {
    let bin = dcsposed_binary().with_file_name("dcspose");
    assert!(
        bin.is_file(),
        "{} is missing: run `cargo build -p dcspose-tools --bin dcspose` first (scripts/test.sh does)",
        bin.display()
    );
    bin
}

/// Rotation (row-major), translation and score as `f32` bits.
type Bits = ([u32; 9], [u32; 3], u32);

fn bits(r: [f32; 9], t: [f32; 3], score: f32) -> Bits {
    (r.map(f32::to_bits), t.map(f32::to_bits), score.to_bits())
}

#[test]
fn estimate_search_auto_gives_the_daemons_poses_to_the_bit() {
    let Some(lib) = ort_library() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let ds = root.join("ds");
    let scene = ds.join("test/000001");
    let grid = TemplateGrid::new(0, 6).unwrap();
    let views = [
        (37, DVec3::new(40.0, -30.0, 650.0)),
        (100, DVec3::new(-120.0, 60.0, 720.0)),
        (151, DVec3::new(90.0, 80.0, 600.0)),
        (5, DVec3::new(0.0, 0.0, 680.0)),
        (170, DVec3::new(-60.0, -70.0, 640.0)),
    ];
    let frames = record_frames(&scene, &grid, &views, false);
    let targets: Vec<_> = (0..frames.len() as u32)
        .map(|im_id| dcspose_bop::scene::TestTarget {
            scene_id: 1,
            im_id,
            obj_id: OBJ,
            inst_count: 1,
        })
        .collect();
    dcspose_bop::scene::write_json(&ds.join("test_targets_bop19.json"), &targets).unwrap();
    let bank = ds.join(format!("banks/obj_{OBJ:06}.bank"));
    std::fs::create_dir_all(bank.parent().unwrap()).unwrap();
    dcspose_engine::testing::catalogue_bank(&lib, OBJ, &grid, &bank).expect("bank build");
    let templates = grid.num_poses();
    // Auto screens this bank: screen-n below its size.
    let screen_n = templates / 2;
    std::fs::create_dir(root.join("state")).unwrap();
    let config = root.join("dcsposed.toml");
    let socket = root.join("dcsposed.sock");
    let text = format!(
        "[camera]\nbackend = \"replay\"\npath = \"{scene}\"\n\
         [model]\npath = \"{model}\"\nonnxruntime = \"{lib}\"\nthreads = 1\n\
         [socket]\npath = \"{socket}\"\n[journal]\npath = \"{journal}\"\n\
         [pipeline]\nsearch = \"auto\"\nscreen-n = {screen_n}\n\
         [[parts]]\nname = \"{PART}\"\nobj-id = {OBJ}\nbank = \"{bank}\"\n",
        scene = scene.display(),
        model = tiny_model().display(),
        lib = lib.display(),
        socket = socket.display(),
        journal = root.join("state/journal.bin").display(),
        bank = bank.display(),
    );
    std::fs::write(&config, text).unwrap();

    // The daemon: one trigger per recorded frame, in order.
    let daemon = Process::spawn(&config, root, &root.join("dcsposed.log"));
    wait_idle_blocking(&socket);
    let st = connect_blocking(&socket).status().unwrap();
    assert!(
        st.estimator.contains("screened search"),
        "auto screens the bank: {}",
        st.estimator
    );
    let mut by_daemon = Vec::new();
    for i in 0..frames.len() {
        let req = TriggerRequest {
            part: part_name(PART),
            roi: None,
            flange: None,
        };
        let (_, r) = connect_blocking(&socket).trigger(req, true).unwrap();
        let r = r.expect("a result with wait");
        let Outcome::Pose { pose, score, .. } = r.outcome else {
            panic!("frame {i}: no pose: {r:?}\n{}", daemon.log_text())
        };
        by_daemon.push(bits(pose.r, pose.t, score));
    }
    // The replay loops: a sixth trigger sees the first frame again, after five others, and
    // must give its result to the bit (a frame's result does not depend on the frames
    // before it: the support plane's fit starts from one seed on every frame).
    let req = TriggerRequest {
        part: part_name(PART),
        roi: None,
        flange: None,
    };
    let (_, r) = connect_blocking(&socket).trigger(req, true).unwrap();
    let Outcome::Pose { pose, score, .. } = r.expect("a result with wait").outcome else {
        panic!("the first frame again: no pose\n{}", daemon.log_text())
    };
    assert_eq!(
        bits(pose.r, pose.t, score),
        by_daemon[0],
        "the first frame, seen again after the others, gives another result"
    );
    drop(daemon);

    // `dcspose estimate` on the same dataset and config.
    let csv = root.join("estimate.csv");
    let out = Command::new(dcspose_binary())
        .args(["estimate", "--dataset"])
        .arg(&ds)
        .arg("--banks")
        .arg(ds.join("banks"))
        .arg("--out")
        .arg(&csv)
        .arg("--config")
        .arg(&config)
        .args([
            "--search",
            "auto",
            "--boxes",
            "segment",
            "--threads",
            "1",
            "--no-spin",
        ])
        .arg("--model")
        .arg(tiny_model())
        .arg("--ort-lib")
        .arg(&lib)
        .output()
        .unwrap();
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "dcspose estimate failed:\n{said}");
    let rows = dcspose_bop::results::read_results(&csv).unwrap();
    assert_eq!(rows.len(), frames.len(), "{said}");
    let by_estimate: Vec<Bits> = rows
        .iter()
        .map(|r| {
            bits(
                r.pose.r_row_major().map(|v| v as f32),
                r.pose.t_array().map(|v| v as f32),
                r.score as f32,
            )
        })
        .collect();
    for (i, (d, e)) in by_daemon.iter().zip(&by_estimate).enumerate() {
        assert_eq!(d, e, "frame {i}: the daemon's pose and estimate's differ");
    }
    // Not a trivial agreement: the frames' poses differ from each other.
    let distinct: std::collections::BTreeSet<_> = by_daemon.iter().map(|b| b.1).collect();
    assert_eq!(distinct.len(), frames.len());
}

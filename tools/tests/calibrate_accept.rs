//! `dcspose calibrate accept` end to end (docs/calibration.md): the project's L bracket,
//! a bank built with the tiny fixture extractor, the random shapes of the shared data as
//! negatives, a few scenes. The command must render, detect, label and write a
//! calibration that the engine reads and binds to the bank, with evidence that adds up;
//! a trial of a point-pair model cap must record its choice, and the engine build the
//! part's model with it; a rebuilt bank must then refuse it.
//!
//! Needs the ONNX Runtime library and the shared data (the two gates of
//! `dcspose_engine::testing`).

use std::path::{Path, PathBuf};
use std::process::Command;

use dcspose_bop::data::shared_data_dir;
use dcspose_engine::bank::Bank;
use dcspose_engine::calibration::{path_beside, Calibration, CalibrationError};
use dcspose_engine::estimate::Engine;
use dcspose_engine::extractor::{Extractor, ExtractorConfig, ModelContract};
use dcspose_engine::testing::{ort_or_skip, shared_data_or_skip};
use dcspose_vision::segment::{Background, SegmentParams};

const BIN: &str = env!("CARGO_BIN_EXE_dcspose");

fn model() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/data/models/tiny_extractor.onnx")
}

fn run(args: &[&str]) -> String {
    let out = Command::new(BIN).args(args).output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "dcspose {args:?}:\n{text}");
    text
}

/// The first mechanical negative's generator seed for calibration seed `seed`
/// (`MECHANICAL_SEEDS` + seed x 1000, docs/calibration.md).
fn first_mechanical_seed(seed: u64) -> u64 {
    50_000 + seed * 1000
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

#[test]
fn calibrate_accept_writes_a_threshold_bound_to_its_bank() {
    let test = "calibrate_accept_writes_a_threshold_bound_to_its_bank";
    let Some(ort) = ort_or_skip(test) else { return };
    let Some(data) = shared_data_or_skip(test, shared_data_dir()) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run(&["parts", "--out", p(&d.join("parts"))]);
    let mesh = d.join("parts/models/obj_000005.ply");
    let bank = d.join("obj_000005.bank");
    let model = model();
    let build = [
        "bank",
        "build",
        "--mesh",
        p(&mesh),
        "--obj-id",
        "5",
        "--out",
        p(&bank),
        "--model",
        p(&model),
        "--ort-lib",
        p(&ort),
        "--level",
        "0",
        "--inplane",
        "6",
        "--quiet",
    ];
    run(&build);
    let shapes = data.join("random_shapes");
    // `dcspose calibrate accept` of the bracket on 4 scenes a kind, keeping its sets in
    // `d/work`, with `extra` arguments.
    let calibrate = |work: &str, extra: &[&str]| {
        let work = d.join(work);
        let mut args = vec![
            "calibrate",
            "accept",
            "--bank",
            p(&bank),
            "--mesh",
            p(&mesh),
            "--negatives",
            p(&shapes),
            "--scenes",
            "4",
            "--model",
            p(&model),
            "--ort-lib",
            p(&ort),
            "--work",
            p(&work),
        ];
        args.extend_from_slice(extra);
        run(&args)
    };
    let out = calibrate("work", &[]);
    assert!(out.contains("part 5: threshold"), "{out}");
    // The bracket's point-pair model is far below the default trial cap (1,000): no
    // trial, and the file records the cap its threshold was measured with (none).
    assert!(!out.contains("capped at"), "{out}");

    let file = path_beside(&bank);
    let c = Calibration::read(&file).unwrap();
    c.check_bank(&file, &Bank::open(&bank, None).unwrap())
        .unwrap();
    assert_eq!(c.obj_id, 5);
    assert!((0.5..=0.99).contains(&c.threshold), "{c:?}");
    let e = &c.evidence;
    // 4 tabletops with the part, 2 piles, 4 tabletops without, 12 empty work areas (3 x
    // --scenes), 4 tabletops of generated mechanical parts.
    assert_eq!(e.images, 26, "{c:?}");
    assert!(e.positives > 0 && e.negatives > 0, "{c:?}");
    assert!(e.positives_accepted <= e.positives && e.negatives_accepted <= e.negatives);
    // The rule holds on what it saw: at most the target's share of the accepted is wrong,
    // or (the strict rule) the threshold lies above every negative.
    let accepted = e.positives_accepted + e.negatives_accepted;
    let precise =
        accepted > 0 && e.positives_accepted as f32 / accepted as f32 >= c.target_precision;
    assert!(precise || c.threshold > e.highest_negative, "{c:?}");
    // The highest negative is named by its set, scene and image, and the summary says it.
    let at = e.highest_negative_at.as_deref().unwrap_or_default();
    assert!(
        [
            "pos_tabletop",
            "pos_pile",
            "neg_tabletop",
            "neg_empty",
            "neg_mechanical"
        ]
        .iter()
        .any(|set| at.starts_with(&format!("{set} scene "))),
        "{c:?}"
    );
    assert!(
        out.contains(&format!("highest {:.3} in {at}", e.highest_negative)),
        "{out}"
    );
    assert_eq!(c.ppf_max_points, Some(0), "{c:?}");
    assert_eq!(e.ppf_cap, None, "{c:?}");
    // The rendered sets and the evaluator's labels were kept with --work.
    for set in [
        "pos_tabletop",
        "pos_pile",
        "neg_tabletop",
        "neg_empty",
        "neg_mechanical",
    ] {
        assert!(d.join(format!("work/{set}.csv")).is_file(), "{set}");
    }
    // The part, 13 shapes and the 12 generated parts (ids after the shapes').
    let models = std::fs::read_dir(d.join("work/models")).unwrap().count();
    assert_eq!(models, 1 + 13 + 12);
    let generated = dcspose_synth::partgen::generate(first_mechanical_seed(1));
    let written = dcspose_bop::mesh_file::load_mesh(
        &d.join("work/models/obj_000019.ply"),
        dcspose_vision::mesh::Units::Millimetre,
    )
    .unwrap();
    assert_eq!(written.faces.len(), generated.mesh.faces.len());

    // A cap below the bracket's model is tried: the detection runs again with it, and the
    // file records the cap it kept (the trial's cap, or none) and why.
    let trial = d.join("trial.accept.toml");
    let out = calibrate("work_trial", &["--out", p(&trial), "--ppf-cap-trial", "60"]);
    let t = Calibration::read(&trial).unwrap();
    let line = t.evidence.ppf_cap.clone().unwrap_or_default();
    assert!(line.contains("capped at 60"), "{t:?}\n{out}");
    let kept = !line.contains("not kept");
    assert_eq!(t.ppf_max_points, Some(if kept { 60 } else { 0 }), "{t:?}");
    assert!(d.join("work_trial/pos_pile.cap60.csv").is_file());
    // The engine builds the part's model with the recorded cap.
    let capped = Calibration {
        ppf_max_points: Some(60),
        ..t
    };
    capped.write(&trial).unwrap();
    let mut engine = Engine::new(
        Extractor::load(&ExtractorConfig {
            library: ort.clone(),
            model: model.clone(),
            intra_threads: 1,
            spinning: true,
            contract: ModelContract::default(),
        })
        .unwrap(),
        SegmentParams::default(),
        Background::FittedPlane,
    );
    let part =
        dcspose_bop::mesh_file::load_mesh(&mesh, dcspose_vision::mesh::Units::Millimetre).unwrap();
    engine.add_bank(&bank, Some(part)).unwrap();
    let full = engine.ppf_model(5).unwrap().points().len();
    assert!(full > 60, "{full} model points");
    engine.load_calibration(5, &trial).unwrap();
    let n = engine.ppf_model(5).unwrap().points().len();
    assert!(n <= 60, "{n} model points after a calibration capped at 60");

    // A rebuilt bank (another in-plane grid) no longer matches the calibration.
    let mut rebuilt = build;
    rebuilt[15] = "4";
    run(&rebuilt);
    let err = c
        .check_bank(&file, &Bank::open(&bank, None).unwrap())
        .unwrap_err();
    assert!(matches!(err, CalibrationError::OtherBank { .. }), "{err}");
}

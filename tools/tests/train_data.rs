//! End-to-end tests of `dcspose train-data` on the procedural demo parts (`dcspose parts`)
//! at QVGA with 64 px crops: the folder matches format v1 (docs/training.md), every query's
//! positive template lies within 5 degrees, query rotations are the ray-corrected ground
//! truth, whole scenes go to validation, and unseen ids and test-set seeds are refused.

use std::path::Path;
use std::process::{Command, Output};

use dcspose_bop::images::{read_grey, read_rgb};
use dcspose_vision::geometry::rotation_angle_deg;
use dcspose_vision::pose::ray_rotation;
use glam::{DMat3, DVec3};
use serde_json::Value;

fn dcspose(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dcspose"))
        .args(args)
        .output()
        .expect("run dcspose")
}

fn read(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("read json")).expect("parse")
}

fn mat(v: &Value) -> DMat3 {
    let a: Vec<f64> = v
        .as_array()
        .expect("R is a list")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect();
    assert_eq!(a.len(), 9);
    // row-major -> glam (column-major)
    DMat3::from_cols_array(&[a[0], a[3], a[6], a[1], a[4], a[7], a[2], a[5], a[8]])
}

/// (bit depth, colour type, width, height) from a PNG's IHDR.
fn png_header(path: &Path) -> (u8, u8, u32, u32) {
    let b = std::fs::read(path).expect("read png");
    assert_eq!(&b[1..4], b"PNG", "{}", path.display());
    let w = u32::from_be_bytes(b[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(b[20..24].try_into().unwrap());
    (b[24], b[25], w, h)
}

#[test]
fn writes_format_v1_with_close_positives() {
    let tmp = tempfile::tempdir().unwrap();
    let parts = tmp.path().join("parts");
    let st = dcspose(&["parts", "--out", parts.to_str().unwrap()]);
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let out = tmp.path().join("pairs");
    let models = parts.join("models");
    let st = dcspose(&[
        "train-data",
        "--models",
        models.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--scenes",
        "2",
        "--images-per-scene",
        "1",
        "--seed",
        "100001",
        "--crop",
        "64",
        "--val-fraction",
        "0.5",
        "--min-visib",
        "0.1",
        "--width",
        "320",
        "--height",
        "240",
        "--focal",
        "285",
    ]);
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );

    let meta = read(&out.join("dataset.json"));
    assert_eq!(meta["format"], "dcspose-pairs");
    assert_eq!(meta["version"], 1);
    assert_eq!(meta["crop_size"], 64);
    assert_eq!(meta["query_depth_mode"], "masked");
    assert_eq!(meta["val_scenes"], serde_json::json!([2]));
    let qs = read(&out.join("queries.json"));
    let ts = read(&out.join("templates.json"));
    let (qs, ts) = (qs.as_array().unwrap(), ts.as_array().unwrap());
    assert!(!qs.is_empty(), "no queries");
    assert_eq!(qs.len(), ts.len());
    assert_eq!(meta["pairs"], qs.len());

    let mut splits = [0usize; 2];
    for (i, q) in qs.iter().enumerate() {
        assert_eq!(q["id"], i);
        let obj = q["obj_id"].as_u64().unwrap();
        assert!((1..=6).contains(&obj), "demo part ids are 1-6, got {obj}");
        let rq = mat(&q["R"]);
        // R is the ray-corrected ground truth: ray(t)^T R_gt.
        let t = q["t_gt"].as_array().unwrap();
        let t = DVec3::new(
            t[0].as_f64().unwrap(),
            t[1].as_f64().unwrap(),
            t[2].as_f64().unwrap(),
        );
        let expect = ray_rotation(t).transpose() * mat(&q["R_gt"]);
        assert!(rotation_angle_deg(&rq, &expect) < 1e-6);
        assert!(
            rotation_angle_deg(&rq, &mat(&q["R_gt"])) > 1e-3,
            "off-axis parts differ"
        );
        let det = rq.determinant();
        assert!((det - 1.0).abs() < 1e-9, "det {det}");
        // The nearest template of the same object (how the reader pairs) is within 5 deg.
        let best = ts
            .iter()
            .filter(|t| t["obj_id"] == q["obj_id"])
            .map(|t| rotation_angle_deg(&mat(&t["R"]), &rq))
            .fold(f64::INFINITY, f64::min);
        assert!(best <= 5.0, "query {i}: nearest template {best} deg");
        let own = &ts[i];
        assert_eq!(own["file"], q["file"]);
        let a = rotation_angle_deg(&mat(&own["R"]), &rq);
        assert!(a <= 4.0 + 1e-6, "jitter {a}");
        // Scene 2 is validation, scene 1 training.
        let split = q["split"].as_str().unwrap();
        let scene = q["scene_id"].as_u64().unwrap();
        assert_eq!(split, if scene == 2 { "val" } else { "train" });
        splits[usize::from(split == "val")] += 1;
        let v = q["visib_fract"].as_f64().unwrap();
        assert!(v >= 0.1, "visib {v}");
        let stem = q["file"].as_str().unwrap();
        for kind in ["queries", "templates"] {
            let d = out.join(kind);
            let f = |sub: &str| d.join(sub).join(format!("{stem}.png"));
            assert_eq!(png_header(&f("rgb")), (8, 2, 64, 64), "{kind} rgb {stem}");
            assert_eq!(
                png_header(&f("depth")),
                (8, 0, 64, 64),
                "{kind} depth {stem}"
            );
            assert_eq!(png_header(&f("mask")), (8, 0, 64, 64), "{kind} mask {stem}");
            let m = read_grey(&f("mask")).unwrap();
            assert!(m.data.iter().all(|&x| x == 0 || x == 255));
            let on = m.data.iter().filter(|&&x| x != 0).count();
            assert!(on > 20, "{kind} {stem}: mask has {on} pixels");
            // Depth is normalised under the mask only: none (0) outside it.
            let dep = read_grey(&f("depth")).unwrap();
            let outside = dep
                .data
                .iter()
                .zip(&m.data)
                .filter(|(&d, &m)| m == 0 && d != 0)
                .count();
            assert_eq!(outside, 0, "{kind} {stem}: depth outside the mask");
            assert!(
                dep.data.iter().any(|&d| d > 200),
                "{kind} {stem}: no near depth"
            );
        }
        // Templates are grey on black; queries are camera images.
        let trgb = read_rgb(&out.join("templates/rgb").join(format!("{stem}.png"))).unwrap();
        assert!(trgb.data.iter().all(|p| p[0] == p[1] && p[1] == p[2]));
    }
    assert!(splits[0] > 0 && splits[1] > 0, "splits {splits:?}");
}

#[test]
fn unseen_objects_and_test_seeds_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("x");
    let o = out.to_str().unwrap();
    let st = dcspose(&[
        "train-data",
        "--tless",
        "/nonexistent",
        "--obj-ids",
        "2,4-16,19",
        "--out",
        o,
    ]);
    assert!(!st.status.success());
    let e = String::from_utf8_lossy(&st.stderr);
    assert!(e.contains("[19]") && e.contains("unseen"), "{e}");
    let st = dcspose(&["train-data", "--primitives", "--seed", "7", "--out", o]);
    assert!(!st.status.success());
    let e = String::from_utf8_lossy(&st.stderr);
    assert!(e.contains("--seed 7") && e.contains("100000"), "{e}");
    let st = dcspose(&[
        "train-data",
        "--primitives",
        "--query-depth",
        "x",
        "--out",
        o,
    ]);
    assert!(String::from_utf8_lossy(&st.stderr).contains("masked or basic"));
    assert!(!out.join("dataset.json").exists());
}

/// `--generate` with `--style random` and `--crop-jitter`: per-image cameras of the
/// training set (never the cross-renderer camera), query boxes that differ from the true
/// ones by at most the jitter, generated ids, and the generator's test seeds refused.
#[test]
fn generated_parts_random_style_and_jittered_crops() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("pairs");
    let st = dcspose(&[
        "train-data",
        "--generate",
        "4",
        "--gen-seed",
        "100000",
        "--style",
        "random",
        "--crop-jitter",
        "0.15",
        "--out",
        out.to_str().unwrap(),
        "--scenes",
        "2",
        "--images-per-scene",
        "1",
        "--crop",
        "64",
        "--seed",
        "100003",
    ]);
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let meta = read(&out.join("dataset.json"));
    assert_eq!(meta["style"], "random");
    let qs = read(&out.join("queries.json"));
    let qs = qs.as_array().unwrap();
    assert!(!qs.is_empty());
    let mut moved = 0;
    for q in qs {
        let id = q["obj_id"].as_u64().unwrap();
        assert!((10_000..10_004).contains(&id), "{id}");
        let cam = q["camera"].as_array().unwrap();
        let wh = (cam[4].as_u64().unwrap(), cam[5].as_u64().unwrap());
        assert!(wh == (640, 480) || wh == (720, 540), "{wh:?}");
        let b: Vec<f64> = q["bbox"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let j: Vec<f64> = q["bbox_query"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let (cx, cxj) = (b[0] + b[2] / 2.0, j[0] + j[2] / 2.0);
        assert!((cx - cxj).abs() <= 0.15 * b[2] + 1.0, "{b:?} {j:?}");
        moved += usize::from(b != j);
    }
    assert!(
        moved * 2 >= qs.len(),
        "most boxes are jittered: {moved} of {}",
        qs.len()
    );
    let bad = dcspose(&[
        "train-data",
        "--generate",
        "2",
        "--gen-seed",
        "900",
        "--out",
        tmp.path().join("x").to_str().unwrap(),
    ]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--gen-seed 900"));
}

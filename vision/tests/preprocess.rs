//! Checks `dcspose_vision::preprocess` against the golden vectors in `tests/data/golden/`.
//!
//! The vectors are written by `python -m dcspose_train golden --out tests/data/golden`
//! (tools/train/dcspose_train/golden.py) from the numpy reference implementation; the same
//! files are checked by `tools/train/tests/test_preprocess.py`. Depth and mask must be
//! identical, RGB within one grey level.

use dcspose_vision::image::{BBox, DepthImage, MaskImage, RgbImage};
use dcspose_vision::preprocess::{cell_mask_into, preprocess, DepthMode};
use std::path::PathBuf;

fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/data/golden")
}

fn read(name: &str) -> Vec<u8> {
    let p = golden_dir().join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("reading {}: {e}", p.display()))
}

#[test]
fn matches_golden_vectors() {
    let manifest: serde_json::Value =
        serde_json::from_slice(&read("manifest.json")).expect("manifest.json parses");
    let input = &manifest["input"];
    let w = input["width"].as_u64().unwrap() as u32;
    let h = input["height"].as_u64().unwrap() as u32;
    let rgb_bytes = read(input["rgb"].as_str().unwrap());
    let rgb = RgbImage::from_vec(
        w,
        h,
        rgb_bytes
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect(),
    )
    .unwrap();
    let depth_bytes = read(input["depth"].as_str().unwrap());
    let depth = DepthImage::from_vec(
        w,
        h,
        depth_bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
    )
    .unwrap();
    let mask = MaskImage::from_vec(w, h, read(input["mask"].as_str().unwrap())).unwrap();

    let cases = manifest["cases"].as_array().unwrap();
    assert!(cases.len() >= 5, "too few golden cases");
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let b: Vec<i32> = case["bbox"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_i64().unwrap() as i32)
            .collect();
        let bbox = BBox {
            x: b[0],
            y: b[1],
            w: b[2],
            h: b[3],
        };
        let mode = match case["mode"].as_str().unwrap() {
            "basic" => DepthMode::Basic,
            "masked" => DepthMode::Masked,
            "template" => DepthMode::Template,
            other => panic!("{name}: unknown mode {other}"),
        };
        let n = case["size"].as_u64().unwrap() as u32;
        let crops = preprocess(&rgb, &depth, Some(&mask), bbox, mode, n).unwrap();

        let want_depth = read(case["depth"].as_str().unwrap());
        assert_eq!(crops.depth.data, want_depth, "{name}: depth differs");
        let want_mask = read(case["mask"].as_str().unwrap());
        assert_eq!(crops.mask.data, want_mask, "{name}: mask differs");
        let want_rgb = read(case["rgb"].as_str().unwrap());
        let got_rgb: Vec<u8> = crops.rgb.data.iter().flatten().copied().collect();
        assert_eq!(got_rgb.len(), want_rgb.len(), "{name}: rgb size");
        let worst = got_rgb
            .iter()
            .zip(&want_rgb)
            .map(|(a, b)| a.abs_diff(*b))
            .max()
            .unwrap();
        assert!(worst <= 1, "{name}: rgb differs by {worst} grey levels");
        // The crop is not trivial: some depth is valid and some is not.
        assert!(crops.depth.data.contains(&255), "{name}: no near pixel");
        assert!(crops.depth.data.contains(&0), "{name}: no invalid pixel");

        if let Some(cells) = case["cells"].as_u64() {
            let cells = cells as u32;
            let mut cm = vec![0u8; (cells * cells) as usize];
            cell_mask_into(&crops.mask.data, n, cells, &mut cm).unwrap();
            assert_eq!(
                cm,
                read(case["cell_mask"].as_str().unwrap()),
                "{name}: cell mask differs"
            );
        }
    }
}

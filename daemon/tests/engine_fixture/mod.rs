//! The real engine for the daemon's tests: the tiny fixture extractor
//! (tests/data/models/tiny_extractor.onnx, made by tools/train/make_fixture_onnx.py), a
//! bank of catalogue part 5 built here on a small grid (level 0, 2 in-plane steps: 24
//! templates, a second or two in a debug build), the `EngineEstimator` the daemon runs, and
//! a 640x480 frame: a table at 800 mm with a 100 mm raised block in the middle.
#![allow(dead_code, missing_docs)]

use std::path::{Path, PathBuf};

use dcspose_config::{Config, PartConfig};
use dcspose_daemon::engine::EngineEstimator;
use dcspose_engine::testing::{catalogue_bank, tiny_model};
use dcspose_hal::RgbdFrame;
use dcspose_vision::viewpoints::TemplateGrid;
use dcspose_vision::{DepthImage, Intrinsics, RgbImage};

pub const OBJ: u32 = 5;

/// Builds the bank at `dir/part.bank` and loads the estimator on it; `None` (skipped)
/// without ONNX Runtime (`dcspose_engine::testing::ort_or_skip`).
pub fn estimator(dir: &Path, test: &str) -> Option<(EngineEstimator, PathBuf)> {
    let lib = dcspose_engine::testing::ort_or_skip(test)?;
    let bank = dir.join("part.bank");
    let grid = TemplateGrid::new(0, 2).unwrap();
    catalogue_bank(&lib, OBJ, &grid, &bank).expect("bank build");
    let mut c = Config::default();
    c.model.path = tiny_model();
    c.model.onnxruntime = Some(lib);
    c.model.threads = 1;
    c.parts = vec![PartConfig {
        name: "part5".into(),
        obj_id: OBJ,
        bank: bank.clone(),
        mesh: None,
        roi: None,
    }];
    let est = EngineEstimator::load(&c).expect("the engine loads");
    Some((est, bank))
}

/// The box of the raised block in [`frame`] (`[x, y, w, h]`, BOP rule).
pub const BLOCK: [i32; 4] = [270, 190, 99, 99];

/// A table at 800 mm with a block 100 mm above it at [`BLOCK`], grey.
pub fn frame() -> RgbdFrame {
    let k = Intrinsics::primesense_vga();
    let mut depth = DepthImage::filled(640, 480, 800.0);
    let mut rgb = RgbImage::new(640, 480);
    let [bx, by, bw, bh] = BLOCK.map(|v| v as u32);
    for y in by..=by + bh {
        for x in bx..=bx + bw {
            *depth.get_mut(x, y) = 700.0;
            rgb.data[(y * 640 + x) as usize] = [180, 180, 180];
        }
    }
    RgbdFrame {
        seq: 0,
        timestamp: std::time::Duration::ZERO,
        source_timestamp: None,
        intrinsics: k,
        depth_scale: 1.0,
        rgb,
        depth,
    }
}

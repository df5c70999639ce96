//! dcspose-bop: files in the BOP format.
//!
//! # Layout
//! - [`scene`]: `scene_camera.json`, `scene_gt.json`, `scene_gt_info.json`,
//!   `models_info.json`, `test_targets_bop19.json` as typed structs, read and written.
//! - [`images`]: 16-bit depth PNGs with `depth_scale`, RGB/grey images, masks.
//! - [`mesh_file`]: loading PLY/STL meshes, writing PLY and `models_info.json`.
//! - [`data`]: finding the shared data folder (`DCSPOSE_DATA` or `../shared/data`).
//! - [`error`]: the one error type, naming the file and what is wrong with it.
//!
//! This crate holds the pipeline's file I/O, so that `dcspose-vision` stays pure.

pub mod data;
pub mod error;
pub mod images;
pub mod mesh_file;
pub mod scene;

pub use error::{BopError, Result};

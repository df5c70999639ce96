//! dcspose-bop: files in the BOP format.
//!
//! # Layout
//! - [`scene`]: `scene_camera.json`, `scene_gt.json`, `scene_gt_info.json`,
//!   `models_info.json`, `test_targets_bop19.json` as typed structs, read and written.
//! - [`images`]: 16-bit depth PNGs with `depth_scale`, RGB/grey images, masks.
//! - [`mesh_file`]: loading PLY/STL meshes, writing PLY and `models_info.json`.
//! - [`results`]: BOP results CSV (`scene_id,im_id,obj_id,score,R,t,time`).
//! - [`eval`]: scoring results against a dataset (VSD, MSSD, MSPD, recall per object).
//! - [`data`]: finding the shared data folder (`DCSPOSE_DATA` or `../shared/data`).
//! - [`error`]: the one error type, naming the file and what is wrong with it.
//!
//! This crate holds the pipeline's file I/O, so that `dcspose-vision` stays pure.

pub mod data;
pub mod error;
pub mod eval;
pub mod images;
pub mod mesh_file;
pub mod results;
pub mod scene;

pub use error::{BopError, Result};

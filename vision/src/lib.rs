//! dcspose-vision: the pure core of the DCSPose pipeline.
//!
//! # Layout
//! - [`geometry`]: camera intrinsics, poses (BOP convention: `X_c = R X_m + t`, millimetres).
//! - [`image`]: small owned image buffers (depth in mm, masks, grey and RGB).
//! - [`mesh`]: triangle meshes, PLY/STL parsing from bytes, `models_info`.
//! - [`parts`]: procedural textureless industrial parts (the project's own demo objects, the
//!   tests' fixture parts) and the extrusions and lathe they are built from.
//! - [`render`]: a CPU rasteriser: depth, mask, normals and shaded grey RGB.
//! - [`preprocess`]: the crop-and-normalise rule shared with the Python trainer (docs/preprocessing.md).
//! - [`pose`]: rotation and translation from a matched template and the measured depth.
//! - [`ppf`]: point-pair-feature voting: pose hypotheses from the depth, no segmentation.
//! - [`refine`]: point-to-plane ICP refinement against the measured depth.
//! - [`segment`]: locating the part from depth (ROI, reference or fitted plane, largest component).
//! - [`proposals`]: instance proposals without a box (foreground, depth-edge and crease cuts, components).
//! - [`edges`]: intensity edges of the colour frame (outline evidence for thin parts).
//! - [`verify`]: render-and-compare scoring of a pose hypothesis against the measured depth.
//! - [`rank`]: one result per physical instance (overlap suppression) and ranking strategies.
//! - [`template`]: rendering and preprocessing one template (bank builder, training data).
//! - [`viewpoints`]: the template pose grid (icosphere views x in-plane rotations).
//! - [`matching`]: masked local cosine similarity of INT8 feature maps against a template set, top-k.
//! - [`metrics`]: VSD and the other BOP pose-error functions.
//! - [`overlay`]: drawing poses over frames (silhouette, contour, axes, boxes, text), plots, contact sheets.
//!
//! The offline world (scene synthesis, layouts, rendering styles, the depth noise models and
//! the random part generator) is the `dcspose-synth` crate: this crate keeps what the daemon
//! runs, and the renderer, meshes and fixture parts that both use.
//!
//! Nothing in this crate touches files, sockets, threads other than rayon's pool, or hardware.
//! `unsafe` is denied everywhere except [`matching::simd`] (runtime-detected SIMD kernels).
#![deny(unsafe_code)]

pub mod edges;
pub mod flat;
pub mod geometry;
pub mod image;
pub mod matching;
pub mod mesh;
pub mod metrics;
pub mod overlay;
pub mod parts;
pub mod pose;
pub mod ppf;
pub mod preprocess;
pub mod proposals;
pub mod rank;
pub mod refine;
pub mod render;
pub mod segment;
pub mod template;
pub mod verify;
pub mod viewpoints;

pub use geometry::{Intrinsics, Pose};
pub use image::{DepthImage, GreyImage, MaskImage, RgbImage};
pub use mesh::Mesh;

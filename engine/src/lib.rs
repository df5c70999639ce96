//! dcspose-engine: the online engine's building blocks.
//!
//! # Layout
//! - [`extractor`]: the ONNX feature extractor, run with ONNX Runtime (`ort`, library loaded
//!   dynamically from a path), with the model contract checked at load.
//! - [`bank`]: the per-object template bank file: builder, a validated reader that reads
//!   the file whole into memory (no memory map: docs/engine.md), and the borrowed
//!   [`dcspose_vision::matching::TemplateSet`] the matcher runs over.
//! - [`calibration`]: a part's acceptance calibrated by simulation (the file beside its
//!   bank) and the one confidence scale of the reported scores.
//! - [`build`]: building a bank (render the grid's templates, extract, write).
//! - [`estimate`]: crop-match-pose end to end ([`estimate::Engine`]); the bank searches
//!   and the rule of `Search::Auto`.
//! - [`policy`]: what the `[pipeline]` keys of the daemon's configuration mean for the
//!   engine (search, segmentation, detection), used by `dcsposed` and `dcspose estimate`.
//! - [`testing`]: the one gate of the tests that need ONNX Runtime or the shared data
//!   ([`testing::ort_or_skip`], [`testing::shared_data_or_skip`]).
//! - [`detect`]: every instance without a box: proposals, top-k hypotheses verified by
//!   render-and-compare, suppression and ranking ([`estimate::Engine::detect`]).
//! - [`flat`]: the flat parts' source (colour regions on the table, for parts too thin
//!   for the depth).
//! - [`pool`]: the hypothesis pool: point-pair voting beside the templates, and joint
//!   selection (each measured pixel explained once).
//!
//! The matcher itself is pure and lives in `dcspose_vision::matching`.

pub mod bank;
pub mod build;
pub mod calibration;
pub mod detect;
pub mod estimate;
pub mod extractor;
pub mod flat;
pub mod policy;
pub mod pool;
pub mod testing;

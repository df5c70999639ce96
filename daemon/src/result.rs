//! Owns what the estimator hands the controller ([`Estimate`]); the result types every
//! trigger ends in are the wire's, from `dcspose-protocol`, re-exported here so that the
//! daemon's modules name one set of types.

pub use dcspose_protocol::result::*;

/// What the estimator returns for a frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Estimate {
    /// The part it found.
    pub part: PartName,
    /// Its pose.
    pub pose: Pose,
    /// Match score (higher is better; the daemon compares it with `min_score`).
    pub score: f32,
}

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
    /// Segment mode: the match score; detect mode: the best instance's verification
    /// score (higher is better; the daemon compares it with `min_score`, which in detect
    /// mode is `[pipeline] accept-score`).
    pub score: f32,
    /// Detect mode: every instance, ranked, the first being `part`, `pose` and `score`;
    /// empty in segment mode.
    pub instances: Instances,
}

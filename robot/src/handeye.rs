//! Owns hand-eye calibration: solving `A X = X B` from pairs of robot flange poses and
//! camera observations of one calibration part, for both mounts, with per-sample
//! residuals and a verdict.
//!
//! Each sample `i` is the flange pose `F_i` (`base_from_flange`, from the robot) and the
//! part's pose `C_i` (`camera_from_target`, from dcspose or a file).
//! - eye-in-hand (`X = flange_from_camera`, the part fixed in the cell):
//!   `F_i X C_i` is the same for every i, so for each pair `A = F_j⁻¹ F_i`, `B = C_j C_i⁻¹`;
//! - eye-to-hand (`X = base_from_camera`, the part held by the gripper):
//!   `F_i⁻¹ X C_i` is the same for every i, so `A = F_j F_i⁻¹`, `B = C_j C_i⁻¹`.
//!
//! Rotation (Park and Martin 1994): the rotation vectors satisfy `α = R_X β`; the
//! least-squares `R_X` over all pairs is the orthogonal Procrustes solution, found here
//! with Horn's quaternion method (largest eigenvector of a 4x4 matrix). Translation: the
//! stacked `(R_A - I) t_X = R_X t_B - t_A`, solved by least squares. Residuals: the
//! constant transform (`base_from_target` or `flange_from_target`) from each sample,
//! against their mean: mm and degrees per sample.

use crate::eigen::symmetric_eigen;
use crate::rigid::{angle_deg, distance_mm, orthonormalized, rotation_angle};
use crate::{Pose, RobotError};
use dcspose_config::robot::HandEyeMode;
use glam::{DMat3, DQuat, DVec3};

/// One pose pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// The robot's flange pose (`base_from_flange`).
    pub base_from_flange: Pose,
    /// The calibration part's pose seen by the camera (`camera_from_target`).
    pub camera_from_target: Pose,
}

/// What counts as a good calibration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerance {
    /// Largest acceptable per-sample position residual, mm.
    pub mm: f64,
    /// Largest acceptable per-sample rotation residual, degrees.
    pub deg: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Self { mm: 2.0, deg: 0.5 }
    }
}

/// The verdict on a calibration.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Every residual within the tolerance.
    Good,
    /// Every residual within twice the tolerance: usable, worth redoing.
    Marginal,
    /// Some residual beyond twice the tolerance: do not use.
    Poor,
}

impl Verdict {
    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Good => "good",
            Verdict::Marginal => "marginal",
            Verdict::Poor => "poor",
        }
    }
}

/// One sample's residual.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Residual {
    /// Position, mm.
    pub mm: f64,
    /// Rotation, degrees.
    pub deg: f64,
}

/// The result of [`calibrate`].
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    /// `flange_from_camera` (eye-in-hand) or `base_from_camera` (eye-to-hand).
    pub transform: Pose,
    /// `base_from_target` (eye-in-hand) or `flange_from_target` (eye-to-hand).
    pub target: Pose,
    /// Per sample, in input order.
    pub residuals: Vec<Residual>,
    /// Root mean square of the position residuals, mm.
    pub rms_mm: f64,
    /// Root mean square of the rotation residuals, degrees.
    pub rms_deg: f64,
    /// Largest position residual, mm.
    pub max_mm: f64,
    /// Largest rotation residual, degrees.
    pub max_deg: f64,
    /// Against the tolerance.
    pub verdict: Verdict,
    /// Pairs used (rotations under 180 degrees minus a margin).
    pub pairs: usize,
}

/// Fewer samples than this cannot determine `X`.
pub const MIN_SAMPLES: usize = 3;

/// Solves for the hand-eye transform (see the module docs).
pub fn calibrate(
    mode: HandEyeMode,
    samples: &[Sample],
    tol: Tolerance,
) -> Result<Calibration, RobotError> {
    if samples.len() < MIN_SAMPLES {
        return Err(RobotError::TooFewSamples {
            got: samples.len(),
            want: MIN_SAMPLES,
        });
    }
    let motions = motions(mode, samples);
    if motions.len() < 2 {
        return Err(RobotError::Degenerate(
            "fewer than two usable motions (each needs a rotation of 1..175 degrees)".into(),
        ));
    }
    let rx = solve_rotation(&motions)?;
    let tx = solve_translation(&motions, rx)?;
    let x = orthonormalized(&Pose::new(rx, tx));
    let targets: Vec<Pose> = samples.iter().map(|s| constant(mode, s, &x)).collect();
    let target = mean(&targets);
    let residuals: Vec<Residual> = targets
        .iter()
        .map(|z| Residual {
            mm: distance_mm(z, &target),
            deg: angle_deg(z, &target),
        })
        .collect();
    let n = residuals.len() as f64;
    let rms_mm = (residuals.iter().map(|r| r.mm * r.mm).sum::<f64>() / n).sqrt();
    let rms_deg = (residuals.iter().map(|r| r.deg * r.deg).sum::<f64>() / n).sqrt();
    let max_mm = residuals.iter().fold(0.0f64, |m, r| m.max(r.mm));
    let max_deg = residuals.iter().fold(0.0f64, |m, r| m.max(r.deg));
    let verdict = if max_mm <= tol.mm && max_deg <= tol.deg {
        Verdict::Good
    } else if max_mm <= 2.0 * tol.mm && max_deg <= 2.0 * tol.deg {
        Verdict::Marginal
    } else {
        Verdict::Poor
    };
    Ok(Calibration {
        transform: x,
        target,
        residuals,
        rms_mm,
        rms_deg,
        max_mm,
        max_deg,
        verdict,
        pairs: motions.len(),
    })
}

/// The transform that should be the same for every sample, given `x`.
pub fn constant(mode: HandEyeMode, s: &Sample, x: &Pose) -> Pose {
    match mode {
        HandEyeMode::EyeInHand => s.base_from_flange.compose(x).compose(&s.camera_from_target),
        HandEyeMode::EyeToHand => s
            .base_from_flange
            .inverse()
            .compose(x)
            .compose(&s.camera_from_target),
    }
}

/// The (A, B) motion pairs with usable rotations, over all sample pairs.
fn motions(mode: HandEyeMode, samples: &[Sample]) -> Vec<(Pose, Pose)> {
    let mut out = Vec::new();
    for (i, si) in samples.iter().enumerate() {
        for sj in &samples[i + 1..] {
            let (fi, fj) = (si.base_from_flange, sj.base_from_flange);
            let a = match mode {
                HandEyeMode::EyeInHand => fj.inverse().compose(&fi),
                HandEyeMode::EyeToHand => fj.compose(&fi.inverse()),
            };
            let b = sj
                .camera_from_target
                .compose(&si.camera_from_target.inverse());
            // Near 0 the axis is noise; near 180 its sign is ambiguous.
            let ok = |r: &Pose| (1.0..175.0).contains(&rotation_angle(r.r).to_degrees());
            if ok(&a) && ok(&b) {
                out.push((a, b));
            }
        }
    }
    out
}

fn log(r: DMat3) -> DVec3 {
    DQuat::from_mat3(&r).normalize().to_scaled_axis()
}

/// `R_X` minimising `Σ |α - R_X β|²` (Horn's quaternion method).
fn solve_rotation(motions: &[(Pose, Pose)]) -> Result<DMat3, RobotError> {
    let mut s = [[0.0f64; 3]; 3];
    let mut spread = [[0.0f64; 3]; 3];
    for (a, b) in motions {
        let (alpha, beta) = (log(a.r), log(b.r));
        let (ua, ub) = (alpha.to_array(), beta.to_array());
        let dir = alpha.normalize().to_array();
        for r in 0..3 {
            for c in 0..3 {
                s[r][c] += ub[r] * ua[c];
                spread[r][c] += dir[r] * dir[c];
            }
        }
    }
    // Rotations all about one axis leave R_X free about it.
    let (ev, _) = symmetric_eigen(spread);
    if ev[1] / motions.len() as f64 <= 0.01 {
        return Err(RobotError::Degenerate(
            "the flange rotated about one axis only: rotate it about at least two different axes"
                .into(),
        ));
    }
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = s;
    let n = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let (_, vecs) = symmetric_eigen(n);
    let [w, x, y, z] = vecs[3];
    Ok(DMat3::from_quat(DQuat::from_xyzw(x, y, z, w).normalize()))
}

/// `t_X` from the stacked `(R_A - I) t_X = R_X t_B - t_A`.
fn solve_translation(motions: &[(Pose, Pose)], rx: DMat3) -> Result<DVec3, RobotError> {
    let mut m = DMat3::ZERO;
    let mut v = DVec3::ZERO;
    for (a, b) in motions {
        let c = a.r - DMat3::IDENTITY;
        m += c.transpose() * c;
        v += c.transpose() * (rx * b.t - a.t);
    }
    let (ev, _) = symmetric_eigen(m.transpose().to_cols_array_2d());
    if ev[0] <= 1e-9 * ev[2].max(1e-300) {
        return Err(RobotError::Degenerate(
            "the translation is undetermined: rotate the flange about at least two different axes"
                .into(),
        ));
    }
    Ok(m.inverse() * v)
}

/// The mean of transforms close to each other: translations averaged, rotations by the
/// normalised sum of sign-aligned quaternions (the chordal mean).
pub fn mean(ts: &[Pose]) -> Pose {
    let Some(first) = ts.first() else {
        return Pose::IDENTITY;
    };
    let q0 = DQuat::from_mat3(&first.r);
    let mut q = DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0);
    let mut t = DVec3::ZERO;
    for r in ts {
        let qi = DQuat::from_mat3(&r.r);
        q += if qi.dot(q0) < 0.0 { -qi } else { qi };
        t += r.t;
    }
    Pose::new(DMat3::from_quat(q.normalize()), t / ts.len() as f64)
}

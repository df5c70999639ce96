//! A part's acceptance calibrated by simulation (docs/calibration.md): the file that
//! `dcspose calibrate accept` writes beside a bank, and the one confidence scale it
//! defines.
//!
//! The verification score of a pose (render-and-compare, 0..1) does not mean the same on
//! every part: a flat plate explains a patch of table as well as its own pose, a bulky
//! part rarely fits anything else. Calibration renders the part's own positives (alone,
//! beside other shapes, in a pile, with sensor noise) and negatives (empty tables and
//! trays, other shapes), runs the detection on them, and stores the least raw score at
//! which the accepted instances reach a target precision: the part's *threshold*.
//!
//! The reported score is then a *confidence* on one scale for every part: the raw score
//! mapped piecewise linearly so that 0 stays 0, 1 stays 1 and the part's threshold
//! becomes [`ANCHOR`] (0.7, the default `accept-score`). `ok` is "confidence >= the
//! accept value" everywhere (the daemon, `dcspose estimate`'s CSV and summary); the
//! default accept value is the anchor itself, i.e. each part's calibrated threshold, and
//! a number above or below it is stricter or looser on that one scale. A part without a
//! calibration keeps its raw score (the same number as before calibration existed).
//!
//! The file is TOML, bound to its bank by the bank's fingerprint (the SHA-256 of its
//! header, which holds the checksums of the whole file): a calibration of another or an
//! older bank is refused with an error naming both files.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::bank::Bank;

/// The confidence a part's calibrated threshold maps to (the default accept value).
pub const ANCHOR: f32 = dcspose_config::CALIBRATED_ACCEPT as f32;

/// The format version this code writes and reads.
pub const FORMAT: u32 = 1;

/// The calibration file beside `bank`: `obj_000101.bank` → `obj_000101.accept.toml`.
pub fn path_beside(bank: &Path) -> PathBuf {
    bank.with_extension("accept.toml")
}

/// A part's calibrated acceptance (the file's content).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct Calibration {
    /// The file format ([`FORMAT`]).
    pub format: u32,
    /// The part (BOP `obj_id`): the bank's.
    pub obj_id: u32,
    /// The bank's fingerprint ([`Bank::fingerprint`]) when it was calibrated.
    pub bank_fingerprint: String,
    /// The raw verification score at and above which an instance is accepted.
    pub threshold: f32,
    /// The precision the threshold was chosen for.
    pub target_precision: f32,
    /// The point-pair model's cap on its points that the threshold was measured with
    /// (`PpfParams::max_points`; absent: the pipeline's `[pipeline] ppf-max-points`).
    /// The engine builds the part's model with it, so that the threshold and the model
    /// belong together: `dcspose calibrate accept` caps a heavy part's model where its
    /// simulated positives hold (docs/calibration.md "A cap per part").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ppf_max_points: Option<u32>,
    /// What the calibration saw: the numbers behind the threshold.
    pub evidence: Evidence,
}

/// The counts behind a threshold (reported, not used online).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct Evidence {
    /// Rendered images (positives and negatives).
    pub images: u32,
    /// Reported instances that are correct poses of the part (VSD).
    pub positives: u32,
    /// Reported instances that are not (wrong poses, other shapes, empty work areas).
    pub negatives: u32,
    /// Positives at or above the threshold.
    pub positives_accepted: u32,
    /// Negatives at or above the threshold.
    pub negatives_accepted: u32,
    /// The highest negative's raw score.
    pub highest_negative: f32,
    /// Where the highest negative was reported: its calibration set, scene and image, so
    /// that the rendered scene can be looked at (`--work` keeps them; absent in files of
    /// session 22 and before).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub highest_negative_at: Option<String>,
    /// The seed of the rendered scenes.
    pub seed: u64,
    /// How the threshold was reached (one line).
    pub rule: String,
    /// How the point-pair model's cap was chosen (one line; absent: not tried).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ppf_cap: Option<String>,
}

/// Why a calibration file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The file could not be read or written.
    #[error("calibration {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a calibration this code reads.
    #[error("calibration {path}: {what}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// The file calibrates another bank, or the bank was rebuilt since.
    #[error("calibration {path} does not belong to bank {bank}: {what} (run `dcspose calibrate accept` again)")]
    OtherBank {
        /// The calibration file.
        path: PathBuf,
        /// The bank file.
        bank: PathBuf,
        /// What differs.
        what: String,
    },
}

impl Calibration {
    /// Reads and checks the file at `path` (format, ranges).
    pub fn read(path: &Path) -> Result<Self, CalibrationError> {
        let text = std::fs::read_to_string(path).map_err(|source| CalibrationError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let invalid = |what: String| CalibrationError::Invalid {
            path: path.to_path_buf(),
            what,
        };
        let c: Calibration = toml::from_str(&text).map_err(|e| invalid(e.to_string()))?;
        if c.format != FORMAT {
            return Err(invalid(format!(
                "format {} (this dcspose reads format {FORMAT})",
                c.format
            )));
        }
        if !(c.threshold.is_finite() && c.threshold > 0.0 && c.threshold < 1.0) {
            return Err(invalid(format!(
                "threshold {} is not inside 0..1",
                c.threshold
            )));
        }
        Ok(c)
    }

    /// Writes the file (a header comment, then the TOML), replacing it atomically.
    pub fn write(&self, path: &Path) -> Result<(), CalibrationError> {
        let io = |source| CalibrationError::Io {
            path: path.to_path_buf(),
            source,
        };
        let body = toml::to_string(self).map_err(|e| CalibrationError::Invalid {
            path: path.to_path_buf(),
            what: e.to_string(),
        })?;
        let text = format!(
            "# dcspose acceptance calibration of part {} (written by `dcspose calibrate accept`;\n\
             # docs/calibration.md). The reported confidence maps `threshold` to {ANCHOR}.\n{body}",
            self.obj_id
        );
        let tmp = path.with_extension("toml.tmp");
        std::fs::write(&tmp, text).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// Checks that this calibration (read from `path`) belongs to `bank`.
    pub fn check_bank(&self, path: &Path, bank: &Bank) -> Result<(), CalibrationError> {
        let other = |what: String| CalibrationError::OtherBank {
            path: path.to_path_buf(),
            bank: bank.path().to_path_buf(),
            what,
        };
        if self.obj_id != bank.info().object_id {
            return Err(other(format!(
                "it calibrates part {}, the bank holds part {}",
                self.obj_id,
                bank.info().object_id
            )));
        }
        if self.bank_fingerprint != bank.fingerprint() {
            return Err(other(
                "the bank's fingerprint differs (the bank was rebuilt after calibration)".into(),
            ));
        }
        Ok(())
    }

    /// The confidence of a raw verification score (see the module header).
    pub fn confidence(&self, raw: f32) -> f32 {
        confidence(raw, self.threshold)
    }
}

/// `raw` mapped piecewise linearly through `(0, 0)`, `(threshold, ANCHOR)`, `(1, 1)`.
pub fn confidence(raw: f32, threshold: f32) -> f32 {
    let raw = raw.clamp(0.0, 1.0);
    let t = threshold.clamp(1e-3, 1.0 - 1e-3);
    if raw <= t {
        ANCHOR * raw / t
    } else {
        ANCHOR + (1.0 - ANCHOR) * (raw - t) / (1.0 - t)
    }
}

/// How far above the highest negative scoring below it a threshold lies at least
/// ([`choose_threshold`]): a change as small as rendering the part with a coarser mesh
/// moves raw scores by about 0.01, and the halfway rule had left thresholds 0.003 above
/// a negative, so that an unseen shape scoring 0.585 passed a threshold of 0.581 (docs/
/// calibration.md, "Session 12").
pub const NEGATIVE_MARGIN: f32 = 0.02;

/// The threshold rule of `dcspose calibrate accept` over labelled raw scores
/// `(score, correct)`: the least score `s` such that the instances scoring at least `s`
/// are at least `target` correct, then moved down halfway to the highest negative
/// scoring below it, but never within `margin` of that negative (the samples are few: an
/// unseen negative slightly above the ones seen should not pass), never below `floor`.
/// `None` when no positive reaches the target precision.
pub fn choose_threshold(
    samples: &[(f32, bool)],
    target: f32,
    floor: f32,
    margin: f32,
) -> Option<f32> {
    let mut s: Vec<(f32, bool)> = samples
        .iter()
        .copied()
        .filter(|x| x.0.is_finite())
        .collect();
    s.sort_by(|a, b| b.0.total_cmp(&a.0));
    let (mut tp, mut fp) = (0u32, 0u32);
    let mut best: Option<f32> = None;
    let mut i = 0;
    while i < s.len() {
        // Equal scores are one step: a threshold cannot split them.
        let v = s[i].0;
        while i < s.len() && s[i].0 == v {
            if s[i].1 {
                tp += 1;
            } else {
                fp += 1;
            }
            i += 1;
        }
        if tp > 0 && tp as f32 / (tp + fp) as f32 >= target {
            best = Some(v);
        }
    }
    let t = best?;
    let below = s
        .iter()
        .filter(|x| !x.1 && x.0 < t)
        .map(|x| x.0)
        .fold(f32::NEG_INFINITY, f32::max);
    let t = if below.is_finite() {
        (0.5 * (t + below)).max(below + margin)
    } else {
        t
    };
    Some(t.max(floor).min(0.99))
}

/// The threshold when [`choose_threshold`] finds none (a negative outscores every
/// positive that would reach the target): halfway from the highest negative to 1, so
/// that nothing seen wrong passes (the part is then rarely `ok`: precision before
/// recall), at most 0.99 and at least `floor`.
pub fn strict_threshold(samples: &[(f32, bool)], floor: f32) -> f32 {
    (0.5 * (highest_negative(samples) + 1.0))
        .max(floor)
        .min(0.99)
}

/// The highest score of a negative (0 when there is none).
pub fn highest_negative(samples: &[(f32, bool)]) -> f32 {
    highest_negative_index(samples).map_or(0.0, |i| samples[i].0.max(0.0))
}

/// Where in `samples` the highest-scoring negative is (of equals the last; `None` when
/// there is none).
pub fn highest_negative_index(samples: &[(f32, bool)]) -> Option<usize> {
    samples
        .iter()
        .enumerate()
        .filter(|(_, x)| !x.1 && x.0.is_finite())
        .max_by(|a, b| a.1 .0.total_cmp(&b.1 .0))
        .map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confidence_maps_the_threshold_to_the_anchor_and_keeps_the_ends() {
        assert_eq!(confidence(0.0, 0.8), 0.0);
        assert!((confidence(0.8, 0.8) - ANCHOR).abs() < 1e-6);
        assert!((confidence(1.0, 0.8) - 1.0).abs() < 1e-6);
        assert!((confidence(0.4, 0.8) - ANCHOR / 2.0).abs() < 1e-6);
        // Monotone, and below the anchor exactly when below the threshold.
        let mut last = -1.0;
        for i in 0..=100 {
            let r = i as f32 / 100.0;
            let c = confidence(r, 0.55);
            assert!(c >= last, "{r}: {c} < {last}");
            assert_eq!(c >= ANCHOR - 1e-6, r >= 0.55 - 1e-6, "{r}: {c}");
            last = c;
        }
    }

    #[test]
    fn the_threshold_reaches_the_precision_and_stays_above_the_negatives_seen() {
        // Positives 0.9, 0.85, 0.8, 0.6; negatives 0.7, 0.5.
        let s = [
            (0.9, true),
            (0.85, true),
            (0.8, true),
            (0.7, false),
            (0.6, true),
            (0.5, false),
        ];
        // 99.5 %: only the three above 0.7 qualify; halfway to the negative at 0.7.
        let t = choose_threshold(&s, 0.995, 0.3, 0.0).unwrap();
        assert!((t - 0.75).abs() < 1e-6, "{t}");
        // 75 %: 4 of 5 at 0.6 (80 %), 4 of 6 at 0.5 (67 %): 0.6, halfway to 0.5.
        let t = choose_threshold(&s, 0.75, 0.3, 0.0).unwrap();
        assert!((t - 0.55).abs() < 1e-6, "{t}");
        // The floor holds; no positive: none.
        assert_eq!(choose_threshold(&s, 0.75, 0.7, 0.0), Some(0.7));
        assert_eq!(choose_threshold(&[(0.9, false)], 0.9, 0.3, 0.0), None);
        // A negative above every positive: no precision threshold; the strict one lies
        // above that negative.
        let s = [(0.9, false), (0.85, true), (0.5, false)];
        assert_eq!(choose_threshold(&s, 0.995, 0.3, 0.0), None);
        assert!((strict_threshold(&s, 0.3) - 0.95).abs() < 1e-6);
        assert_eq!(strict_threshold(&[(0.999, false)], 0.3), 0.99);
        // No negative at all: the lowest positive.
        assert_eq!(
            choose_threshold(&[(0.9, true), (0.6, true)], 0.99, 0.3, NEGATIVE_MARGIN),
            Some(0.6)
        );
        // The margin: halfway between a positive at 0.71 and a negative at 0.70 would
        // be 0.705; with the margin the threshold stays 0.02 above the negative, and
        // that positive is not accepted (precision first). A wide gap keeps halfway.
        let close = [(0.9, true), (0.71, true), (0.7, false)];
        let t = choose_threshold(&close, 0.995, 0.3, 0.0).unwrap();
        assert!((t - 0.705).abs() < 1e-6, "{t}");
        let t = choose_threshold(&close, 0.995, 0.3, NEGATIVE_MARGIN).unwrap();
        assert!((t - 0.72).abs() < 1e-6, "{t}");
        let t = choose_threshold(&s[1..], 0.995, 0.3, NEGATIVE_MARGIN).unwrap();
        assert!((t - 0.675).abs() < 1e-6, "{t}");
    }

    #[test]
    fn a_file_round_trips_and_a_bad_one_names_itself() {
        let dir = std::env::temp_dir().join(format!("dcspose-calib-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("obj_000007.accept.toml");
        let c = Calibration {
            format: FORMAT,
            obj_id: 7,
            bank_fingerprint: "ab".repeat(32),
            threshold: 0.62,
            target_precision: 0.995,
            ppf_max_points: Some(1000),
            evidence: Evidence {
                images: 40,
                positives: 30,
                negatives: 100,
                positives_accepted: 25,
                negatives_accepted: 0,
                highest_negative: 0.58,
                seed: 1,
                rule: "test".into(),
                highest_negative_at: None,
                ppf_cap: Some("model 3000 points; capped at 1000: kept".into()),
            },
        };
        c.write(&path).unwrap();
        assert_eq!(Calibration::read(&path).unwrap(), c);
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(&path, text.replace("threshold = 0.62", "threshold = 1.5")).unwrap();
        let e = Calibration::read(&path).unwrap_err().to_string();
        assert!(
            e.contains("obj_000007.accept.toml") && e.contains("threshold"),
            "{e}"
        );
        std::fs::write(&path, "format = 1\nobj-id = 7\ntreshold = 0.5\n").unwrap();
        let e = Calibration::read(&path).unwrap_err().to_string();
        assert!(e.contains("treshold"), "{e}");
        assert_eq!(
            path_beside(Path::new("/b/obj_000007.bank")),
            Path::new("/b/obj_000007.accept.toml")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

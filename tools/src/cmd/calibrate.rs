//! `dcspose calibrate`: hand-eye calibration (`hand-eye`, here) and a part's accept threshold
//! (`accept`, in `calibrate_accept.rs`). `hand-eye`: calibration from pose pairs (docs/robot.md
//! "Hand-eye calibration"). Reads the robot's flange poses with the camera's
//! observations of one calibration part, solves `AX = XB` (dcspose-robot), prints the
//! per-sample residuals and the verdict, and writes the `[robot]` section.
//!
//! Inputs (the flange in the robot's units and convention, the part's pose as dcspose
//! writes it: `R` row-major, `t` in mm, camera frame):
//! - `--pairs FILE.csv`: per line `x,y,z,o1,o2,o3[,o4],r11,...,r33,tx,ty,tz`
//!   (a header line and `#` comments are skipped);
//! - `--pairs FILE.json`: `[{"flange": {"position": [..], "orientation": [..]},
//!   "camera": {"R": [..], "t": [..]}}, ..]`, where `camera` may also be a dcspose
//!   result object (its `pose` is used);
//! - `--flange FILE.csv --results FILE.csv`: flange poses (`x,y,z,o1,o2,o3[,o4]` per
//!   line) and the BOP results CSV of `dcspose estimate` on the recorded images, paired
//!   in order (results sorted by scene and image).

use anyhow::{bail, ensure, Context};
use dcspose_config::robot::RobotConfig;
use dcspose_config::robot::{convention_name, AngleUnit, HandEyeMode, LengthUnit};
use dcspose_robot::handeye::{calibrate, Sample, Tolerance, Verdict};
use dcspose_robot::{pose_from_config, pose_to_config, Pose, RobotPoseConfig};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Arguments of `dcspose calibrate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The calibration.
    #[command(subcommand)]
    pub what: What,
}

/// What to calibrate.
#[derive(Debug, clap::Subcommand)]
pub enum What {
    /// Camera to robot: writes the `[robot]` section.
    HandEye(HandEyeArgs),
    /// A part's accept threshold from rendered positives and negatives: writes
    /// `obj_XXXXXX.accept.toml` beside its bank (docs/calibration.md).
    Accept(super::calibrate_accept::AcceptArgs),
}

/// Arguments of `dcspose calibrate hand-eye`.
#[derive(Debug, clap::Args)]
pub struct HandEyeArgs {
    /// `eye-to-hand` (fixed camera, part in the gripper) or `eye-in-hand` (camera on
    /// the flange, part fixed in the cell).
    #[arg(long)]
    pub mode: String,
    /// The robot's orientation convention: zyx, xyz-fixed, zyz, rotation-vector, quaternion.
    #[arg(long, default_value = "zyx")]
    pub convention: String,
    /// The robot's length unit: mm or m.
    #[arg(long, default_value = "mm")]
    pub length_unit: String,
    /// The robot's angle unit: deg or rad.
    #[arg(long, default_value = "deg")]
    pub angle_unit: String,
    /// Pose pairs, CSV or JSON (see the module docs).
    #[arg(long, conflicts_with_all = ["flange", "results"])]
    pub pairs: Option<PathBuf>,
    /// Flange poses, one per line, paired with `--results`.
    #[arg(long, requires = "results")]
    pub flange: Option<PathBuf>,
    /// dcspose BOP results CSV of the calibration images.
    #[arg(long, requires = "flange")]
    pub results: Option<PathBuf>,
    /// Largest acceptable per-sample position residual, mm.
    #[arg(long, default_value_t = 2.0)]
    pub tol_mm: f64,
    /// Largest acceptable per-sample rotation residual, degrees.
    #[arg(long, default_value_t = 0.5)]
    pub tol_deg: f64,
    /// Where to write the `[robot]` section (default: standard output).
    #[arg(long, short)]
    pub out: Option<PathBuf>,
    /// Write the section even when the verdict is `poor`.
    #[arg(long)]
    pub force: bool,
}

/// Runs `dcspose calibrate`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.what {
        What::HandEye(a) => hand_eye(a),
        What::Accept(a) => super::calibrate_accept::accept(a),
    }
}

/// A config enum from its kebab-case name, with the choices in the error.
fn enum_arg<T: serde::de::DeserializeOwned>(
    flag: &str,
    v: &str,
    choices: &str,
) -> anyhow::Result<T> {
    serde_json::from_value(Value::String(v.into()))
        .map_err(|_| anyhow::anyhow!("--{flag} `{v}`: expected one of {choices}"))
}

fn hand_eye(a: HandEyeArgs) -> anyhow::Result<()> {
    let cell = RobotConfig {
        mode: enum_arg("mode", &a.mode, "eye-to-hand, eye-in-hand")?,
        convention: enum_arg(
            "convention",
            &a.convention,
            "zyx, xyz-fixed, zyz, rotation-vector, quaternion",
        )?,
        length_unit: enum_arg::<LengthUnit>("length-unit", &a.length_unit, "mm, m")?,
        angle_unit: enum_arg::<AngleUnit>("angle-unit", &a.angle_unit, "deg, rad")?,
        ..RobotConfig::default()
    };
    let samples = match (&a.pairs, &a.flange, &a.results) {
        (Some(p), _, _) => read_pairs(p, &cell)?,
        (None, Some(f), Some(r)) => read_flange_and_results(f, r, &cell)?,
        _ => bail!("give --pairs FILE, or --flange FILE with --results FILE"),
    };
    let tol = Tolerance {
        mm: a.tol_mm,
        deg: a.tol_deg,
    };
    let cal = calibrate(cell.mode, &samples, tol).context("hand-eye calibration")?;
    eprintln!("| sample | residual mm | residual deg |");
    eprintln!("|---|---|---|");
    for (i, r) in cal.residuals.iter().enumerate() {
        let flag = if r.mm > tol.mm || r.deg > tol.deg {
            " (over tolerance)"
        } else {
            ""
        };
        eprintln!("| {} | {:.3} | {:.4}{flag} |", i + 1, r.mm, r.deg);
    }
    eprintln!(
        "{} samples, {} motion pairs: rms {:.3} mm {:.4} deg, max {:.3} mm {:.4} deg (tolerance {} mm {} deg)",
        samples.len(),
        cal.pairs,
        cal.rms_mm,
        cal.rms_deg,
        cal.max_mm,
        cal.max_deg,
        tol.mm,
        tol.deg
    );
    eprintln!("verdict: {}", cal.verdict.as_str());
    if cal.verdict == Verdict::Poor && !a.force {
        bail!("verdict poor: the [robot] section was not written (check the samples over tolerance, or --force)");
    }
    let section = RobotConfig {
        transform: pose_to_config(&cal.transform, &cell),
        ..cell
    };
    let text = section_text(&section, &cal)?;
    match &a.out {
        Some(p) => {
            std::fs::write(p, &text).with_context(|| format!("cannot write {}", p.display()))?;
            eprintln!("[robot] section written to {}", p.display());
        }
        None => print!("{text}"),
    }
    Ok(())
}

fn section_text(
    section: &RobotConfig,
    cal: &dcspose_robot::handeye::Calibration,
) -> anyhow::Result<String> {
    #[derive(serde::Serialize)]
    struct Wrap<'a> {
        robot: &'a RobotConfig,
    }
    let what = match section.mode {
        HandEyeMode::EyeToHand => "base_from_camera",
        HandEyeMode::EyeInHand => "flange_from_camera",
    };
    Ok(format!(
        "# dcspose calibrate hand-eye: transform = {what} ({}, {:?}/{:?}); \
         {} samples, rms {:.3} mm {:.4} deg, verdict {}\n{}",
        convention_name(section.convention),
        section.length_unit,
        section.angle_unit,
        cal.residuals.len(),
        cal.rms_mm,
        cal.rms_deg,
        cal.verdict.as_str(),
        toml::to_string(&Wrap { robot: section })?
    ))
}

/// Numbers of one CSV line (`what` names it in errors).
fn numbers(line: &str, what: &str) -> anyhow::Result<Vec<f64>> {
    line.split(',')
        .map(|f| {
            let f = f.trim();
            f.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .with_context(|| format!("{what}: `{f}` is not a finite number"))
        })
        .collect()
}

/// The data lines of a CSV file: (1-based line number, text), no comments, no header.
fn csv_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
        .filter(|(_, l)| {
            let first = l.split(',').next().unwrap_or("").trim();
            first.parse::<f64>().is_ok()
        })
}

fn flange_pose(v: &[f64], cell: &RobotConfig, what: &str) -> anyhow::Result<Pose> {
    let p = RobotPoseConfig {
        position: [v[0], v[1], v[2]],
        orientation: v[3..].to_vec(),
    };
    pose_from_config(&p, cell).with_context(|| format!("{what}: flange pose"))
}

fn camera_pose(r: &[f64], t: &[f64], what: &str) -> anyhow::Result<Pose> {
    let r: [f64; 9] = r
        .try_into()
        .map_err(|_| anyhow::anyhow!("{what}: R needs 9 numbers"))?;
    let t: [f64; 3] = t
        .try_into()
        .map_err(|_| anyhow::anyhow!("{what}: t needs 3 numbers"))?;
    let p = Pose::from_bop(&r, &t);
    ensure!(
        dcspose_robot::is_rotation(p.r, 1e-4),
        "{what}: R is not a rotation (orthonormal, determinant 1)"
    );
    Ok(p)
}

fn read(path: &Path) -> anyhow::Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
}

fn read_pairs(path: &Path, cell: &RobotConfig) -> anyhow::Result<Vec<Sample>> {
    let text = read(path)?;
    let n = cell.convention.len();
    if path.extension().is_some_and(|e| e == "json") {
        let v: Vec<Value> = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a JSON array of pairs", path.display()))?;
        return v
            .iter()
            .enumerate()
            .map(|(i, p)| {
                json_pair(p, cell).with_context(|| format!("{}: pair {i}", path.display()))
            })
            .collect();
    }
    let want = 3 + n + 12;
    csv_lines(&text)
        .map(|(no, line)| {
            let what = format!("{}:{no}", path.display());
            let v = numbers(line, &what)?;
            ensure!(
                v.len() == want,
                "{what}: {} fields; want {want} (x,y,z, {n} orientation numbers for `{}`, R as 9, t as 3)",
                v.len(),
                convention_name(cell.convention)
            );
            Ok(Sample {
                base_from_flange: flange_pose(&v[..3 + n], cell, &what)?,
                camera_from_target: camera_pose(&v[3 + n..want - 3], &v[want - 3..], &what)?,
            })
        })
        .collect()
}

fn json_numbers(v: Option<&Value>, key: &str) -> anyhow::Result<Vec<f64>> {
    v.and_then(Value::as_array)
        .with_context(|| format!("`{key}` missing or not an array"))?
        .iter()
        .map(|x| {
            x.as_f64()
                .with_context(|| format!("`{key}` holds a non-number"))
        })
        .collect()
}

fn json_pair(p: &Value, cell: &RobotConfig) -> anyhow::Result<Sample> {
    let f = p.get("flange").context("`flange` missing")?;
    let pos = json_numbers(f.get("position"), "flange.position")?;
    ensure!(pos.len() == 3, "`flange.position` needs 3 numbers");
    let mut v = pos;
    v.extend(json_numbers(f.get("orientation"), "flange.orientation")?);
    let c = p.get("camera").context("`camera` missing")?;
    let c = c.get("pose").filter(|p| !p.is_null()).unwrap_or(c);
    Ok(Sample {
        base_from_flange: flange_pose(&v, cell, "flange")?,
        camera_from_target: camera_pose(
            &json_numbers(c.get("R"), "camera.R")?,
            &json_numbers(c.get("t"), "camera.t")?,
            "camera",
        )?,
    })
}

fn read_flange_and_results(
    flange: &Path,
    results: &Path,
    cell: &RobotConfig,
) -> anyhow::Result<Vec<Sample>> {
    let text = read(flange)?;
    let n = cell.convention.len();
    let poses: Vec<Pose> = csv_lines(&text)
        .map(|(no, line)| {
            let what = format!("{}:{no}", flange.display());
            let v = numbers(line, &what)?;
            ensure!(
                v.len() == 3 + n,
                "{what}: {} fields; want {}",
                v.len(),
                3 + n
            );
            flange_pose(&v, cell, &what)
        })
        .collect::<anyhow::Result<_>>()?;
    let mut est = dcspose_bop::results::read_results(results)?;
    est.sort_by_key(|e| (e.scene_id, e.im_id));
    ensure!(
        est.len() == poses.len(),
        "{} has {} flange poses but {} has {} results: one result per calibration image is needed",
        flange.display(),
        poses.len(),
        results.display(),
        est.len()
    );
    Ok(poses
        .into_iter()
        .zip(est)
        .map(|(f, e)| Sample {
            base_from_flange: f,
            camera_from_target: e.pose,
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_lines_skip_header_and_comments_and_keep_line_numbers() {
        let text = "x,y,z\n# note\n\n1,2,3\n 4,5,6\n";
        let got: Vec<(usize, &str)> = csv_lines(text).collect();
        assert_eq!(got, vec![(4, "1,2,3"), (5, "4,5,6")]);
        let e = numbers("1,x,3", "f.csv:4").unwrap_err();
        assert_eq!(e.to_string(), "f.csv:4: `x` is not a finite number");
    }
}

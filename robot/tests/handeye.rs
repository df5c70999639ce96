//! Hand-eye calibration on synthetic pose pairs: a known transform recovered for both
//! mounts, exactly without noise and within a bound that scales with the noise, plus
//! the degenerate and too-few cases. Run with `--nocapture` for the error-vs-noise table
//! (docs/robot.md quotes it).

use dcspose_robot::handeye::{calibrate, Sample, Tolerance, Verdict};
use dcspose_robot::{angle_deg, distance_mm, HandEyeMode, Pose, RobotError};
use glam::{DMat3, DQuat, DVec3};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

fn rot(axis: DVec3, deg: f64) -> DMat3 {
    DMat3::from_quat(DQuat::from_axis_angle(axis.normalize(), deg.to_radians()))
}

fn random_axis(rng: &mut impl Rng) -> DVec3 {
    loop {
        let v = DVec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        if let Some(n) = v.try_normalize() {
            return n;
        }
    }
}

/// A pose perturbed by Gaussian noise: `sigma_mm` per axis, `sigma_deg` about a random axis.
fn noisy(p: Pose, sigma_mm: f64, sigma_deg: f64, rng: &mut impl Rng) -> Pose {
    if sigma_mm == 0.0 && sigma_deg == 0.0 {
        return p;
    }
    let n = Normal::new(0.0, 1.0).unwrap();
    let dt = DVec3::new(n.sample(rng), n.sample(rng), n.sample(rng)) * sigma_mm;
    let dr = rot(random_axis(rng), n.sample(rng) * sigma_deg);
    Pose::new(dr * p.r, p.t + dt)
}

struct Setup {
    x: Pose,
    samples: Vec<Sample>,
}

/// A cell with a known `x`, `n` flange poses turning up to 35 degrees about random axes
/// around a working pose, and camera observations of the target with noise.
fn setup(mode: HandEyeMode, n: usize, sigma_mm: f64, sigma_deg: f64, seed: u64) -> Setup {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let flip = DMat3::from_rotation_x(std::f64::consts::PI);
    let (x, fixed) = match mode {
        // Camera 80 mm off the flange, looking along the tool; target 500 mm below.
        HandEyeMode::EyeInHand => (
            Pose::new(
                rot(DVec3::new(0.3, -0.2, 1.0), 25.0),
                DVec3::new(60.0, -40.0, 80.0),
            ),
            Pose::new(rot(DVec3::Z, 40.0), DVec3::new(600.0, 100.0, 0.0)),
        ),
        // Camera 1.2 m above the base looking down; the target held 120 mm off the flange.
        HandEyeMode::EyeToHand => (
            Pose::new(
                flip * rot(DVec3::new(0.1, 0.2, 1.0), 30.0),
                DVec3::new(400.0, -150.0, 1200.0),
            ),
            Pose::new(
                rot(DVec3::new(1.0, 1.0, 0.0), 15.0),
                DVec3::new(10.0, 0.0, 120.0),
            ),
        ),
    };
    let home = Pose::new(flip, DVec3::new(600.0, 100.0, 500.0));
    let samples = (0..n)
        .map(|_| {
            let wobble = rot(random_axis(&mut rng), rng.random_range(10.0..35.0));
            let shift = DVec3::new(
                rng.random_range(-100.0..100.0),
                rng.random_range(-100.0..100.0),
                rng.random_range(-50.0..50.0),
            );
            let f = Pose::new(home.r * wobble, home.t + shift);
            let c = match mode {
                HandEyeMode::EyeInHand => f.compose(&x).inverse().compose(&fixed),
                HandEyeMode::EyeToHand => x.inverse().compose(&f).compose(&fixed),
            };
            Sample {
                base_from_flange: f,
                camera_from_target: noisy(c, sigma_mm, sigma_deg, &mut rng),
            }
        })
        .collect();
    Setup { x, samples }
}

#[test]
fn recovers_the_transform_for_both_mounts_against_the_noise() {
    println!("| mount | pairs | noise mm | noise deg | error mm | error deg | rms resid mm | rms resid deg | verdict |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for mode in [HandEyeMode::EyeInHand, HandEyeMode::EyeToHand] {
        for (sigma_mm, sigma_deg) in [(0.0, 0.0), (0.2, 0.05), (0.5, 0.1), (1.0, 0.3)] {
            let s = setup(mode, 15, sigma_mm, sigma_deg, 11);
            let cal = calibrate(mode, &s.samples, Tolerance::default()).unwrap();
            let e_mm = distance_mm(&cal.transform, &s.x);
            let e_deg = angle_deg(&cal.transform, &s.x);
            println!(
                "| {mode:?} | {} | {sigma_mm} | {sigma_deg} | {e_mm:.3} | {e_deg:.4} | {:.3} | {:.4} | {} |",
                s.samples.len(),
                cal.rms_mm,
                cal.rms_deg,
                cal.verdict.as_str()
            );
            if sigma_mm == 0.0 {
                assert!(
                    e_mm < 1e-6 && e_deg < 1e-6,
                    "{mode:?}: {e_mm} mm {e_deg} deg"
                );
                assert!(cal.max_mm < 1e-6 && cal.max_deg < 1e-6);
                assert_eq!(cal.verdict, Verdict::Good);
            } else {
                // The translation error grows with the rotation noise times the lever arm
                // (the target is 0.5-1.2 m from the camera: about 20 mm per degree).
                let bound_mm = 3.0 * sigma_mm + 25.0 * sigma_deg;
                assert!(
                    e_mm < bound_mm,
                    "{mode:?} {sigma_mm}: {e_mm} mm > {bound_mm}"
                );
                assert!(e_deg < 2.0 * sigma_deg, "{mode:?} {sigma_deg}: {e_deg} deg");
                assert_eq!(cal.residuals.len(), 15);
            }
        }
    }
}

#[test]
fn a_bad_sample_shows_in_its_residual_and_the_verdict() {
    let mode = HandEyeMode::EyeInHand;
    let mut s = setup(mode, 10, 0.1, 0.02, 5);
    let good = calibrate(mode, &s.samples, Tolerance::default()).unwrap();
    assert_eq!(good.verdict, Verdict::Good, "{good:?}");
    // The robot reported the wrong flange pose for sample 4: 15 mm off.
    s.samples[4].base_from_flange.t.x += 15.0;
    let bad = calibrate(mode, &s.samples, Tolerance::default()).unwrap();
    assert_eq!(bad.verdict, Verdict::Poor);
    let worst = (0..10)
        .max_by(|&a, &b| bad.residuals[a].mm.total_cmp(&bad.residuals[b].mm))
        .unwrap();
    assert_eq!(worst, 4, "{:?}", bad.residuals);
}

#[test]
fn degenerate_motions_and_too_few_samples_are_errors() {
    let mode = HandEyeMode::EyeInHand;
    let s = setup(mode, 2, 0.0, 0.0, 3);
    assert_eq!(
        calibrate(mode, &s.samples, Tolerance::default()),
        Err(RobotError::TooFewSamples { got: 2, want: 3 })
    );
    // Flange turning about its z only (a common mistake: only the last joint moves).
    let base = setup(mode, 6, 0.0, 0.0, 3);
    let x = base.x;
    let fixed = Pose::new(DMat3::IDENTITY, DVec3::new(600.0, 0.0, 0.0));
    let samples: Vec<Sample> = (0..6)
        .map(|k| {
            let f = Pose::new(
                rot(DVec3::Z, 20.0 * k as f64),
                DVec3::new(500.0, 0.0, 400.0),
            );
            Sample {
                base_from_flange: f,
                camera_from_target: f.compose(&x).inverse().compose(&fixed),
            }
        })
        .collect();
    assert!(matches!(
        calibrate(mode, &samples, Tolerance::default()),
        Err(RobotError::Degenerate(_))
    ));
}

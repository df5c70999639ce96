//! Owns detect mode's ranking frame (`[pipeline] rank`, `rank-direction`, `rank-frame`)
//! and each instance's `pickable` flag ([`pick`]):
//! turns `rank = "highest"` along a direction given in the camera frame or in the robot
//! base frame into the engine's camera-frame [`Strategy`] for one trigger.
//!
//! "Highest in the base frame" is `d_base . (R_bc p + t_bc)` for an instance at camera
//! position `p`: the same order as `(R_bc^T d_base) . p` (the `d_base . t_bc` term is the
//! same for every instance), so the base-frame ranking is the camera-frame ranking along
//! the base direction rotated into the camera. Eye-to-hand cells have a fixed
//! `base_from_camera` (rotated once, at load); eye-in-hand cells take the trigger's
//! flange pose (`base_from_flange ∘ flange_from_camera`), and a trigger without a usable
//! flange (GPIO, a socket trigger without `flange`, a flange that does not fit the
//! convention) is ranked nearest to the camera first: without the flange the base's up is
//! unknown in the camera, and read as camera coordinates the base direction would rank
//! backwards (the base's up `[0, 0, 1]` is the camera's forward: the farthest part
//! first). That result says why through its `base_error` (`no_flange`, `bad_flange`),
//! and the daemon logs it (at most every 10 s).
//!
//! Nothing here allocates per trigger.

use std::time::{Duration, Instant};

use dcspose_config::robot::HandEyeMode;
use dcspose_config::{Config, RankFrame, RankMethod};
use dcspose_protocol::Flange;
use dcspose_robot::Cell;
use dcspose_vision::rank::Strategy;
use glam::DVec3;

/// How often the eye-in-hand fallback is logged at most.
const FALLBACK_WARN_EVERY: Duration = Duration::from_secs(10);

/// The ranking of a loaded configuration.
#[derive(Debug, Clone)]
pub enum Ranking {
    /// The same strategy for every trigger (score, nearest, highest in the camera frame,
    /// or highest in the base frame of an eye-to-hand cell, rotated into the camera).
    Fixed(Strategy),
    /// Highest in the base frame of an eye-in-hand cell: through each trigger's flange.
    ThroughFlange {
        /// The cell (its convention reads the flange; its transform is
        /// `flange_from_camera`).
        cell: Box<Cell>,
        /// The direction, base frame, unit length.
        up: DVec3,
    },
}

/// Why a trigger was not ranked in the frame the config asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fallback {
    /// Eye-in-hand, base frame, and the trigger carried no flange pose.
    NoFlange,
    /// Eye-in-hand, base frame, and the flange does not fit the cell's convention.
    BadFlange,
}

impl Ranking {
    /// From `[pipeline]` and `[robot]`. `rank-frame = "base"` without a `[robot]`
    /// section (the config check refuses it) or with a section the cell cannot be built
    /// from is an error naming the key.
    pub fn from_config(c: &Config) -> Result<Self, String> {
        let p = &c.pipeline;
        let d = DVec3::from_array(p.rank_direction).normalize_or_zero();
        let strategy = match p.rank {
            RankMethod::Score => return Ok(Self::Fixed(Strategy::Score)),
            RankMethod::Nearest => return Ok(Self::Fixed(Strategy::Nearest)),
            RankMethod::Highest => Strategy::Highest(d),
        };
        if p.rank_frame == RankFrame::Camera {
            return Ok(Self::Fixed(strategy));
        }
        let robot = c.robot.as_ref().ok_or(
            "[pipeline] rank-frame = \"base\" needs a [robot] section (where the camera is \
             relative to the robot base)",
        )?;
        let cell = Cell::from_config(robot)
            .map_err(|e| format!("[pipeline] rank-frame = \"base\": [robot]: {e}"))?;
        Ok(match cell.mode {
            HandEyeMode::EyeToHand => {
                Self::Fixed(Strategy::Highest(cell.transform.r.transpose() * d))
            }
            HandEyeMode::EyeInHand => Self::ThroughFlange {
                cell: Box::new(cell),
                up: d,
            },
        })
    }

    /// The camera-frame strategy for a trigger with `flange`, and the fallback taken
    /// when the trigger cannot be ranked as configured.
    pub fn strategy(&self, flange: Option<&Flange>) -> (Strategy, Option<Fallback>) {
        match self {
            Self::Fixed(s) => (*s, None),
            Self::ThroughFlange { cell, up } => {
                let Some(f) = flange else {
                    return (Strategy::Nearest, Some(Fallback::NoFlange));
                };
                let Ok(base_from_flange) = cell.from_robot(f.position, f.orientation()) else {
                    return (Strategy::Nearest, Some(Fallback::BadFlange));
                };
                let base_from_camera = base_from_flange.r * cell.transform.r;
                (Strategy::Highest(base_from_camera.transpose() * *up), None)
            }
        }
    }

    /// What `status` (the estimator's description) says about the ranking.
    pub fn describe(&self) -> &'static str {
        match self {
            Self::Fixed(Strategy::Score) => "rank by score",
            Self::Fixed(Strategy::Nearest) => "rank nearest first",
            Self::Fixed(Strategy::Highest(_)) => "rank highest first",
            Self::ThroughFlange { .. } => "rank highest first (base frame, through the flange)",
        }
    }
}

/// A rate limit for the fallback's WARN: at most one per [`FALLBACK_WARN_EVERY`], with
/// the count of the fallbacks it stands for.
#[derive(Debug, Default)]
pub struct FallbackLog {
    last: Option<Instant>,
    unwarned: u64,
}

impl FallbackLog {
    /// Logs `fallback` (rate-limited).
    pub fn note(&mut self, fallback: Fallback) {
        self.unwarned += 1;
        let now = Instant::now();
        if self
            .last
            .is_some_and(|t| now.duration_since(t) < FALLBACK_WARN_EVERY)
        {
            return;
        }
        let why = match fallback {
            Fallback::NoFlange => "the trigger carried no flange pose",
            Fallback::BadFlange => "the trigger's flange does not fit the [robot] convention",
        };
        tracing::warn!(
            triggers = self.unwarned,
            "rank-frame = \"base\" (eye-in-hand): {why}; instances ranked nearest to the \
             camera first (the result's base_error says why)"
        );
        self.last = Some(now);
        self.unwarned = 0;
    }
}

/// An instance's pick is free when at least this share of its surface facing the camera
/// is measured...
pub const PICK_MIN_VISIBLE: f32 = 0.8;
/// ...and at most this share of it lies behind something measured nearer (a part on top
/// of it, along the camera's line of sight).
pub const PICK_MAX_COVERED: f32 = 0.05;

/// `(visible, pickable)` of an instance from its verification counts: the share of its
/// rendered surface the measurement shows (inliers), and whether it is accepted, that
/// visible, and at most [`PICK_MAX_COVERED`] of it covered (occluded: measured nearer).
pub fn pick(v: &dcspose_vision::verify::Verification, accepted: bool) -> (f32, bool) {
    if v.rendered == 0 {
        return (0.0, false);
    }
    let n = v.rendered as f32;
    let visible = v.inliers as f32 / n;
    let covered = v.occluded as f32 / n;
    (
        visible,
        accepted && visible >= PICK_MIN_VISIBLE && covered <= PICK_MAX_COVERED,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcspose_vision::image::BBox;
    use dcspose_vision::rank::{rank, Candidate};

    #[derive(Debug, Clone, Copy)]
    struct At(&'static str, DVec3);
    impl Candidate for At {
        fn score(&self) -> f32 {
            0.5
        }
        fn bbox(&self) -> BBox {
            BBox {
                x: 0,
                y: 0,
                w: 1,
                h: 1,
            }
        }
        fn position(&self) -> DVec3 {
            self.1
        }
    }

    /// Two parts seen by a camera looking straight down from 1 m above the base origin
    /// (camera x = base x, camera y = base -y, camera z = base -z): `top` 600 mm away
    /// (base z 400), `low` 700 mm away (base z 300) but 150 mm further to the image's
    /// top (camera -y).
    fn instances() -> [At; 2] {
        [
            At("low", DVec3::new(0.0, -150.0, 700.0)),
            At("top", DVec3::new(0.0, 0.0, 600.0)),
        ]
    }

    fn order(ranking: &Ranking, flange: Option<&Flange>) -> ([&'static str; 2], Option<Fallback>) {
        let (s, fb) = ranking.strategy(flange);
        let mut v = instances();
        rank(&mut v, s);
        ([v[0].0, v[1].0], fb)
    }

    fn config(text: &str) -> Config {
        let base = "[pipeline]\nlocate = \"detect\"\nrank = \"highest\"\n";
        dcspose_config::parse_str(&format!("{base}{text}"), std::path::Path::new("t.toml"))
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// Looking down: ZYX (0, 0, 180) is Rx(180), camera z = base -z.
    const DOWN: &str = "[robot]\nmode = \"eye-to-hand\"\n\
                        transform = { position = [0, 0, 1000], orientation = [0, 0, 180] }\n";

    #[test]
    fn the_base_frame_flips_the_camera_frame_order_under_a_downward_camera() {
        // Camera frame, "up" = the image's top (-y): `low` is higher in the image.
        let camera = config("rank-direction = [0, -1, 0]\n");
        let r = Ranking::from_config(&camera).unwrap();
        assert_eq!(order(&r, None), (["low", "top"], None));
        // The same vector read in the base frame: `low` is at base y +150 and `top` at
        // base y 0, so along the base's -y `top` comes first.
        let base = config(&format!(
            "rank-direction = [0, -1, 0]\nrank-frame = \"base\"\n{DOWN}"
        ));
        let r = Ranking::from_config(&base).unwrap();
        assert_eq!(order(&r, None), (["top", "low"], None));
        // The base's up: the part nearer the camera (higher above the table) first,
        // although `low` is higher in the image.
        let up = config(&format!(
            "rank-direction = [0, 0, 1]\nrank-frame = \"base\"\n{DOWN}"
        ));
        let r = Ranking::from_config(&up).unwrap();
        let (Strategy::Highest(d), None) = r.strategy(None) else {
            panic!("{r:?}")
        };
        assert!((d - DVec3::new(0.0, 0.0, -1.0)).length() < 1e-9, "{d}");
        assert_eq!(order(&r, None), (["top", "low"], None));
        // The same direction in the camera frame ranks backwards (farthest first).
        let wrong = config("rank-direction = [0, 0, 1]\n");
        assert_eq!(
            order(&Ranking::from_config(&wrong).unwrap(), None),
            (["low", "top"], None)
        );
    }

    #[test]
    fn eye_in_hand_ranks_through_the_flange_or_nearest_without_one() {
        // The camera on the flange, looking along the flange's z; the flange pose turns
        // it: tool down (ZYX 0, 0, 180) looks down at the table, tool up (0, 0, 0) up.
        let c = config(
            "rank-direction = [0, 0, 1]\nrank-frame = \"base\"\n[robot]\n\
             mode = \"eye-in-hand\"\n\
             transform = { position = [0, 0, 50], orientation = [0, 0, 0] }\n",
        );
        let r = Ranking::from_config(&c).unwrap();
        let down = Flange::new([0.0, 0.0, 1050.0], &[0.0, 0.0, 180.0]).unwrap();
        assert_eq!(order(&r, Some(&down)), (["top", "low"], None));
        // Looking up (camera z = base z): the farther part is the higher one.
        let up = Flange::new([0.0, 0.0, 0.0], &[0.0, 0.0, 0.0]).unwrap();
        assert_eq!(order(&r, Some(&up)), (["low", "top"], None));
        // No flange, or one of the wrong length: nearest to the camera, and said so.
        assert_eq!(order(&r, None), (["top", "low"], Some(Fallback::NoFlange)));
        assert_eq!(r.strategy(None).0, Strategy::Nearest);
        let four = Flange::new([0.0; 3], &[1.0, 0.0, 0.0, 0.0]).unwrap();
        assert_eq!(
            r.strategy(Some(&four)),
            (Strategy::Nearest, Some(Fallback::BadFlange))
        );
        // A log of many fallbacks does not panic and counts them.
        let mut log = FallbackLog::default();
        for _ in 0..3 {
            log.note(Fallback::NoFlange);
        }
        assert_eq!(log.unwarned, 2, "one WARN, two counted for the next");
    }

    #[test]
    fn a_base_frame_without_a_robot_section_is_refused_and_other_ranks_ignore_the_frame() {
        let c = config("rank-frame = \"base\"\n");
        let e = Ranking::from_config(&c).unwrap_err();
        assert!(e.contains("rank-frame") && e.contains("[robot]"), "{e}");
        let mut score = config(&format!("rank-frame = \"base\"\n{DOWN}"));
        score.pipeline.rank = RankMethod::Nearest;
        assert!(matches!(
            Ranking::from_config(&score).unwrap(),
            Ranking::Fixed(Strategy::Nearest)
        ));
    }

    #[test]
    fn an_instance_is_pickable_when_accepted_visible_and_uncovered() {
        use dcspose_vision::verify::Verification;
        let v = |inliers, occluded| Verification {
            inliers,
            occluded,
            rendered: 100,
            ..Verification::default()
        };
        assert_eq!(pick(&v(90, 2), true), (0.9, true));
        // Not accepted, too little seen, something on top: not pickable.
        assert!(!pick(&v(90, 2), false).1);
        assert!(!pick(&v(70, 2), true).1);
        let (visible, ok) = pick(&v(85, 10), true);
        assert!((visible - 0.85).abs() < 1e-6 && !ok);
        assert_eq!(pick(&Verification::default(), true), (0.0, false));
    }
}

//! One result per physical instance, ranked (docs/pose.md, "Suppression and ranking").
//!
//! [`suppress`] keeps, among candidates whose boxes overlap by more than an IoU, or whose
//! centres lie closer than a distance, only the best-scored one (greedy NMS). [`rank`]
//! orders the survivors by a [`Strategy`]: score, nearest to the camera first, or highest
//! along a configured direction (for example the bin's up axis in the camera frame).

use crate::image::BBox;
use glam::DVec3;

/// How the instances are ordered.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Strategy {
    /// Highest verification score first.
    Score,
    /// Smallest distance from the camera centre first.
    Nearest,
    /// Largest `t . direction` first (`direction` in the camera frame, e.g. the table's
    /// up axis: the top of a pile first).
    Highest(DVec3),
}

/// What suppression and ranking need of an instance.
pub trait Candidate {
    /// Its score (higher is better).
    fn score(&self) -> f32;
    /// Its box in the image.
    fn bbox(&self) -> BBox;
    /// Its position (camera frame, mm).
    fn position(&self) -> DVec3;
}

/// Intersection over union of two boxes (BOP rule: `w = x_max - x_min`, inclusive
/// pixel counts `w + 1`).
pub fn box_iou(a: &BBox, b: &BBox) -> f64 {
    let ix = ((a.x + a.w).min(b.x + b.w) - a.x.max(b.x) + 1).max(0) as f64;
    let iy = ((a.y + a.h).min(b.y + b.h) - a.y.max(b.y) + 1).max(0) as f64;
    let inter = ix * iy;
    let area = |r: &BBox| ((r.w + 1).max(0) * (r.h + 1).max(0)) as f64;
    let uni = area(a) + area(b) - inter;
    if uni <= 0.0 {
        0.0
    } else {
        inter / uni
    }
}

/// Greedy suppression in place: sorts by score (best first) and drops every candidate
/// whose box IoU with a kept one exceeds `max_iou` or whose position lies within
/// `min_dist_mm` of a kept one. Ties keep the earlier candidate. Allocates nothing.
pub fn suppress<C: Candidate>(items: &mut Vec<C>, max_iou: f64, min_dist_mm: f64) {
    items.sort_by(|a, b| b.score().total_cmp(&a.score()));
    let mut kept = 0;
    for i in 0..items.len() {
        let dup = (0..kept).any(|j| {
            box_iou(&items[j].bbox(), &items[i].bbox()) > max_iou
                || (items[j].position() - items[i].position()).length() < min_dist_mm
        });
        if !dup {
            items.swap(kept, i);
            kept += 1;
        }
    }
    items.truncate(kept);
}

/// Orders `items` by `strategy` (stable: equal keys keep their order).
pub fn rank<C: Candidate>(items: &mut [C], strategy: Strategy) {
    match strategy {
        Strategy::Score => items.sort_by(|a, b| b.score().total_cmp(&a.score())),
        Strategy::Nearest => {
            items.sort_by(|a, b| a.position().length().total_cmp(&b.position().length()))
        }
        Strategy::Highest(dir) => {
            let d = dir.normalize_or_zero();
            items.sort_by(|a, b| b.position().dot(d).total_cmp(&a.position().dot(d)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, Copy, PartialEq)]
    struct C(f32, BBox, DVec3);
    impl Candidate for C {
        fn score(&self) -> f32 {
            self.0
        }
        fn bbox(&self) -> BBox {
            self.1
        }
        fn position(&self) -> DVec3 {
            self.2
        }
    }
    fn b(x: i32, y: i32, w: i32, h: i32) -> BBox {
        BBox { x, y, w, h }
    }

    #[test]
    fn box_iou_counts_inclusive_pixels() {
        assert_eq!(box_iou(&b(0, 0, 9, 9), &b(0, 0, 9, 9)), 1.0);
        assert_eq!(box_iou(&b(0, 0, 9, 9), &b(10, 0, 9, 9)), 0.0);
        // 10x10 boxes sharing a 5x10 half: 50 / 150.
        assert!((box_iou(&b(0, 0, 9, 9), &b(5, 0, 9, 9)) - 1.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn suppression_keeps_the_best_of_each_instance() {
        let mut v = vec![
            C(0.5, b(0, 0, 50, 50), DVec3::new(0.0, 0.0, 600.0)),
            C(0.9, b(5, 5, 50, 50), DVec3::new(2.0, 0.0, 600.0)),
            // A different box but the same position: a fragment of instance 1.
            C(0.4, b(200, 0, 20, 20), DVec3::new(5.0, 3.0, 602.0)),
            C(0.7, b(300, 300, 40, 40), DVec3::new(150.0, 100.0, 650.0)),
        ];
        suppress(&mut v, 0.5, 20.0);
        let scores: Vec<f32> = v.iter().map(|c| c.0).collect();
        assert_eq!(scores, vec![0.9, 0.7]);
    }

    #[test]
    fn ranking_strategies_order_as_configured() {
        let mut v = vec![
            C(0.9, b(0, 0, 9, 9), DVec3::new(0.0, 0.0, 800.0)),
            C(0.6, b(0, 0, 9, 9), DVec3::new(0.0, -50.0, 600.0)),
            C(0.7, b(0, 0, 9, 9), DVec3::new(0.0, 80.0, 700.0)),
        ];
        rank(&mut v, Strategy::Nearest);
        assert_eq!(v.iter().map(|c| c.0).collect::<Vec<_>>(), [0.6, 0.7, 0.9]);
        rank(&mut v, Strategy::Score);
        assert_eq!(v.iter().map(|c| c.0).collect::<Vec<_>>(), [0.9, 0.7, 0.6]);
        // "Up" is -y in the camera frame here.
        rank(&mut v, Strategy::Highest(DVec3::new(0.0, -1.0, 0.0)));
        assert_eq!(v.iter().map(|c| c.0).collect::<Vec<_>>(), [0.6, 0.9, 0.7]);
    }
}

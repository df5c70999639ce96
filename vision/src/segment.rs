//! Locating the part without a ground-truth box: foreground from depth inside a region of
//! interest, against a captured empty-scene reference or a fitted support plane, then the
//! largest connected component gives the part's mask and box.
//!
//! A [`Segmenter`] owns all scratch buffers, sized once for an image size, so segmenting
//! a frame allocates nothing (the daemon's trigger path relies on this).

use crate::geometry::Intrinsics;
use crate::image::{BBox, DepthImage, MaskImage};
use glam::DVec3;
use rand::{Rng, SeedableRng};

/// The seed of every frame's RANSAC plane fit.
const PLANE_SEED: u64 = 0x5e9;

/// What the foreground is measured against.
#[derive(Clone, Debug, PartialEq)]
pub enum Background {
    /// A captured depth image of the empty scene (same size as the frames).
    Reference(DepthImage),
    /// The support plane (table), fitted to each frame's ROI by RANSAC.
    FittedPlane,
}

/// Segmentation settings (see docs/pose.md).
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentParams {
    /// The region of interest in pixels; `None` means the whole image.
    pub roi: Option<BBox>,
    /// Minimum height above the background (mm) for a pixel to count as foreground.
    pub min_height_mm: f32,
    /// Pixels farther than this (mm) are ignored (beyond the work area).
    pub max_depth_mm: f32,
    /// Components smaller than this many pixels are rejected.
    pub min_area_px: usize,
    /// RANSAC plane inlier distance (mm).
    pub plane_inlier_mm: f64,
    /// RANSAC iterations.
    pub plane_iterations: usize,
}

impl Default for SegmentParams {
    fn default() -> Self {
        Self {
            roi: None,
            min_height_mm: 8.0,
            max_depth_mm: 2000.0,
            min_area_px: 150,
            plane_inlier_mm: 4.0,
            plane_iterations: 200,
        }
    }
}

/// Why no part was found.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SegmentError {
    /// The frame's size differs from what the segmenter was built for.
    #[error("frame is {got:?}, segmenter was built for {want:?}")]
    SizeMismatch {
        /// Frame size.
        got: (u32, u32),
        /// Expected size.
        want: (u32, u32),
    },
    /// The reference background is not the size of the frames.
    #[error("the reference background is {}x{}, the frames {}x{}: teach it again with this camera mode", got.0, got.1, want.0, want.1)]
    ReferenceSize {
        /// The reference's size.
        got: (u32, u32),
        /// The frames' size.
        want: (u32, u32),
    },
    /// Too few valid depth pixels in the ROI to fit the support plane.
    #[error("no support plane: {valid} valid depth pixels in the ROI")]
    NoPlane {
        /// Valid pixels found.
        valid: usize,
    },
    /// No foreground component reached the minimum area.
    #[error("no part found: largest foreground component has {largest} px (minimum {min})")]
    NothingFound {
        /// Area of the largest component.
        largest: usize,
        /// The configured minimum.
        min: usize,
    },
}

/// The part found in a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Segment {
    /// The part's box (BOP rule).
    pub bbox: BBox,
    /// Pixels in the part's mask.
    pub area: usize,
}

/// Depth segmentation with preallocated scratch space.
#[derive(Debug)]
pub struct Segmenter {
    width: u32,
    height: u32,
    params: SegmentParams,
    background: Background,
    fg: Vec<u8>,
    labels: Vec<u32>,
    stack: Vec<u32>,
    samples: Vec<DVec3>,
    rng: rand_chacha::ChaCha8Rng,
}

impl Segmenter {
    /// A segmenter for `width x height` frames.
    pub fn new(width: u32, height: u32, params: SegmentParams, background: Background) -> Self {
        let n = width as usize * height as usize;
        Self {
            width,
            height,
            params,
            background,
            fg: vec![0; n],
            labels: vec![0; n],
            stack: Vec::with_capacity(n),
            samples: Vec::with_capacity(4096),
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(PLANE_SEED),
        }
    }

    /// Sets the region of interest of the next frames (`None`: the whole image); the
    /// fitted plane and the components are searched inside it only. Allocates nothing.
    pub fn set_roi(&mut self, roi: Option<BBox>) {
        self.params.roi = roi;
    }

    /// The region of interest in use.
    pub fn roi_box(&self) -> Option<BBox> {
        self.params.roi
    }

    fn roi(&self) -> (u32, u32, u32, u32) {
        match self.params.roi {
            Some(b) => {
                let x0 = b.x.clamp(0, self.width as i32) as u32;
                let y0 = b.y.clamp(0, self.height as i32) as u32;
                let x1 = (b.x + b.w + 1).clamp(0, self.width as i32) as u32;
                let y1 = (b.y + b.h + 1).clamp(0, self.height as i32) as u32;
                (x0, y0, x1, y1)
            }
            None => (0, 0, self.width, self.height),
        }
    }

    /// Finds the part in `depth` and writes its mask into `mask` (resized to the frame).
    pub fn segment(
        &mut self,
        depth: &DepthImage,
        k: &Intrinsics,
        mask: &mut MaskImage,
    ) -> Result<Segment, SegmentError> {
        self.foreground(depth, k)?;
        let (x0, y0, x1, y1) = self.roi();
        let w = self.width as usize;
        let (best_label, best_area) = self.largest_component(x0, y0, x1, y1);
        if best_area < self.params.min_area_px {
            return Err(SegmentError::NothingFound {
                largest: best_area,
                min: self.params.min_area_px,
            });
        }
        mask.width = self.width;
        mask.height = self.height;
        mask.data.resize(w * self.height as usize, 0);
        for (m, &l) in mask.data.iter_mut().zip(&self.labels) {
            *m = u8::from(l == best_label);
        }
        let bbox = BBox::of_mask(mask).ok_or(SegmentError::NothingFound { largest: 0, min: 1 })?;
        Ok(Segment {
            bbox,
            area: best_area,
        })
    }

    /// The pixel rectangle `[x0, x1) x [y0, y1)` of the region of interest.
    pub fn roi_rect(&self) -> (u32, u32, u32, u32) {
        self.roi()
    }

    /// The settings in use.
    pub fn params(&self) -> &SegmentParams {
        &self.params
    }

    /// Computes the foreground of `depth` inside the ROI (pixels higher than
    /// `min_height_mm` above the fitted plane or the reference, nearer than
    /// `max_depth_mm`) and returns it, row-major over the whole frame (1 = foreground).
    pub fn foreground(
        &mut self,
        depth: &DepthImage,
        k: &Intrinsics,
    ) -> Result<&[u8], SegmentError> {
        if (depth.width, depth.height) != (self.width, self.height) {
            return Err(SegmentError::SizeMismatch {
                got: (depth.width, depth.height),
                want: (self.width, self.height),
            });
        }
        if let Background::Reference(r) = &self.background {
            if (r.width, r.height) != (self.width, self.height) {
                return Err(SegmentError::ReferenceSize {
                    got: (r.width, r.height),
                    want: (self.width, self.height),
                });
            }
        }
        let (x0, y0, x1, y1) = self.roi();
        let w = self.width as usize;
        self.fg.iter_mut().for_each(|v| *v = 0);
        let plane = match &self.background {
            Background::FittedPlane => Some(self.fit_plane(depth, k)?),
            Background::Reference(_) => None,
        };
        for y in y0..y1 {
            for x in x0..x1 {
                let i = y as usize * w + x as usize;
                let d = depth.data[i];
                if d <= 0.0 || d > self.params.max_depth_mm {
                    continue;
                }
                let height = match (&self.background, plane) {
                    (Background::Reference(r), _) => {
                        let b = r.data[i];
                        if b <= 0.0 {
                            // No reference there: anything clearly nearer than the
                            // work area's far limit is foreground only with a plane.
                            continue;
                        }
                        b - d
                    }
                    (_, Some((n, off))) => {
                        let p = k.unproject(x as f64, y as f64, d as f64);
                        (n.dot(p) + off) as f32
                    }
                    _ => continue,
                };
                if height > self.params.min_height_mm {
                    self.fg[i] = 1;
                }
            }
        }
        Ok(&self.fg)
    }

    /// Labels 4-connected foreground components; returns the largest's label and area.
    fn largest_component(&mut self, x0: u32, y0: u32, x1: u32, y1: u32) -> (u32, usize) {
        let w = self.width as usize;
        self.labels.iter_mut().for_each(|v| *v = 0);
        let (mut next, mut best, mut best_area) = (1u32, 0u32, 0usize);
        for y in y0..y1 {
            for x in x0..x1 {
                let start = y as usize * w + x as usize;
                if self.fg[start] == 0 || self.labels[start] != 0 {
                    continue;
                }
                let label = next;
                next += 1;
                let mut area = 0;
                self.stack.clear();
                self.stack.push(start as u32);
                self.labels[start] = label;
                while let Some(i) = self.stack.pop() {
                    area += 1;
                    let (px, py) = (i as usize % w, i as usize / w);
                    let mut visit = |j: usize| {
                        if self.fg[j] != 0 && self.labels[j] == 0 {
                            self.labels[j] = label;
                            self.stack.push(j as u32);
                        }
                    };
                    if px > x0 as usize {
                        visit(i as usize - 1);
                    }
                    if px + 1 < x1 as usize {
                        visit(i as usize + 1);
                    }
                    if py > y0 as usize {
                        visit(i as usize - w);
                    }
                    if py + 1 < y1 as usize {
                        visit(i as usize + w);
                    }
                }
                if area > best_area {
                    best_area = area;
                    best = label;
                }
            }
        }
        (best, best_area)
    }

    /// RANSAC fit of the dominant plane in the ROI: returns (unit normal towards the
    /// camera, offset) with `n . p + offset` = height above the plane. The draws start
    /// from [`PLANE_SEED`] on every frame, so that a frame's plane depends on that frame
    /// only, not on how many came before (a daemon's trigger and `dcspose estimate` on
    /// its capture agree).
    fn fit_plane(
        &mut self,
        depth: &DepthImage,
        k: &Intrinsics,
    ) -> Result<(DVec3, f64), SegmentError> {
        self.rng = rand_chacha::ChaCha8Rng::seed_from_u64(PLANE_SEED);
        let (x0, y0, x1, y1) = self.roi();
        let w = self.width as usize;
        self.samples.clear();
        // A regular subsample of valid points keeps the fit cheap and allocation-free.
        let step = (((x1 - x0) as usize * (y1 - y0) as usize) / self.samples.capacity()).max(1);
        let step = (step as f64).sqrt().ceil() as u32;
        for y in (y0..y1).step_by(step as usize) {
            for x in (x0..x1).step_by(step as usize) {
                let d = depth.data[y as usize * w + x as usize];
                if d > 0.0
                    && d <= self.params.max_depth_mm
                    && self.samples.len() < self.samples.capacity()
                {
                    self.samples.push(k.unproject(x as f64, y as f64, d as f64));
                }
            }
        }
        let n_pts = self.samples.len();
        if n_pts < 50 {
            return Err(SegmentError::NoPlane { valid: n_pts });
        }
        let tol = self.params.plane_inlier_mm;
        let mut best = (DVec3::Z, 0.0, 0usize);
        for _ in 0..self.params.plane_iterations {
            let a = self.samples[self.rng.random_range(0..n_pts)];
            let b = self.samples[self.rng.random_range(0..n_pts)];
            let c = self.samples[self.rng.random_range(0..n_pts)];
            let n = (b - a).cross(c - a);
            if n.length_squared() < 1e-6 {
                continue;
            }
            let mut n = n.normalize();
            if n.z > 0.0 {
                n = -n; // normal towards the camera (camera looks along +z)
            }
            let off = -n.dot(a);
            let inliers = self
                .samples
                .iter()
                .filter(|p| (n.dot(**p) + off).abs() < tol)
                .count();
            if inliers > best.2 {
                best = (n, off, inliers);
            }
        }
        if best.2 < 3 {
            return Err(SegmentError::NoPlane { valid: n_pts });
        }
        Ok((best.0, best.1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{look_at, Pose};
    use crate::mesh::primitives::cuboid;
    use crate::render::{render, Light, RenderObject};
    use glam::Vec3;

    /// A box resting on a large thin slab (the table), seen from above at an angle.
    fn scene(with_part: bool) -> (DepthImage, MaskImage, Intrinsics) {
        let k = Intrinsics::primesense_vga();
        let eye = DVec3::new(0.0, -450.0, 600.0);
        let r = look_at(eye, DVec3::ZERO, DVec3::Z);
        let cam = Pose::new(r, -(r * eye));
        let table = cuboid(Vec3::new(1500.0, 1500.0, 10.0));
        let part = cuboid(Vec3::new(60.0, 40.0, 30.0));
        let table_pose = cam.compose(&Pose::new(
            glam::DMat3::IDENTITY,
            DVec3::new(0.0, 0.0, -5.0),
        ));
        let part_pose = cam.compose(&Pose::new(
            glam::DMat3::IDENTITY,
            DVec3::new(30.0, 10.0, 15.0),
        ));
        let mut objects = vec![RenderObject {
            mesh: &table,
            pose: table_pose,
            albedo: 0.5,
        }];
        if with_part {
            objects.push(RenderObject {
                mesh: &part,
                pose: part_pose,
                albedo: 0.8,
            });
        }
        let out = render(&objects, &k, &Light::default());
        let mask = out.mask_of(1);
        (out.depth, mask, k)
    }

    fn iou(a: &MaskImage, b: &MaskImage) -> f64 {
        let inter = a
            .data
            .iter()
            .zip(&b.data)
            .filter(|(x, y)| **x != 0 && **y != 0)
            .count();
        let uni = a
            .data
            .iter()
            .zip(&b.data)
            .filter(|(x, y)| **x != 0 || **y != 0)
            .count();
        inter as f64 / uni as f64
    }

    #[test]
    fn finds_the_part_against_a_fitted_plane_and_a_reference() {
        let (depth, truth, k) = scene(true);
        let (empty, _, _) = scene(false);
        let mut mask = MaskImage::new(0, 0);
        let mut seg = Segmenter::new(640, 480, SegmentParams::default(), Background::FittedPlane);
        let s = seg.segment(&depth, &k, &mut mask).unwrap();
        // The bottom rim of the part (< min height above the table) is not foreground.
        assert!(iou(&mask, &truth) > 0.8, "plane IoU {}", iou(&mask, &truth));
        assert_eq!(s.area, mask.data.iter().filter(|&&m| m != 0).count());
        let mut seg = Segmenter::new(
            640,
            480,
            SegmentParams::default(),
            Background::Reference(empty),
        );
        seg.segment(&depth, &k, &mut mask).unwrap();
        assert!(
            iou(&mask, &truth) > 0.8,
            "reference IoU {}",
            iou(&mask, &truth)
        );
    }

    #[test]
    fn a_frame_gets_the_same_plane_whatever_came_before() {
        let (depth, _, k) = scene(true);
        let mut seg = Segmenter::new(
            k.width,
            k.height,
            SegmentParams::default(),
            Background::FittedPlane,
        );
        let first = seg.fit_plane(&depth, &k).unwrap();
        // Other frames in between (the part elsewhere, an empty table) draw other samples.
        let (other, _, _) = scene(false);
        seg.fit_plane(&other, &k).unwrap();
        let again = seg.fit_plane(&depth, &k).unwrap();
        assert_eq!(first, again);
        let fresh = Segmenter::new(
            k.width,
            k.height,
            SegmentParams::default(),
            Background::FittedPlane,
        )
        .fit_plane(&depth, &k)
        .unwrap();
        assert_eq!(first, fresh);
    }

    #[test]
    fn reports_an_empty_scene_and_a_wrong_size() {
        let (empty, _, k) = scene(false);
        let mut mask = MaskImage::new(0, 0);
        let mut seg = Segmenter::new(640, 480, SegmentParams::default(), Background::FittedPlane);
        let err = seg.segment(&empty, &k, &mut mask).unwrap_err();
        assert!(matches!(err, SegmentError::NothingFound { .. }), "{err}");
        let mut seg = Segmenter::new(320, 240, SegmentParams::default(), Background::FittedPlane);
        assert!(matches!(
            seg.segment(&empty, &k, &mut mask),
            Err(SegmentError::SizeMismatch { .. })
        ));
    }

    /// Two parts on the table: the larger wins on the whole image, the ROI around the
    /// smaller one selects it.
    #[test]
    fn the_roi_selects_the_smaller_of_two_parts() {
        let k = Intrinsics::primesense_vga();
        let eye = DVec3::new(0.0, -450.0, 600.0);
        let r = look_at(eye, DVec3::ZERO, DVec3::Z);
        let cam = Pose::new(r, -(r * eye));
        let at = |x: f64, y: f64, z: f64| {
            cam.compose(&Pose::new(glam::DMat3::IDENTITY, DVec3::new(x, y, z)))
        };
        let table = cuboid(Vec3::new(1500.0, 1500.0, 10.0));
        let small = cuboid(Vec3::new(40.0, 30.0, 30.0));
        let big = cuboid(Vec3::new(120.0, 80.0, 40.0));
        let objects = [
            RenderObject {
                mesh: &table,
                pose: at(0.0, 0.0, -5.0),
                albedo: 0.5,
            },
            RenderObject {
                mesh: &small,
                pose: at(-120.0, 0.0, 15.0),
                albedo: 0.8,
            },
            RenderObject {
                mesh: &big,
                pose: at(100.0, 20.0, 20.0),
                albedo: 0.8,
            },
        ];
        let out = render(&objects, &k, &Light::default());
        let (small_truth, big_truth) = (out.mask_of(1), out.mask_of(2));
        let mut mask = MaskImage::new(0, 0);
        let mut seg = Segmenter::new(640, 480, SegmentParams::default(), Background::FittedPlane);
        seg.segment(&out.depth, &k, &mut mask).unwrap();
        assert!(
            iou(&mask, &big_truth) > 0.8,
            "whole image: IoU with the big part {}",
            iou(&mask, &big_truth)
        );
        let b = BBox::of_mask(&small_truth).unwrap();
        let roi = BBox {
            x: b.x - 30,
            y: b.y - 30,
            w: b.w + 60,
            h: b.h + 60,
        };
        seg.set_roi(Some(roi));
        assert_eq!(seg.roi_box(), Some(roi));
        let s = seg.segment(&out.depth, &k, &mut mask).unwrap();
        assert!(
            iou(&mask, &small_truth) > 0.8,
            "roi: IoU with the small part {}",
            iou(&mask, &small_truth)
        );
        let inside =
            |x: i32, y: i32| x >= roi.x && y >= roi.y && x <= roi.x + roi.w && y <= roi.y + roi.h;
        assert!(
            inside(s.bbox.x, s.bbox.y) && inside(s.bbox.x + s.bbox.w, s.bbox.y + s.bbox.h),
            "{s:?} outside {roi:?}"
        );
    }
}

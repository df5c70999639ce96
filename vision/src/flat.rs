//! Proposals for parts too thin to rise out of the depth: the regions of the colour
//! frame that its intensity edges close off on the table or the tray (docs/ppf.md
//! "Session 15").
//!
//! A sheet 1 mm thick lying on the table is below the foreground's least height and the
//! sensor's noise, so the depth proposals and the point pairs never see it. Its outline is
//! plain in the colour image: another reflectance, another shading, a closed contour of
//! intensity edges ([`crate::edges::rgb_edges`]). [`FlatProposer::propose`] labels the
//! 4-connected regions of pixels that are no edge and lie in the region of interest, and
//! keeps a region as a proposal where
//! - its area, at its mean measured depth, lies within [`FlatParams::min_area_mm2`] ..
//!   [`FlatParams::max_area_mm2`] (the flat parts' faces: the table around them is one
//!   region far larger, a speck of texture far smaller);
//! - at most [`FlatParams::max_fg_share`] of it is foreground (a face of a part that the
//!   depth sees is the depth proposals' work);
//! - at least [`FlatParams::min_valid`] of it has a depth measurement;
//! - it does not touch the frame's or the region of interest's border (a patch cut by
//!   the border has no outline to judge there).
//!
//! The engine crops, matches and verifies these like any proposal, for the flat parts
//! only. Cost: one pass over the frame and a flood fill of every pixel once.
//!
//! A template's pose is as good as the bank's in-plane step (30 degrees at level 0), and
//! ICP cannot turn a sheet within the table's plane, so the outline of a flat part's pose
//! is then fitted to its region: [`align_to_region`] turns the part about its own
//! thickness axis (within [`ALIGN_TURN_DEG`], [`ALIGN_STEPS`] steps) and shifts it so that
//! its silhouette's centroid is the region's, and keeps the pose whose silhouette overlaps
//! the region best (intersection over union, sampled every [`ALIGN_STEP_PX`] pixels).

use glam::{DMat3, DVec3};

use crate::geometry::{Intrinsics, Pose};
use crate::image::{neighbours4, BBox, DepthImage, MaskImage};
use crate::mesh::Mesh;
use crate::render::{RenderObject, Renderer};

/// Flat-region settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlatParams {
    /// Least area (mm² at the region's depth, seen face on) of a proposal...
    pub min_area_mm2: f64,
    /// ...and the most.
    pub max_area_mm2: f64,
    /// Most share of a proposal's pixels that may be foreground.
    pub max_fg_share: f32,
    /// Least share of a proposal's pixels with a depth measurement.
    pub min_valid: f32,
    /// Most share of a proposal's surround (the pixels [`FlatParams::ring_px`] beyond
    /// its boundary) that may be foreground: a region that foreground encloses is a hole
    /// through a part (a ring's inside) or a gap between parts, not a sheet on the table.
    pub max_ring_fg: f32,
    /// How far beyond the boundary (past the edge band) the surround is looked at: a
    /// boundary pixel is enclosed when any pixel out to this far is foreground.
    pub ring_px: usize,
    /// Most proposals returned (the largest).
    pub max_proposals: usize,
}

impl Default for FlatParams {
    fn default() -> Self {
        Self {
            min_area_mm2: 0.0,
            max_area_mm2: f64::INFINITY,
            // A sheet on the table is background to the depth (0 on the development
            // set); a face of a part the depth sees half-fails the foreground test at
            // its rim and holes (0.28 on a stranger's 8.5 mm disc: docs/ppf.md).
            max_fg_share: 0.1,
            min_valid: 0.5,
            max_ring_fg: 0.5,
            ring_px: 8,
            max_proposals: 8,
        }
    }
}

/// One flat region: a proposal for the flat parts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlatRegion {
    /// Its box (frame pixels).
    pub bbox: BBox,
    /// Its pixels.
    pub area_px: u32,
    /// Its mean measured depth (mm).
    pub depth_mm: f32,
    /// Its area at that depth (mm²).
    pub area_mm2: f64,
    label: u32,
}

/// Labels and scratch of the flat regions (sized on first use; no allocation after).
#[derive(Debug, Default)]
pub struct FlatProposer {
    labels: Vec<u32>,
    stack: Vec<u32>,
    regions: Vec<FlatRegion>,
    width: usize,
}

/// A pixel no region may hold (an edge, outside the region of interest).
const WALL: u32 = u32::MAX;

impl FlatProposer {
    /// The flat regions of a frame: `edges` (non-zero = an intensity edge), `fg`
    /// (non-zero = foreground), `depth` and `k` of one frame size; `roi` limits them.
    /// Largest first. Maps of another size give none.
    pub fn propose(
        &mut self,
        edges: &MaskImage,
        fg: &[u8],
        depth: &DepthImage,
        k: &Intrinsics,
        roi: Option<BBox>,
        p: &FlatParams,
    ) -> &[FlatRegion] {
        self.regions.clear();
        let (w, h) = (depth.width as usize, depth.height as usize);
        if edges.width != depth.width
            || edges.height != depth.height
            || fg.len() != w * h
            || edges.data.len() != w * h
            || w < 3
            || h < 3
        {
            return &self.regions;
        }
        self.width = w;
        let (rx0, ry0, rx1, ry1) = match roi {
            Some(b) => (
                b.x.clamp(0, w as i32) as usize,
                b.y.clamp(0, h as i32) as usize,
                (b.x + b.w).clamp(0, w as i32) as usize,
                (b.y + b.h).clamp(0, h as i32) as usize,
            ),
            None => (0, 0, w, h),
        };
        self.labels.clear();
        self.labels.resize(w * h, WALL);
        for y in ry0..ry1 {
            for x in rx0..rx1 {
                let i = y * w + x;
                if edges.data[i] == 0 {
                    self.labels[i] = 0;
                }
            }
        }
        let mut next = 1u32;
        for start in 0..w * h {
            if self.labels[start] != 0 {
                continue;
            }
            let label = next;
            next += 1;
            self.labels[start] = label;
            self.stack.clear();
            self.stack.push(start as u32);
            let (mut n, mut n_fg, mut n_valid, mut sum_z) = (0u32, 0u32, 0u32, 0f64);
            let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
            let mut border = false;
            while let Some(i) = self.stack.pop() {
                let i = i as usize;
                let (x, y) = (i % w, i / w);
                n += 1;
                n_fg += u32::from(fg[i] != 0);
                let z = depth.data[i];
                if z > 0.0 {
                    n_valid += 1;
                    sum_z += f64::from(z);
                }
                (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
                border |= x == rx0 || y == ry0 || x + 1 == rx1 || y + 1 == ry1;
                for j in neighbours4(i, w, h) {
                    if self.labels[j] == 0 {
                        self.labels[j] = label;
                        self.stack.push(j as u32);
                    }
                }
            }
            if border || n_valid == 0 {
                continue;
            }
            if (n_fg as f32) > p.max_fg_share * n as f32
                || (n_valid as f32) < p.min_valid * n as f32
            {
                continue;
            }
            let z = sum_z / f64::from(n_valid);
            let area_mm2 = f64::from(n) * (z / k.fx) * (z / k.fy);
            if !(p.min_area_mm2..=p.max_area_mm2).contains(&area_mm2) {
                continue;
            }
            let bbox = (x0, y0, x1, y1);
            if self.ring_fg_share(label, bbox, fg, w, h, p.ring_px) > p.max_ring_fg {
                continue;
            }
            self.regions.push(FlatRegion {
                bbox: BBox {
                    x: x0 as i32,
                    y: y0 as i32,
                    w: (x1 - x0 + 1) as i32,
                    h: (y1 - y0 + 1) as i32,
                },
                area_px: n,
                depth_mm: z as f32,
                area_mm2,
                label,
            });
        }
        // Largest first; equal areas in the order found (deterministic).
        self.regions.sort_by_key(|r| std::cmp::Reverse(r.area_px));
        self.regions.truncate(p.max_proposals);
        &self.regions
    }

    /// The share of region `label`'s boundary (its pixels' outward 4-neighbour
    /// directions) with foreground within `r` pixels beyond it.
    fn ring_fg_share(
        &self,
        label: u32,
        (x0, y0, x1, y1): (usize, usize, usize, usize),
        fg: &[u8],
        w: usize,
        h: usize,
        r: usize,
    ) -> f32 {
        let (mut n, mut set) = (0u32, 0u32);
        for y in y0..=y1 {
            for x in x0..=x1 {
                if self.labels[y * w + x] != label {
                    continue;
                }
                for (dx, dy) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
                    let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                    let inside = nx >= 0 && ny >= 0 && (nx as usize) < w && (ny as usize) < h;
                    if inside && self.labels[ny as usize * w + nx as usize] == label {
                        continue;
                    }
                    // Any foreground on the ray out to `r` pixels (a thin rim, whose
                    // depth edges the foreground's core leaves out, still counts).
                    let hit = (1..=r as i64 + 1).any(|j| {
                        let (fx, fy) = (x as i64 + dx * j, y as i64 + dy * j);
                        fx >= 0
                            && fy >= 0
                            && (fx as usize) < w
                            && (fy as usize) < h
                            && fg[fy as usize * w + fx as usize] != 0
                    });
                    n += 1;
                    set += u32::from(hit);
                }
            }
        }
        if n == 0 {
            0.0
        } else {
            set as f32 / n as f32
        }
    }

    /// Writes `r`'s pixels into `mask` (frame-sized, cleared first; 1 = the region).
    pub fn mask_into(&self, r: &FlatRegion, mask: &mut MaskImage) {
        let w = self.width;
        mask.data.iter_mut().for_each(|m| *m = 0);
        if w == 0 || mask.data.len() != self.labels.len() {
            return;
        }
        for y in r.bbox.y..r.bbox.y + r.bbox.h {
            for x in r.bbox.x..r.bbox.x + r.bbox.w {
                let i = y as usize * w + x as usize;
                mask.data[i] = u8::from(self.labels[i] == r.label);
            }
        }
    }
}

/// [`align_to_region`] turns the part by up to this (degrees) either way...
pub const ALIGN_TURN_DEG: f64 = 18.0;
/// ...in this many steps each way...
pub const ALIGN_STEPS: i32 = 12;
/// ...and samples the silhouettes every this many pixels.
pub const ALIGN_STEP_PX: u32 = 2;

/// A silhouette fit of a flat part to its region (see the module's header).
#[derive(Debug)]
pub struct RegionFit {
    renderer: Renderer,
    depth: DepthImage,
}

impl Default for RegionFit {
    fn default() -> Self {
        Self {
            renderer: Renderer::default(),
            depth: DepthImage::new(0, 0),
        }
    }
}

/// The sampling window of a region: its box grown by a quarter on every side, clamped to
/// the frame.
struct Window {
    x0: i32,
    y0: i32,
    lw: i32,
    lh: i32,
    kl: Intrinsics,
}

impl RegionFit {
    /// The pose near `pose` whose silhouette best overlaps the region `mask` (frame-sized,
    /// non-zero = the region, inside `bbox`), turning the part about `axis` (camera frame,
    /// unit: the part's thickness axis at `pose`) through `centre` (camera frame, the
    /// part's centre at `pose`), and its overlap (intersection over union). Returns `pose`
    /// itself when nothing overlaps better.
    #[expect(
        clippy::too_many_arguments,
        reason = "the part, its pose, its axes and the region"
    )]
    pub fn align(
        &mut self,
        mesh: &Mesh,
        pose: &Pose,
        axis: DVec3,
        centre: DVec3,
        mask: &MaskImage,
        bbox: &BBox,
        k: &Intrinsics,
    ) -> (Pose, f32) {
        let Some(win) = window(bbox, k) else {
            return (*pose, 0.0);
        };
        if mask.width != k.width || mask.height != k.height {
            return (*pose, 0.0);
        }
        let (first, _) = self.overlap(mesh, pose, mask, &win, k);
        let mut best = (*pose, first);
        let axis = axis.normalize_or_zero();
        if axis == DVec3::ZERO {
            return best;
        }
        for i in -ALIGN_STEPS..=ALIGN_STEPS {
            let turn = ALIGN_TURN_DEG.to_radians() * f64::from(i) / f64::from(ALIGN_STEPS);
            let rot = DMat3::from_axis_angle(axis, turn);
            let mut p = Pose::new(rot * pose.r, centre + rot * (pose.t - centre));
            // Two centroid steps: the first from the template's box, the second to settle.
            for _ in 0..2 {
                let (_, shift) = self.overlap(mesh, &p, mask, &win, k);
                let Some((du, dv)) = shift else { break };
                let z = p.transform(DVec3::ZERO).z.max(1.0);
                let mut d = DVec3::new(du * z / k.fx, dv * z / k.fy, 0.0);
                d -= axis * d.dot(axis);
                p.t += d;
            }
            let (o, _) = self.overlap(mesh, &p, mask, &win, k);
            if o > best.1 {
                best = (p, o);
            }
        }
        best
    }

    /// The overlap of the silhouette at `pose` with the region, and the shift (frame
    /// pixels) from the silhouette's centroid to the region's (`None` when either is
    /// empty).
    fn overlap(
        &mut self,
        mesh: &Mesh,
        pose: &Pose,
        mask: &MaskImage,
        win: &Window,
        k: &Intrinsics,
    ) -> (f32, Option<(f64, f64)>) {
        self.renderer.render_depth_into(
            &[RenderObject {
                mesh,
                pose: *pose,
                albedo: 1.0,
            }],
            &win.kl,
            &mut self.depth,
        );
        let s = ALIGN_STEP_PX as i32;
        let fw = k.width as usize;
        let (mut inter, mut union) = (0u32, 0u32);
        let (mut ru, mut rv, mut rn) = (0f64, 0f64, 0u32);
        let (mut mu, mut mv, mut mn) = (0f64, 0f64, 0u32);
        for ly in 0..win.lh {
            for lx in 0..win.lw {
                let (fx, fy) = (win.x0 + s * lx, win.y0 + s * ly);
                let r = self.depth.data[(ly * win.lw + lx) as usize] > 0.0;
                let m = mask.data[fy as usize * fw + fx as usize] != 0;
                inter += u32::from(r && m);
                union += u32::from(r || m);
                if r {
                    (ru, rv, rn) = (ru + f64::from(fx), rv + f64::from(fy), rn + 1);
                }
                if m {
                    (mu, mv, mn) = (mu + f64::from(fx), mv + f64::from(fy), mn + 1);
                }
            }
        }
        let iou = if union == 0 {
            0.0
        } else {
            inter as f32 / union as f32
        };
        let shift = (rn > 0 && mn > 0).then(|| {
            (
                mu / f64::from(mn) - ru / f64::from(rn),
                mv / f64::from(mn) - rv / f64::from(rn),
            )
        });
        (iou, shift)
    }
}

fn window(bbox: &BBox, k: &Intrinsics) -> Option<Window> {
    let s = ALIGN_STEP_PX as i32;
    let grow = (bbox.w.max(bbox.h) + 3) / 4 + s;
    let x0 = (bbox.x - grow).max(0);
    let y0 = (bbox.y - grow).max(0);
    let x1 = (bbox.x + bbox.w + grow).min(k.width as i32 - 1);
    let y1 = (bbox.y + bbox.h + grow).min(k.height as i32 - 1);
    if x1 < x0 || y1 < y0 {
        return None;
    }
    let (lw, lh) = ((x1 - x0) / s + 1, (y1 - y0) / s + 1);
    let sf = f64::from(s);
    let kl = Intrinsics::new(
        k.fx / sf,
        k.fy / sf,
        (k.cx - f64::from(x0)) / sf,
        (k.cy - f64::from(y0)) / sf,
        lw as u32,
        lh as u32,
    );
    Some(Window { x0, y0, lw, lh, kl })
}

/// The plane through the measured points of the region `mask` (frame-sized, non-zero =
/// the region, inside `bbox`), sampled every [`ALIGN_STEP_PX`] pixels: its unit normal,
/// facing the camera, and its points' mean (camera frame, mm). `None` with fewer than 10
/// points.
pub fn region_plane(
    mask: &MaskImage,
    bbox: &BBox,
    depth: &DepthImage,
    k: &Intrinsics,
) -> Option<(DVec3, DVec3)> {
    let (w, h) = (depth.width as i32, depth.height as i32);
    if mask.width != depth.width || mask.height != depth.height {
        return None;
    }
    let s = ALIGN_STEP_PX as usize;
    let mut pts = Vec::new();
    for y in (bbox.y.max(0)..(bbox.y + bbox.h).min(h)).step_by(s) {
        for x in (bbox.x.max(0)..(bbox.x + bbox.w).min(w)).step_by(s) {
            let i = (y * w + x) as usize;
            let z = depth.data[i];
            if mask.data[i] != 0 && z > 0.0 {
                pts.push(k.unproject(f64::from(x), f64::from(y), f64::from(z)));
            }
        }
    }
    if pts.len() < 10 {
        return None;
    }
    let mean = pts.iter().copied().sum::<DVec3>() / pts.len() as f64;
    let n = crate::ppf::least_axis(&crate::ppf::covariance(&pts))?;
    // Facing the camera (at the origin).
    let n = if n.dot(-mean) < 0.0 { -n } else { n };
    Some((n, mean))
}

/// `pose` (model to camera) turned about the part's centre so that its thickness axis
/// (`axis`, model frame, unit) lies along the plane's normal, and moved along the normal so
/// that the part's centre (`mean`, model frame) is `half_thickness` above the plane
/// (`plane`: unit normal towards the camera, a point on it): a sheet resting on the table.
pub fn rest_on_plane(
    pose: &Pose,
    axis: DVec3,
    mean: DVec3,
    half_thickness: f64,
    (n, p0): (DVec3, DVec3),
) -> Pose {
    let a = (pose.r * axis).normalize_or_zero();
    if a == DVec3::ZERO {
        return *pose;
    }
    let target = if a.dot(n) >= 0.0 { n } else { -n };
    let rot = DMat3::from_quat(glam::DQuat::from_rotation_arc(a, target));
    let r = rot * pose.r;
    let c = pose.transform(mean);
    let c = c - n * (c - p0).dot(n) + n * half_thickness;
    Pose::new(r, c - r * mean)
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: u32 = 80;
    const H: u32 = 60;

    /// A table at 700 mm; `rect` ring of edges (x0, y0, x1, y1, inclusive) drawn into the
    /// edge map.
    fn frame(rects: &[(usize, usize, usize, usize)]) -> (MaskImage, DepthImage, Intrinsics) {
        let mut e = MaskImage::new(W, H);
        for &(x0, y0, x1, y1) in rects {
            for x in x0..=x1 {
                e.data[y0 * W as usize + x] = 1;
                e.data[y1 * W as usize + x] = 1;
            }
            for y in y0..=y1 {
                e.data[y * W as usize + x0] = 1;
                e.data[y * W as usize + x1] = 1;
            }
        }
        let mut d = DepthImage::new(W, H);
        d.data.iter_mut().for_each(|z| *z = 700.0);
        let k = Intrinsics::new(700.0, 700.0, 40.0, 30.0, W, H);
        (e, d, k)
    }

    /// Regions of 100-1,000 mm² (at 1 mm a pixel: 100-1,000 pixels).
    fn sized() -> FlatParams {
        FlatParams {
            min_area_mm2: 100.0,
            max_area_mm2: 1000.0,
            ..FlatParams::default()
        }
    }

    #[test]
    fn a_closed_outline_on_the_table_is_a_region_and_the_table_is_not() {
        // A 20 x 10 px interior at 700 mm with f = 700: 1 mm a pixel, 200 mm².
        let (e, d, k) = frame(&[(10, 10, 31, 21)]);
        let fg = vec![0u8; (W * H) as usize];
        let p = sized();
        let mut fp = FlatProposer::default();
        let r = fp.propose(&e, &fg, &d, &k, None, &p).to_vec();
        assert_eq!(r.len(), 1, "{r:?}");
        assert_eq!(
            r[0].bbox,
            BBox {
                x: 11,
                y: 11,
                w: 20,
                h: 10
            }
        );
        assert_eq!(r[0].area_px, 200);
        assert!((r[0].area_mm2 - 200.0).abs() < 1e-6);
        let mut m = MaskImage::new(W, H);
        fp.mask_into(&r[0], &mut m);
        assert_eq!(m.data.iter().filter(|&&v| v != 0).count(), 200);
        assert_eq!(m.data[15 * W as usize + 15], 1);
        assert_eq!(
            m.data[15 * W as usize + 10],
            0,
            "the edge is not the region"
        );
    }

    #[test]
    fn foreground_size_and_the_border_rule_regions_out() {
        // Too small (4 x 4 = 16 mm²), foreground, cut by the frame's border, and one kept.
        let (e, d, k) = frame(&[
            (2, 2, 7, 7),
            (40, 5, 61, 16),
            (0, 30, 20, 45),
            (40, 30, 61, 41),
        ]);
        let mut fg = vec![0u8; (W * H) as usize];
        for y in 6..16 {
            for x in 41..61 {
                fg[y * W as usize + x] = 1;
            }
        }
        let p = sized();
        let mut fp = FlatProposer::default();
        let r = fp.propose(&e, &fg, &d, &k, None, &p).to_vec();
        assert_eq!(r.len(), 2, "{r:?}");
        assert!(r.iter().any(|r| r.bbox.x == 41 && r.bbox.y == 31));
        // The one at the left border (x = 0 is its edge, so its inside starts at 1 and
        // is closed): kept; drop the border edge and it merges with the table.
        assert!(r.iter().any(|r| r.bbox.x == 1 && r.bbox.y == 31));
        let mut e2 = e.clone();
        for y in 30..=45 {
            e2.data[y * W as usize] = 0;
        }
        let r = fp.propose(&e2, &fg, &d, &k, None, &p).to_vec();
        assert_eq!(r.len(), 1, "{r:?}");
        assert_eq!(r[0].bbox.x, 41);
        // A region that foreground encloses (a ring's inside): not a sheet.
        let mut ring = fg.clone();
        for y in 27..49 {
            for x in 37..65 {
                if !(40..=61).contains(&x) || !(30..=41).contains(&y) {
                    ring[y * W as usize + x] = 1;
                }
            }
        }
        assert!(fp
            .propose(&e, &ring, &d, &k, None, &p)
            .iter()
            .all(|r| r.bbox.x != 41));
        // Limited to a region of interest that cuts it: none.
        let roi = BBox {
            x: 0,
            y: 0,
            w: 50,
            h: 60,
        };
        assert!(fp
            .propose(&e, &fg, &d, &k, Some(roi), &p)
            .iter()
            .all(|r| r.bbox.x != 41));
    }

    #[test]
    fn a_sheet_turned_and_shifted_off_its_region_is_fitted_back() {
        use crate::mesh::primitives::cuboid;
        use crate::render::render_depth;
        use glam::Vec3;
        // A 1 mm sheet, 80 x 50 mm, lying face on 700 mm from the camera.
        let sheet = cuboid(Vec3::new(80.0, 50.0, 1.0));
        let k = Intrinsics::new(570.0, 570.0, 160.0, 120.0, 320, 240);
        let truth = Pose::new(DMat3::from_rotation_z(0.3), DVec3::new(5.0, -8.0, 700.0));
        let d = render_depth(&sheet, &truth, &k);
        let mut mask = MaskImage::new(k.width, k.height);
        for (m, z) in mask.data.iter_mut().zip(&d.data) {
            *m = u8::from(*z > 0.0);
        }
        let bbox = BBox::of_mask(&mask).expect("the sheet is in view");
        // The template's guess: 12 degrees off about the sheet's normal, 6 mm aside.
        let start = Pose::new(
            DMat3::from_rotation_z(0.3 + 12f64.to_radians()),
            truth.t + DVec3::new(6.0, 3.0, 0.0),
        );
        let mut fit = RegionFit::default();
        let (first, _) = fit.overlap(&sheet, &start, &mask, &window(&bbox, &k).unwrap(), &k);
        let (pose, iou) = fit.align(&sheet, &start, DVec3::Z, start.t, &mask, &bbox, &k);
        assert!(first < 0.85, "the start overlaps {first}");
        assert!(iou > 0.93, "fitted overlap {iou}");
        let left = pose.r.transpose() * truth.r;
        let turn = left.x_axis.y.atan2(left.x_axis.x);
        assert!(
            turn.to_degrees().abs() < 3.0,
            "turn left {}",
            turn.to_degrees()
        );
        assert!(
            (pose.t - truth.t).length() < 3.0,
            "offset {:?}",
            pose.t - truth.t
        );
    }

    #[test]
    fn a_tilted_guess_is_laid_on_the_region_s_plane() {
        // A table tilted 20 degrees about x, 700 mm away; the region is a disc on it.
        let k = Intrinsics::new(570.0, 570.0, 160.0, 120.0, 320, 240);
        let n_true = DMat3::from_rotation_x(20f64.to_radians()) * DVec3::new(0.0, 0.0, -1.0);
        let p_true = DVec3::new(0.0, 0.0, 700.0);
        let mut depth = DepthImage::new(k.width, k.height);
        let mut mask = MaskImage::new(k.width, k.height);
        for y in 0..k.height {
            for x in 0..k.width {
                let ray = k.unproject(f64::from(x), f64::from(y), 1.0);
                let z = p_true.dot(n_true) / ray.dot(n_true);
                let i = (y * k.width + x) as usize;
                depth.data[i] = z as f32;
                let (dx, dy) = (f64::from(x) - 160.0, f64::from(y) - 120.0);
                mask.data[i] = u8::from(dx * dx + dy * dy < 900.0);
            }
        }
        let bbox = BBox::of_mask(&mask).unwrap();
        let (n, p0) = region_plane(&mask, &bbox, &depth, &k).unwrap();
        assert!(n.dot(n_true) > 0.9999, "normal {n:?}");
        assert!((p0 - p_true).dot(n_true).abs() < 0.5, "point {p0:?}");
        // A guess tilted 10 degrees off the table and 15 mm above it.
        let guess = Pose::new(
            DMat3::from_rotation_x(30f64.to_radians()),
            DVec3::new(0.0, 0.0, 680.0),
        );
        let laid = rest_on_plane(&guess, DVec3::Z, DVec3::ZERO, 0.5, (n, p0));
        let a = laid.r * DVec3::Z;
        assert!(a.dot(n_true).abs() > 0.9999, "axis {a:?}");
        let height = (laid.t - p_true).dot(n_true);
        assert!((height - 0.5).abs() < 0.5, "height {height}");
    }
}

//! Instance proposals without a box: every part-sized piece of foreground in the region
//! of interest, with touching and stacked parts split apart (docs/pose.md, "Proposals").
//!
//! 1. Foreground: [`Segmenter::foreground`] (height above the RANSAC support plane, or
//!    above a captured empty-scene reference).
//! 2. Depth discontinuities: a foreground pixel whose 4-neighbour's measured depth differs
//!    by more than `max(edge_abs_mm, edge_rel * z)` is an edge pixel; edges are taken out,
//!    which cuts touching parts at different heights and parts lying on others; so is a
//!    pixel in a concave crease (deeper than the mean of its neighbours `concave_step` px
//!    away by more than `concave_mm`), where a part meets the part or table it rests on
//!    without a depth step.
//! 3. Connected components (4-connected) of what is left are the instance cores.
//! 4. The edge pixels are given back to the neighbouring core of the nearest depth (at most
//!    `grow_px` rounds), so that masks cover the parts' rims.
//! 5. Components of at least `min_area_px` are proposals, largest first, at most
//!    `max_proposals`.
//! 6. A finer cut (`fine_edge_mm` > 0; off by default, 0): every depth step between
//!    4-neighbours larger than `fine_edge_mm` is an edge as well, whatever the depth (the
//!    relative step of 2 is 14 mm at 0.7 m: a 4 mm plate lying on another is no edge
//!    there). Its components that are not a coarse proposal already (mask IoU below
//!    [`FINE_SAME_IOU`] with the coarse component most of them lie in) are added as
//!    proposals too, largest first, at most `fine_max`: in a pile the coarse cut keeps
//!    stacked plates together, the fine one splits them, and a part that the fine cut
//!    splits into its faces keeps its coarse proposal (docs/pose.md "Proposals").
//!
//! A [`Proposer`] owns every buffer (sized on construction for one frame size): proposing
//! allocates nothing but the growth of its output list up to `max_proposals`.

use crate::geometry::Intrinsics;
use crate::image::{neighbours4, BBox, DepthImage, MaskImage};
use crate::segment::{Background, SegmentError, SegmentParams, Segmenter};

/// Proposal settings.
#[derive(Clone, Debug, PartialEq)]
pub struct ProposalParams {
    /// Foreground (ROI, plane or reference, minimum height, minimum component area).
    pub segment: SegmentParams,
    /// A depth step larger than this (mm) between neighbours is an edge...
    pub edge_abs_mm: f32,
    /// ...or larger than this fraction of the depth.
    pub edge_rel: f32,
    /// A pixel deeper by more than this (mm) than the mean of its two neighbours
    /// `concave_step` pixels away (along x or y) lies in a concave crease (where a part
    /// meets the one it rests on) and is an edge too; `f32::INFINITY` turns this off.
    pub concave_mm: f32,
    /// The neighbour distance (px) of the crease test.
    pub concave_step: usize,
    /// Rounds of giving edge pixels back to their cores.
    pub grow_px: usize,
    /// Most proposals returned (the largest).
    pub max_proposals: usize,
    /// The finer cut's least depth step between neighbours (mm; 0: no finer cut).
    /// Its proposals ([`Proposal::fine`]) come after the coarse ones.
    pub fine_edge_mm: f32,
    /// Most proposals the finer cut adds (the largest of those that are new).
    pub fine_max: usize,
}

/// A finer cut's component whose mask IoU with its coarse component reaches this is that
/// proposal again and is not added.
pub const FINE_SAME_IOU: f64 = 0.8;

impl Default for ProposalParams {
    fn default() -> Self {
        Self {
            // Chosen on the development sets (docs/pose.md): thin parts need a low
            // foreground height.
            segment: SegmentParams {
                min_height_mm: 3.0,
                ..SegmentParams::default()
            },
            edge_abs_mm: 6.0,
            edge_rel: 0.02,
            concave_mm: 3.0,
            concave_step: 3,
            grow_px: 3,
            max_proposals: 24,
            // Off: 5 mm (chosen on the development sets by proposal recall and detection)
            // gained there but not on the fresh t36, where it let two more wrong pile
            // poses pass (docs/pose.md "Proposals", docs/results.md "Session 25").
            fine_edge_mm: 0.0,
            fine_max: 24,
        }
    }
}

/// One proposed instance: a component of the label image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Proposal {
    /// Its label in [`Proposer::labels`].
    pub label: u32,
    /// Its box (BOP rule: `w = x_max - x_min`).
    pub bbox: BBox,
    /// Its pixels.
    pub area: usize,
    /// Whether the finer cut made it (step 6 of the module's list).
    pub fine: bool,
}

/// Proposes instances; owns the buffers.
#[derive(Debug)]
pub struct Proposer {
    params: ProposalParams,
    seg: Segmenter,
    width: u32,
    height: u32,
    core: Vec<u8>,
    labels: Vec<u32>,
    next: Vec<u32>,
    stack: Vec<u32>,
    comps: Vec<Comp>,
    /// The finer cut's cores, labels and components (empty while it is off).
    fine_core: Vec<u8>,
    fine_labels: Vec<u32>,
    fine_comps: Vec<Comp>,
    /// Per fine label: the coarse label of its first pixel and the pixels it shares.
    parent: Vec<(u32, usize)>,
}

/// A component: its label, its area and its box (`[x_min, y_min, x_max, y_max]`).
type Comp = (u32, usize, [u32; 4]);

/// What the labelling of a core map needs besides its buffers.
struct Cut<'a> {
    d: &'a [f32],
    w: usize,
    rect: (usize, usize, usize, usize),
    /// The depth difference (mm) within which an edge pixel joins a core, at depth `z`.
    join: &'a dyn Fn(f32) -> f32,
    grow_px: usize,
    min_area: usize,
}

impl Proposer {
    /// A proposer for `width x height` frames.
    pub fn new(width: u32, height: u32, params: ProposalParams, background: Background) -> Self {
        let n = width as usize * height as usize;
        Self {
            seg: Segmenter::new(width, height, params.segment.clone(), background),
            params,
            width,
            height,
            core: vec![0; n],
            labels: vec![0; n],
            next: vec![0; n],
            stack: Vec::with_capacity(n),
            comps: Vec::with_capacity(1024),
            fine_core: Vec::new(),
            fine_labels: Vec::new(),
            fine_comps: Vec::new(),
            parent: Vec::new(),
        }
    }

    /// The frame size it was built for.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The settings it was built with.
    pub fn params(&self) -> &ProposalParams {
        &self.params
    }

    /// Sets the region of interest (`None`: the whole frame).
    pub fn set_roi(&mut self, roi: Option<BBox>) {
        self.seg.set_roi(roi);
    }

    /// The region of interest in use.
    pub fn roi(&self) -> Option<BBox> {
        self.seg.roi_box()
    }

    /// The label image of the last [`Proposer::propose`] (0 = no proposal).
    pub fn labels(&self) -> &[u32] {
        &self.labels
    }

    /// The foreground of the last [`Proposer::propose`], row-major over the frame
    /// (non-zero: above the support plane or reference inside the ROI; 2 marks a depth
    /// edge or crease pixel).
    pub fn foreground(&self) -> &[u8] {
        &self.core
    }

    /// Writes the mask of proposal `p` into `mask` (resized to the frame).
    pub fn mask_into(&self, p: &Proposal, mask: &mut MaskImage) {
        mask.width = self.width;
        mask.height = self.height;
        mask.data.resize(self.labels.len(), 0);
        let labels = if p.fine {
            &self.fine_labels
        } else {
            &self.labels
        };
        for (m, &l) in mask.data.iter_mut().zip(labels) {
            *m = u8::from(l == p.label);
        }
    }

    /// Proposes the instances of `depth` (mm) into `out` (cleared first), largest first.
    /// An empty ROI gives no proposals; a frame without a support plane is an error.
    pub fn propose(
        &mut self,
        depth: &DepthImage,
        k: &Intrinsics,
        out: &mut Vec<Proposal>,
    ) -> Result<(), SegmentError> {
        out.clear();
        let (w, h) = (self.width as usize, self.height as usize);
        let (x0, y0, x1, y1) = self.seg.roi_rect();
        let fg = self.seg.foreground(depth, k)?;
        let (x0, y0, x1, y1) = (x0 as usize, y0 as usize, x1 as usize, y1 as usize);
        let d = &depth.data;
        let (ea, er) = (self.params.edge_abs_mm, self.params.edge_rel);
        let jump = |a: f32, b: f32| b > 0.0 && (a - b).abs() > ea.max(er * a);
        let (cs, cm) = (self.params.concave_step.max(1), self.params.concave_mm);
        let crease = |z: f32, a: f32, b: f32| a > 0.0 && b > 0.0 && z - 0.5 * (a + b) > cm;
        // 2. Cores: foreground minus depth edges.
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                self.core[i] = 0;
                if fg[i] == 0 {
                    continue;
                }
                let z = d[i];
                let edge = (x > x0 && jump(z, d[i - 1]))
                    || (x + 1 < x1 && jump(z, d[i + 1]))
                    || (y > y0 && jump(z, d[i - w]))
                    || (y + 1 < y1 && jump(z, d[i + w]))
                    || (x >= x0 + cs && x + cs < x1 && crease(z, d[i - cs], d[i + cs]))
                    || (y >= y0 + cs && y + cs < y1 && crease(z, d[i - cs * w], d[i + cs * w]));
                self.core[i] = if edge { 2 } else { 1 };
            }
        }
        // 3-5. Components of the cores, edge pixels given back, areas and boxes.
        let join = |z: f32| ea.max(er * z) * 2.0;
        let cut = Cut {
            d,
            w,
            rect: (x0, y0, x1, y1),
            join: &join,
            grow_px: self.params.grow_px,
            min_area: self.params.segment.min_area_px,
        };
        label_components(
            &self.core,
            &mut self.labels,
            &mut self.next,
            &mut self.stack,
            &mut self.comps,
            &cut,
        );
        self.comps.truncate(self.params.max_proposals);
        keep_labels(&mut self.labels, &self.comps);
        out.extend(self.comps.iter().map(|&c| proposal(c, false)));
        // 6. The finer cut: its new components only.
        let fe = self.params.fine_edge_mm;
        if fe <= 0.0 || self.params.fine_max == 0 {
            self.fine_comps.clear();
            return Ok(());
        }
        let n = w * h;
        self.fine_core.resize(n, 0);
        self.fine_labels.resize(n, 0);
        let step = |a: f32, b: f32| b > 0.0 && (a - b).abs() > fe;
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let c = self.core[i];
                self.fine_core[i] = if c == 1 {
                    let z = d[i];
                    let edge = (x > x0 && step(z, d[i - 1]))
                        || (x + 1 < x1 && step(z, d[i + 1]))
                        || (y > y0 && step(z, d[i - w]))
                        || (y + 1 < y1 && step(z, d[i + w]));
                    if edge {
                        2
                    } else {
                        1
                    }
                } else {
                    c
                };
            }
        }
        label_components(
            &self.fine_core,
            &mut self.fine_labels,
            &mut self.next,
            &mut self.stack,
            &mut self.fine_comps,
            &cut,
        );
        // Each fine component against the coarse component its first pixel lies in.
        let top = self.fine_comps.iter().map(|c| c.0).max().unwrap_or(0) as usize;
        self.parent.clear();
        self.parent.resize(top + 1, (u32::MAX, 0));
        for (&f, &c) in self.fine_labels.iter().zip(&self.labels) {
            if f == 0 || f as usize > top {
                continue;
            }
            let p = &mut self.parent[f as usize];
            if p.0 == u32::MAX {
                p.0 = c;
            }
            if p.0 == c && c != 0 {
                p.1 += 1;
            }
        }
        let (coarse, parent) = (&self.comps, &self.parent);
        self.fine_comps.retain(|f| {
            let (c, inter) = parent[f.0 as usize];
            let area = coarse.iter().find(|k| k.0 == c).map_or(0, |k| k.1);
            let iou = inter as f64 / (f.1 + area - inter).max(1) as f64;
            iou < FINE_SAME_IOU
        });
        self.fine_comps.truncate(self.params.fine_max);
        keep_labels(&mut self.fine_labels, &self.fine_comps);
        out.extend(self.fine_comps.iter().map(|&c| proposal(c, true)));
        Ok(())
    }
}

/// The proposal of component `c`.
fn proposal((label, area, b): Comp, fine: bool) -> Proposal {
    Proposal {
        label,
        area,
        bbox: BBox {
            x: b[0] as i32,
            y: b[1] as i32,
            w: (b[2] - b[0]) as i32,
            h: (b[3] - b[1]) as i32,
        },
        fine,
    }
}

/// Labels of components not in `keep` become 0.
fn keep_labels(labels: &mut [u32], keep: &[Comp]) {
    for l in labels.iter_mut() {
        if *l != 0 && !keep.iter().any(|c| c.0 == *l) {
            *l = 0;
        }
    }
}

/// Calls `f` with the index of each 4-neighbour of pixel `(x, y)` (rows of `w` pixels)
/// that lies inside `rect` (`(x0, y0, x1, y1)`, exclusive ends).
fn each_neighbour(
    x: usize,
    y: usize,
    w: usize,
    (x0, y0, x1, y1): (usize, usize, usize, usize),
    mut f: impl FnMut(usize),
) {
    let i = y * w + x;
    if x > x0 {
        f(i - 1);
    }
    if x + 1 < x1 {
        f(i + 1);
    }
    if y > y0 {
        f(i - w);
    }
    if y + 1 < y1 {
        f(i + w);
    }
}

/// Labels the 4-connected components of the cores (`core` 1) inside the cut's rectangle
/// into `labels`, gives edge pixels (`core` 2) back to the neighbouring component of the
/// nearest depth (within `cut.join` of it, at most `cut.grow_px` rounds), and lists in
/// `comps` the components of at least `cut.min_area` pixels, largest first.
fn label_components(
    core: &[u8],
    labels: &mut Vec<u32>,
    next: &mut Vec<u32>,
    stack: &mut Vec<u32>,
    comps: &mut Vec<Comp>,
    cut: &Cut<'_>,
) {
    let (d, w) = (cut.d, cut.w);
    let (x0, y0, x1, y1) = cut.rect;
    labels.iter_mut().for_each(|l| *l = 0);
    comps.clear();
    let mut label = 0u32;
    for y in y0..y1 {
        for x in x0..x1 {
            let s = y * w + x;
            if core[s] != 1 || labels[s] != 0 {
                continue;
            }
            label += 1;
            labels[s] = label;
            stack.clear();
            stack.push(s as u32);
            while let Some(i) = stack.pop() {
                let i = i as usize;
                let (px, py) = (i % w, i / w);
                each_neighbour(px, py, w, cut.rect, |j| {
                    if core[j] == 1 && labels[j] == 0 {
                        labels[j] = label;
                        stack.push(j as u32);
                    }
                });
            }
        }
    }
    // Give edge pixels back to the neighbouring core of the nearest depth.
    next.resize(labels.len(), 0);
    for _ in 0..cut.grow_px {
        next.copy_from_slice(labels);
        let mut changed = false;
        for y in y0..y1 {
            for x in x0..x1 {
                let i = y * w + x;
                if core[i] != 2 || labels[i] != 0 {
                    continue;
                }
                let z = d[i];
                let mut best = (0u32, f32::INFINITY);
                each_neighbour(x, y, w, cut.rect, |j| {
                    let l = labels[j];
                    let dz = (d[j] - z).abs();
                    if l != 0 && dz < best.1 && dz <= (cut.join)(z) {
                        best = (l, dz);
                    }
                });
                if best.0 != 0 {
                    next[i] = best.0;
                    changed = true;
                }
            }
        }
        std::mem::swap(labels, next);
        if !changed {
            break;
        }
    }
    // Areas and boxes.
    comps.resize(label as usize + 1, (0, 0, [u32::MAX, u32::MAX, 0, 0]));
    for (c, e) in comps.iter_mut().enumerate() {
        *e = (c as u32, 0, [u32::MAX, u32::MAX, 0, 0]);
    }
    for y in y0..y1 {
        for x in x0..x1 {
            let l = labels[y * w + x] as usize;
            if l == 0 {
                continue;
            }
            let c = &mut comps[l];
            c.1 += 1;
            let b = &mut c.2;
            b[0] = b[0].min(x as u32);
            b[1] = b[1].min(y as u32);
            b[2] = b[2].max(x as u32);
            b[3] = b[3].max(y as u32);
        }
    }
    comps.retain(|c| c.0 != 0 && c.1 >= cut.min_area);
    comps.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
}

/// Clears every 4-connected component of the row-major mask `m` (`w` pixels a row;
/// non-zero = set) that has fewer than `min_area` pixels: sensor noise above the support
/// plane or the reference leaves specks no part could make. `comp` and `stack` are scratch
/// (no allocation once they have grown).
pub fn drop_small_components(
    m: &mut [u8],
    w: usize,
    min_area: usize,
    comp: &mut Vec<u32>,
    stack: &mut Vec<u32>,
) {
    const SEEN: u8 = 0x80;
    let h = m.len().checked_div(w).unwrap_or(0);
    for s in 0..m.len() {
        if m[s] == 0 || m[s] & SEEN != 0 {
            continue;
        }
        comp.clear();
        stack.clear();
        m[s] |= SEEN;
        stack.push(s as u32);
        while let Some(i) = stack.pop() {
            comp.push(i);
            for j in neighbours4(i as usize, w, h) {
                if m[j] != 0 && m[j] & SEEN == 0 {
                    m[j] |= SEEN;
                    stack.push(j as u32);
                }
            }
        }
        if comp.len() < min_area {
            for &i in comp.iter() {
                m[i as usize] = SEEN;
            }
        }
    }
    // Kept pixels lose the mark; dropped ones were left holding only the mark.
    for v in m.iter_mut() {
        *v = if *v == SEEN { 0 } else { *v & !SEEN };
    }
}

/// Intersection over union of two masks of the same size.
pub fn mask_iou(a: &[u8], b: &[u8]) -> f64 {
    let (mut inter, mut uni) = (0usize, 0usize);
    for (&x, &y) in a.iter().zip(b) {
        inter += usize::from(x != 0 && y != 0);
        uni += usize::from(x != 0 || y != 0);
    }
    if uni == 0 {
        0.0
    } else {
        inter as f64 / uni as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{look_at, Pose};
    use crate::mesh::primitives::cuboid;
    use crate::render::{render, Light, RenderObject};
    use glam::{DMat3, DVec3, Vec3};

    /// The camera pose of a part at `(x, y, z)` on the table (mm, z up), the camera 350 mm
    /// in front of the table's centre and 600 mm above it, looking at the centre.
    fn table_frame() -> impl Fn(f64, f64, f64) -> Pose {
        let eye = DVec3::new(0.0, -350.0, 600.0);
        let r = look_at(eye, DVec3::ZERO, DVec3::Z);
        let cam = Pose::new(r, -(r * eye));
        move |x, y, z| cam.compose(&Pose::new(DMat3::IDENTITY, DVec3::new(x, y, z)))
    }

    /// A table with two touching boxes of different heights (faces not coplanar: coplanar
    /// touching faces leave no depth cue) and a flat plate with a small box lying on it,
    /// seen from above at an angle.
    fn scene() -> (DepthImage, Vec<MaskImage>, Intrinsics) {
        let k = Intrinsics::primesense_vga();
        let at = table_frame();
        let table = cuboid(Vec3::new(1500.0, 1500.0, 10.0));
        let tall = cuboid(Vec3::new(50.0, 50.0, 60.0));
        let low = cuboid(Vec3::new(50.0, 50.0, 25.0));
        let plate = cuboid(Vec3::new(90.0, 90.0, 15.0));
        let top = cuboid(Vec3::new(40.0, 30.0, 20.0));
        let objects = [
            RenderObject {
                mesh: &table,
                pose: at(0.0, 0.0, -5.0),
                albedo: 0.5,
            },
            RenderObject {
                mesh: &tall,
                pose: at(-60.0, 0.0, 30.0),
                albedo: 0.8,
            },
            RenderObject {
                mesh: &low,
                pose: at(-10.0, 15.0, 12.5),
                albedo: 0.8,
            },
            RenderObject {
                mesh: &plate,
                pose: at(90.0, 10.0, 7.5),
                albedo: 0.8,
            },
            RenderObject {
                mesh: &top,
                pose: at(90.0, 10.0, 25.0),
                albedo: 0.8,
            },
        ];
        let out = render(&objects, &k, &Light::default());
        let masks = (1..5).map(|i| out.mask_of(i)).collect();
        (out.depth, masks, k)
    }

    #[test]
    fn touching_and_stacked_parts_become_separate_proposals() {
        let (depth, truth, k) = scene();
        // The small box's front face meets the plate in a shallow crease: on this clean
        // depth a 2 mm crease threshold cuts it (the default 3 mm was chosen on noisy
        // development scenes).
        let params = ProposalParams {
            concave_mm: 2.0,
            ..ProposalParams::default()
        };
        let mut p = Proposer::new(640, 480, params, Background::FittedPlane);
        let mut out = Vec::new();
        p.propose(&depth, &k, &mut out).unwrap();
        let mut m = MaskImage::new(0, 0);
        for (ti, t) in truth.iter().enumerate() {
            let best = out
                .iter()
                .map(|q| {
                    p.mask_into(q, &mut m);
                    mask_iou(&m.data, &t.data)
                })
                .fold(0.0, f64::max);
            assert!(
                best > 0.7,
                "part {ti}: best proposal IoU {best:.2} of {}",
                out.len()
            );
        }
        // Without the depth-edge and crease cuts, touching parts merge (one component for two parts).
        let mut merged = Proposer::new(
            640,
            480,
            ProposalParams {
                edge_abs_mm: 1e6,
                edge_rel: 1e6,
                concave_mm: f32::INFINITY,
                fine_edge_mm: 0.0,
                ..ProposalParams::default()
            },
            Background::FittedPlane,
        );
        merged.propose(&depth, &k, &mut out).unwrap();
        assert_eq!(out.len(), 2, "{out:?}");
    }

    /// The best mask IoU of any proposal with each of `truth`.
    fn best_ious(p: &Proposer, out: &[Proposal], truth: &[MaskImage]) -> Vec<f64> {
        let mut m = MaskImage::new(0, 0);
        truth
            .iter()
            .map(|t| {
                out.iter()
                    .map(|q| {
                        p.mask_into(q, &mut m);
                        mask_iou(&m.data, &t.data)
                    })
                    .fold(0.0, f64::max)
            })
            .collect()
    }

    #[test]
    fn the_finer_cut_splits_a_plate_lying_on_another_and_keeps_the_coarse_proposal() {
        // A 5 mm plate half on a larger 5 mm plate: the step between them is under the
        // coarse cut's 12 mm at 0.7 m, and no crease.
        let k = Intrinsics::primesense_vga();
        let at = table_frame();
        let (table, low, top) = (
            cuboid(Vec3::new(1500.0, 1500.0, 10.0)),
            cuboid(Vec3::new(120.0, 120.0, 5.0)),
            cuboid(Vec3::new(60.0, 60.0, 5.0)),
        );
        let objects = [
            (&table, at(0.0, 0.0, -5.0)),
            (&low, at(0.0, 0.0, 2.5)),
            (&top, at(30.0, 10.0, 7.5)),
        ]
        .map(|(mesh, pose)| RenderObject {
            mesh,
            pose,
            albedo: 0.8,
        });
        let rendered = render(&objects, &k, &Light::default());
        let truth: Vec<MaskImage> = (1..3).map(|i| rendered.mask_of(i)).collect();
        let mut out = Vec::new();
        let no_fine = ProposalParams {
            fine_edge_mm: 0.0,
            ..ProposalParams::default()
        };
        let mut coarse = Proposer::new(640, 480, no_fine, Background::FittedPlane);
        coarse.propose(&rendered.depth, &k, &mut out).unwrap();
        assert_eq!(out.len(), 1, "the coarse cut keeps them together: {out:?}");
        let merged = best_ious(&coarse, &out, &truth);
        assert!(merged[1] < 0.5, "{merged:?}");
        let params = ProposalParams {
            fine_edge_mm: 2.0,
            ..ProposalParams::default()
        };
        let mut fine = Proposer::new(640, 480, params, Background::FittedPlane);
        fine.propose(&rendered.depth, &k, &mut out).unwrap();
        assert!(!out[0].fine && out[1..].iter().all(|p| p.fine), "{out:?}");
        let split = best_ious(&fine, &out, &truth);
        assert!(split.iter().all(|&u| u > 0.8), "{split:?} of {out:?}");
        // The coarse proposal is still the first.
        let mut m = MaskImage::new(0, 0);
        fine.mask_into(&out[0], &mut m);
        let union: Vec<u8> = truth[0]
            .data
            .iter()
            .zip(&truth[1].data)
            .map(|(a, b)| a | b)
            .collect();
        assert!(mask_iou(&m.data, &union) > 0.8);
    }

    #[test]
    fn an_empty_table_gives_no_proposals() {
        let k = Intrinsics::primesense_vga();
        let table = cuboid(Vec3::new(1500.0, 1500.0, 10.0));
        let pose = table_frame()(0.0, 0.0, -5.0);
        let out = render(
            &[RenderObject {
                mesh: &table,
                pose,
                albedo: 0.5,
            }],
            &k,
            &Light::default(),
        );
        let mut p = Proposer::new(640, 480, ProposalParams::default(), Background::FittedPlane);
        let mut props = vec![Proposal {
            label: 9,
            bbox: BBox {
                x: 0,
                y: 0,
                w: 1,
                h: 1,
            },
            area: 1,
            fine: false,
        }];
        p.propose(&out.depth, &k, &mut props).unwrap();
        assert!(props.is_empty(), "{props:?}");
        assert!(p.labels().iter().all(|&l| l == 0));
    }

    #[test]
    fn small_components_are_dropped_and_large_ones_kept_whole() {
        // 6 x 4: a 2-pixel speck, a 5-pixel L and a diagonal neighbour (not 4-connected).
        #[rustfmt::skip]
        let mut m: Vec<u8> = vec![
            1, 1, 0, 0, 2, 0,
            0, 0, 0, 0, 1, 0,
            0, 0, 1, 0, 1, 1,
            0, 0, 0, 1, 0, 1,
        ];
        let (mut comp, mut stack) = (Vec::new(), Vec::new());
        drop_small_components(&mut m, 6, 3, &mut comp, &mut stack);
        #[rustfmt::skip]
        let want: Vec<u8> = vec![
            0, 0, 0, 0, 2, 0,
            0, 0, 0, 0, 1, 0,
            0, 0, 0, 0, 1, 1,
            0, 0, 0, 0, 0, 1,
        ];
        assert_eq!(m, want);
    }
}

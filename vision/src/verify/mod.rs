//! Render-and-compare verification of a pose hypothesis (docs/pose.md, "Verification"):
//! the model's depth is rendered at the pose at low resolution in a window around the
//! hypothesis' box and compared with the measured depth pixel by pixel.
//!
//! Per sampled pixel with a measured depth `m` and a rendered depth `r`:
//! - *inlier*: `|r - m| <= tol_mm` (the model explains the measurement);
//! - *in front*: `r < m - tol_mm` (model surface where the camera sees farther: the part
//!   cannot be there);
//! - *occluded*: `r > m + tol_mm` (something nearer hides it: neutral);
//! - *unexplained*: a pixel of the proposal's mask (the measured foreground) that is no
//!   inlier.
//!
//! `depth score = inliers / (inliers + in_front + unexplained)`, in 0..1: 1 when the
//! rendered visible surface agrees with the measurement and accounts for the whole
//! proposal.
//!
//! The outline: a visible rendered pixel on the model's silhouette (an inlier with a
//! 4-neighbour the model does not cover) is *edge-supported* when the measurement steps
//! away there too (that neighbour's measured depth is farther by more than
//! `edge_jump_mm`, or missing, as depth cameras lose returns at edges), else
//! *edge-unsupported*: the measured surface runs on smoothly past the model's outline, as
//! when a part is fitted into a tray floor or into the wrong part.
//! `score = depth score x (1 - edge_weight x unsupported / (supported + unsupported))`;
//! with `outline_prior` K (off by default) the share is `(unsupported + K / 2) /
//! (supported + unsupported + K)`.
//!
//! Plausibility: a hypothesis whose outline is almost nowhere supported (`supported /
//! (supported + unsupported) < min_outline_support`, with the outline term on) or whose
//! rendered pixels are mostly not inliers (`inliers / rendered < min_coverage`) is a part
//! fitted into a surface that does not end where the part would (a table patch, a
//! neighbour, a part that is not configured): its score is multiplied by
//! `implausible_factor`, so that it neither passes an accept threshold of more than that
//! factor nor outranks a plausible hypothesis of half its score. The factor is 1 (the gate
//! off) by default: on the test sets it called many correct poses of thin parts `ng`
//! (docs/results.md, "Plausibility gate").
//! Normals (off by default, `normal_weight` 0): an inlier whose neighbours
//! `normal_baseline` samples away are inliers too compares the rendered and the measured
//! normal, both from central differences of the depth over the same pixels; the score is
//! multiplied by `1 - normal_weight x disagreeing / compared` (a round part fitted onto a
//! flat face, a face fitted onto a curved one).
//! Coverage: the score is multiplied by `(inliers / rendered) ^ coverage_exp`, so that a
//! hypothesis mostly hidden behind measured surface (occluded pixels are otherwise
//! neutral) cannot score high from the few pixels it explains.
//!
//! Resolution: a hypothesis that covers fewer than `min_rendered_px` frame pixels
//! (rendered samples x step^2) scores 0 and is implausible: too little of the part is in
//! view to tell it from what the measurement holds anyway (a rod two pixels wide at 2 m
//! on a curtain's fold, whose 13 samples are all outline and all "supported" by the
//! sensor's 14 mm depth quantisation there). The default is the proposals' least blob
//! area (`[pipeline.segmentation] min-area-px`, 200), so that the cell's one least area
//! holds for what it segments and what it accepts.
//!
//! A [`Verifier`] owns the renderer and its buffers (no allocation once sized). Given a
//! [`RenderCache`], it renders a (mesh, pose, window) once per frame ([`cache`]).

use std::sync::Arc;

use crate::geometry::{Intrinsics, Pose};
use crate::image::{BBox, DepthImage, MaskImage};
use crate::mesh::Mesh;
use crate::render::{RenderObject, RenderOptions, Renderer};

/// Verification settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VerifyParams {
    /// Sample every `step`-th pixel in x and y (the render is `1/step` of the frame).
    pub step: u32,
    /// Depth agreement tolerance (mm).
    pub tol_mm: f32,
    /// The window is the box grown by this fraction of its larger side on every side.
    pub margin: f32,
    /// A silhouette pixel is edge-supported when the measured depth steps farther by more
    /// than this (mm) across the outline.
    pub edge_jump_mm: f32,
    /// Weight of the outline term (0: the depth score alone).
    pub edge_weight: f32,
    /// Plausibility: the least share of edge-supported outline pixels (outline term on).
    pub min_outline_support: f32,
    /// Plausibility: the least share of rendered pixels that are inliers.
    pub min_coverage: f32,
    /// The factor an implausible hypothesis' score is multiplied by (1: no gate).
    pub implausible_factor: f32,
    /// The score is multiplied by `coverage ^ coverage_exp`, coverage being the share of
    /// the rendered pixels that are inliers (0: off). A hypothesis whose surface is
    /// mostly hidden behind measured surface (sunk into the table or a neighbour) keeps
    /// a high depth score from the few pixels it explains; this term takes it down.
    pub coverage_exp: f32,
    /// An intensity edge ([`OutlineEvidence::edges`]) supports an outline sample only
    /// where the measured depth's slope along the outline's normal differs by at most
    /// this (mm per pixel) between its two sides, each measured over
    /// [`EDGE_SLOPE_BASE`] pixels: outside from the neighbour outwards, inside from
    /// that far inwards on (past a thin part's side band); 0: any edge supports.
    pub edge_slope_tol: f32,
    /// The work area's outline ([`OutlineEvidence::foreground`]) also supports an outline
    /// sample that is not foreground itself when the pixel this far inwards (frame
    /// pixels, against the outside neighbour's direction) is (0, the default: the sample
    /// only; docs/ppf.md "Session 10").
    pub fg_inward: u32,
    /// An outline sample is edge-supported when the measured depth steps away (or the work
    /// area ends) at its outside neighbour or up to this many samples farther out (1: the
    /// neighbour only), so that a silhouette a pixel or two off the measured edge
    /// (sensor edge noise, a refined pose's residual) still finds its step.
    pub edge_reach: u32,
    /// The least area (frame pixels: rendered samples x `step`^2) a hypothesis must cover
    /// to be scored; a smaller one scores 0 and is implausible (0: no least area).
    pub min_rendered_px: u32,
    /// An outline sample is edge-supported where the measured depth has a concave crease
    /// between it and its outside neighbour: a pixel there lies deeper by more than this
    /// (mm) than the mean of the pixels [`EDGE_SLOPE_BASE`] away on both sides along the
    /// outline's normal (the valley where touching parts meet, or where a part meets the
    /// table it rests on, without a depth step; the proposals cut at the same creases).
    /// 0: off.
    pub crease_mm: f32,
    /// Weight of the normal term (0: off, the default): the score is multiplied by
    /// `1 - normal_weight x off / checked`, `checked` being the inliers whose four
    /// neighbours [`Self::normal_baseline`] samples away are inliers too, `off` those of
    /// them whose rendered and measured normals (from the depth's central differences over
    /// the same pixels) differ by more than [`Self::normal_deg`] (docs/ppf.md "Session 20").
    pub normal_weight: f32,
    /// ...the angle (degrees) past which a sample's normals disagree...
    pub normal_deg: f32,
    /// ...and the half-baseline of the differences (samples; at least 1).
    pub normal_baseline: u32,
    /// The outline term counts this many more outline samples, half of them unsupported
    /// (0: off, the default): a hypothesis with only a few outline samples in view (cut
    /// by the frame's border, mostly hidden) no longer passes the term untouched on
    /// three supported ones (docs/ppf.md "Session 23").
    pub outline_prior: u32,
}

/// The baseline (frame pixels) of the slopes that [`VerifyParams::edge_slope_tol`] compares.
pub const EDGE_SLOPE_BASE: i32 = 3;

impl Default for VerifyParams {
    fn default() -> Self {
        Self {
            step: 2,
            tol_mm: 8.0,
            margin: 0.25,
            edge_jump_mm: 10.0,
            edge_weight: 0.3,
            min_outline_support: 0.05,
            min_coverage: 0.5,
            // Off by default: it cost correct poses on the test sets (docs/results.md).
            implausible_factor: 1.0,
            // Chosen on the development sets (docs/ppf.md, "Verification").
            coverage_exp: 1.0,
            edge_slope_tol: 0.6,
            // Off: on the session-10 test set it let more strangers pass (docs/ppf.md).
            fg_inward: 0,
            // 2 found more correct poses on the development sets but let wrong ones score
            // higher (docs/ppf.md "Session 11"): off.
            edge_reach: 1,
            // The proposals' least blob area (`[pipeline.segmentation] min-area-px`).
            min_rendered_px: 200,
            crease_mm: 0.0,
            // Off: measured on the development sets only (docs/ppf.md "Session 20").
            normal_weight: 0.0,
            normal_deg: 30.0,
            normal_baseline: 2,
            // Off: measured on the development sets only (docs/ppf.md "Session 23").
            outline_prior: 0,
        }
    }
}

/// The counts and score of one verification.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Verification {
    /// `inliers / (inliers + in_front + unexplained)`.
    pub score: f32,
    /// Sampled pixels where the model agrees with the measured depth.
    pub inliers: u32,
    /// Sampled pixels where the model lies in front of the measured surface.
    pub in_front: u32,
    /// Sampled pixels where the model is hidden behind nearer measured surface.
    pub occluded: u32,
    /// Sampled mask pixels with valid depth that the model does not explain.
    pub unexplained: u32,
    /// Sampled pixels the model covers.
    pub rendered: u32,
    /// Visible silhouette pixels where the measured depth steps away too.
    pub edge_supported: u32,
    /// Visible silhouette pixels where the measured surface runs on.
    pub edge_unsupported: u32,
    /// Whether the hypothesis passed the plausibility gate (its score is not reduced).
    pub plausible: bool,
    /// Inliers whose normals were compared ([`VerifyParams::normal_weight`] > 0)...
    pub normal_checked: u32,
    /// ...and of them those whose normals disagree.
    pub normal_off: u32,
}

/// Outline evidence beyond the depth step, each map frame-sized (a map of another size is
/// ignored); an outline sample is edge-supported where any of them says so.
#[derive(Clone, Copy, Debug, Default)]
pub struct OutlineEvidence<'a> {
    /// Non-zero = above the support plane or the taught reference: an outline sample that
    /// is foreground is supported where its outside neighbour is not (the part ends where
    /// the table or tray begins, as along the line where a part rests on the table and
    /// the depth runs on without a step).
    pub foreground: Option<&'a MaskImage>,
    /// Non-zero = an intensity edge of the colour frame ([`crate::edges::rgb_edges`]): an
    /// outline sample is supported where it or its outside neighbour is one (a thin part
    /// whose outline barely steps the depth).
    pub edges: Option<&'a MaskImage>,
}

/// The outline term's unsupported share of `supported` and `unsupported` outline samples,
/// with `prior` more samples half unsupported ([`VerifyParams::outline_prior`]); 0 with
/// no samples and no prior.
pub fn outline_unsupported(supported: u32, unsupported: u32, prior: u32) -> f32 {
    let edges = supported + unsupported + prior;
    if edges == 0 {
        0.0
    } else {
        (unsupported as f32 + 0.5 * prior as f32) / edges as f32
    }
}

/// Scores pose hypotheses against a frame's measured depth.
#[derive(Debug)]
pub struct Verifier {
    /// Settings.
    pub params: VerifyParams,
    renderer: Renderer,
    depth: DepthImage,
    /// Renders shared with the frame's other verifications ([`Self::set_cache`]).
    cache: Option<Arc<RenderCache>>,
}

impl Verifier {
    /// A verifier with `params`.
    pub fn new(params: VerifyParams) -> Self {
        Self {
            params,
            renderer: Renderer::with_options(RenderOptions {
                shading: false,
                ..RenderOptions::default()
            }),
            depth: DepthImage::new(0, 0),
            cache: None,
        }
    }

    /// Looks renders up in `cache` and keeps them there (at the cache's step), or renders
    /// every time (`None`, the default). The scores are the same either way.
    pub fn set_cache(&mut self, cache: Option<Arc<RenderCache>>) {
        self.cache = cache;
    }

    /// Scores `mesh` at `pose` against `depth` (mm, seen by `k`) in a window around `bbox`;
    /// `mask` (the proposal's or the part's visible pixels, frame-sized) defines the
    /// foreground that the model must explain.
    pub fn verify(
        &mut self,
        mesh: &Mesh,
        pose: &Pose,
        depth: &DepthImage,
        k: &Intrinsics,
        bbox: &BBox,
        mask: Option<&MaskImage>,
    ) -> Verification {
        self.verify_claiming(
            mesh,
            pose,
            depth,
            k,
            bbox,
            mask,
            OutlineEvidence::default(),
            None,
        )
    }

    /// [`Self::verify`], also writing into `claims` (cleared first) the frame pixels the
    /// hypothesis explains (its inliers), each snapped to the `step` grid of the frame
    /// (`x - x % step`, `y - y % step`) so that the claims of hypotheses with different
    /// windows can be compared (joint selection).
    ///
    /// `evidence` adds outline evidence beyond the depth step ([`OutlineEvidence`]).
    #[expect(
        clippy::too_many_arguments,
        reason = "verify's inputs, the outline evidence and the claims list"
    )]
    pub fn verify_claiming(
        &mut self,
        mesh: &Mesh,
        pose: &Pose,
        depth: &DepthImage,
        k: &Intrinsics,
        bbox: &BBox,
        mask: Option<&MaskImage>,
        evidence: OutlineEvidence<'_>,
        mut claims: Option<&mut Vec<u32>>,
    ) -> Verification {
        let frame_sized = |m: &&MaskImage| m.width == k.width && m.height == k.height;
        let fg = evidence
            .foreground
            .filter(frame_sized)
            .map(|f| f.data.as_slice());
        let edges = evidence
            .edges
            .filter(frame_sized)
            .map(|e| e.data.as_slice());
        if let Some(c) = claims.as_deref_mut() {
            c.clear();
        }
        let p = self.params;
        let s = p.step.max(1) as i32;
        let grow = (p.margin * bbox.w.max(bbox.h) as f32).ceil() as i32 + s;
        let x0 = (bbox.x - grow).max(0);
        let y0 = (bbox.y - grow).max(0);
        let x1 = (bbox.x + bbox.w + grow).min(k.width as i32 - 1);
        let y1 = (bbox.y + bbox.h + grow).min(k.height as i32 - 1);
        if x1 < x0 || y1 < y0 || depth.width != k.width || depth.height != k.height {
            return Verification::default();
        }
        // Low-resolution pixel (u, v) samples frame pixel (x0 + s u, y0 + s v).
        let (lw, lh) = ((x1 - x0) / s + 1, (y1 - y0) / s + 1);
        let sf = s as f64;
        let kl = Intrinsics::new(
            k.fx / sf,
            k.fy / sf,
            (k.cx - x0 as f64) / sf,
            (k.cy - y0 as f64) / sf,
            lw as u32,
            lh as u32,
        );
        let cached = (self.cache.as_deref())
            .filter(|c| c.keeps(p.step))
            .map(|c| (c, cache::key(mesh, pose, &kl)));
        let hit = (cached.as_ref()).is_some_and(|(c, key)| c.get_into(key, &kl, &mut self.depth));
        if !hit {
            self.renderer.render_depth_into(
                &[RenderObject {
                    mesh,
                    pose: *pose,
                    albedo: 1.0,
                }],
                &kl,
                &mut self.depth,
            );
            if let Some((c, key)) = cached {
                c.put(key, &self.depth);
            }
        }
        let mut v = Verification::default();
        let fw = k.width as usize;
        let tol = p.tol_mm;
        let outline = p.edge_weight > 0.0;
        // The normal term's least cosine (computed once, not per sample).
        let normal_cos = (p.normal_weight > 0.0).then(|| p.normal_deg.to_radians().cos());
        for ly in 0..lh {
            for lx in 0..lw {
                let r = self.depth.data[(ly * lw + lx) as usize];
                let i = (y0 + s * ly) as usize * fw + (x0 + s * lx) as usize;
                let m = depth.data[i];
                let in_mask = mask.is_some_and(|mk| mk.data[i] != 0);
                let mut inlier = false;
                if r > 0.0 {
                    v.rendered += 1;
                    if m > 0.0 {
                        if (r - m).abs() <= tol {
                            v.inliers += 1;
                            inlier = true;
                            if let Some(c) = claims.as_deref_mut() {
                                let (fx, fy) = (x0 + s * lx, y0 + s * ly);
                                c.push(
                                    ((fy - fy % s) as usize * fw + (fx - fx % s) as usize) as u32,
                                );
                            }
                            if let Some(least) = normal_cos {
                                self.count_normal(
                                    depth,
                                    (x0, y0, s, fw),
                                    (lx, ly, lw, lh),
                                    (k.fx as f32, k.fy as f32, m, least),
                                    &mut v,
                                );
                            }
                            if outline {
                                self.count_outline(
                                    depth,
                                    (fg, edges),
                                    (x0, y0, s, fw),
                                    (lx, ly, lw, lh),
                                    m,
                                    &mut v,
                                );
                            }
                        } else if r < m - tol {
                            v.in_front += 1;
                        } else {
                            v.occluded += 1;
                        }
                    }
                }
                if in_mask && m > 0.0 && !inlier {
                    v.unexplained += 1;
                }
            }
        }
        let den = v.inliers + v.in_front + v.unexplained;
        let depth_score = if den == 0 {
            0.0
        } else {
            v.inliers as f32 / den as f32
        };
        let edges = v.edge_supported + v.edge_unsupported;
        let unsupported =
            outline_unsupported(v.edge_supported, v.edge_unsupported, p.outline_prior);
        v.score = depth_score * (1.0 - p.edge_weight.clamp(0.0, 1.0) * unsupported);
        if v.normal_checked > 0 {
            let off = v.normal_off as f32 / v.normal_checked as f32;
            v.score *= 1.0 - p.normal_weight.clamp(0.0, 1.0) * off;
        }
        let supported = if edges == 0 {
            0.0
        } else {
            v.edge_supported as f32 / edges as f32
        };
        let coverage = v.inliers as f32 / v.rendered.max(1) as f32;
        if p.coverage_exp > 0.0 {
            v.score *= coverage.powf(p.coverage_exp);
        }
        let implausible =
            (outline && supported < p.min_outline_support) || coverage < p.min_coverage;
        if implausible {
            v.score *= p.implausible_factor.clamp(0.0, 1.0);
        }
        let unresolved = u64::from(v.rendered) * ((s * s) as u64) < u64::from(p.min_rendered_px);
        if unresolved {
            v.score = 0.0;
        }
        v.plausible = !implausible && !unresolved;
        v
    }

    /// Compares the rendered and the measured normal at the inlier sample `(lx, ly)` of
    /// the window `lw` x `lh` (measured depth `m`; `fx`, `fy` the frame's focal lengths;
    /// `least` the cosine of [`VerifyParams::normal_deg`]) when its four neighbours
    /// [`VerifyParams::normal_baseline`] samples away are inliers too (one surface on both
    /// sides, in the model and in the measurement).
    fn count_normal(
        &self,
        depth: &DepthImage,
        (x0, y0, s, fw): (i32, i32, i32, usize),
        (lx, ly, lw, lh): (i32, i32, i32, i32),
        (fx, fy, m, least): (f32, f32, f32, f32),
        v: &mut Verification,
    ) {
        let b = self.params.normal_baseline.max(1) as i32;
        if lx < b || ly < b || lx + b >= lw || ly + b >= lh {
            return;
        }
        let pair = |x: i32, y: i32| {
            let r = self.depth.data[(y * lw + x) as usize];
            let d = depth.data[(y0 + s * y) as usize * fw + (x0 + s * x) as usize];
            (r > 0.0 && d > 0.0 && (r - d).abs() <= self.params.tol_mm).then_some((r, d))
        };
        let (Some(l), Some(r), Some(u), Some(w)) = (
            pair(lx - b, ly),
            pair(lx + b, ly),
            pair(lx, ly - b),
            pair(lx, ly + b),
        ) else {
            return;
        };
        // Slopes (mm of depth per mm across) over the same frame pixels, at depth `m`.
        let (span_x, span_y) = (2.0 * (b * s) as f32 * m / fx, 2.0 * (b * s) as f32 * m / fy);
        let normal = |dx: f32, dy: f32| glam::Vec3::new(-dx / span_x, -dy / span_y, 1.0);
        let rendered = normal(r.0 - l.0, w.0 - u.0);
        let measured = normal(r.1 - l.1, w.1 - u.1);
        let cos = rendered.dot(measured) / (rendered.length() * measured.length());
        v.normal_checked += 1;
        if cos < least {
            v.normal_off += 1;
        }
    }

    /// Adds the inlier sample `(lx, ly)` (measured depth `m`) of the window `lw` x `lh`
    /// to the outline counts if it lies on the render's silhouette. `frame` is the
    /// window's origin, step and the frame's width.
    fn count_outline(
        &self,
        depth: &DepthImage,
        (fg, edges): (Option<&[u8]>, Option<&[u8]>),
        frame: (i32, i32, i32, usize),
        (lx, ly, lw, lh): (i32, i32, i32, i32),
        m: f32,
        v: &mut Verification,
    ) {
        let (x0, y0, s, fw) = frame;
        let at = |x: i32, y: i32| (y0 + s * y) as usize * fw + (x0 + s * x) as usize;
        let here = at(lx, ly);
        let edge = |i: usize| edges.is_some_and(|e| e[i] != 0 || e[here] != 0);
        let (fx, fy) = (x0 + s * lx, y0 + s * ly);
        // A frame pixel's index, `None` outside the frame.
        let (w, h) = (depth.width as i32, depth.height as i32);
        let index = |x: i32, y: i32| {
            (x >= 0 && y >= 0 && x < w && y < h).then(|| y as usize * fw + x as usize)
        };
        // An outline sample whose neighbour is background ends where the work area does,
        // when it is foreground itself or, with `fg_inward` > 0, the pixel that far
        // inwards is: a thin part's lower rim lies below the foreground's least height,
        // its top face above it.
        let inward = self.params.fg_inward as i32;
        let fg_inside = |dx: i32, dy: i32| {
            fg.is_some_and(|f| {
                f[here] != 0
                    || (inward > 0
                        && index(fx - inward * dx, fy - inward * dy).is_some_and(|i| f[i] != 0))
            })
        };
        let d = |x: i32, y: i32| index(x, y).map_or(0.0, |i| depth.data[i]);
        let (k, tol) = (EDGE_SLOPE_BASE, self.params.edge_slope_tol);
        // An intensity edge is the part's outline only where the measured surfaces on its
        // two sides are parallel (a plate on a table: the same slope, a small step) and
        // the outside one is not nearer; across a crease of a larger surface (the rim of
        // a cylinder's top, a box's edge) the slope changes.
        let parallel = |dx: i32, dy: i32| {
            let (ox, oy) = (fx + s * dx, fy + s * dy);
            // Inside, the slope is taken past the outline's own band (a thin part's side).
            let (a, b) = (
                d(fx - k * dx, fy - k * dy),
                d(fx - 2 * k * dx, fy - 2 * k * dy),
            );
            let (c, e) = (d(ox, oy), d(ox + k * dx, oy + k * dy));
            a > 0.0
                && b > 0.0
                && c > 0.0
                && e > 0.0
                && c >= m - self.params.tol_mm
                && ((a - b) - (e - c)).abs() <= tol * k as f32
        };
        // The measurement ends at frame pixel `i` (outside the sample along `(dx, dy)`):
        // no return, a step away, or the work area's edge.
        let ends = |i: usize, dx: i32, dy: i32| {
            let n = depth.data[i];
            n <= 0.0
                || n > m + self.params.edge_jump_mm
                || (fg_inside(dx, dy) && fg.is_some_and(|f| f[i] == 0))
        };
        // A concave crease at frame pixel (x, y) across the direction (dx, dy).
        let cm = self.params.crease_mm;
        let concave = |x: i32, y: i32, dx: i32, dy: i32| {
            let (z, a, b) = (
                d(x, y),
                d(x - k * dx, y - k * dy),
                d(x + k * dx, y + k * dy),
            );
            z > 0.0 && a > 0.0 && b > 0.0 && z - 0.5 * (a + b) > cm
        };
        let crease = |dx: i32, dy: i32| {
            cm > 0.0 && (0..=s).any(|j| concave(fx + j * dx, fy + j * dy, dx, dy))
        };
        let (mut outside, mut steps) = (0, 0);
        for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
            let (nx, ny) = (lx + dx, ly + dy);
            if nx < 0 || ny < 0 || nx >= lw || ny >= lh {
                continue;
            }
            if self.depth.data[(ny * lw + nx) as usize] > 0.0 {
                continue;
            }
            outside += 1;
            let i = at(nx, ny);
            // Farther out along the same direction (frame pixels, `s` apart).
            let far =
                |j: i32| index(fx + j * s * dx, fy + j * s * dy).is_some_and(|i| ends(i, dx, dy));
            if ends(i, dx, dy)
                || (edge(i) && (tol <= 0.0 || parallel(dx, dy)))
                || (2..=self.params.edge_reach as i32).any(far)
                || (crease(dx, dy) && fg.is_none_or(|f| f[i] != 0))
            {
                steps += 1;
            }
        }
        if outside > 0 {
            if steps > 0 {
                v.edge_supported += 1;
            } else {
                v.edge_unsupported += 1;
            }
        }
    }
}

mod cache;
mod support;
#[cfg(test)]
mod tests;

pub use cache::RenderCache;
pub use support::{behind_background, Support};

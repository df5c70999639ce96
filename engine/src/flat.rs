//! The flat parts' source of the pool: crop-match-pose on the colour frame's closed
//! regions on the table or the tray, for the parts too thin for the depth to see
//! (docs/ppf.md "Session 15").
//!
//! A part is *flat* when its principal thickness ([`PpfModel::extents`]) is below the
//! foreground's least height (`segment.min_height_mm`): lying on its face it never
//! becomes foreground, so neither the depth proposals nor the point pairs can find it.
//! For those parts only, [`Engine::flat_candidates`] proposes the regions that the
//! intensity edges close off ([`dcspose_vision::flat`]), of a flat part's face size at
//! their depth, and gives each the templates' route (crop, extract, search the flat parts'
//! banks, pose, verify, ICP) like a depth proposal. The pose is then laid on the
//! region's measured plane and its outline fitted to the region; a candidate whose fitted
//! outline overlaps its region by less than [`FLAT_MIN_IOU`] is dropped. The joint
//! selection then judges a flat part's outline by the intensity edges as well
//! ([`crate::pool`]): its depth does not step.
//!
//! [`PpfModel::extents`]: dcspose_vision::ppf::PpfModel::extents

use std::time::Instant;

use dcspose_vision::edges::{rgb_edges, EdgeParams};
use dcspose_vision::flat::{region_plane, rest_on_plane, FlatParams, FlatRegion};
use dcspose_vision::geometry::Intrinsics;
use dcspose_vision::image::{BBox, DepthImage, MaskImage, RgbImage};

use crate::detect::{DetectOptions, DetectScratch, DetectTimings};
use crate::estimate::{Engine, EstimateError};

/// A flat region is a proposal when its area lies between this share of the smallest
/// flat part's face (principal width x length)...
pub const FLAT_MIN_SHARE: f64 = 0.2;
/// ...and this share of the largest one's.
pub const FLAT_MAX_SHARE: f64 = 1.2;
/// A flat candidate is kept only when its fitted silhouette overlaps its region by at
/// least this (intersection over union): the region is the sheet's face, so its outline
/// must explain it. The correct sheets of the development set fitted at 0.73-0.80 (the
/// region leaves out the edge band, 1-2 pixels a side).
pub const FLAT_MIN_IOU: f32 = 0.6;
/// The flat regions' intensity edges: the least gradient (grey levels a pixel after the
/// blur) of an edge. Lower than the joint selection's option (`PoolOptions::edges`, 6): a
/// sheet's outline is often faint (a shade near the table's, a dark scene), and a region
/// must close all round. On the development set 741: 6 found 4 of 10 sheets, 4 found 5, 3
/// found 6, with no other candidate and no stranger more.
pub const FLAT_EDGE_GRADIENT: f32 = 3.0;
/// The joint selection's parallel-surface rule for a flat part lying on the background
/// (`VerifyParams::edge_slope_tol`; 0: any intensity edge supports its outline). The
/// rule keeps the creases of parts the depth sees from supporting an outline; under a
/// flat part there are none, and the sensor's depth steps (1-2 mm at 0.7 m) broke it on
/// the true outline of a sheet in half the samples.
pub const FLAT_EDGE_SLOPE_TOL: f32 = 0.0;

impl Engine {
    /// Whether part `id` is flat under `opts` (thinner than the foreground's least
    /// height; a part without a point-pair model is not).
    pub fn is_flat(&self, id: u32, opts: &DetectOptions) -> bool {
        let min_height = f64::from(opts.proposals.segment.min_height_mm);
        self.ppf_model(id)
            .is_some_and(|m| m.extents()[0] < min_height)
    }

    /// The candidates of the flat parts `flat` in the flat regions of the frame (`fg`: the
    /// work area's foreground, non-zero = set; `rgb` of the depth's size, as the caller
    /// checks; the edge map is left in the scratch's `edges` for the joint selection).
    /// Appends to `sc.found`.
    #[expect(
        clippy::too_many_arguments,
        reason = "one frame's inputs and the shared scratch"
    )]
    pub(crate) fn flat_candidates(
        &mut self,
        sc: &mut DetectScratch,
        rgb: &RgbImage,
        depth: &DepthImage,
        k: &Intrinsics,
        fg: &[u8],
        roi: Option<BBox>,
        flat: &[u32],
        mask: &mut MaskImage,
        opts: &DetectOptions,
        tm: &mut DetectTimings,
    ) -> Result<(), EstimateError> {
        let (w, h) = (depth.width, depth.height);
        let t0 = Instant::now();
        let faces: Vec<f64> = flat
            .iter()
            .filter_map(|&id| self.ppf_model(id).map(|m| m.extents()[1] * m.extents()[2]))
            .collect();
        let params = FlatParams {
            min_area_mm2: FLAT_MIN_SHARE * faces.iter().copied().fold(f64::INFINITY, f64::min),
            max_area_mm2: FLAT_MAX_SHARE * faces.iter().copied().fold(0.0, f64::max),
            ..FlatParams::default()
        };
        let edges = sc.edges.get_or_insert_with(|| MaskImage::new(w, h));
        let edge_params = EdgeParams {
            min_gradient: FLAT_EDGE_GRADIENT,
            ..opts.pool.edges
        };
        rgb_edges(rgb, &edge_params, edges, &mut sc.edge_scratch);
        let regions: Vec<FlatRegion> = sc.flat.propose(edges, fg, depth, k, roi, &params).to_vec();
        tm.propose += t0.elapsed();
        if regions.is_empty() {
            return Ok(());
        }
        let eo = &opts.estimate;
        sc.rgb_in.clear();
        sc.depth_in.clear();
        sc.measured.clear();
        for r in &regions {
            sc.flat.mask_into(r, mask);
            tm.preprocess += self.prepare_crop(rgb, depth, r.bbox, Some(mask), eo.variant)?;
            let (ri, di) = self.crop_inputs();
            sc.rgb_in.extend_from_slice(ri);
            sc.depth_in.extend_from_slice(di);
            let t0 = Instant::now();
            sc.measured.push(self.masked_median_depth(eo.min_depth_px));
            tm.pose += t0.elapsed();
        }
        tm.extract += self.extract_queries(
            regions.len(),
            &sc.rgb_in,
            &sc.depth_in,
            &mut sc.features,
            &mut sc.queries,
        )?;
        sc.flat_tops.resize_with(flat.len(), Vec::new);
        for (&id, tops) in flat.iter().zip(sc.flat_tops.iter_mut()) {
            let t0 = Instant::now();
            self.search_part_many(id, &sc.queries, eo, opts.top_k.clamp(1, 64), tops)?;
            tm.matching += t0.elapsed();
        }
        let v = crate::detect::verifiers(&mut sc.verifiers, opts.verify);
        for (i, r) in regions.iter().enumerate() {
            sc.flat.mask_into(r, mask);
            let tops = flat.iter().zip(&sc.flat_tops).map(|(&id, t)| (id, &t[i]));
            let found = self.hypothesise(
                v,
                &mut sc.hypotheses,
                depth,
                k,
                tops,
                sc.measured[i],
                r.bbox,
                mask,
                opts,
                tm,
            )?;
            let Some(mut inst) = found else { continue };
            // The template's in-plane turn is as coarse as the bank's: fit the outline.
            if let (Some(mesh), Some(model)) = (self.mesh(inst.obj_id), self.ppf_model(inst.obj_id))
            {
                let (axis, mean) = (model.thin_axis(), model.centre());
                // A sheet rests on the region's plane: its tilt and height from the
                // measured table, not from the template's nearest viewpoint.
                let start = match region_plane(mask, &r.bbox, depth, k) {
                    Some(plane) => {
                        rest_on_plane(&inst.pose, axis, mean, 0.5 * model.extents()[0], plane)
                    }
                    None => inst.pose,
                };
                let (pose, iou) = sc.fit.align(
                    mesh,
                    &start,
                    start.r * axis,
                    start.transform(mean),
                    mask,
                    &r.bbox,
                    k,
                );
                if iou < FLAT_MIN_IOU {
                    // The part's outline does not explain the region (a patch of
                    // another shape, a strip of table between edges).
                    continue;
                }
                if pose != inst.pose {
                    let t0 = Instant::now();
                    let ver = &mut v[0];
                    ver.params = opts.verify;
                    inst.verification = ver.verify(mesh, &pose, depth, k, &r.bbox, Some(mask));
                    inst.score = inst.verification.score;
                    inst.pose = pose;
                    tm.verify += t0.elapsed();
                }
            }
            inst.flat = true;
            if inst.score >= opts.min_score {
                sc.found.push(inst);
            }
        }
        Ok(())
    }
}

//! Mask-packed template features: each template's features with only the runs of cells
//! that its mask covers, so that exact search reads the bytes that can add to a score and
//! skips the zeros outside the mask (docs/engine.md, "Matching").
//!
//! A template's *spans* are the runs of consecutive mask cells (in cell order, so a run may
//! wrap from one grid row to the next), widened to whole blocks of [`ALIGN_BYTES`] bytes
//! (4 cells of 16 channels) and merged where they meet, so that every dot product runs in
//! full SIMD blocks. The widening adds only cells outside the mask, whose features are zero
//! by the [`TemplateSet`] contract: a packed score is the dense score exactly (the same
//! integer sums). [`PackedFeatures::from_set`] checks that contract while it packs and
//! names the first template and cell that break it.

use super::{MatchError, TemplateSet};

/// Spans are widened to multiples of this many bytes (one AVX-512 register).
pub const ALIGN_BYTES: usize = 64;

/// One run of cells: `start` (first cell) and `len` (cells).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Span {
    /// First cell of the run.
    pub start: u16,
    /// Number of cells.
    pub len: u16,
}

/// The packed features of a whole template set (owned; built once when a bank is opened).
#[derive(Debug, Clone, Default)]
pub struct PackedFeatures {
    spans: Vec<Span>,
    /// `span_index[t]..span_index[t + 1]`: template `t`'s spans.
    span_index: Vec<u32>,
    features: Vec<i8>,
    /// `feature_index[t]`: where template `t`'s packed features start.
    feature_index: Vec<usize>,
    cells: usize,
    channels: usize,
}

/// Why a template set cannot be packed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PackError {
    /// A cell outside the template's mask holds a non-zero feature (the set breaks the
    /// zero-outside-mask contract: the bank was not written by the bank builder, or is
    /// damaged).
    #[error("template {template}: cell {cell} lies outside the mask but holds a non-zero feature")]
    OutsideMask {
        /// The template.
        template: usize,
        /// The first offending cell.
        cell: usize,
    },
    /// The grid has more cells than a span can address.
    #[error("{0} cells per template; packing supports at most 65,535")]
    TooManyCells(usize),
    /// The set has no dense features to pack (it is packed already).
    #[error("the template set holds no dense features to pack")]
    NoDense,
}

impl PackedFeatures {
    /// Packs every template of `set`, checking that the cells outside each mask are zero.
    pub fn from_set(set: &TemplateSet<'_>) -> Result<Self, PackError> {
        let (cells, ch) = (set.cells(), set.channels());
        if cells > u16::MAX as usize {
            return Err(PackError::TooManyCells(cells));
        }
        if !set.is_empty() && set.features(0).is_empty() {
            return Err(PackError::NoDense);
        }
        // Cells per aligned block: 4 for 16 channels; 1 when channels do not divide it.
        let align = if ALIGN_BYTES.is_multiple_of(ch) {
            (ALIGN_BYTES / ch).max(1)
        } else {
            1
        };
        let mut out = PackedFeatures {
            cells,
            channels: ch,
            span_index: Vec::with_capacity(set.len() + 1),
            feature_index: Vec::with_capacity(set.len() + 1),
            ..Self::default()
        };
        out.span_index.push(0);
        out.feature_index.push(0);
        let mut covered = vec![false; cells];
        for t in 0..set.len() {
            let mask = set.mask(t);
            let dense = set.features(t);
            covered.fill(false);
            let mut c = 0;
            while c < cells {
                if !bit(mask, c) {
                    c += 1;
                    continue;
                }
                let mut end = c;
                while end < cells && bit(mask, end) {
                    end += 1;
                }
                let start = c / align * align;
                let stop = end.div_ceil(align).saturating_mul(align).min(cells);
                let first = out.span_index[t] as usize;
                match out.spans[first..].last_mut() {
                    Some(last) if last.start as usize + last.len as usize >= start => {
                        last.len = (stop - last.start as usize) as u16;
                    }
                    _ => out.spans.push(Span {
                        start: start as u16,
                        len: (stop - start) as u16,
                    }),
                }
                covered[start..stop].fill(true);
                c = end;
            }
            if let Some(cell) = (0..cells)
                .find(|&c| !covered[c] && dense[c * ch..(c + 1) * ch].iter().any(|&v| v != 0))
            {
                return Err(PackError::OutsideMask { template: t, cell });
            }
            for s in &out.spans[out.span_index[t] as usize..] {
                let (a, b) = (
                    s.start as usize * ch,
                    (s.start as usize + s.len as usize) * ch,
                );
                out.features.extend_from_slice(&dense[a..b]);
            }
            out.span_index.push(out.spans.len() as u32);
            out.feature_index.push(out.features.len());
        }
        out.features.shrink_to_fit();
        out.spans.shrink_to_fit();
        Ok(out)
    }

    /// Number of templates.
    pub fn len(&self) -> usize {
        self.span_index.len().saturating_sub(1)
    }

    /// True when no template is packed.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Bytes of packed features (against `len() * cells * channels` dense).
    pub fn feature_bytes(&self) -> usize {
        self.features.len()
    }

    /// Template `t`'s spans and packed features (`sum of span lengths * channels` values).
    pub fn template(&self, t: usize) -> (&[Span], &[i8]) {
        let spans = &self.spans[self.span_index[t] as usize..self.span_index[t + 1] as usize];
        let feats = &self.features[self.feature_index[t]..self.feature_index[t + 1]];
        (spans, feats)
    }

    /// Checks that this packing belongs to a set of `count` templates of `cells` x
    /// `channels`.
    pub(super) fn check(
        &self,
        count: usize,
        cells: usize,
        channels: usize,
    ) -> Result<(), MatchError> {
        if self.len() != count || self.cells != cells || self.channels != channels {
            return Err(MatchError::Dims(format!(
                "packed features of {} templates of {}x{} for a set of {count} of {cells}x{channels}",
                self.len(),
                self.cells,
                self.channels
            )));
        }
        Ok(())
    }
}

/// Bit `c` of a template's mask words.
#[inline]
fn bit(mask: &[u64], c: usize) -> bool {
    mask[c / 64] >> (c % 64) & 1 == 1
}

#[cfg(test)]
mod tests {
    use super::super::{match_all, match_subset, quantize_cells, score_template, MatchParams};
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const CELLS: usize = 784;
    const CH: usize = 16;

    /// A bank of `n` random templates whose masks are unions of random discs (ragged,
    /// several runs per row, some touching the grid's edges), plus an empty and a full mask.
    fn bank(n: usize, seed: u64) -> (Vec<i8>, Vec<u64>, Vec<u32>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let w = super::super::mask_words(CELLS);
        let (mut feats, mut masks, mut areas) = (vec![0i8; n * CELLS * CH], Vec::new(), Vec::new());
        for t in 0..n {
            let mut m = vec![0u64; w];
            let discs = match t {
                0 => 0,
                1 => 99,
                _ => rng.random_range(1..4),
            };
            for _ in 0..discs.min(3) {
                let (cx, cy) = (
                    rng.random_range(-2.0f32..30.0),
                    rng.random_range(-2.0f32..30.0),
                );
                let r = rng.random_range(2.0f32..12.0);
                for c in 0..CELLS {
                    let (x, y) = ((c % 28) as f32, (c / 28) as f32);
                    if (x - cx).powi(2) + (y - cy).powi(2) <= r * r {
                        m[c / 64] |= 1 << (c % 64);
                    }
                }
            }
            if discs == 99 {
                m.iter_mut().for_each(|v| *v = u64::MAX);
                m[w - 1] = (1u64 << (CELLS % 64)) - 1;
            }
            let f: Vec<f32> = (0..CELLS * CH)
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect();
            let dst = &mut feats[t * CELLS * CH..(t + 1) * CELLS * CH];
            areas.push(quantize_cells(&f, Some(&m), CELLS, CH, dst).unwrap());
            masks.extend_from_slice(&m);
        }
        (feats, masks, areas)
    }

    #[test]
    fn packed_scores_equal_dense_scores_exactly() {
        let (feats, masks, areas) = bank(60, 7);
        let dense = TemplateSet::new(&feats, &masks, &areas, CELLS, CH).unwrap();
        let packed = PackedFeatures::from_set(&dense).unwrap();
        assert!(
            packed.feature_bytes() < feats.len(),
            "packing saved nothing"
        );
        let set = dense.with_packed(&packed).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let q: Vec<i8> = (0..CELLS * CH).map(|_| rng.random()).collect();
        for th in [None, Some(0.2), Some(-0.1)] {
            let params = MatchParams {
                occlusion_threshold: th,
            };
            for t in 0..dense.len() {
                let (a, b) = (
                    score_template(&q, &dense, t, &params),
                    score_template(&q, &set, t, &params),
                );
                assert_eq!(
                    a.to_bits(),
                    b.to_bits(),
                    "template {t}, threshold {th:?}: {a} vs {b}"
                );
            }
            let (a, b) = (
                match_all(&q, &dense, &params, 10).unwrap(),
                match_all(&q, &set, &params, 10).unwrap(),
            );
            assert_eq!(a.as_slice(), b.as_slice());
            let cand: Vec<u32> = (0..60).step_by(3).collect();
            let (a, b) = (
                match_subset(&q, &dense, &cand, &params, 5).unwrap(),
                match_subset(&q, &set, &cand, &params, 5).unwrap(),
            );
            assert_eq!(a.as_slice(), b.as_slice());
        }
    }

    #[test]
    fn spans_are_aligned_merged_and_cover_the_mask() {
        let (feats, masks, areas) = bank(40, 9);
        let dense = TemplateSet::new(&feats, &masks, &areas, CELLS, CH).unwrap();
        let packed = PackedFeatures::from_set(&dense).unwrap();
        assert_eq!(packed.len(), 40);
        assert_eq!(packed.template(0).0, &[], "an empty mask has no span");
        assert_eq!(
            packed.template(1).0,
            &[Span {
                start: 0,
                len: CELLS as u16
            }]
        );
        for t in 0..40 {
            let (spans, f) = packed.template(t);
            let mut prev_end = None;
            let mut total = 0;
            for s in spans {
                assert_eq!(s.start % 4, 0, "template {t}: span {s:?} not aligned");
                assert!(
                    s.len % 4 == 0 || s.start as usize + s.len as usize == CELLS,
                    "{s:?}"
                );
                if let Some(e) = prev_end {
                    assert!(
                        s.start as usize > e,
                        "template {t}: spans {spans:?} overlap or touch"
                    );
                }
                prev_end = Some(s.start as usize + s.len as usize);
                total += s.len as usize;
            }
            assert_eq!(f.len(), total * CH);
            for c in 0..CELLS {
                if dense.mask(t)[c / 64] >> (c % 64) & 1 == 1 {
                    assert!(
                        spans
                            .iter()
                            .any(|s| (s.start as usize..(s.start + s.len) as usize).contains(&c)),
                        "template {t}: mask cell {c} not in a span"
                    );
                }
            }
        }
    }

    #[test]
    fn a_feature_outside_the_mask_is_refused_by_template_and_cell() {
        let (mut feats, masks, areas) = bank(5, 10);
        let dense = TemplateSet::new(&feats, &masks, &areas, CELLS, CH).unwrap();
        // The first cell of template 3 that no span covers.
        let packed = PackedFeatures::from_set(&dense).unwrap();
        let (spans, _) = packed.template(3);
        let cell = (0..CELLS)
            .find(|&c| {
                !spans
                    .iter()
                    .any(|s| (s.start as usize..(s.start + s.len) as usize).contains(&c))
            })
            .unwrap();
        feats[(3 * CELLS + cell) * CH + 5] = 1;
        let dense = TemplateSet::new(&feats, &masks, &areas, CELLS, CH).unwrap();
        let err = PackedFeatures::from_set(&dense).unwrap_err();
        assert_eq!(err, PackError::OutsideMask { template: 3, cell });
        assert!(
            err.to_string()
                .contains(&format!("template 3: cell {cell}")),
            "{err}"
        );
    }

    #[test]
    fn a_packed_only_set_scores_and_rebuilds_the_dense_maps() {
        let (feats, masks, areas) = bank(30, 12);
        let dense = TemplateSet::new(&feats, &masks, &areas, CELLS, CH).unwrap();
        let packed = PackedFeatures::from_set(&dense).unwrap();
        let only = TemplateSet::from_packed(&packed, &masks, &areas, CELLS, CH).unwrap();
        assert!(only.features(3).is_empty());
        let mut out = vec![1i8; CELLS * CH];
        for t in 0..30 {
            only.dense_features_into(t, &mut out).unwrap();
            assert_eq!(out, dense.features(t), "template {t}");
        }
        let q: Vec<i8> = (0..CELLS * CH).map(|i| (i % 251) as i8).collect();
        let p = MatchParams::default();
        assert_eq!(
            match_all(&q, &dense, &p, 8).unwrap().as_slice(),
            match_all(&q, &only, &p, 8).unwrap().as_slice()
        );
        assert_eq!(
            PackedFeatures::from_set(&only).unwrap_err(),
            PackError::NoDense
        );
    }

    #[test]
    fn a_packing_of_another_set_is_refused() {
        let (feats, masks, areas) = bank(5, 11);
        let set = TemplateSet::new(&feats, &masks, &areas, CELLS, CH).unwrap();
        let packed = PackedFeatures::from_set(&set).unwrap();
        let fewer = TemplateSet::new(
            &feats[..4 * CELLS * CH],
            &masks[..4 * 13],
            &areas[..4],
            CELLS,
            CH,
        )
        .unwrap();
        assert!(matches!(
            fewer.with_packed(&packed),
            Err(MatchError::Dims(_))
        ));
    }
}

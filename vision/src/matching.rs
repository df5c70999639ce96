//! Template matching: masked local cosine similarity between a query feature map and a
//! bank of template feature maps, exact over all templates or over a candidate subset.
//!
//! Features are 28x28 grids of 16-channel vectors (in general `cells` x `channels`),
//! stored as INT8: each cell's vector is normalised to unit length and multiplied by
//! [`FEATURE_SCALE`] (127), so the cosine of two cells is their integer dot product divided
//! by 127^2 (up to quantisation error, about 1e-2 at worst per cell). Layout: template-major,
//! cell-major, channels contiguous (`features[(t * cells + c) * channels + k]`).
//!
//! **Contract of a [`TemplateSet`]:** cells outside a template's mask hold zero vectors
//! (the bank builder guarantees it by quantising with the mask, see [`quantize_cells`]), and
//! `areas[t]` is the number of mask cells. The similarity (DESIGN.md section 3) is then
//! `sum over mask cells of cos(q_c, t_c) / area`, which for the plain variant is one long
//! integer dot product per template. With the occlusion-aware variant
//! ([`MatchParams::occlusion_threshold`], 0.2 in the predecessor) a cell whose cosine is
//! `<= threshold` adds 0; cells outside the mask add 0 in both variants.
//!
//! Scoring a template allocates nothing; [`match_all`] and [`match_subset`] split the work
//! over rayon's current pool (install a pool to pick the thread count) in chunks of
//! [`CHUNK`] templates, each keeping a fixed-capacity [`TopK`] on the stack. The inner loops
//! are plain `i8 -> i32` multiply-adds that the compiler vectorises (SSE2 `pmaddwd` on any
//! x86-64; AVX2/AVX-512 when built with `-C target-cpu=native`); no intrinsics, no unsafe.

use rayon::prelude::*;

/// Scale of the INT8 unit vectors: a unit vector's components times 127, rounded.
pub const FEATURE_SCALE: f32 = 127.0;

/// Largest `k` a [`TopK`] holds.
pub const MAX_TOP_K: usize = 64;

/// Templates per rayon work item.
pub const CHUNK: usize = 128;

/// Errors of building a [`TemplateSet`] or a query.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MatchError {
    /// A slice has the wrong length for the stated dimensions.
    #[error("{what}: expected {expected} elements, got {got}")]
    Length {
        /// Which slice.
        what: &'static str,
        /// Expected number of elements.
        expected: usize,
        /// Actual number of elements.
        got: usize,
    },
    /// A dimension is zero.
    #[error("invalid dimensions: {0}")]
    Dims(String),
    /// `k` is 0 or above [`MAX_TOP_K`].
    #[error("top-k of {0} requested; 1..={MAX_TOP_K} supported")]
    BadK(usize),
    /// A candidate template index is out of range.
    #[error("candidate template {index} out of range (bank has {count} templates)")]
    Candidate {
        /// The bad index.
        index: u32,
        /// Number of templates.
        count: usize,
    },
}

/// Number of `u64` words holding one template's bit-packed mask of `cells` bits.
pub fn mask_words(cells: usize) -> usize {
    cells.div_ceil(64)
}

/// A borrowed view of a template bank's matching data (for example slices of a memory
/// mapped bank file). See the module docs for the layout and the zero-outside-mask contract.
#[derive(Debug, Clone, Copy)]
pub struct TemplateSet<'a> {
    features: &'a [i8],
    masks: &'a [u64],
    areas: &'a [u32],
    cells: usize,
    channels: usize,
    count: usize,
}

impl<'a> TemplateSet<'a> {
    /// Wraps the slices, checking their lengths against `count` templates of `cells` cells x
    /// `channels` channels. `masks` holds [`mask_words`]`(cells)` words per template (bit `c`
    /// of the template's words: bit `c % 64` of word `c / 64`); `areas[t]` is its popcount.
    pub fn new(
        features: &'a [i8],
        masks: &'a [u64],
        areas: &'a [u32],
        cells: usize,
        channels: usize,
    ) -> Result<Self, MatchError> {
        if cells == 0 || channels == 0 {
            return Err(MatchError::Dims(format!(
                "cells {cells}, channels {channels}"
            )));
        }
        let count = areas.len();
        let check = |what, expected: usize, got: usize| {
            if expected == got {
                Ok(())
            } else {
                Err(MatchError::Length {
                    what,
                    expected,
                    got,
                })
            }
        };
        check("features", count * cells * channels, features.len())?;
        check("masks", count * mask_words(cells), masks.len())?;
        Ok(Self {
            features,
            masks,
            areas,
            cells,
            channels,
            count,
        })
    }

    /// Number of templates.
    pub fn len(&self) -> usize {
        self.count
    }

    /// True when the set holds no template.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Cells per feature map (28 x 28 = 784).
    pub fn cells(&self) -> usize {
        self.cells
    }

    /// Channels per cell (16).
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Template `t`'s features (`cells * channels` values).
    pub fn features(&self, t: usize) -> &'a [i8] {
        let n = self.cells * self.channels;
        &self.features[t * n..(t + 1) * n]
    }

    /// Template `t`'s bit-packed mask.
    pub fn mask(&self, t: usize) -> &'a [u64] {
        let n = mask_words(self.cells);
        &self.masks[t * n..(t + 1) * n]
    }

    /// Template `t`'s mask area in cells.
    pub fn area(&self, t: usize) -> u32 {
        self.areas[t]
    }
}

/// Options of the similarity.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MatchParams {
    /// Occlusion-aware variant: cells with cosine `<=` this add 0 (the predecessor uses
    /// 0.2 at test time). `None`: plain masked mean of the cosines.
    pub occlusion_threshold: Option<f32>,
}

/// One scored template.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// Template index in the bank.
    pub template: u32,
    /// Similarity: mean cosine over the template's mask cells (in [-1, 1]).
    pub score: f32,
}

/// A fixed-capacity top-k, best first (ties: lower template index first). No heap.
#[derive(Debug, Clone, Copy)]
pub struct TopK {
    items: [Match; MAX_TOP_K],
    len: usize,
    k: usize,
}

impl TopK {
    /// An empty top-k keeping the best `k` (1..=[`MAX_TOP_K`]).
    pub fn new(k: usize) -> Result<Self, MatchError> {
        if k == 0 || k > MAX_TOP_K {
            return Err(MatchError::BadK(k));
        }
        Ok(Self {
            items: [Match {
                template: 0,
                score: f32::NEG_INFINITY,
            }; MAX_TOP_K],
            len: 0,
            k,
        })
    }

    fn better(a: &Match, b: &Match) -> bool {
        a.score > b.score || (a.score == b.score && a.template < b.template)
    }

    /// Offers one candidate; kept if it ranks among the best `k` so far.
    pub fn push(&mut self, m: Match) {
        if self.len == self.k && !Self::better(&m, &self.items[self.len - 1]) {
            return;
        }
        let mut i = if self.len < self.k {
            self.len += 1;
            self.len - 1
        } else {
            self.k - 1
        };
        while i > 0 && Self::better(&m, &self.items[i - 1]) {
            self.items[i] = self.items[i - 1];
            i -= 1;
        }
        self.items[i] = m;
    }

    /// Merges another top-k into this one.
    pub fn merge(mut self, other: &TopK) -> TopK {
        for m in other.as_slice() {
            self.push(*m);
        }
        self
    }

    /// The kept matches, best first.
    pub fn as_slice(&self) -> &[Match] {
        &self.items[..self.len]
    }

    /// The best match, if any.
    pub fn best(&self) -> Option<Match> {
        self.as_slice().first().copied()
    }
}

/// Quantises a float feature map (`cells * channels`, cell-major, channels contiguous) into
/// INT8 unit vectors x [`FEATURE_SCALE`], writing zeros for cells outside `mask` (when
/// given) and for zero vectors. Returns the number of cells inside the mask (all cells when
/// `mask` is `None`). Note: the extractor's output is channel-major ([16, 28, 28]); see
/// [`channel_major_to_cell_major`].
pub fn quantize_cells(
    features: &[f32],
    mask: Option<&[u64]>,
    cells: usize,
    channels: usize,
    out: &mut [i8],
) -> Result<u32, MatchError> {
    if features.len() != cells * channels {
        return Err(MatchError::Length {
            what: "features",
            expected: cells * channels,
            got: features.len(),
        });
    }
    if out.len() != cells * channels {
        return Err(MatchError::Length {
            what: "out",
            expected: cells * channels,
            got: out.len(),
        });
    }
    if let Some(m) = mask {
        if m.len() != mask_words(cells) {
            return Err(MatchError::Length {
                what: "mask",
                expected: mask_words(cells),
                got: m.len(),
            });
        }
    }
    let mut area = 0u32;
    for c in 0..cells {
        let src = &features[c * channels..(c + 1) * channels];
        let dst = &mut out[c * channels..(c + 1) * channels];
        let inside = mask.is_none_or(|m| m[c / 64] >> (c % 64) & 1 == 1);
        area += inside as u32;
        let norm = src.iter().map(|v| v * v).sum::<f32>().sqrt();
        if !inside || norm <= f32::MIN_POSITIVE || !norm.is_finite() {
            dst.fill(0);
            continue;
        }
        let s = FEATURE_SCALE / norm;
        for (d, v) in dst.iter_mut().zip(src) {
            *d = (v * s).round().clamp(-127.0, 127.0) as i8;
        }
    }
    Ok(area)
}

/// Reorders a channel-major map (`[channels][cells]`, the ONNX `[16, 28, 28]` output of
/// one image) into the cell-major order the matcher uses (`[cells][channels]`).
pub fn channel_major_to_cell_major(src: &[f32], cells: usize, channels: usize, dst: &mut [f32]) {
    for k in 0..channels {
        for c in 0..cells {
            dst[c * channels + k] = src[k * cells + c];
        }
    }
}

/// Plain dot product of two INT8 slices (i32 accumulate; auto-vectorised).
#[inline]
fn dot_i8(a: &[i8], b: &[i8]) -> i32 {
    // Process in blocks of 64 with i32 lanes; the compiler turns this into widening
    // multiply-adds. Overflow: |a_i b_i| <= 16129, so an i32 accumulator holds > 133k terms.
    let mut acc = 0i32;
    let mut ca = a.chunks_exact(64);
    let mut cb = b.chunks_exact(64);
    for (x, y) in (&mut ca).zip(&mut cb) {
        let mut s = 0i32;
        for i in 0..64 {
            s += x[i] as i16 as i32 * y[i] as i16 as i32;
        }
        acc += s;
    }
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        acc += *x as i32 * *y as i32;
    }
    acc
}

/// Integer threshold: cell dot `d` counts when `d > floor(threshold * 127^2)`, which equals
/// `d / 127^2 > threshold` for integer `d`.
fn int_threshold(t: f32) -> i32 {
    (t * FEATURE_SCALE * FEATURE_SCALE).floor() as i32
}

/// Similarity of `query` (quantised like the templates, `cells * channels` values) with
/// template `t` of `set`. Allocates nothing. A template with empty mask scores 0.
pub fn score_template(query: &[i8], set: &TemplateSet<'_>, t: usize, params: &MatchParams) -> f32 {
    let tf = set.features(t);
    let area = set.area(t);
    if area == 0 {
        return 0.0;
    }
    let sum = match params.occlusion_threshold {
        None => dot_i8(query, tf) as i64,
        Some(th) => {
            let th = int_threshold(th);
            let ch = set.channels();
            let mut sum = 0i64;
            for (q, f) in query.chunks_exact(ch).zip(tf.chunks_exact(ch)) {
                let d = dot_i8(q, f);
                if d > th {
                    sum += d as i64;
                }
            }
            sum
        }
    };
    sum as f32 / (FEATURE_SCALE * FEATURE_SCALE * area as f32)
}

fn check_query(query: &[i8], set: &TemplateSet<'_>) -> Result<(), MatchError> {
    let n = set.cells() * set.channels();
    if query.len() != n {
        return Err(MatchError::Length {
            what: "query",
            expected: n,
            got: query.len(),
        });
    }
    Ok(())
}

/// Exact search: scores every template of `set` and returns the best `k`, using rayon's
/// current pool.
pub fn match_all(
    query: &[i8],
    set: &TemplateSet<'_>,
    params: &MatchParams,
    k: usize,
) -> Result<TopK, MatchError> {
    check_query(query, set)?;
    let empty = TopK::new(k)?;
    let n = set.len();
    let chunks = n.div_ceil(CHUNK);
    Ok((0..chunks)
        .into_par_iter()
        .fold(
            || empty,
            |mut top, c| {
                for t in c * CHUNK..((c + 1) * CHUNK).min(n) {
                    top.push(Match {
                        template: t as u32,
                        score: score_template(query, set, t, params),
                    });
                }
                top
            },
        )
        .reduce(|| empty, |a, b| a.merge(&b)))
}

/// Searches only the `candidates` (template indices, e.g. the templates of the coarse
/// viewpoints, or the children of the best coarse matches) and returns the best `k`.
pub fn match_subset(
    query: &[i8],
    set: &TemplateSet<'_>,
    candidates: &[u32],
    params: &MatchParams,
    k: usize,
) -> Result<TopK, MatchError> {
    check_query(query, set)?;
    let empty = TopK::new(k)?;
    if let Some(&bad) = candidates.iter().find(|&&c| c as usize >= set.len()) {
        return Err(MatchError::Candidate {
            index: bad,
            count: set.len(),
        });
    }
    Ok(candidates
        .par_chunks(CHUNK)
        .fold(
            || empty,
            |mut top, chunk| {
                for &t in chunk {
                    top.push(Match {
                        template: t,
                        score: score_template(query, set, t as usize, params),
                    });
                }
                top
            },
        )
        .reduce(|| empty, |a, b| a.merge(&b)))
}

/// Coarse-to-fine search: scores `coarse` candidates, keeps the best `k_coarse`, asks
/// `children` to append the fine candidates of each kept coarse template to `scratch`
/// (cleared first; reserve it once at start-up so nothing allocates per query), and
/// returns the best `k` over the coarse winners and their children.
#[expect(
    clippy::too_many_arguments,
    reason = "a flat call mirroring match_subset"
)]
pub fn match_coarse_to_fine<F>(
    query: &[i8],
    set: &TemplateSet<'_>,
    coarse: &[u32],
    k_coarse: usize,
    mut children: F,
    scratch: &mut Vec<u32>,
    params: &MatchParams,
    k: usize,
) -> Result<TopK, MatchError>
where
    F: FnMut(u32, &mut Vec<u32>),
{
    let top = match_subset(query, set, coarse, params, k_coarse)?;
    scratch.clear();
    for m in top.as_slice() {
        scratch.push(m.template);
        children(m.template, scratch);
    }
    scratch.sort_unstable();
    scratch.dedup();
    match_subset(query, set, scratch, params, k)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const CELLS: usize = 784;
    const CH: usize = 16;
    const W: usize = 13; // mask words for 784 cells

    /// A random float feature map and a random blob-like mask.
    fn random_map(rng: &mut ChaCha8Rng) -> Vec<f32> {
        (0..CELLS * CH)
            .map(|_| rng.random_range(-1.0f32..1.0))
            .collect()
    }

    fn disc_mask(cx: f32, cy: f32, r: f32) -> Vec<u64> {
        let mut m = vec![0u64; W];
        for c in 0..CELLS {
            let (x, y) = ((c % 28) as f32, (c / 28) as f32);
            if (x - cx).powi(2) + (y - cy).powi(2) <= r * r {
                m[c / 64] |= 1 << (c % 64);
            }
        }
        m
    }

    struct Bank {
        feats: Vec<i8>,
        masks: Vec<u64>,
        areas: Vec<u32>,
        floats: Vec<Vec<f32>>,
    }

    fn random_bank(n: usize, seed: u64) -> Bank {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut b = Bank {
            feats: vec![0; n * CELLS * CH],
            masks: Vec::new(),
            areas: Vec::new(),
            floats: Vec::new(),
        };
        for t in 0..n {
            let f = random_map(&mut rng);
            let m = disc_mask(
                rng.random_range(8.0..20.0),
                rng.random_range(8.0..20.0),
                rng.random_range(4.0..10.0),
            );
            let dst = &mut b.feats[t * CELLS * CH..(t + 1) * CELLS * CH];
            let area = quantize_cells(&f, Some(&m), CELLS, CH, dst).unwrap();
            b.masks.extend_from_slice(&m);
            b.areas.push(area);
            b.floats.push(f);
        }
        b
    }

    fn in_mask(m: &[u64], c: usize) -> bool {
        m[c / 64] >> (c % 64) & 1 == 1
    }

    /// Straightforward f32 reference: per-cell cosine over the mask cells / area.
    fn reference(q: &[f32], t: &[f32], m: &[u64], threshold: Option<f32>) -> f32 {
        let (mut sum, mut area) = (0.0f64, 0usize);
        for c in 0..CELLS {
            if !in_mask(m, c) {
                continue;
            }
            area += 1;
            let (a, b) = (&q[c * CH..(c + 1) * CH], &t[c * CH..(c + 1) * CH]);
            let dot: f32 = a.iter().zip(b).map(|(x, y)| x * y).sum();
            let na = a.iter().map(|x| x * x).sum::<f32>().sqrt();
            let nb = b.iter().map(|x| x * x).sum::<f32>().sqrt();
            let cos = dot / (na * nb);
            if threshold.is_none_or(|th| cos > th) {
                sum += cos as f64;
            }
        }
        (sum / area as f64) as f32
    }

    fn quant(f: &[f32]) -> Vec<i8> {
        let mut q = vec![0i8; CELLS * CH];
        quantize_cells(f, None, CELLS, CH, &mut q).unwrap();
        q
    }

    #[test]
    fn quantised_cosine_matches_f32_reference() {
        let bank = random_bank(20, 1);
        let set = TemplateSet::new(&bank.feats, &bank.masks, &bank.areas, CELLS, CH).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for trial in 0..5 {
            // A query correlated with template `trial`, plus noise, so scores span a range.
            let qf: Vec<f32> = bank.floats[trial]
                .iter()
                .map(|v| v + rng.random_range(-0.8f32..0.8))
                .collect();
            let q = quant(&qf);
            for t in 0..set.len() {
                for th in [None, Some(0.2)] {
                    let params = MatchParams {
                        occlusion_threshold: th,
                    };
                    let got = score_template(&q, &set, t, &params);
                    let want = reference(&qf, &bank.floats[t], set.mask(t), th);
                    // Unthresholded: the mean of ~200 per-cell errors of <= 1e-2 each.
                    // Thresholded: a cell near 0.2 may flip, moving the mean by ~0.2/area.
                    let tol = if th.is_some() { 0.02 } else { 0.01 };
                    assert!((got - want).abs() < tol, "t {t} {th:?}: {got} vs {want}");
                }
            }
        }
        // Self-similarity of a template is ~1 (unit vectors after quantisation).
        let q = quant(&bank.floats[3]);
        let s = score_template(&q, &set, 3, &MatchParams::default());
        assert!((s - 1.0).abs() < 0.01, "{s}");
    }

    #[test]
    fn threshold_zeroes_low_cosine_cells() {
        // Query: half the mask cells identical to the template (cos 1), half orthogonal-ish
        // with cosine ~0.1 (below 0.2) -> plain mean ~0.55, thresholded ~0.5.
        let mut t = vec![0f32; CELLS * CH];
        let mut q = vec![0f32; CELLS * CH];
        for c in 0..CELLS {
            t[c * CH] = 1.0;
            if c % 2 == 0 {
                q[c * CH] = 1.0;
            } else {
                q[c * CH] = 0.1;
                q[c * CH + 1] = (1.0f32 - 0.01).sqrt();
            }
        }
        let mask = vec![u64::MAX; W];
        let mut tq = vec![0i8; CELLS * CH];
        let area = quantize_cells(&t, Some(&mask), CELLS, CH, &mut tq).unwrap();
        assert_eq!(area, 784);
        let masks = vec![u64::MAX; W];
        let set = TemplateSet::new(&tq, &masks, &[784], CELLS, CH).unwrap();
        let qq = quant(&q);
        let plain = score_template(&qq, &set, 0, &MatchParams::default());
        let occl = score_template(
            &qq,
            &set,
            0,
            &MatchParams {
                occlusion_threshold: Some(0.2),
            },
        );
        assert!((plain - 0.55).abs() < 0.01, "{plain}");
        assert!((occl - 0.5).abs() < 0.005, "{occl}");
        // A threshold above 1 zeroes everything.
        let none = score_template(
            &qq,
            &set,
            0,
            &MatchParams {
                occlusion_threshold: Some(1.01),
            },
        );
        assert_eq!(none, 0.0);
    }

    #[test]
    fn exact_match_finds_planted_template_and_orders_topk() {
        let bank = random_bank(700, 7);
        let set = TemplateSet::new(&bank.feats, &bank.masks, &bank.areas, CELLS, CH).unwrap();
        let planted = 517;
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let qf: Vec<f32> = bank.floats[planted]
            .iter()
            .map(|v| v + rng.random_range(-0.3f32..0.3))
            .collect();
        let q = quant(&qf);
        for th in [None, Some(0.2)] {
            let params = MatchParams {
                occlusion_threshold: th,
            };
            let top = match_all(&q, &set, &params, 10).unwrap();
            assert_eq!(top.as_slice().len(), 10);
            assert_eq!(top.best().unwrap().template, planted as u32);
            assert!(top.best().unwrap().score > 0.8);
            // Order and values agree with a serial full sort.
            let mut all: Vec<Match> = (0..set.len())
                .map(|t| Match {
                    template: t as u32,
                    score: score_template(&q, &set, t, &params),
                })
                .collect();
            all.sort_by(|a, b| {
                b.score
                    .total_cmp(&a.score)
                    .then(a.template.cmp(&b.template))
            });
            assert_eq!(top.as_slice(), &all[..10]);
            // Subset search over odd indices plus the planted one.
            let cands: Vec<u32> = (0..700u32).filter(|i| i % 2 == 1).collect();
            let sub = match_subset(&q, &set, &cands, &params, 3).unwrap();
            assert_eq!(sub.best().unwrap().template, planted as u32);
            let wo: Vec<u32> = cands
                .iter()
                .copied()
                .filter(|&i| i != planted as u32)
                .collect();
            let sub2 = match_subset(&q, &set, &wo, &params, 3).unwrap();
            assert!(sub2.as_slice().iter().all(|m| m.template != planted as u32));
        }
    }

    #[test]
    fn coarse_to_fine_expands_children() {
        let bank = random_bank(300, 11);
        let set = TemplateSet::new(&bank.feats, &bank.masks, &bank.areas, CELLS, CH).unwrap();
        // Hierarchy: coarse t = 0, 10, 20, ... with children t+1..t+9. Plant a query at a
        // child (123) whose parent (120) resembles it.
        let mut feats = bank.feats.clone();
        let n = CELLS * CH;
        let child = bank.floats[123].clone();
        let parent: Vec<f32> = child.iter().map(|v| v * 0.8 + 0.1).collect();
        quantize_cells(
            &parent,
            Some(set.mask(120)),
            CELLS,
            CH,
            &mut feats[120 * n..121 * n],
        )
        .unwrap();
        let mut masks = bank.masks.clone();
        let m123 = set.mask(123).to_vec();
        masks[120 * W..121 * W].copy_from_slice(&m123);
        let mut areas = bank.areas.clone();
        areas[120] = areas[123];
        let set = TemplateSet::new(&feats, &masks, &areas, CELLS, CH).unwrap();
        let q = quant(&child);
        let coarse: Vec<u32> = (0..30).map(|i| i * 10).collect();
        let mut scratch = Vec::with_capacity(64);
        let top = match_coarse_to_fine(
            &q,
            &set,
            &coarse,
            2,
            |p, out| out.extend(p + 1..p + 10),
            &mut scratch,
            &MatchParams::default(),
            5,
        )
        .unwrap();
        assert_eq!(top.best().unwrap().template, 123);
        assert!(scratch.contains(&120) && scratch.contains(&129));
    }

    #[test]
    fn topk_keeps_best_in_order_and_rejects_bad_input() {
        let mut top = TopK::new(3).unwrap();
        for (t, s) in [(0, 0.1), (1, 0.9), (2, 0.5), (3, 0.9), (4, -0.2), (5, 0.7)] {
            top.push(Match {
                template: t,
                score: s,
            });
        }
        let got: Vec<u32> = top.as_slice().iter().map(|m| m.template).collect();
        assert_eq!(got, vec![1, 3, 5]);
        assert_eq!(TopK::new(0).unwrap_err(), MatchError::BadK(0));
        assert!(TopK::new(MAX_TOP_K + 1).is_err());
        let feats = vec![0i8; CELLS * CH];
        let masks = vec![0u64; W];
        let err = TemplateSet::new(&feats, &masks, &[0, 0], CELLS, CH).unwrap_err();
        assert_eq!(
            err.to_string(),
            "features: expected 25088 elements, got 12544"
        );
        let set = TemplateSet::new(&feats, &masks, &[0], CELLS, CH).unwrap();
        let q = vec![0i8; 10];
        assert!(match_all(&q, &set, &MatchParams::default(), 1).is_err());
        let q = vec![0i8; CELLS * CH];
        let e = match_subset(&q, &set, &[1], &MatchParams::default(), 1).unwrap_err();
        assert_eq!(
            e.to_string(),
            "candidate template 1 out of range (bank has 1 templates)"
        );
        // Empty mask scores 0, not NaN.
        assert_eq!(score_template(&q, &set, 0, &MatchParams::default()), 0.0);
    }
}

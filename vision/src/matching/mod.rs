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
//! are `i8 -> i32` dot products picked at run time by [`simd`]: AVX-512 VNNI, AVX2, or
//! portable code (SSE2 on baseline x86-64), all exact.

use rayon::prelude::*;

mod batch;
mod packed;
mod plan;
mod screen;
pub mod simd;
pub use batch::{match_all_many, match_screened_many, BatchScratch};
pub use packed::{PackError, PackedFeatures, Span, ALIGN_BYTES};
pub use plan::SearchPlan;
pub use screen::{match_screened, pool_cells, Screen, ScreenScratch, POOL};
pub use simd::{dot_i8, Kernel};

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
    packed: Option<&'a PackedFeatures>,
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
        Self::checked(Some(features), masks, areas, cells, channels)
    }

    /// [`TemplateSet::new`], or with `features` `None` a set without dense features.
    fn checked(
        features: Option<&'a [i8]>,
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
        if let Some(f) = features {
            check("features", count * cells * channels, f.len())?;
        }
        check("masks", count * mask_words(cells), masks.len())?;
        Ok(Self {
            features: features.unwrap_or(&[]),
            masks,
            areas,
            cells,
            channels,
            count,
            packed: None,
        })
    }

    /// The same set scored from `packed` (the mask-packed copy of these features, see
    /// [`PackedFeatures`]): the same scores, fewer bytes read per template.
    pub fn with_packed(mut self, packed: &'a PackedFeatures) -> Result<Self, MatchError> {
        packed.check(self.count, self.cells, self.channels)?;
        self.packed = Some(packed);
        Ok(self)
    }

    /// A set held only in packed form (no dense features: [`TemplateSet::features`] is
    /// empty; [`TemplateSet::dense_features_into`] rebuilds a template's map), with its
    /// masks and areas as for [`TemplateSet::new`].
    pub fn from_packed(
        packed: &'a PackedFeatures,
        masks: &'a [u64],
        areas: &'a [u32],
        cells: usize,
        channels: usize,
    ) -> Result<Self, MatchError> {
        Self::checked(None, masks, areas, cells, channels)?.with_packed(packed)
    }

    /// Writes template `t`'s dense map (`cells * channels` values, zero outside the mask)
    /// into `out`, from the dense features or the packed ones.
    pub fn dense_features_into(&self, t: usize, out: &mut [i8]) -> Result<(), MatchError> {
        let n = self.cells * self.channels;
        if out.len() != n {
            return Err(MatchError::Length {
                what: "out",
                expected: n,
                got: out.len(),
            });
        }
        match self.packed {
            Some(p) if self.features.is_empty() => {
                out.fill(0);
                let (spans, feats) = p.template(t);
                let mut pos = 0;
                for s in spans {
                    let (a, len) = (
                        s.start as usize * self.channels,
                        s.len as usize * self.channels,
                    );
                    out[a..a + len].copy_from_slice(&feats[pos..pos + len]);
                    pos += len;
                }
            }
            _ => out.copy_from_slice(self.features(t)),
        }
        Ok(())
    }

    /// The mask-packed features the set is scored from, if any.
    pub fn packed(&self) -> Option<&'a PackedFeatures> {
        self.packed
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

    /// Template `t`'s dense features (`cells * channels` values); empty for a set held
    /// only in packed form ([`TemplateSet::from_packed`]).
    pub fn features(&self, t: usize) -> &'a [i8] {
        let n = self.cells * self.channels;
        self.features.get(t * n..(t + 1) * n).unwrap_or(&[])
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

/// Dot product of one 16-channel cell.
#[inline]
fn dot16(a: &[i8; 16], b: &[i8; 16]) -> i32 {
    let mut s = 0i32;
    for i in 0..16 {
        s += a[i] as i16 as i32 * b[i] as i16 as i32;
    }
    s
}

/// Sum of the cell dot products above `th` (the occlusion-aware variant).
fn thresholded_sum(q: &[i8], t: &[i8], channels: usize, th: i32) -> i64 {
    let mut sum = 0i64;
    if channels == 16 {
        for (qc, tc) in q.chunks_exact(16).zip(t.chunks_exact(16)) {
            let (Ok(qa), Ok(ta)) = (<&[i8; 16]>::try_from(qc), <&[i8; 16]>::try_from(tc)) else {
                continue;
            };
            let d = dot16(qa, ta);
            if d > th {
                sum += d as i64;
            }
        }
    } else {
        for (qc, tc) in q.chunks_exact(channels).zip(t.chunks_exact(channels)) {
            let d = dot_i8(qc, tc);
            if d > th {
                sum += d as i64;
            }
        }
    }
    sum
}

/// Integer threshold: cell dot `d` counts when `d > floor(threshold * 127^2)`, which equals
/// `d / 127^2 > threshold` for integer `d`.
fn int_threshold(t: f32) -> i32 {
    (t * FEATURE_SCALE * FEATURE_SCALE).floor() as i32
}

/// Similarity of `query` (quantised like the templates, `cells * channels` values) with
/// template `t` of `set`. Allocates nothing. A template with empty mask scores 0.
pub fn score_template(query: &[i8], set: &TemplateSet<'_>, t: usize, params: &MatchParams) -> f32 {
    let area = set.area(t);
    if area == 0 {
        return 0.0;
    }
    let ch = set.channels();
    let sum = match set.packed {
        Some(p) => {
            let (spans, feats) = p.template(t);
            let mut pos = 0;
            let mut sum = 0i64;
            for s in spans {
                let (a, n) = (s.start as usize * ch, s.len as usize * ch);
                // A query shorter than the set's maps adds nothing past its end (as the
                // dense dot product ignores it).
                let q = query.get(a..a + n).unwrap_or(&[]);
                let f = &feats[pos..pos + n];
                sum += match params.occlusion_threshold {
                    None => dot_i8(q, f) as i64,
                    Some(th) => thresholded_sum(q, f, ch, int_threshold(th)),
                };
                pos += n;
            }
            sum
        }
        None => {
            let tf = set.features(t);
            match params.occlusion_threshold {
                None => dot_i8(query, tf) as i64,
                Some(th) => thresholded_sum(query, tf, ch, int_threshold(th)),
            }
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
mod tests;

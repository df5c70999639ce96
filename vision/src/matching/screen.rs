//! Pooled screening search: every template is scored on 2x2-pooled features (a quarter of
//! the cells, read mask-packed), the best `n` of those scores are rescored exactly with the
//! full-resolution features, and the best `k` of the rescored are returned.
//!
//! Unlike coarse-to-fine over a viewpoint hierarchy ([`super::SearchPlan`]), no template is
//! left out of the first stage: a template is missed only when its pooled score ranks
//! below `n` others while its exact score ranks first. The pooled score approximates the
//! exact one: for a 2x2 block `b` of cells, `sum over c in b of q_c . t_c` is taken as
//! `4 * mean(q)_b . mean(t)_b` (exact when the query is constant over the block), so it
//! errs only where the query's features change within a block.
//!
//! A [`Screen`] is built once from a [`TemplateSet`] (when a bank is opened) and holds,
//! per template, the pooled blocks from its first to its last mask block (in block order):
//! one contiguous run, so that a pooled score is one dot product (the blocks between
//! that hold no mask cell are zero and add nothing). Searching uses a caller-owned
//! [`ScreenScratch`], so that a query allocates nothing once the scratch has grown to the
//! bank's size.

use rayon::prelude::*;

use super::batch::{match_screened_many, BatchScratch};
use super::{dot_i8, MatchError, MatchParams, TemplateSet, TopK};

/// Side of a pooling block, in cells.
pub const POOL: usize = 2;

/// The pooled copy of a template set: per template, each 2x2 block's mean feature
/// (INT8, rounded), from its first to its last block that holds a mask cell.
#[derive(Debug, Clone, Default)]
pub struct Screen {
    features: Vec<i8>,
    /// Template `t`'s run: `features[offsets[t]..offsets[t + 1]]`, starting at block
    /// `first[t]`.
    offsets: Vec<usize>,
    first: Vec<u32>,
    /// The full-resolution mask areas (the pooled score is scaled like the exact one).
    areas: Vec<u32>,
    side: usize,
    pooled_side: usize,
    channels: usize,
}

/// Reusable buffers of [`match_screened`] (those of the batched search and its one
/// result). Empty at first; they grow to the largest bank searched and stay.
#[derive(Debug, Clone, Default)]
pub struct ScreenScratch {
    batch: BatchScratch,
    out: Vec<TopK>,
}

/// Pools a `side` x `side` grid of `channels`-vectors (cell-major, as the matcher stores
/// them) into `ceil(side / POOL)` squared blocks, each the rounded mean of its cells' vectors
/// (the sum over the cells present divided by `POOL^2`, so that border blocks of an odd
/// side are not inflated). `out` holds `pooled_side^2 * channels` values.
pub fn pool_cells(src: &[i8], side: usize, channels: usize, out: &mut [i8]) {
    let ps = side.div_ceil(POOL);
    let div = (POOL * POOL) as f32;
    for by in 0..ps {
        for bx in 0..ps {
            let dst = &mut out[(by * ps + bx) * channels..(by * ps + bx + 1) * channels];
            for (k, d) in dst.iter_mut().enumerate() {
                let mut s = 0i32;
                for y in by * POOL..((by + 1) * POOL).min(side) {
                    for x in bx * POOL..((bx + 1) * POOL).min(side) {
                        s += src[(y * side + x) * channels + k] as i32;
                    }
                }
                *d = (s as f32 / div).round().clamp(-127.0, 127.0) as i8;
            }
        }
    }
}

/// The run `lo..hi` of pooled blocks widened to whole 64-byte SIMD blocks where the map
/// allows (upwards, else downwards; the whole map when it is shorter), as
/// `(first block, blocks)`. The blocks added hold no mask cell, so their pooled features are
/// zero and the dot product is unchanged; the SIMD kernels then run without a scalar tail.
fn widen(lo: usize, hi: usize, pcells: usize, ch: usize) -> (u32, u32) {
    let mut g = (64usize, ch.max(1));
    while g.1 != 0 {
        g = (g.1, g.0 % g.1);
    }
    let step = 64 / g.0;
    let want = (hi - lo).div_ceil(step) * step;
    let (lo, hi) = if want >= pcells {
        (0, pcells)
    } else if lo + want <= pcells {
        (lo, lo + want)
    } else {
        (pcells - want, pcells)
    };
    (lo as u32, (hi - lo) as u32)
}

impl Screen {
    /// The pooled copy of `set`, whose maps are `side` x `side` cells (`side^2` must be the
    /// set's cell count).
    pub fn build(set: &TemplateSet<'_>, side: usize) -> Result<Self, MatchError> {
        let (cells, ch, count) = (set.cells(), set.channels(), set.len());
        if side == 0 || side * side != cells {
            return Err(MatchError::Dims(format!(
                "screen: side {side} does not square to {cells} cells"
            )));
        }
        let ps = side.div_ceil(POOL);
        let pcells = ps * ps;
        let mut pooled = vec![0i8; count * pcells * ch];
        let mut runs = vec![(0u32, 0u32); count];
        pooled
            .par_chunks_mut(pcells * ch)
            .zip(runs.par_iter_mut())
            .enumerate()
            .try_for_each_init(
                || vec![0i8; cells * ch],
                |dense, (t, (out, run))| -> Result<(), MatchError> {
                    set.dense_features_into(t, dense)?;
                    pool_cells(dense, side, ch, out);
                    let full = set.mask(t);
                    let (mut lo, mut hi) = (pcells, 0);
                    for c in 0..cells {
                        if full[c / 64] >> (c % 64) & 1 == 1 {
                            let b = (c / side / POOL) * ps + (c % side) / POOL;
                            lo = lo.min(b);
                            hi = hi.max(b + 1);
                        }
                    }
                    *run = if lo < hi {
                        widen(lo, hi, pcells, ch)
                    } else {
                        (0, 0)
                    };
                    Ok(())
                },
            )?;
        let total: usize = runs.iter().map(|r| r.1 as usize * ch).sum();
        let mut features = Vec::with_capacity(total);
        let mut offsets = Vec::with_capacity(count + 1);
        offsets.push(0);
        for (t, &(lo, len)) in runs.iter().enumerate() {
            let base = t * pcells * ch;
            let (a, n) = (lo as usize * ch, len as usize * ch);
            features.extend_from_slice(&pooled[base + a..base + a + n]);
            offsets.push(features.len());
        }
        Ok(Self {
            features,
            offsets,
            first: runs.iter().map(|r| r.0).collect(),
            areas: (0..count).map(|t| set.area(t)).collect(),
            side,
            pooled_side: ps,
            channels: ch,
        })
    }

    /// Number of templates.
    pub fn len(&self) -> usize {
        self.areas.len()
    }

    /// True when the screen holds no template.
    pub fn is_empty(&self) -> bool {
        self.areas.is_empty()
    }

    /// Bytes of pooled features read per search (all templates).
    pub fn feature_bytes(&self) -> usize {
        self.features.len()
    }

    /// Side of the full-resolution maps, in cells.
    pub fn side(&self) -> usize {
        self.side
    }

    /// Values of one pooled map (`pooled side^2 * channels`).
    pub fn pooled_len(&self) -> usize {
        self.pooled_side * self.pooled_side * self.channels
    }

    /// Refuses a screen that was not built for a set of `set`'s size and cells.
    pub(super) fn check_for(&self, set: &TemplateSet<'_>) -> Result<(), MatchError> {
        if self.len() != set.len() || self.side * self.side != set.cells() {
            return Err(MatchError::Dims(format!(
                "screen of {} templates ({} cells) for a set of {} ({} cells)",
                self.len(),
                self.side * self.side,
                set.len(),
                set.cells()
            )));
        }
        Ok(())
    }

    /// Template `t`'s pooled score against the pooled query `pq` (`pooled_len` values):
    /// the integer dot product over its run divided by its full-resolution area (about a
    /// quarter of the exact score's scale; only the order matters). 0 for an empty mask.
    pub(super) fn score(&self, pq: &[i8], t: usize) -> f32 {
        let area = self.areas[t];
        if area == 0 {
            return 0.0;
        }
        let (first, f) = self.run(t);
        let a = first * self.channels;
        dot_i8(&pq[a..a + f.len()], f) as f32 / area as f32
    }

    /// Template `t`'s pooled run: its first block and its features.
    pub(super) fn run(&self, t: usize) -> (usize, &[i8]) {
        (
            self.first[t] as usize,
            &self.features[self.offsets[t]..self.offsets[t + 1]],
        )
    }
}

/// Screened search of `query` (quantised, full resolution) over `set` with its `screen`:
/// pooled scores of every template, the best `n` (at least `k`) rescored exactly with
/// `params`, the best `k` of those returned (same order and ties as [`super::match_all`]).
/// With `n` at or above the set's size it is [`super::match_all`]. One query of
/// [`super::match_screened_many`].
pub fn match_screened(
    query: &[i8],
    set: &TemplateSet<'_>,
    screen: &Screen,
    n: usize,
    params: &MatchParams,
    k: usize,
    scratch: &mut ScreenScratch,
) -> Result<TopK, MatchError> {
    super::check_query(query, set)?;
    let out = &mut scratch.out;
    match_screened_many(query, set, screen, n, params, k, &mut scratch.batch, out)?;
    out.first()
        .copied()
        .ok_or_else(|| MatchError::Dims("screened search returned no result".into()))
}

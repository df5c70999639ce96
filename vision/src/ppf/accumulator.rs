//! One reference point's vote table ([`Accumulator`]) and the record of which (feature
//! key, angle bin) it has cast ([`Seen`], for `PpfParams::skip_repeats`).
//!
//! Each new reference clears the whole table, and the peak search reads all of it.
//! Session 21 tried a list of the cells a reference voted in, so that only those would be
//! cleared and read. It gave the same peaks, but cost 1.6 % more instructions and made
//! the vote slower: keeping the list cost more than the full pass (docs/ppf.md
//! "Session 21").

use super::Entry;

/// One reference's votes over (model point, angle) cells. Each cell is one word: the
/// votes (saturating at `u16::MAX`) in the low half and, in the high half, the scene pair
/// that last voted there, so that a pair whose spread keys reach the same cell twice
/// votes once. Votes and stamp share a load and half the cache of two arrays.
pub(super) struct Accumulator {
    cells: Vec<u32>,
    /// The current scene pair's stamp (1..=`u16::MAX`; 0 is never a live stamp).
    pair: u32,
}

impl Accumulator {
    const VOTES: u32 = 0xFFFF;

    pub(super) fn new(cells: usize) -> Self {
        Self {
            cells: vec![0; cells],
            pair: 0,
        }
    }

    /// Clears every cell for a new reference point.
    pub(super) fn next_reference(&mut self) {
        self.cells.iter_mut().for_each(|c| *c = 0);
        self.pair = 0;
    }

    /// Starts a new scene pair.
    pub(super) fn next_pair(&mut self) {
        if self.pair == Self::VOTES {
            // Stamps wrap: forget them all (the votes stay).
            self.cells.iter_mut().for_each(|c| *c &= Self::VOTES);
            self.pair = 0;
        }
        self.pair += 1;
    }

    /// One vote for every model pair of `entries` at the scene angle `alpha_s` ([`cell`]),
    /// whatever this pair cast before: the hot loop of the voting, its state in locals
    /// rather than behind the closures' references.
    #[inline]
    pub(super) fn cast(&mut self, entries: &[Entry], alpha_s: u16, n_alpha: usize) {
        let cells = self.cells.as_mut_slice();
        for e in entries {
            let c = &mut cells[cell(e, alpha_s, n_alpha)];
            *c += u32::from(*c & Self::VOTES != Self::VOTES);
        }
    }

    /// One vote for every model pair of `entries` at the scene angle `alpha_s`, in each
    /// cell this pair has not voted in yet (see [`Self::cast`]).
    #[inline]
    pub(super) fn cast_once(&mut self, entries: &[Entry], alpha_s: u16, n_alpha: usize) {
        let stamp = self.pair;
        let cells = self.cells.as_mut_slice();
        for e in entries {
            let c = &mut cells[cell(e, alpha_s, n_alpha)];
            if *c >> 16 != stamp {
                let votes = *c & Self::VOTES;
                *c = (stamp << 16) | (votes + u32::from(votes != Self::VOTES));
            }
        }
    }

    /// The `n` cells with the most votes (best first; of equals the last), each with at
    /// least `ratio` of the best one's and `least` votes.
    pub(super) fn peaks(&self, n: usize, ratio: f32, least: u32) -> Vec<(usize, u32)> {
        if n == 1 {
            // One pass without the list (the default).
            let best = self
                .cells
                .iter()
                .map(|c| c & Self::VOTES)
                .enumerate()
                .max_by_key(|&(_, v)| v);
            return best.filter(|b| b.1 >= least).into_iter().collect();
        }
        let mut top: Vec<(usize, u32)> = Vec::with_capacity(n + 1);
        for (i, c) in self.cells.iter().enumerate() {
            let v = c & Self::VOTES;
            if v < least || (top.len() == n && v < top[n - 1].1) {
                continue;
            }
            let at = top.partition_point(|t| t.1 > v);
            top.insert(at, (i, v));
            top.truncate(n);
        }
        let floor = top
            .first()
            .map_or(0, |b| (b.1 as f32 * ratio).ceil() as u32);
        top.retain(|t| t.1 >= floor);
        top
    }
}

/// Which (feature key, scene angle bin) one reference has cast ([`super::PpfParams::
/// skip_repeats`]): a bit per angle bin (at most 32 bins; more share bits), reset per
/// reference by a generation stamp per key.
pub(super) struct Seen {
    bits: Vec<u32>,
    stamp: Vec<u32>,
    gen: u32,
}

impl Seen {
    pub(super) fn new(keys: usize) -> Self {
        Self {
            bits: vec![0; keys],
            stamp: vec![0; keys],
            gen: 0,
        }
    }

    pub(super) fn next_reference(&mut self) {
        self.gen = self.gen.wrapping_add(1);
        if self.gen == 0 {
            self.stamp.iter_mut().for_each(|v| *v = u32::MAX);
            self.gen = 1;
        }
    }

    /// Whether `(key, bin)` is new for this reference (and marks it).
    pub(super) fn first(&mut self, key: usize, bin: usize) -> bool {
        if self.stamp[key] != self.gen {
            self.stamp[key] = self.gen;
            self.bits[key] = 0;
        }
        let bit = 1u32 << (bin % 32);
        let new = self.bits[key] & bit == 0;
        self.bits[key] |= bit;
        new
    }
}

/// The accumulator cell (model point, angle bin of `n_alpha`) that the model pair `e`
/// votes for when the scene pair's angle is `alpha_s` (fixed point of a turn).
#[inline]
pub(super) fn cell(e: &Entry, alpha_s: u16, n_alpha: usize) -> usize {
    let turn = alpha_s.wrapping_sub(e.alpha) as usize;
    e.point as usize * n_alpha + ((turn * n_alpha) >> 16)
}

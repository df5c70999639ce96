//! Further rounds of the point-pair voting (`PoolOptions::rounds`, docs/ppf.md "Session
//! 18"): the pixels of the instances kept so far are explained away, the pieces of the
//! foreground left that border them are voted on together and one by one, and the joint
//! selection runs again over the old and the new candidates. In a pile a found part's
//! points no longer pair with a hidden neighbour's, and a piece the found parts cut off
//! keeps its own clusters. With `PoolOptions::defer_whole_area` (off by default) the
//! second round is also the whole area's only vote, on all the foreground left
//! (docs/ppf.md "Session 21").

use dcspose_vision::geometry::Intrinsics;
use dcspose_vision::image::{neighbours4, BBox, DepthImage, MaskImage};
use dcspose_vision::verify::OutlineEvidence;
use std::time::Instant;

use crate::detect::{verifiers, DetectOptions, DetectScratch, DetectTimings};
use crate::estimate::{Engine, EstimateError};

impl Engine {
    /// Rounds 2 to `opts.pool.rounds` over `sc.found`, the first round's joint selection
    /// (which left in `sc.claimed` the pixels to explain away). `edges_used`: whether
    /// that selection had `sc.edges` as outline evidence.
    #[expect(
        clippy::too_many_arguments,
        reason = "one frame's inputs and the shared scratch"
    )]
    pub(crate) fn further_rounds(
        &self,
        sc: &mut DetectScratch,
        depth: &DepthImage,
        k: &Intrinsics,
        roi: Option<BBox>,
        ids: &[u32],
        edges_used: bool,
        opts: &DetectOptions,
        tm: &mut DetectTimings,
    ) -> Result<(), EstimateError> {
        let po = &opts.pool;
        let (w, h) = (depth.width, depth.height);
        // The whole area has not voted yet (`PoolOptions::defer_whole_area`): the second
        // round votes on what the first left, whatever it explained.
        let deferred = po.defers_whole_area();
        let rounds = po.rounds;
        for round in 1..rounds {
            let first_vote = deferred && round == 1;
            // Explain away what the kept instances explain, and vote on the rest;
            // with nothing explained the rest is what this round voted on.
            if !first_vote && sc.claimed.iter().all(|&c| c == 0) {
                break;
            }
            let fg = sc.fg.as_ref().expect("computed above");
            let rest = sc.rest.get_or_insert_with(|| MaskImage::new(w, h));
            explain_away(fg, &sc.claimed, opts.verify.step, po.explain_grow_px, rest);
            // Only the pieces of the least area that border what was explained away: a
            // blob no kept instance touches is the scene this round already voted on.
            // The deferred whole-area vote takes all that is left, and its pieces are
            // cut from it after it has voted.
            let min_area = opts.proposals.segment.min_area_px;
            let mut pieces = Vec::new();
            if !first_vote {
                pieces = touched_pieces(fg, rest, min_area);
                if pieces.is_empty() {
                    break;
                }
            }
            let before = sc.found.len();
            let mut rest = sc.rest.take().expect("set above");
            let v = verifiers(&mut sc.verifiers, opts.verify);
            self.ppf_candidates(v, depth, k, &rest, roi, ids, None, opts, tm, &mut sc.found)?;
            if first_vote {
                pieces = touched_pieces(fg, &mut rest, min_area);
            }
            if po.round_blobs {
                let blob_opts = opts.for_blobs();
                let mut piece = MaskImage::new(w, h);
                for (bbox, px) in pieces {
                    px.iter().for_each(|&p| piece.data[p as usize] = 1);
                    self.ppf_candidates(
                        v,
                        depth,
                        k,
                        &piece,
                        Some(bbox),
                        ids,
                        None,
                        &blob_opts,
                        tm,
                        &mut sc.found,
                    )?;
                    px.iter().for_each(|&p| piece.data[p as usize] = 0);
                }
            }
            sc.rest = Some(rest);
            if sc.found.len() == before {
                break;
            }
            let again = (round + 1 < rounds).then_some(po.explain_score);
            self.select_found(sc, depth, k, edges_used, opts, again, &[], tm)?;
        }
        Ok(())
    }

    /// The joint selection over `sc.found` with the frame's outline evidence: the work
    /// area's foreground and, when `edges_used`, the intensity edges in `sc.edges`.
    /// `explain` and `turned` as for [`Engine::joint_select`]. Its time counts as
    /// verification.
    #[expect(
        clippy::too_many_arguments,
        reason = "one frame's inputs and the shared scratch"
    )]
    pub(crate) fn select_found(
        &self,
        sc: &mut DetectScratch,
        depth: &DepthImage,
        k: &Intrinsics,
        edges_used: bool,
        opts: &DetectOptions,
        explain: Option<f32>,
        turned: &[(usize, usize)],
        tm: &mut DetectTimings,
    ) -> Result<(), EstimateError> {
        let t0 = Instant::now();
        let evidence = OutlineEvidence {
            foreground: sc.fg.as_ref(),
            edges: if edges_used { sc.edges.as_ref() } else { None },
        };
        let v = verifiers(&mut sc.verifiers, opts.verify);
        let r = self.joint_select(
            v,
            &mut sc.found,
            depth,
            k,
            evidence,
            opts,
            &mut sc.claimed,
            explain,
            turned,
        );
        tm.verify += t0.elapsed();
        r
    }
}

/// The foreground `fg` less the pixels `explained` marks (on the verification's `step`
/// grid: each marks its `step x step` cell) and `grow` pixels around them, into `rest`:
/// the scene of a further voting round (`PoolOptions::rounds`).
pub fn explain_away(fg: &MaskImage, explained: &[u8], step: u32, grow: u32, rest: &mut MaskImage) {
    let (w, h) = (fg.width as i64, fg.height as i64);
    rest.width = fg.width;
    rest.height = fg.height;
    rest.data.clear();
    rest.data.extend_from_slice(&fg.data);
    let (s, g) = (i64::from(step.max(1)), i64::from(grow));
    for (i, _) in explained.iter().enumerate().filter(|(_, &e)| e != 0) {
        let (x, y) = (i as i64 % w, i as i64 / w);
        if y >= h {
            break;
        }
        for yy in (y - g).max(0)..(y + s + g).min(h) {
            let row = (yy * w) as usize;
            let (x0, x1) = ((x - g).max(0) as usize, (x + s + g).min(w) as usize);
            rest.data[row + x0..row + x1].fill(0);
        }
    }
}

/// The pieces of `rest` (the foreground `fg` less what was explained away) of at least
/// `min_area` pixels that border an explained pixel (set in `fg`, clear in `rest`), as
/// [`components`] gives them; `rest` is left holding those pieces only.
pub fn touched_pieces(
    fg: &MaskImage,
    rest: &mut MaskImage,
    min_area: usize,
) -> Vec<(BBox, Vec<u32>)> {
    let (w, h) = (rest.width as usize, rest.height as usize);
    let explained = |j: usize| fg.data[j] != 0 && rest.data[j] == 0;
    let touched: Vec<_> = components(rest, min_area)
        .into_iter()
        .filter(|(_, px)| {
            px.iter()
                .any(|&p| neighbours4(p as usize, w, h).any(explained))
        })
        .collect();
    rest.data.fill(0);
    for (_, px) in &touched {
        px.iter().for_each(|&p| rest.data[p as usize] = 1);
    }
    touched
}

/// The 4-connected components of `m` with at least `min_area` pixels: each one's box and
/// pixels (row-major indices), in the order of their first pixel.
pub fn components(m: &MaskImage, min_area: usize) -> Vec<(BBox, Vec<u32>)> {
    let (w, h) = (m.width as usize, m.height as usize);
    let mut seen = vec![false; m.data.len()];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for s in 0..m.data.len() {
        if m.data[s] == 0 || seen[s] {
            continue;
        }
        seen[s] = true;
        stack.push(s);
        let mut px = Vec::new();
        let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
        while let Some(i) = stack.pop() {
            px.push(i as u32);
            let (x, y) = (i % w, i / w);
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
            for j in neighbours4(i, w, h) {
                if m.data[j] != 0 && !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        if px.len() >= min_area {
            let bbox = BBox {
                x: x0 as i32,
                y: y0 as i32,
                w: (x1 - x0 + 1) as i32,
                h: (y1 - y0 + 1) as i32,
            };
            out.push((bbox, px));
        }
    }
    out
}

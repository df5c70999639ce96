//! Several queries in one pass over a bank: the exact and the screened search of `Q`
//! queries at once, each returning what the one-query search returns for that query (the
//! same templates, scores, order and ties), while every template's features are read from
//! memory once instead of `Q` times. Exact search is bound by memory bandwidth (docs/
//! benchmarks.md, "Template matching"), so a detection that matches each of its proposals
//! against every bank pays for the bank's bytes once per bank, not once per proposal.
//!
//! Queries are stored back to back (`Q * cells * channels` values, each quantised like a
//! one-query search's).

use rayon::prelude::*;

use super::screen::{pool_cells, Screen};
use super::{
    match_subset, score_template, Match, MatchError, MatchParams, TemplateSet, TopK, CHUNK,
};

/// Buffers of the batched searches: pooled queries, the scores of every (template, query)
/// pair and one query's candidates. They grow to the largest batch and bank and stay.
#[derive(Debug, Clone, Default)]
pub struct BatchScratch {
    pooled: Vec<i8>,
    scores: Vec<f32>,
    candidates: Vec<u32>,
}

/// The length of one query of `set`, after checking that `queries` holds whole ones.
fn query_len(queries: &[i8], set: &TemplateSet<'_>) -> Result<usize, MatchError> {
    let n = set.cells() * set.channels();
    if queries.is_empty() || !queries.len().is_multiple_of(n) {
        return Err(MatchError::Length {
            what: "queries",
            expected: n * (queries.len() / n).max(1),
            got: queries.len(),
        });
    }
    Ok(n)
}

/// Writes into `cands` the `n` (< `count`) templates of highest `score`, ties to the
/// lower index (a total order: pooled scores are finite), in index order.
fn select_best(cands: &mut Vec<u32>, count: usize, n: usize, score: impl Fn(usize) -> f32) {
    cands.clear();
    cands.extend(0..count as u32);
    cands.select_nth_unstable_by(n - 1, |&a, &b| {
        score(b as usize)
            .total_cmp(&score(a as usize))
            .then(a.cmp(&b))
    });
    cands.truncate(n);
    cands.sort_unstable();
}

/// Exact search of every query in `queries` over `set`: `out[i]` is
/// [`super::match_all`] of query `i` (`out` is cleared first).
pub fn match_all_many(
    queries: &[i8],
    set: &TemplateSet<'_>,
    params: &MatchParams,
    k: usize,
    out: &mut Vec<TopK>,
) -> Result<(), MatchError> {
    let ql = query_len(queries, set)?;
    let nq = queries.len() / ql;
    let empty = TopK::new(k)?;
    let n = set.len();
    let chunks = n.div_ceil(CHUNK);
    let tops = (0..chunks)
        .into_par_iter()
        .fold(
            || vec![empty; nq],
            |mut tops, c| {
                for t in c * CHUNK..((c + 1) * CHUNK).min(n) {
                    for (q, top) in queries.chunks_exact(ql).zip(tops.iter_mut()) {
                        top.push(Match {
                            template: t as u32,
                            score: score_template(q, set, t, params),
                        });
                    }
                }
                tops
            },
        )
        .reduce(
            || vec![empty; nq],
            |a, b| a.iter().zip(&b).map(|(x, y)| x.merge(y)).collect(),
        );
    out.clear();
    out.extend(tops);
    Ok(())
}

/// Screened search ([`super::match_screened`]) of every query in `queries` over `set`
/// with its `screen`: `out[i]` is the one-query result of query `i` (`out` is cleared
/// first). The pooled scores of all queries come from one pass over the pooled features;
/// each query's best `n` are then rescored exactly.
#[expect(
    clippy::too_many_arguments,
    reason = "mirrors match_screened, plus the output"
)]
pub fn match_screened_many(
    queries: &[i8],
    set: &TemplateSet<'_>,
    screen: &Screen,
    n: usize,
    params: &MatchParams,
    k: usize,
    scratch: &mut BatchScratch,
    out: &mut Vec<TopK>,
) -> Result<(), MatchError> {
    TopK::new(k)?;
    let ql = query_len(queries, set)?;
    let count = set.len();
    screen.check_for(set)?;
    let n = n.max(k);
    if n >= count {
        return match_all_many(queries, set, params, k, out);
    }
    let nq = queries.len() / ql;
    let plen = screen.pooled_len();
    scratch.pooled.resize(nq * plen, 0);
    for (q, p) in queries
        .chunks_exact(ql)
        .zip(scratch.pooled.chunks_exact_mut(plen))
    {
        pool_cells(q, screen.side(), set.channels(), p);
    }
    scratch.scores.resize(count * nq, 0.0);
    let pooled = &scratch.pooled;
    // Template-major: scores[t * nq + i].
    scratch
        .scores
        .par_chunks_mut(CHUNK * nq)
        .enumerate()
        .for_each(|(c, block)| {
            for (j, row) in block.chunks_exact_mut(nq).enumerate() {
                let t = c * CHUNK + j;
                for (s, pq) in row.iter_mut().zip(pooled.chunks_exact(plen)) {
                    *s = screen.score(pq, t);
                }
            }
        });
    out.clear();
    for (i, q) in queries.chunks_exact(ql).enumerate() {
        let scores = &scratch.scores;
        select_best(&mut scratch.candidates, count, n, |t| scores[t * nq + i]);
        out.push(match_subset(q, set, &scratch.candidates, params, k)?);
    }
    Ok(())
}

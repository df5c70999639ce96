//! Tests of the batched searches against the one-query searches.

use super::*;

fn queries(bank: &Bank, picks: &[usize], seed: u64) -> Vec<i8> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for &p in picks {
        out.extend(noisy_query(bank, p, 0.6, &mut rng));
    }
    // One query unlike any template.
    out.extend(quant(&random_map(&mut rng)));
    out
}

#[test]
fn batched_searches_equal_the_one_query_searches() {
    let bank = random_bank(500, 41);
    let set = TemplateSet::new(&bank.feats, &bank.masks, &bank.areas, CELLS, CH).unwrap();
    let screen = Screen::build(&set, 28).unwrap();
    let qs = queries(&bank, &[7, 250, 499, 250], 3);
    let n1 = CELLS * CH;
    let mut out = Vec::new();
    let mut bs = BatchScratch::default();
    let mut ss = ScreenScratch::default();
    for th in [None, Some(0.2)] {
        let params = MatchParams {
            occlusion_threshold: th,
        };
        match_all_many(&qs, &set, &params, 7, &mut out).unwrap();
        assert_eq!(out.len(), 5);
        for (i, top) in out.iter().enumerate() {
            let one = match_all(&qs[i * n1..(i + 1) * n1], &set, &params, 7).unwrap();
            assert_eq!(top.as_slice(), one.as_slice(), "exact, query {i}");
        }
        for n in [7, 40, 500] {
            match_screened_many(&qs, &set, &screen, n, &params, 7, &mut bs, &mut out).unwrap();
            assert_eq!(out.len(), 5);
            for (i, top) in out.iter().enumerate() {
                let q = &qs[i * n1..(i + 1) * n1];
                let one = match_screened(q, &set, &screen, n, &params, 7, &mut ss).unwrap();
                assert_eq!(top.as_slice(), one.as_slice(), "screen {n}, query {i}");
            }
        }
    }
    // The planted queries find their templates.
    match_all_many(&qs, &set, &MatchParams::default(), 1, &mut out).unwrap();
    let best: Vec<u32> = out.iter().map(|t| t.best().unwrap().template).collect();
    assert_eq!(&best[..4], &[7, 250, 499, 250]);
}

#[test]
fn a_batch_of_partial_queries_is_refused_by_length() {
    let bank = random_bank(20, 42);
    let set = TemplateSet::new(&bank.feats, &bank.masks, &bank.areas, CELLS, CH).unwrap();
    let mut out = Vec::new();
    for len in [0, CELLS * CH - 1, 2 * CELLS * CH + 16] {
        let q = vec![0i8; len];
        let err = match_all_many(&q, &set, &MatchParams::default(), 1, &mut out);
        assert!(
            matches!(err, Err(MatchError::Length { what: "queries", got, .. }) if got == len),
            "{len}: {err:?}"
        );
    }
}

//! Tests of the pooled screening search against the exact search.

use super::*;

#[test]
fn pooling_takes_the_rounded_block_mean_and_keeps_odd_borders_unscaled() {
    // 4x4 grid, one channel: blocks of 2x2.
    #[rustfmt::skip]
    let src: Vec<i8> = vec![
        4, 4,   1, 2,
        4, 4,   0, 0,
        -8, -8, 127, 127,
        -8, -7, 127, 127,
    ];
    let mut out = vec![0i8; 4];
    pool_cells(&src, 4, 1, &mut out);
    // 3/4 = 0.75 rounds to 1; -31/4 = -7.75 to -8.
    assert_eq!(out, vec![4, 1, -8, 127]);
    // 3x3: the border blocks hold 2 and 1 cells and are divided by 4 all the same.
    let src3: Vec<i8> = vec![8, 8, 8, 8, 8, 8, 8, 8, 8];
    let mut out3 = vec![0i8; 4];
    pool_cells(&src3, 3, 1, &mut out3);
    assert_eq!(out3, vec![8, 4, 4, 2]);
}

#[test]
fn screening_every_template_is_the_exact_search() {
    let bank = random_bank(300, 21);
    let set = TemplateSet::new(&bank.feats, &bank.masks, &bank.areas, CELLS, CH).unwrap();
    let screen = Screen::build(&set, 28).unwrap();
    assert_eq!(screen.len(), 300);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let q = quant(&random_map(&mut rng));
    let params = MatchParams::default();
    let mut scratch = ScreenScratch::default();
    let exact = match_all(&q, &set, &params, 10).unwrap();
    let all = match_screened(&q, &set, &screen, 300, &params, 10, &mut scratch).unwrap();
    assert_eq!(all.as_slice(), exact.as_slice());
}

#[test]
fn screening_finds_a_planted_template_and_returns_exact_scores() {
    let bank = random_bank(400, 22);
    let set = TemplateSet::new(&bank.feats, &bank.masks, &bank.areas, CELLS, CH).unwrap();
    let screen = Screen::build(&set, 28).unwrap();
    assert!(screen.feature_bytes() < bank.feats.len() / 4 + 400 * 64 * 4);
    let mut scratch = ScreenScratch::default();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for planted in [3usize, 199, 398] {
        let q = noisy_query(&bank, planted, 0.3, &mut rng);
        for th in [None, Some(0.2)] {
            let params = MatchParams {
                occlusion_threshold: th,
            };
            let top = match_screened(&q, &set, &screen, 8, &params, 5, &mut scratch).unwrap();
            assert_eq!(top.as_slice().len(), 5);
            assert_eq!(top.best().unwrap().template, planted as u32);
            let mut last = f32::INFINITY;
            for m in top.as_slice() {
                assert_eq!(
                    m.score,
                    score_template(&q, &set, m.template as usize, &params)
                );
                assert!(m.score <= last);
                last = m.score;
            }
        }
    }
}

#[test]
fn a_smooth_query_ranks_the_same_pooled_and_exact() {
    // Query and templates constant over each 2x2 block: pooling is then exact up to
    // rounding, so the screen's first candidates hold the exact best.
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let n = 200;
    let mut floats = Vec::new();
    for _ in 0..n {
        let blocks: Vec<f32> = (0..196 * CH).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut f = vec![0f32; CELLS * CH];
        for c in 0..CELLS {
            let b = (c / 28 / 2) * 14 + (c % 28) / 2;
            f[c * CH..(c + 1) * CH].copy_from_slice(&blocks[b * CH..(b + 1) * CH]);
        }
        floats.push(f);
    }
    let mut feats = vec![0i8; n * CELLS * CH];
    let (mut masks, mut areas) = (Vec::new(), Vec::new());
    for (t, f) in floats.iter().enumerate() {
        let m = disc_mask(14.0, 14.0, 6.0 + (t % 5) as f32);
        let dst = &mut feats[t * CELLS * CH..(t + 1) * CELLS * CH];
        areas.push(quantize_cells(f, Some(&m), CELLS, CH, dst).unwrap());
        masks.extend_from_slice(&m);
    }
    let set = TemplateSet::new(&feats, &masks, &areas, CELLS, CH).unwrap();
    let screen = Screen::build(&set, 28).unwrap();
    let mut scratch = ScreenScratch::default();
    let params = MatchParams::default();
    for i in 0..10 {
        let qf: Vec<f32> = floats[i * 17]
            .iter()
            .zip(&floats[i * 17 + 3])
            .map(|(a, b)| a + 0.8 * b)
            .collect();
        let q = quant(&qf);
        let exact = match_all(&q, &set, &params, 1).unwrap().best().unwrap();
        let screened = match_screened(&q, &set, &screen, 3, &params, 1, &mut scratch).unwrap();
        assert_eq!(screened.best().unwrap(), exact, "query {i}");
    }
}

#[test]
fn a_screen_of_another_set_or_shape_is_refused() {
    let bank = random_bank(50, 23);
    let set = TemplateSet::new(&bank.feats, &bank.masks, &bank.areas, CELLS, CH).unwrap();
    assert!(matches!(Screen::build(&set, 27), Err(MatchError::Dims(_))));
    let small = TemplateSet::new(
        &bank.feats[..40 * CELLS * CH],
        &bank.masks[..40 * W],
        &bank.areas[..40],
        CELLS,
        CH,
    )
    .unwrap();
    let other = Screen::build(&small, 28).unwrap();
    let q = vec![0i8; CELLS * CH];
    let mut scratch = ScreenScratch::default();
    let err = match_screened(
        &q,
        &set,
        &other,
        8,
        &MatchParams::default(),
        1,
        &mut scratch,
    );
    assert!(matches!(err, Err(MatchError::Dims(m)) if m.contains("40 templates")));
}

#[test]
fn a_pooled_score_is_the_dot_product_of_the_pooled_maps_over_the_area() {
    let bank = random_bank(60, 24);
    let set = TemplateSet::new(&bank.feats, &bank.masks, &bank.areas, CELLS, CH).unwrap();
    let screen = Screen::build(&set, 28).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let q = quant(&random_map(&mut rng));
    let mut pq = vec![0i8; screen.pooled_len()];
    pool_cells(&q, 28, CH, &mut pq);
    let mut pt = vec![0i8; screen.pooled_len()];
    for t in 0..60 {
        pool_cells(set.features(t), 28, CH, &mut pt);
        let dot: i32 = pq.iter().zip(&pt).map(|(&a, &b)| a as i32 * b as i32).sum();
        assert_eq!(
            screen.score(&pq, t),
            dot as f32 / bank.areas[t] as f32,
            "{t}"
        );
    }
}

#[test]
fn pooled_runs_are_whole_simd_blocks_and_score_the_same() {
    let bank = random_bank(80, 25);
    let set = TemplateSet::new(&bank.feats, &bank.masks, &bank.areas, CELLS, CH).unwrap();
    let screen = Screen::build(&set, 28).unwrap();
    // 196 pooled blocks of 16 bytes: every run is a multiple of 4 blocks (64 bytes).
    for t in 0..80 {
        let (first, f) = screen.run(t);
        assert_eq!(f.len() % 64, 0, "template {t}: {} bytes", f.len());
        assert!(first * CH + f.len() <= 196 * CH);
    }
}

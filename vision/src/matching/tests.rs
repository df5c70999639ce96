//! Tests of the matcher against f32 references and planted templates.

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

/// Template `t`'s float map plus uniform noise of +-`amp`, quantised: a query that
/// should find `t`.
fn noisy_query(bank: &Bank, t: usize, amp: f32, rng: &mut ChaCha8Rng) -> Vec<i8> {
    let qf: Vec<f32> = bank.floats[t]
        .iter()
        .map(|v| v + rng.random_range(-amp..amp))
        .collect();
    quant(&qf)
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
    let q = noisy_query(&bank, planted, 0.3, &mut rng);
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

#[test]
fn other_channel_counts_use_the_generic_path() {
    // 9 cells x 8 channels (not the 16-channel fast path), all in the mask.
    let (cells, ch) = (9usize, 8usize);
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let t: Vec<f32> = (0..cells * ch)
        .map(|_| rng.random_range(-1.0f32..1.0))
        .collect();
    let q: Vec<f32> = t
        .iter()
        .map(|v| v + rng.random_range(-1.0f32..1.0))
        .collect();
    let (mut tq, mut qq) = (vec![0i8; cells * ch], vec![0i8; cells * ch]);
    let mask = [0x1FFu64];
    let area = quantize_cells(&t, Some(&mask), cells, ch, &mut tq).unwrap();
    quantize_cells(&q, None, cells, ch, &mut qq).unwrap();
    let areas = [area];
    let set = TemplateSet::new(&tq, &mask, &areas, cells, ch).unwrap();
    for th in [None, Some(0.2)] {
        let mut want = 0.0f32;
        for c in 0..cells {
            let (a, b) = (&q[c * ch..(c + 1) * ch], &t[c * ch..(c + 1) * ch]);
            let dot: f32 = a.iter().zip(b).map(|(x, y)| x * y).sum();
            let n = |v: &[f32]| v.iter().map(|x| x * x).sum::<f32>().sqrt();
            let cos = dot / (n(a) * n(b));
            if th.is_none_or(|th| cos > th) {
                want += cos / cells as f32;
            }
        }
        let got = score_template(
            &qq,
            &set,
            0,
            &MatchParams {
                occlusion_threshold: th,
            },
        );
        assert!((got - want).abs() < 0.02, "{th:?}: {got} vs {want}");
    }
}

mod plan_tests {
    use super::super::*;
    use crate::viewpoints::Hierarchy;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn plan_covers_the_fine_grid_and_finds_templates_coarse_to_fine() {
        let h = Hierarchy::new(&[(0, 9), (1, 18)]).unwrap();
        let fine = &h.grids()[1];
        let n = fine.num_poses();
        assert_eq!(n, 142 * 18);
        let plan = SearchPlan::from_hierarchy(&h, 0, 2, 1, 0).unwrap();
        assert_eq!(plan.coarse().len(), 32 * 9);
        let mut seen = vec![false; n];
        for &c in plan.coarse() {
            seen[c as usize] = true;
            for &t in plan.children(c) {
                seen[t as usize] = true;
            }
        }
        assert!(seen.iter().all(|&s| s), "every fine template is reachable");
        assert!(plan.children(u32::MAX).is_empty());

        // Features that vary smoothly with the rotation: 4 cells, each 16 random linear
        // functions of R's 9 entries.
        let (cells, ch) = (4usize, 16usize);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let proj: Vec<f32> = (0..cells * ch * 9)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let feat = |t: usize| -> Vec<f32> {
            let r = fine.rotation(t).to_cols_array();
            (0..cells * ch)
                .map(|j| (0..9).map(|i| proj[j * 9 + i] * r[i] as f32).sum())
                .collect()
        };
        let mut feats = vec![0i8; n * cells * ch];
        for t in 0..n {
            quantize_cells(&feat(t), None, cells, ch, &mut feats[t * 64..(t + 1) * 64]).unwrap();
        }
        let masks = vec![0xF_u64; n];
        let areas = vec![4u32; n];
        let set = TemplateSet::new(&feats, &masks, &areas, cells, ch).unwrap();
        // The same plan whose children also descend from the neighbouring coarse views.
        let wide = SearchPlan::from_hierarchy(&h, 0, 2, 1, 1).unwrap();
        assert_eq!(wide.coarse(), plan.coarse());
        for &c in plan.coarse() {
            let (a, b) = (plan.children(c), wide.children(c));
            assert!(b.len() > a.len() && a.iter().all(|t| b.contains(t)));
        }
        let mut scratch = Vec::with_capacity(wide.max_fine(MAX_TOP_K));
        let cap = scratch.capacity();
        // found[plan][k]: queries whose exact best score coarse-to-fine reached.
        let mut found = [[0usize; 2]; 2];
        for _ in 0..40 {
            let x = rng.random_range(0..n);
            let q = &feats[x * 64..(x + 1) * 64];
            let exact = match_all(q, &set, &MatchParams::default(), 1).unwrap();
            for (p, pl) in [&plan, &wide].into_iter().enumerate() {
                for (i, kc) in [4, MAX_TOP_K].into_iter().enumerate() {
                    let top = pl
                        .search(q, &set, kc, &mut scratch, &MatchParams::default(), 3)
                        .unwrap();
                    let hit = top.best().unwrap().score == exact.best().unwrap().score;
                    found[p][i] += hit as usize;
                    assert!(scratch.len() <= cap && scratch.capacity() == cap);
                }
            }
        }
        eprintln!("coarse-to-fine found the exact best (k_coarse 4, 64): {found:?} of 40 (own cells, with neighbours)");
        // Approximate by design; with this seed 31 and 36 of 40 for the own cells (random
        // linear features are a rougher function of the rotation than learned ones), and
        // the neighbours' cells never reach fewer.
        let [own, wide] = found;
        assert!(
            own[0] >= 28 && own[1] >= 34 && own[1] >= own[0],
            "{found:?}"
        );
        assert!(wide[0] >= own[0] && wide[1] >= own[1], "{found:?}");
    }
}

mod batch;
mod screen;

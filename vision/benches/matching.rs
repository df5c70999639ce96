//! Exact matching of one query against a full-size random bank (21,672 templates of
//! 28x28x16 INT8 under silhouette-like masks, as one object's bank), dense and
//! mask-packed, against the coarse subset of a coarse-to-fine
//! plan, and the whole coarse-to-fine search, on 2 rayon threads; and each SIMD kernel
//! alone on cache-resident data. `DCSPOSE_SIMD=portable|avx2` picks the searches' kernel.
//!
//! Run: `cargo bench -p dcspose-vision --bench matching`.
#![expect(
    missing_docs,
    reason = "criterion_group! generates an undocumented pub fn"
)]

use criterion::{criterion_group, criterion_main, Criterion};
use dcspose_vision::matching::simd::{dot_with, kernel, Kernel};
use dcspose_vision::matching::{
    mask_words, match_all, match_screened, match_subset, quantize_cells, MatchParams,
    PackedFeatures, Screen, ScreenScratch, SearchPlan, TemplateSet,
};
use dcspose_vision::viewpoints::Hierarchy;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

const N: usize = 21_672;
const CELLS: usize = 784;
const CH: usize = 16;

fn bench(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let w = mask_words(CELLS);
    // Random features under a silhouette-like mask: an ellipse of random centre and
    // radii, 25-60 % of the cells, as a part's template covers its crop.
    let mut feats = vec![0i8; N * CELLS * CH];
    let mut masks = vec![0u64; N * w];
    let mut areas = vec![0u32; N];
    for t in 0..N {
        let m = &mut masks[t * w..(t + 1) * w];
        let (cx, cy) = (
            rng.random_range(11.0f32..17.0),
            rng.random_range(11.0f32..17.0),
        );
        let (rx, ry) = (
            rng.random_range(8.0f32..14.0),
            rng.random_range(8.0f32..14.0),
        );
        for c in 0..CELLS {
            let (x, y) = ((c % 28) as f32 - cx, (c / 28) as f32 - cy);
            if (x / rx).powi(2) + (y / ry).powi(2) <= 1.0 {
                m[c / 64] |= 1 << (c % 64);
            }
        }
        areas[t] = m.iter().map(|x| x.count_ones()).sum();
        for c in 0..CELLS {
            if m[c / 64] >> (c % 64) & 1 == 1 {
                for k in 0..CH {
                    feats[(t * CELLS + c) * CH + k] = rng.random_range(-31i8..=31);
                }
            }
        }
    }
    let set = TemplateSet::new(&feats, &masks, &areas, CELLS, CH).unwrap();
    let packed = PackedFeatures::from_set(&set).unwrap();
    let packed_set = set.with_packed(&packed).unwrap();
    eprintln!(
        "mask cover {:.1} %, packed features {:.1} MB of {:.1} MB dense",
        100.0 * areas.iter().map(|&a| a as f64).sum::<f64>() / (N * CELLS) as f64,
        packed.feature_bytes() as f64 / 1e6,
        feats.len() as f64 / 1e6
    );
    let qf: Vec<f32> = (0..CELLS * CH)
        .map(|_| rng.random_range(-1.0f32..1.0))
        .collect();
    let mut q = vec![0i8; CELLS * CH];
    quantize_cells(&qf, None, CELLS, CH, &mut q).unwrap();
    // Coarse-to-fine plan on the standard hierarchy: level-1 views (142) at every other
    // roll (20 degrees) = 2,556 coarse templates; children: level-2 descendants at +-1 roll.
    let plan = SearchPlan::from_hierarchy(&Hierarchy::standard(), 1, 2, 1, 0).unwrap();
    let coarse = plan.coarse().to_vec();
    let mut scratch = Vec::with_capacity(plan.max_fine(8));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let plain = MatchParams::default();
    let occl = MatchParams {
        occlusion_threshold: Some(0.2),
    };
    // The kernels alone, one thread: one query against 64 templates (800 KB, cache-resident).
    let mut d = c.benchmark_group("dot_64_templates_1t");
    for k in [Kernel::Portable, Kernel::Avx2, Kernel::Avx512Vnni] {
        if !k.supported() {
            continue;
        }
        let n = CELLS * CH;
        d.bench_function(k.name(), |b| {
            b.iter(|| {
                (0..64)
                    .map(|t| dot_with(k, black_box(&q), &feats[t * n..(t + 1) * n]).unwrap())
                    .sum::<i32>()
            })
        });
    }
    d.finish();
    eprintln!("matching kernel in use: {}", kernel().name());
    let mut g = c.benchmark_group("matching");
    g.sample_size(10);
    g.bench_function("exact_21672_plain_2t", |b| {
        b.iter(|| pool.install(|| match_all(black_box(&q), &set, &plain, 10).unwrap()))
    });
    g.bench_function("exact_21672_plain_packed_2t", |b| {
        b.iter(|| pool.install(|| match_all(black_box(&q), &packed_set, &plain, 10).unwrap()))
    });
    g.bench_function("exact_21672_occlusion_2t", |b| {
        b.iter(|| pool.install(|| match_all(black_box(&q), &set, &occl, 10).unwrap()))
    });
    let label = format!("subset_{}_plain_2t", coarse.len());
    g.bench_function(label.as_str(), |b| {
        b.iter(|| pool.install(|| match_subset(black_box(&q), &set, &coarse, &plain, 10).unwrap()))
    });
    g.bench_function("plan_coarse_to_fine_k8_2t", |b| {
        b.iter(|| {
            pool.install(|| {
                plan.search(black_box(&q), &set, 8, &mut scratch, &plain, 10)
                    .unwrap()
            })
        })
    });
    g.bench_function("plan_coarse_to_fine_k8_packed_2t", |b| {
        b.iter(|| {
            pool.install(|| {
                plan.search(black_box(&q), &packed_set, 8, &mut scratch, &plain, 10)
                    .unwrap()
            })
        })
    });
    let screen = Screen::build(&packed_set, 28).unwrap();
    eprintln!(
        "pooled screen features {:.1} MB",
        screen.feature_bytes() as f64 / 1e6
    );
    let mut sscratch = ScreenScratch::default();
    for n in [256usize, 1024] {
        let label = format!("screen_{n}_packed_2t");
        g.bench_function(label.as_str(), |b| {
            b.iter(|| {
                pool.install(|| {
                    match_screened(
                        black_box(&q),
                        &packed_set,
                        &screen,
                        n,
                        &plain,
                        10,
                        &mut sscratch,
                    )
                    .unwrap()
                })
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

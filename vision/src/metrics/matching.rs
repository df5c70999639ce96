//! Greedy matching of pose estimates to ground-truth instances (BOP
//! `pose_matching.match_poses`).
//!
//! Within one (scene, image, object), the estimates are sorted by decreasing score
//! (ties keep input order), only the top `max_ests` are kept, and each in turn is matched
//! to the not yet matched, valid ground-truth instance with the lowest error that is
//! strictly below the threshold.

/// Matches estimates to ground-truth instances.
///
/// `errors[e][g]` is the error of estimate `e` against instance `g` (use
/// `f64::INFINITY` where it was not computed); `gt_valid[g]` says whether instance `g`
/// may be matched (BOP: visible fraction >= 0.1 and a test target). Returns, per
/// instance, the index of the estimate matched to it.
pub fn match_greedy(
    scores: &[f64],
    errors: &[Vec<f64>],
    gt_valid: &[bool],
    threshold: f64,
    max_ests: usize,
) -> Vec<Option<usize>> {
    let mut matched = vec![None; gt_valid.len()];
    for e in top_by_score(scores, max_ests) {
        let mut best: Option<(usize, f64)> = None;
        for (g, &err) in errors[e].iter().enumerate().take(gt_valid.len()) {
            if !gt_valid[g] || matched[g].is_some() {
                continue;
            }
            let bound = best.map_or(threshold, |b| b.1);
            if err < bound {
                best = Some((g, err));
            }
        }
        if let Some((g, _)) = best {
            matched[g] = Some(e);
        }
    }
    matched
}

/// Indices of the `max_ests` highest scores, highest first (stable for ties; NaN scores
/// sort last).
pub fn top_by_score(scores: &[f64], max_ests: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&a, &b| {
        let (sa, sb) = (scores[a], scores[b]);
        match (sa.is_nan(), sb.is_nan()) {
            (true, true) => std::cmp::Ordering::Equal,
            (true, false) => std::cmp::Ordering::Greater,
            (false, true) => std::cmp::Ordering::Less,
            _ => sb.partial_cmp(&sa).unwrap_or(std::cmp::Ordering::Equal),
        }
    });
    order.truncate(max_ests);
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn higher_score_claims_first() {
        // Both estimates are good for both instances; the higher-scored one takes its best
        // (instance 0) even though the other estimate is better there.
        let scores = [0.2, 0.9];
        let errors = vec![vec![0.1, 0.28], vec![0.2, 0.25]];
        let m = match_greedy(&scores, &errors, &[true, true], 0.3, 2);
        assert_eq!(m, vec![Some(1), Some(0)]);
        // Only the top one is kept.
        let m = match_greedy(&scores, &errors, &[true, true], 0.3, 1);
        assert_eq!(m, vec![Some(1), None]);
    }

    #[test]
    fn invalid_and_over_threshold_are_not_matched() {
        let m = match_greedy(&[1.0], &[vec![0.1, 0.2]], &[false, true], 0.3, 1);
        assert_eq!(m, vec![None, Some(0)]);
        let m = match_greedy(&[1.0], &[vec![0.3]], &[true], 0.3, 1);
        assert_eq!(m, vec![None], "the threshold is strict");
    }

    #[test]
    fn nan_scores_sort_last() {
        assert_eq!(
            top_by_score(&[f64::NAN, 0.5, 0.7, 0.5], 4),
            vec![2, 1, 3, 0]
        );
    }
}

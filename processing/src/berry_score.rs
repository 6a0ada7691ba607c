//! Scoring found berries against the true ones of a simulated bunch.
//!
//! Matching rule: a detection matches a true berry when the detection's sphere centre
//! lies within the true berry's radius of its true centre, in 3-D. Pairs are taken
//! nearest first, each detection and each true berry at most once; berries whose centre
//! is visible are matched first, then the detections left over may match berries whose
//! centre is hidden (a berry seen by its side is still a berry).
//!
//! - precision = matched detections (either kind) / detections;
//! - recall = matched visible-centre berries / visible-centre berries;
//! - unoccluded recall: the same over the visible-centre berries of which at least
//!   [`UNOCCLUDED_FRACTION`] of the image disc is seen (no neighbour or leaf in front of
//!   more than a sliver), which separates what the detector misses from what the
//!   bunch hides;
//! - radius errors `|r_found − r_true|` over every matched pair: mean (MAE) and median,
//!   and the signed mean (positive: too big).

/// A true berry for scoring.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrueSphere {
    /// Centre, mm.
    pub centre: [f64; 3],
    /// Radius, mm.
    pub r: f64,
    /// Whether its centre is visible from the camera.
    pub visible: bool,
    /// The fraction of its image disc that is seen, 0–1.
    pub visible_fraction: f64,
}

/// The least fraction of its image disc seen for a berry to count as unoccluded.
pub const UNOCCLUDED_FRACTION: f64 = 0.95;

impl TrueSphere {
    /// Whether its centre is visible and at least [`UNOCCLUDED_FRACTION`] of it is seen.
    pub fn unoccluded(&self) -> bool {
        self.visible && self.visible_fraction >= UNOCCLUDED_FRACTION
    }
}

/// The score of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Score {
    /// Detections.
    pub detections: usize,
    /// True berries whose centre is visible.
    pub visible: usize,
    /// Detections matched to a visible-centre berry.
    pub matched_visible: usize,
    /// Detections matched to a berry whose centre is hidden.
    pub matched_hidden: usize,
    /// Unoccluded true berries ([`TrueSphere::unoccluded`]).
    pub unoccluded: usize,
    /// Detections matched to an unoccluded berry.
    pub matched_unoccluded: usize,
    /// Per true berry, in the order given: whether a detection matched it.
    pub matched: Vec<bool>,
    /// Per detection, in the order given: whether it matched a true berry.
    pub detection_matched: Vec<bool>,
    /// `|r_found − r_true|` per matched pair, mm.
    pub radius_errors: Vec<f64>,
    /// Signed mean radius error, mm.
    pub radius_bias_mm: Option<f64>,
}

impl Score {
    /// Matched / detections; `None` without detections.
    pub fn precision(&self) -> Option<f64> {
        (self.detections > 0)
            .then(|| (self.matched_visible + self.matched_hidden) as f64 / self.detections as f64)
    }

    /// Matched visible / visible; `None` without visible berries.
    pub fn recall(&self) -> Option<f64> {
        (self.visible > 0).then(|| self.matched_visible as f64 / self.visible as f64)
    }

    /// Matched unoccluded / unoccluded; `None` without unoccluded berries.
    pub fn recall_unoccluded(&self) -> Option<f64> {
        (self.unoccluded > 0).then(|| self.matched_unoccluded as f64 / self.unoccluded as f64)
    }

    /// Mean absolute radius error, mm.
    pub fn radius_mae_mm(&self) -> Option<f64> {
        (!self.radius_errors.is_empty())
            .then(|| self.radius_errors.iter().sum::<f64>() / self.radius_errors.len() as f64)
    }

    /// Median absolute radius error, mm.
    pub fn radius_median_mm(&self) -> Option<f64> {
        median(&self.radius_errors)
    }
}

/// The median of `v` (mean of the middle two for an even count), `None` if empty.
pub fn median(v: &[f64]) -> Option<f64> {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(s[n / 2]),
        _ => Some((s[n / 2 - 1] + s[n / 2]) / 2.0),
    }
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Scores `found` (centre, radius, mm) against `truth` (module docs).
pub fn score(found: &[([f64; 3], f64)], truth: &[TrueSphere]) -> Score {
    let mut det_used = vec![false; found.len()];
    let mut true_used = vec![false; truth.len()];
    let mut errors = Vec::new();
    let mut signed = Vec::new();
    let mut matched = [0usize; 2];
    let mut matched_unoccluded = 0;
    for (pass, want_visible) in [true, false].into_iter().enumerate() {
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (i, (c, _)) in found.iter().enumerate() {
            for (j, t) in truth.iter().enumerate() {
                let d = dist(c, &t.centre);
                if t.visible == want_visible && d <= t.r {
                    pairs.push((d, i, j));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (_, i, j) in pairs {
            if det_used[i] || true_used[j] {
                continue;
            }
            det_used[i] = true;
            true_used[j] = true;
            matched[pass] += 1;
            matched_unoccluded += usize::from(truth[j].unoccluded());
            let e = found[i].1 - truth[j].r;
            errors.push(e.abs());
            signed.push(e);
        }
    }
    Score {
        detections: found.len(),
        visible: truth.iter().filter(|t| t.visible).count(),
        matched_visible: matched[0],
        matched_hidden: matched[1],
        unoccluded: truth.iter().filter(|t| t.unoccluded()).count(),
        matched_unoccluded,
        radius_bias_mm: (!signed.is_empty())
            .then(|| signed.iter().sum::<f64>() / signed.len() as f64),
        matched: true_used,
        detection_matched: det_used,
        radius_errors: errors,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(x: f64, r: f64, visible: bool) -> TrueSphere {
        TrueSphere {
            centre: [x, 0.0, 400.0],
            r,
            visible,
            visible_fraction: if visible { 1.0 } else { 0.3 },
        }
    }

    #[test]
    fn nearest_pairs_match_once_and_the_rest_are_false_positives() {
        let truth = [t(0.0, 8.0, true), t(16.0, 8.0, true), t(40.0, 8.0, false)];
        let found = [
            ([1.0, 0.0, 402.0], 9.0),   // the first berry
            ([3.0, 0.0, 400.0], 7.0),   // also nearest the first, which is taken: none
            ([15.0, 0.0, 405.0], 8.5),  // the second berry
            ([41.0, 0.0, 400.0], 8.0),  // a berry with hidden centre: counts for precision
            ([100.0, 0.0, 400.0], 8.0), // nothing there
        ];
        let s = score(&found, &truth);
        assert_eq!((s.matched_visible, s.matched_hidden), (2, 1));
        assert_eq!(s.matched, [true, true, true]);
        assert_eq!(s.detection_matched, [true, false, true, true, false]);
        assert_eq!(s.precision(), Some(3.0 / 5.0));
        assert_eq!(s.recall(), Some(1.0));
        assert_eq!(s.recall_unoccluded(), Some(1.0));
        assert_eq!(s.radius_median_mm(), Some(0.5));
        assert!((s.radius_mae_mm().expect("matches") - 0.5).abs() < 1e-12);
        assert!((s.radius_bias_mm.expect("matches") - 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_centre_outside_the_true_radius_does_not_match() {
        let s = score(&[([0.0, 0.0, 409.0], 8.0)], &[t(0.0, 8.0, true)]);
        assert_eq!(s.matched_visible, 0);
        assert_eq!(s.precision(), Some(0.0));
        assert_eq!(s.recall(), Some(0.0));
        // A visible centre with most of the berry hidden counts for recall only.
        let partly = TrueSphere {
            visible_fraction: 0.6,
            ..t(0.0, 8.0, true)
        };
        let s = score(&[([0.0, 0.0, 401.0], 8.0)], &[partly, t(20.0, 8.0, true)]);
        assert_eq!((s.matched_visible, s.matched_unoccluded), (1, 0));
        assert_eq!((s.recall(), s.recall_unoccluded()), (Some(0.5), Some(0.0)));
        let none = score(&[], &[]);
        assert_eq!((none.precision(), none.recall()), (None, None));
        assert_eq!(median(&[3.0, 1.0, 2.0, 10.0]), Some(2.5));
    }
}

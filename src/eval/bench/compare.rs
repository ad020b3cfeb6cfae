//! Paired bootstrap comparisons. Owns: whether `unblock detail`'s defaults row is more real than
//! R without tolerance and than the DCC's spline by pose-speed FD and FID on the same clips, with
//! a 95 % interval of the *difference* ([`Comparison`]), and the pose-speed FD's own interval.
//!
//! One resample draws clip indices with replacement once and uses them for both rows and for the
//! real windows, so the clips' own spread, which dominates each row's interval, cancels from the
//! difference: "the intervals say so" means the difference's interval lies below 0. The
//! pose-speed FD pools per-frame features; each clip's moment sums are taken once, so a
//! resample's mean and covariance are sums over its clips rather than a pass over its frames.
//! Deterministic: the resamples come from a `ChaCha8Rng` seeded with the bench seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::clips::ClipGroup;
use super::evaluate::{par_map, RealSet, RowRun};
use super::sig3;
use crate::motion::metrics::{self, Matrix};

/// Resamples of every paired comparison and pose-speed FD interval.
pub const COMPARE_REPS: usize = 200;

/// The rows the defaults row is compared with (labels of Table 1).
pub const COMPARED_WITH: [&str; 2] = ["no-tolerance", "spline"];

/// The two distribution distances a comparison is made on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Distance {
    /// Fréchet distance of per-frame hip-frame positions and speeds (no learned encoder).
    #[serde(rename = "PS-FD")]
    PoseSpeed,
    /// Fréchet distance of the FID encoder's window embeddings.
    #[serde(rename = "FID")]
    Fid,
}

impl Distance {
    pub fn name(self) -> &'static str {
        match self {
            Distance::PoseSpeed => "PS-FD",
            Distance::Fid => "FID",
        }
    }
}

/// `ours` against `other` on one set of clips: the distances and the paired interval of
/// `ours − other`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// The content group; `None`: every clip.
    pub group: Option<ClipGroup>,
    pub clips: usize,
    pub ours: String,
    pub other: String,
    pub distance: Distance,
    pub ours_value: f64,
    pub other_value: f64,
    /// `ours_value − other_value`, and the 2.5th / 97.5th percentiles of its resamples.
    pub diff: f64,
    pub lo: f64,
    pub hi: f64,
}

impl Comparison {
    /// Lower (more real) with the whole interval below 0.
    pub fn wins(&self) -> bool {
        self.hi < 0.0
    }

    /// "wins", "loses" (interval above 0) or "tie" (it straddles 0).
    pub fn verdict(&self) -> &'static str {
        if self.wins() {
            "wins"
        } else if self.lo > 0.0 {
            "loses"
        } else {
            "tie"
        }
    }
}

/// Moment sums of a set of feature vectors: count, Σx and Σxxᵀ (upper triangle mirrored).
#[derive(Clone, Debug)]
struct Moments {
    n: f64,
    sum: Vec<f64>,
    outer: Vec<f64>,
}

impl Moments {
    fn zero(dim: usize) -> Moments {
        Moments { n: 0.0, sum: vec![0.0; dim], outer: vec![0.0; dim * dim] }
    }

    fn of(rows: &[Vec<f64>], dim: usize) -> Moments {
        let mut m = Moments::zero(dim);
        for r in rows {
            m.n += 1.0;
            for i in 0..dim {
                m.sum[i] += r[i];
                let (row, ri) = (&mut m.outer[i * dim..(i + 1) * dim], r[i]);
                for j in i..dim {
                    row[j] += ri * r[j];
                }
            }
        }
        m
    }

    fn add(&mut self, other: &Moments) {
        self.n += other.n;
        self.sum.iter_mut().zip(&other.sum).for_each(|(a, b)| *a += b);
        self.outer.iter_mut().zip(&other.outer).for_each(|(a, b)| *a += b);
    }

    /// Mean and unbiased covariance, as [`metrics::mean_cov`] gives them.
    fn mean_cov(&self) -> (Vec<f64>, Matrix) {
        let dim = self.sum.len();
        let mu: Vec<f64> = self.sum.iter().map(|s| s / self.n.max(1.0)).collect();
        let div = (self.n - 1.0).max(1.0);
        let mut cov = vec![vec![0.0; dim]; dim];
        for i in 0..dim {
            for j in i..dim {
                let c = (self.outer[i * dim + j] - self.n * mu[i] * mu[j]) / div;
                cov[i][j] = c;
                cov[j][i] = c;
            }
        }
        (mu, cov)
    }
}

/// [`metrics::frechet_distance`] from moment sums; NaN when either set is empty.
fn frechet(a: &Moments, b: &Moments) -> f64 {
    if a.n == 0.0 || b.n == 0.0 {
        return f64::NAN;
    }
    let ((ma, ca), (mb, cb)) = (a.mean_cov(), b.mean_cov());
    metrics::frechet_of_gaussians((&ma, &ca), (&mb, &cb))
}

/// Every clip's moment sums for one row (or the real windows), per distance.
struct ClipMoments {
    pose_speed: Vec<Moments>,
    fid: Vec<Moments>,
}

impl ClipMoments {
    fn new(pose_speed: &[&Vec<Vec<f64>>], emb: &[Vec<f64>]) -> ClipMoments {
        let ps_dim = pose_speed.iter().find_map(|c| c.first()).map_or(0, Vec::len);
        let emb_dim = emb.first().map_or(0, Vec::len);
        ClipMoments {
            pose_speed: pose_speed.iter().map(|c| Moments::of(c, ps_dim)).collect(),
            fid: emb.iter().map(|e| Moments::of(std::slice::from_ref(e), emb_dim)).collect(),
        }
    }

    fn of(&self, d: Distance) -> &[Moments] {
        match d {
            Distance::PoseSpeed => &self.pose_speed,
            Distance::Fid => &self.fid,
        }
    }

    /// The pooled moments of the clips `idx` (repeats count again).
    fn pooled(&self, d: Distance, idx: &[usize]) -> Moments {
        let clips = self.of(d);
        let mut m = Moments::zero(clips.first().map_or(0, |c| c.sum.len()));
        idx.iter().for_each(|&i| m.add(&clips[i]));
        m
    }
}

/// `COMPARE_REPS` resamples of `idx`, with replacement, from `seed`.
fn resamples(idx: &[usize], seed: u64) -> Vec<Vec<usize>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xC0_4D_A2_E5);
    (0..COMPARE_REPS).map(|_| (0..idx.len()).map(|_| idx[rng.gen_range(0..idx.len())]).collect()).collect()
}

/// The 2.5th and 97.5th percentiles of the finite values.
fn interval(values: &[f64]) -> (f64, f64) {
    let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if finite.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    (metrics::percentile(&finite, 2.5), metrics::percentile(&finite, 97.5))
}

/// The inputs every comparison reads: each row's clip moments and the real windows'.
pub(crate) struct Pools {
    labels: Vec<String>,
    rows: Vec<ClipMoments>,
    real: ClipMoments,
}

impl Pools {
    pub(crate) fn new(labels: Vec<String>, runs: &[RowRun], real: &RealSet, threads: usize) -> Pools {
        let rows = par_map(runs, threads, |run| {
            let ps: Vec<&Vec<Vec<f64>>> = run.clips.iter().map(|c| &c.scored.pose_speed).collect();
            ClipMoments::new(&ps, &run.emb)
        });
        let ps: Vec<&Vec<Vec<f64>>> = real.scored.iter().map(|s| &s.pose_speed).collect();
        Pools { labels, rows, real: ClipMoments::new(&ps, &real.emb) }
    }

    fn row(&self, label: &str) -> Option<&ClipMoments> {
        self.labels.iter().position(|l| l == label).map(|i| &self.rows[i])
    }

    /// 95 % bootstrap interval of a row's pose-speed FD over the clips `idx` (clips and real
    /// windows drawn together, as in [`Pools::compare`]).
    pub(crate) fn pose_speed_interval(&self, label: &str, idx: &[usize], seed: u64) -> (f64, f64) {
        let Some(row) = self.row(label) else { return (f64::NAN, f64::NAN) };
        let d = Distance::PoseSpeed;
        let values: Vec<f64> = resamples(idx, seed).iter().map(|s| frechet(&row.pooled(d, s), &self.real.pooled(d, s))).collect();
        interval(&values)
    }

    /// `ours` against each of `others` on the clips `idx`, by both distances; rows not run are
    /// left out.
    pub(crate) fn compare(&self, ours: &str, others: &[&str], idx: &[usize], group: Option<ClipGroup>, seed: u64) -> Vec<Comparison> {
        let Some(a) = self.row(ours) else { return Vec::new() };
        let draws = resamples(idx, seed);
        let mut out = Vec::new();
        for d in [Distance::PoseSpeed, Distance::Fid] {
            let real_full = self.real.pooled(d, idx);
            let real_draws: Vec<Moments> = draws.iter().map(|s| self.real.pooled(d, s)).collect();
            let a_value = frechet(&a.pooled(d, idx), &real_full);
            let a_draws: Vec<f64> = draws.iter().zip(&real_draws).map(|(s, r)| frechet(&a.pooled(d, s), r)).collect();
            for &other in others {
                let Some(b) = self.row(other) else { continue };
                let b_value = frechet(&b.pooled(d, idx), &real_full);
                let diffs: Vec<f64> =
                    draws.iter().zip(&real_draws).zip(&a_draws).map(|((s, r), av)| av - frechet(&b.pooled(d, s), r)).collect();
                let (lo, hi) = interval(&diffs);
                out.push(Comparison {
                    group,
                    clips: idx.len(),
                    ours: ours.to_string(),
                    other: other.to_string(),
                    distance: d,
                    ours_value: a_value,
                    other_value: b_value,
                    diff: a_value - b_value,
                    lo,
                    hi,
                });
            }
        }
        out
    }
}

/// The comparisons as a markdown table, one line per set of clips, distance and other row.
pub fn comparisons_markdown(comparisons: &[Comparison]) -> String {
    let Some(first) = comparisons.first() else { return String::new() };
    let mut s = format!(
        "## {} against no-tolerance and the spline (paired bootstrap, {COMPARE_REPS} resamples)\n\n\
         Δ = {} − other; it wins where the whole 95 % interval of Δ is below 0.\n\n\
         | clips | distance | other | {} | other | Δ [95% CI] | |\n|---|---|---|---|---|---|---|\n",
        first.ours, first.ours, first.ours
    );
    for c in comparisons {
        let clips = match c.group {
            Some(g) => format!("{g} ({})", c.clips),
            None => format!("all ({})", c.clips),
        };
        s.push_str(&format!(
            "| {clips} | {} | {} | {} | {} | {} [{}, {}] | {} |\n",
            c.distance.name(),
            c.other,
            sig3(c.ours_value),
            sig3(c.other_value),
            sig3(c.diff),
            sig3(c.lo),
            sig3(c.hi),
            c.verdict()
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(seed: u64, n: usize, shift: f64) -> Vec<Vec<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| (0..3).map(|d| rng.gen_range(-1.0..1.0) + shift * d as f64).collect()).collect()
    }

    #[test]
    fn moments_give_the_frechet_distance_of_the_rows() {
        let (a, b) = (rows(1, 50, 0.0), rows(2, 70, 0.5));
        let got = frechet(&Moments::of(&a, 3), &Moments::of(&b, 3));
        let want = metrics::frechet_distance(&a, &b);
        assert!((got - want).abs() < 1e-9 * want.max(1.0), "{got} vs {want}");
        // Pooling clip by clip is pooling the rows.
        let mut pooled = Moments::of(&a[..20], 3);
        pooled.add(&Moments::of(&a[20..], 3));
        assert!((frechet(&pooled, &Moments::of(&b, 3)) - want).abs() < 1e-9 * want.max(1.0));
    }

    #[test]
    fn verdicts_read_the_interval() {
        let c = |lo: f64, hi: f64| Comparison {
            group: None,
            clips: 1,
            ours: "a".into(),
            other: "b".into(),
            distance: Distance::Fid,
            ours_value: 0.0,
            other_value: 0.0,
            diff: 0.5 * (lo + hi),
            lo,
            hi,
        };
        assert_eq!(c(-2.0, -0.1).verdict(), "wins");
        assert_eq!(c(-2.0, 0.1).verdict(), "tie");
        assert_eq!(c(0.1, 2.0).verdict(), "loses");
    }
}

//! The loop's statistics, independent of any simulator: the chi-square distribution (CDF and
//! quantiles through the regularized incomplete gamma function), weighted least-squares
//! amplitudes, leave-one-out chi^2 reductions, the best-of-K null distribution by Monte Carlo,
//! cosine similarity of signatures, the pooled model scatter and the error figures.
//!
//! Weights are `w_i = 1 / sigma_i^2` with `sigma_i^2 = sigma_meas,i^2 + sigma_model,i^2`, so
//! newtons and kilopascals never mix unweighted: every sum here is dimensionless.

use crate::scenario::rng::Rng;

const EPS: f64 = 1e-15;
const TINY: f64 = 1e-300;

/// ln Gamma(x) for x > 0 (Lanczos, g = 7, 9 terms; relative error about 1e-15).
pub fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Gamma(x) Gamma(1 - x) = pi / sin(pi x).
        let s = (std::f64::consts::PI * x).sin();
        return std::f64::consts::PI.ln() - s.abs().ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// The regularized incomplete gamma functions (P(a, x), Q(a, x)) = lower and upper, for
/// a > 0, x >= 0: the series below a + 1, Lentz's continued fraction above.
pub fn regularized_gamma(a: f64, x: f64) -> (f64, f64) {
    if a.is_nan() || a <= 0.0 || x.is_nan() {
        return (f64::NAN, f64::NAN);
    }
    if x <= 0.0 {
        return (0.0, 1.0);
    }
    if x.is_infinite() {
        return (1.0, 0.0);
    }
    let log_prefix = -x + a * x.ln() - ln_gamma(a);
    if x < a + 1.0 {
        let mut term = 1.0 / a;
        let mut sum = term;
        for n in 1..10_000 {
            term *= x / (a + n as f64);
            sum += term;
            if term.abs() < sum.abs() * EPS {
                break;
            }
        }
        let p = (sum.ln() + log_prefix).exp().min(1.0);
        (p, 1.0 - p)
    } else {
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / TINY;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..10_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < TINY {
                d = TINY;
            }
            c = b + an / c;
            if c.abs() < TINY {
                c = TINY;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < EPS {
                break;
            }
        }
        let q = (h.ln() + log_prefix).exp().min(1.0);
        (1.0 - q, q)
    }
}

/// P(X <= x) for X chi-square with `dof` degrees of freedom.
pub fn chi2_cdf(x: f64, dof: f64) -> f64 {
    regularized_gamma(0.5 * dof, 0.5 * x).0
}

/// P(X > x) for X chi-square with `dof` degrees of freedom (accurate in the far tail).
pub fn chi2_sf(x: f64, dof: f64) -> f64 {
    regularized_gamma(0.5 * dof, 0.5 * x).1
}

/// The `p` quantile of the chi-square distribution with `dof` degrees of freedom: the x with
/// P(X <= x) = p (bisection on the CDF, or on the upper tail for p > 0.5).
pub fn chi2_quantile(p: f64, dof: f64) -> f64 {
    if !(p > 0.0 && p < 1.0 && dof > 0.0) {
        return if p <= 0.0 && dof > 0.0 {
            0.0
        } else if p >= 1.0 && dof > 0.0 {
            f64::INFINITY
        } else {
            f64::NAN
        };
    }
    // below(x): the quantile lies above x.
    let below = |x: f64| {
        if p > 0.5 {
            chi2_sf(x, dof) > 1.0 - p
        } else {
            chi2_cdf(x, dof) < p
        }
    };
    let mut lo = 0.0;
    let mut hi = dof.max(1.0) * 2.0 + 10.0;
    while below(hi) {
        lo = hi;
        hi *= 2.0;
    }
    for _ in 0..300 {
        let mid = 0.5 * (lo + hi);
        if below(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-13 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// chi^2 = sum w_i r_i^2.
pub fn chi2(r: &[f64], w: &[f64]) -> f64 {
    r.iter().zip(w).map(|(r, w)| w * r * r).sum()
}

/// The weights 1 / sigma_i^2 of the total sigmas; None when a sigma is not positive and finite.
pub fn weights(sigma: &[f64]) -> Option<Vec<f64>> {
    sigma
        .iter()
        .map(|&s| (s > 0.0 && s.is_finite()).then(|| 1.0 / (s * s)))
        .collect()
}

/// Weighted least-squares amplitude of a signature `s` (response per unit magnitude) in the
/// residual `r`: the A minimising sum w (r - A s)^2, clamped to `bounds` (the effect's valid
/// range; the clamped A is the constrained optimum, chi^2 being a parabola in A). None when
/// the signature is zero at every point.
pub fn wls_amplitude(r: &[f64], s: &[f64], w: &[f64], bounds: (f64, f64)) -> Option<f64> {
    let sss: f64 = s.iter().zip(w).map(|(s, w)| w * s * s).sum();
    if sss.is_nan() || sss <= 0.0 {
        return None;
    }
    let srs: f64 = r.iter().zip(s).zip(w).map(|((r, s), w)| w * r * s).sum();
    Some((srs / sss).clamp(bounds.0, bounds.1))
}

/// chi^2 reduction of the residual by the amplitude-fitted signature: sum w r^2 - sum w (r -
/// A s)^2 (A from [`wls_amplitude`]; 0 for a zero signature).
pub fn chi2_reduction(r: &[f64], s: &[f64], w: &[f64], bounds: (f64, f64)) -> f64 {
    match wls_amplitude(r, s, w, bounds) {
        None => 0.0,
        Some(a) => {
            let after: f64 = r
                .iter()
                .zip(s)
                .zip(w)
                .map(|((r, s), w)| w * (r - a * s).powi(2))
                .sum();
            chi2(r, w) - after
        }
    }
}

/// Leave-one-out reduction of chi^2: sum_j w_j r_j^2 - sum_j w_j (r_j - A_(-j) s_j)^2, where
/// A_(-j) is the clamped amplitude fitted without point j. It rewards a signature for
/// predicting points it was not fitted to, so an effect that only fits noise scores <= 0.
pub fn loo_score(r: &[f64], s: &[f64], w: &[f64], bounds: (f64, f64)) -> f64 {
    let sss: f64 = s.iter().zip(w).map(|(s, w)| w * s * s).sum();
    let srs: f64 = r.iter().zip(s).zip(w).map(|((r, s), w)| w * r * s).sum();
    let mut before = 0.0;
    let mut after = 0.0;
    for j in 0..r.len() {
        let ss = sss - w[j] * s[j] * s[j];
        let a = if ss > 1e-12 * sss.abs() && ss > 0.0 {
            ((srs - w[j] * s[j] * r[j]) / ss).clamp(bounds.0, bounds.1)
        } else {
            0.0
        };
        before += w[j] * r[j] * r[j];
        after += w[j] * (r[j] - a * s[j]).powi(2);
    }
    before - after
}

/// Weighted cosine of two signatures, sum w a b / sqrt(sum w a^2 sum w b^2) (0 when either is
/// zero): the weights make it independent of units.
pub fn weighted_cosine(a: &[f64], b: &[f64], w: &[f64]) -> f64 {
    let mut ab = 0.0;
    let mut aa = 0.0;
    let mut bb = 0.0;
    for ((a, b), w) in a.iter().zip(b).zip(w) {
        ab += w * a * b;
        aa += w * a * a;
        bb += w * b * b;
    }
    if aa > 0.0 && bb > 0.0 {
        (ab / (aa * bb).sqrt()).clamp(-1.0, 1.0)
    } else {
        0.0
    }
}

/// A standard normal deviate (Box-Muller on the crate's seeded generator).
pub fn gaussian(rng: &mut Rng) -> f64 {
    let u1 = 1.0 - rng.uniform(); // (0, 1]
    let u2 = rng.uniform();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// Linear-interpolated quantile `q` in [0, 1] of ascending `sorted` values.
pub fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let x = q.clamp(0.0, 1.0) * (n - 1) as f64;
            let k = (x.floor() as usize).min(n - 2);
            let f = x - k as f64;
            sorted[k] * (1.0 - f) + sorted[k + 1] * f
        }
    }
}

/// The distribution of the best leave-one-out score over K candidate signatures on residuals
/// that are pure noise with the data's own sigmas: the yardstick that corrects a winner for
/// having tried K effects.
#[derive(Clone, Debug, PartialEq)]
pub struct NullDistribution {
    /// Best-of-K scores of each draw, ascending.
    pub best: Vec<f64>,
    /// Number of candidates K.
    pub candidates: usize,
    /// Seed of the draws.
    pub seed: u64,
}

impl NullDistribution {
    /// `draws` residual vectors r_i = sigma_i z_i (z standard normal, seeded), each scored by
    /// [`loo_score`] against every `(signature, bounds)` and the best kept.
    pub fn simulate(
        signatures: &[(Vec<f64>, (f64, f64))],
        sigma: &[f64],
        draws: usize,
        seed: u64,
    ) -> Self {
        let w: Vec<f64> = sigma.iter().map(|s| 1.0 / (s * s)).collect();
        Self::simulate_correlated(signatures, &w, sigma, &[], draws, seed)
    }

    /// As [`NullDistribution::simulate`], with residuals r_i = sd_i z_i + sum_s g_s m_s,i
    /// (z, g standard normal, seeded): an independent part of sd `independent` and a part
    /// correlated across the points, one vector `modes[s]` per packing seed; scored with the
    /// weights `w` (1 / the total variance).
    pub fn simulate_correlated(
        signatures: &[(Vec<f64>, (f64, f64))],
        w: &[f64],
        independent: &[f64],
        modes: &[Vec<f64>],
        draws: usize,
        seed: u64,
    ) -> Self {
        let mut rng = Rng::new(seed);
        let mut r = vec![0.0; independent.len()];
        let mut best = Vec::with_capacity(draws);
        for _ in 0..draws {
            for (ri, s) in r.iter_mut().zip(independent) {
                *ri = s * gaussian(&mut rng);
            }
            for m in modes {
                let g = gaussian(&mut rng);
                for (ri, x) in r.iter_mut().zip(m) {
                    *ri += g * x;
                }
            }
            let b = signatures
                .iter()
                .map(|(sig, bounds)| loo_score(&r, sig, w, *bounds))
                .fold(f64::NEG_INFINITY, f64::max);
            best.push(if b.is_finite() { b } else { 0.0 });
        }
        best.sort_by(f64::total_cmp);
        NullDistribution {
            best,
            candidates: signatures.len(),
            seed,
        }
    }

    /// The more demanding of two nulls of the same size at every quantile (the sorted
    /// draws' element-wise maximum): its quantiles are the larger of the two, its p-values at
    /// least the larger.
    pub fn at_least(mut self, other: &NullDistribution) -> Self {
        for (a, b) in self.best.iter_mut().zip(&other.best) {
            *a = a.max(*b);
        }
        self
    }

    /// Quantile `q` of the best-of-K score (q = 0.99 is the winner's bar).
    pub fn quantile(&self, q: f64) -> f64 {
        quantile_sorted(&self.best, q)
    }

    /// Family-wise p-value of a score: (1 + #draws whose best >= score) / (1 + draws).
    pub fn p_value(&self, score: f64) -> f64 {
        let above = self.best.len() - self.best.partition_point(|b| *b < score);
        (1 + above) as f64 / (1 + self.best.len()) as f64
    }
}

/// How the model's scatter over packing seeds is pooled for one observable.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ScatterModel {
    /// sd proportional to the mean (forces and cone index scale with their value): sd_rel
    /// [-] = sqrt(mean_i (s_i / mean_i)^2).
    Relative {
        /// Pooled relative sd of one run [-].
        sd_rel: f64,
    },
    /// One sd for all points, where the means change sign or touch zero: sqrt(mean s_i^2).
    Absolute {
        /// Pooled sd of one run, in the observable's unit.
        sd: f64,
    },
    /// A floor plus a part proportional to the mean: sd^2 = sd_abs^2 + (sd_rel mean)^2, for
    /// forces whose scatter does not vanish with the mean (a shallow tool working a few
    /// particles: its relative scatter is far larger than a deep one's).
    Combined {
        /// The floor, in the observable's unit.
        sd_abs: f64,
        /// The part proportional to the mean [-].
        sd_rel: f64,
    },
}

impl ScatterModel {
    /// Pool per-point sds `sds` (between seeds, one run each) about their `means`.
    ///
    /// With at least three points whose |mean| differ, the variance is fitted as
    /// `a + b mean^2` (a, b >= 0) by least squares reweighted by 1 / (a + b mean^2)^2 (a
    /// sample variance's own variance grows with the square of its expectation); an a or b of
    /// zero gives the relative or the absolute model. Otherwise (or when that fit has no
    /// positive variance): the relative model where the means keep one sign, the absolute one
    /// where they change sign or touch zero.
    pub fn pool(means: &[f64], sds: &[f64]) -> Self {
        if let Some(m) = Self::fit_combined(means, sds) {
            return m;
        }
        let n = means.len().max(1) as f64;
        let same_sign = means.iter().all(|m| *m > 0.0) || means.iter().all(|m| *m < 0.0);
        if same_sign && !means.is_empty() {
            let v: f64 = means
                .iter()
                .zip(sds)
                .map(|(m, s)| (s / m).powi(2))
                .sum::<f64>()
                / n;
            ScatterModel::Relative { sd_rel: v.sqrt() }
        } else {
            let v: f64 = sds.iter().map(|s| s * s).sum::<f64>() / n;
            ScatterModel::Absolute { sd: v.sqrt() }
        }
    }

    /// The reweighted least-squares fit of `var = a + b mean^2` (see [`ScatterModel::pool`]).
    fn fit_combined(means: &[f64], sds: &[f64]) -> Option<Self> {
        let pts: Vec<(f64, f64)> = means
            .iter()
            .zip(sds)
            .filter(|(m, s)| m.is_finite() && s.is_finite())
            .map(|(m, s)| (m * m, s * s))
            .collect();
        let (lo, hi) = pts.iter().fold((f64::INFINITY, 0.0f64), |(l, h), p| {
            (l.min(p.0), h.max(p.0))
        });
        if pts.len() < 3 || hi <= 0.0 || hi - lo <= 1e-9 * hi {
            return None;
        }
        let mut w = vec![1.0; pts.len()];
        let (mut a, mut b) = (0.0, 0.0);
        for _ in 0..8 {
            let (mut sw, mut sx, mut sxx, mut sy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for (&(x, y), &wi) in pts.iter().zip(&w) {
                sw += wi;
                sx += wi * x;
                sxx += wi * x * x;
                sy += wi * y;
                sxy += wi * x * y;
            }
            let det = sw * sxx - sx * sx;
            (a, b) = if det > 0.0 {
                ((sy * sxx - sx * sxy) / det, (sw * sxy - sx * sy) / det)
            } else {
                (-1.0, -1.0)
            };
            if a < 0.0 || b < 0.0 {
                // The better of the two one-parameter fits.
                let b_only = (sxy / sxx).max(0.0);
                let a_only = (sy / sw).max(0.0);
                let sse = |a: f64, b: f64| -> f64 {
                    pts.iter()
                        .zip(&w)
                        .map(|(&(x, y), &wi)| wi * (y - a - b * x).powi(2))
                        .sum()
                };
                (a, b) = if sse(0.0, b_only) <= sse(a_only, 0.0) {
                    (0.0, b_only)
                } else {
                    (a_only, 0.0)
                };
            }
            let floor = 1e-12 * (a + b * hi).max(f64::MIN_POSITIVE);
            for (wi, &(x, _)) in w.iter_mut().zip(&pts) {
                *wi = 1.0 / (a + b * x).max(floor).powi(2);
            }
        }
        if !(a.is_finite() && b.is_finite()) || a + b * lo <= 0.0 {
            return None;
        }
        Some(if a == 0.0 {
            ScatterModel::Relative { sd_rel: b.sqrt() }
        } else if b == 0.0 {
            ScatterModel::Absolute { sd: a.sqrt() }
        } else {
            ScatterModel::Combined {
                sd_abs: a.sqrt(),
                sd_rel: b.sqrt(),
            }
        })
    }

    /// The sd of one run whose mean is `mean`.
    pub fn sd_at(&self, mean: f64) -> f64 {
        match *self {
            ScatterModel::Relative { sd_rel } => sd_rel * mean.abs(),
            ScatterModel::Absolute { sd } => sd,
            ScatterModel::Combined { sd_abs, sd_rel } => sd_abs.hypot(sd_rel * mean),
        }
    }
}

/// Mean and sample sd (n - 1; 0 for one value) of values.
pub fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let m = v.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return (m, 0.0);
    }
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64;
    (m, var.sqrt())
}

/// The worst point of a set.
#[derive(Clone, Debug, PartialEq)]
pub struct WorstPoint {
    /// Index into the slices given.
    pub index: usize,
    /// measured - simulated, in the point's unit.
    pub residual: f64,
    /// Residual relative to |measured| [%] (None when measured is 0).
    pub relative_error_pct: Option<f64>,
}

/// Error figures of simulated against measured values.
#[derive(Clone, Debug, PartialEq)]
pub struct ErrorMetrics {
    /// Number of points.
    pub n: usize,
    /// Mean absolute percentage error [%] over points with measured != 0.
    pub mape_pct: Option<f64>,
    /// Weighted absolute percentage error [%]: sum |measured - simulated| / sum |measured|.
    /// Unlike the MAPE it is not blown up by a point measured near zero; None when the
    /// points mix units or every measured value is 0.
    pub wape_pct: Option<f64>,
    /// Root-mean-square residual in `unit` (None when the points mix units or there are none).
    pub rmse: Option<f64>,
    /// The unit of `rmse`.
    pub unit: Option<String>,
    /// The point with the largest |relative error| (or |residual| where measured is 0).
    pub worst: Option<WorstPoint>,
}

/// The unit all of `units` share (None when they differ or there are none).
pub fn one_unit<'a>(units: &[&'a str]) -> Option<&'a str> {
    units
        .first()
        .copied()
        .filter(|u| units.iter().all(|x| x == u))
}

/// MAPE, RMSE and the worst point of `simulated` against `measured`, with each point's unit.
pub fn error_metrics(measured: &[f64], simulated: &[f64], units: &[&str]) -> ErrorMetrics {
    let n = measured.len();
    let mut ape = Vec::new();
    let mut sq = 0.0;
    let (mut abs_r, mut abs_m) = (0.0, 0.0);
    let mut worst: Option<(bool, f64, usize)> = None;
    for i in 0..n {
        let r = measured[i] - simulated[i];
        sq += r * r;
        abs_r += r.abs();
        abs_m += measured[i].abs();
        let rel = (measured[i] != 0.0).then(|| 100.0 * r / measured[i].abs());
        if let Some(x) = rel {
            ape.push(x.abs());
        }
        // Relative errors rank first; a point measured as 0 ranks by its residual only when
        // no point has a relative error.
        let key = (rel.is_some(), rel.unwrap_or(r).abs());
        if worst.is_none_or(|(h, k, _)| key > (h, k)) {
            worst = Some((key.0, key.1, i));
        }
    }
    let worst = worst.map(|(_, _, i)| {
        let r = measured[i] - simulated[i];
        WorstPoint {
            index: i,
            residual: r,
            relative_error_pct: (measured[i] != 0.0).then(|| 100.0 * r / measured[i].abs()),
        }
    });
    let one_unit = one_unit(units);
    ErrorMetrics {
        n,
        mape_pct: (!ape.is_empty()).then(|| ape.iter().sum::<f64>() / ape.len() as f64),
        wape_pct: (one_unit.is_some() && abs_m > 0.0).then(|| 100.0 * abs_r / abs_m),
        rmse: (n > 0 && one_unit.is_some()).then(|| (sq / n as f64).sqrt()),
        unit: one_unit.map(|u| u.to_string()),
        worst,
    }
}

/// Least-squares parabola y = c0 + c1 x + c2 x^2 through at least three points with at least
/// three distinct x (None otherwise); solved about the mean x for conditioning.
pub fn fit_parabola(points: &[(f64, f64)]) -> Option<[f64; 3]> {
    let mut xs: Vec<f64> = points.iter().map(|p| p.0).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    if xs.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let xm = points.iter().map(|p| p.0).sum::<f64>() / n;
    let scale = points
        .iter()
        .map(|p| (p.0 - xm).abs())
        .fold(0.0, f64::max)
        .max(TINY);
    // Normal equations in u = (x - xm) / scale.
    let mut m = [[0.0f64; 3]; 3];
    let mut rhs = [0.0f64; 3];
    for &(x, y) in points {
        let u = (x - xm) / scale;
        let basis = [1.0, u, u * u];
        for i in 0..3 {
            rhs[i] += basis[i] * y;
            for j in 0..3 {
                m[i][j] += basis[i] * basis[j];
            }
        }
    }
    let b = solve3(m, rhs)?;
    // Back to x: y = b0 + b1 (x - xm)/s + b2 (x - xm)^2 / s^2.
    let (b1, b2) = (b[1] / scale, b[2] / (scale * scale));
    Some([b[0] - b1 * xm + b2 * xm * xm, b1 - 2.0 * b2 * xm, b2])
}

fn solve3(mut a: [[f64; 3]; 3], mut b: [f64; 3]) -> Option<[f64; 3]> {
    for col in 0..3 {
        let piv = (col..3).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() < 1e-14 {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        let pivot = a[col];
        for row in col + 1..3 {
            let f = a[row][col] / pivot[col];
            for (x, p) in a[row].iter_mut().zip(pivot).skip(col) {
                *x -= f * p;
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 3];
    for row in (0..3).rev() {
        let s: f64 = (row + 1..3).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A point measured near zero blows the MAPE up; the WAPE stays the share of the total.
    #[test]
    fn wape_is_not_blown_up_by_a_point_measured_near_zero() {
        let measured = [0.01, 10.0, 20.0];
        let simulated = [1.01, 9.0, 21.0];
        let e = error_metrics(&measured, &simulated, &["N", "N", "N"]);
        // MAPE: (10000 + 10 + 5) / 3 %; WAPE: 3 / 30.01.
        assert!((e.mape_pct.unwrap() - 10015.0 / 3.0).abs() < 1e-9);
        assert!((e.wape_pct.unwrap() - 300.0 / 30.01).abs() < 1e-9);
        assert!((e.rmse.unwrap() - 1.0).abs() < 1e-12);
        // Mixed units: neither a WAPE nor an RMSE.
        let e = error_metrics(&measured, &simulated, &["N", "kPa", "N"]);
        assert!(e.wape_pct.is_none() && e.rmse.is_none());
        assert!(error_metrics(&[0.0], &[1.0], &["N"]).wape_pct.is_none());
    }

    #[test]
    fn ln_gamma_matches_factorials_and_sqrt_pi() {
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-13);
        assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-13);
        assert!((ln_gamma(100.0) - 359.134_205_369_575_4).abs() < 1e-9);
    }

    #[test]
    fn chi2_quantiles_match_tables() {
        // (p, dof, tabulated quantile), e.g. Abramowitz & Stegun table 26.8.
        let table = [
            (0.95, 1.0, 3.841),
            (0.99, 1.0, 6.635),
            (0.95, 2.0, 5.991),
            (0.99, 2.0, 9.210),
            (0.95, 5.0, 11.070),
            (0.99, 5.0, 15.086),
            (0.05, 10.0, 3.940),
            (0.50, 10.0, 9.342),
            (0.95, 10.0, 18.307),
            (0.99, 10.0, 23.209),
            (0.95, 20.0, 31.410),
            (0.99, 20.0, 37.566),
            (0.99, 30.0, 50.892),
            (0.95, 100.0, 124.342),
        ];
        for (p, k, q) in table {
            let got = chi2_quantile(p, k);
            assert!((got - q).abs() < 6e-4, "chi2_{p}({k}) = {got}, table {q}");
            assert!((chi2_cdf(got, k) - p).abs() < 1e-9);
        }
    }

    #[test]
    fn chi2_cdf_closed_forms() {
        for x in [0.1, 1.0, 3.0, 10.0, 40.0] {
            assert!((chi2_cdf(x, 2.0) - (1.0 - (-x / 2.0).exp())).abs() < 1e-13);
        }
        assert!((chi2_cdf(1.0, 1.0) - 0.682_689_492_137_085_9).abs() < 1e-12);
        assert!((chi2_sf(100.0, 2.0) - (-50f64).exp()).abs() < 1e-30);
    }

    #[test]
    fn loo_score_of_a_true_signature_is_large_and_of_noise_small() {
        let s: Vec<f64> = (0..10).map(|i| 1.0 + i as f64).collect();
        let w = vec![1.0; 10];
        let r: Vec<f64> = s.iter().map(|x| 3.0 * x).collect();
        let full = chi2(&r, &w);
        assert!((loo_score(&r, &s, &w, (-10.0, 10.0)) - full).abs() < 1e-9);
        // Clamped to a range that excludes the true amplitude's sign: no gain.
        assert!(loo_score(&r, &s, &w, (-10.0, 0.0)) <= 0.0);
    }

    #[test]
    fn scatter_pool_fits_a_floor_plus_a_relative_part() {
        // sd^2 = 0.2^2 + (0.1 m)^2 exactly: the fit returns both (1e-9 relative).
        let means = [0.5, 1.0, 2.0, 4.0, 8.0];
        let sds: Vec<f64> = means.iter().map(|m: &f64| 0.2f64.hypot(0.1 * m)).collect();
        match ScatterModel::pool(&means, &sds) {
            ScatterModel::Combined { sd_abs, sd_rel } => {
                assert!((sd_abs - 0.2).abs() < 1e-9 * 0.2, "{sd_abs}");
                assert!((sd_rel - 0.1).abs() < 1e-9 * 0.1, "{sd_rel}");
            }
            m => panic!("expected a combined model, got {m:?}"),
        }
        // Purely proportional scatter comes back relative, a constant one absolute.
        let rel: Vec<f64> = means.iter().map(|m| 0.05 * m).collect();
        match ScatterModel::pool(&means, &rel) {
            ScatterModel::Relative { sd_rel } => assert!((sd_rel - 0.05).abs() < 1e-9),
            m => panic!("expected relative, got {m:?}"),
        }
        let abs = [0.3; 5];
        match ScatterModel::pool(&means, &abs) {
            ScatterModel::Absolute { sd } => assert!((sd - 0.3).abs() < 1e-9),
            m => panic!("expected absolute, got {m:?}"),
        }
        // Two points, or means of one size: the old rules (relative for one sign).
        match ScatterModel::pool(&[1.0, 2.0], &[0.1, 0.2]) {
            ScatterModel::Relative { sd_rel } => assert!((sd_rel - 0.1).abs() < 1e-12),
            m => panic!("expected relative, got {m:?}"),
        }
        match ScatterModel::pool(&[-1.0, 1.0, 1.0], &[0.2, 0.2, 0.2]) {
            ScatterModel::Absolute { sd } => assert!((sd - 0.2).abs() < 1e-12),
            m => panic!("expected absolute, got {m:?}"),
        }
        // The sd at a mean follows the model.
        let c = ScatterModel::Combined {
            sd_abs: 0.3,
            sd_rel: 0.4,
        };
        assert!((c.sd_at(-1.0) - 0.5).abs() < 1e-15);
    }

    #[test]
    fn parabola_recovers_coefficients() {
        let pts: Vec<(f64, f64)> = [1.0, 2.0, 4.0, 7.0]
            .iter()
            .map(|&x| (x, 2.0 - 3.0 * x + 0.5 * x * x))
            .collect();
        let c = fit_parabola(&pts).unwrap();
        assert!(
            (c[0] - 2.0).abs() < 1e-9 && (c[1] + 3.0).abs() < 1e-9 && (c[2] - 0.5).abs() < 1e-9
        );
    }
}

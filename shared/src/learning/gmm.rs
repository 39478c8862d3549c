//! Gaussian mixture models with full covariances, fitted by EM, and the BIC sweep that picks the
//! number of components.
//!
//! Numerics (the lessons of the field notes): the E-step takes `ln sum exp` with the maximum shifted
//! out, so points far from every component do not underflow to `-inf`; every M-step adds `reg_covar`
//! to the diagonal; EM stops when the relative change of the log-likelihood falls below `tol`.
//! Fitting happens on standardised data (each dimension shifted to zero mean and scaled to unit
//! variance), so one `reg_covar` suits seconds, metres and radians alike and k-means distances weigh
//! the dimensions evenly; the model is transformed back, and likelihoods and BIC are reported for the
//! original units. Initialisation is seeded k-means++ followed by Lloyd iterations (deterministic for
//! a seed), or equal-width bins of the first dimension (for time-indexed data).
//!
//! BIC = -2 ln L + p ln N with p = K D (D+1)/2 + K D + (K - 1) free parameters (full covariances, as
//! scikit-learn counts them).

use nalgebra::{SMatrix, SVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

const LN_2PI: f64 = 1.837_877_066_409_345_3;

/// How many other seeds [`pooled_runs`] tries for a run that ends degenerate.
const RETRIES: usize = 3;

#[derive(Debug, Clone, PartialEq, Error)]
pub enum GmmError {
    #[error("no data points to fit")]
    NoData,
    #[error("data point {0} is not finite")]
    NotFinite(usize),
    #[error("cannot fit {k} components to {n} points")]
    TooFewPoints { k: usize, n: usize },
    #[error("number of components must be at least 1")]
    ZeroComponents,
}

/// A mixture of `K` full-covariance Gaussians in `D` dimensions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gmm<const D: usize> {
    pub weights: Vec<f64>,
    pub means: Vec<SVector<f64, D>>,
    pub covariances: Vec<SMatrix<f64, D, D>>,
}

/// How EM starts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Init {
    /// k-means++ seeding with this seed, then Lloyd iterations, then one M-step on the hard labels.
    KMeans { seed: u64 },
    /// Equal-width bins of dimension 0 (time): the natural start for time-indexed trajectories.
    TimeBins,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EmOptions {
    pub max_iter: usize,
    /// Stop when |ln L - ln L_prev| <= tol * |ln L|.
    pub tol: f64,
    /// Added to every covariance diagonal (standardised units) at each M-step.
    pub reg_covar: f64,
    pub init: Init,
    pub kmeans_iter: usize,
    /// How much more dimension 0 (time) counts than each other dimension in the k-means start, in
    /// the standardised units EM works in (1: all alike). Above 1 the starting clusters are
    /// nearer to slices of time across all the series than to pieces of single series; EM then
    /// moves on from there. scikit-learn's k-means start, in the data's own units, is dominated by
    /// time (seconds against metres) for the same reason (docs/learning.md, "Set size").
    #[serde(default = "unit_weight")]
    pub kmeans_time_weight: f64,
}

fn unit_weight() -> f64 {
    1.0
}

impl Default for EmOptions {
    fn default() -> Self {
        Self {
            max_iter: 200,
            tol: 1e-6,
            reg_covar: 1e-6,
            init: Init::KMeans { seed: 7 },
            kmeans_iter: 20,
            kmeans_time_weight: 1.0,
        }
    }
}

/// A fitted model with its log-likelihood on the training data (original units).
#[derive(Debug, Clone, PartialEq)]
pub struct Fit<const D: usize> {
    pub gmm: Gmm<D>,
    pub log_likelihood: f64,
    pub iterations: usize,
    pub converged: bool,
    pub bic: f64,
}

/// The whole BIC curve and the model at its minimum.
#[derive(Debug, Clone, PartialEq)]
pub struct BicSweep<const D: usize> {
    /// `(K, BIC)` for K = 1..=kmax (fewer if there are fewer points than components).
    pub curve: Vec<(usize, f64)>,
    pub best_k: usize,
    pub best: Fit<D>,
}

/// Free parameters of a full-covariance mixture.
pub fn parameter_count(k: usize, d: usize) -> usize {
    k * d * (d + 1) / 2 + k * d + (k - 1)
}

impl<const D: usize> Gmm<D> {
    pub fn components(&self) -> usize {
        self.weights.len()
    }

    /// Total log-likelihood of `data` (max-shifted log-sum-exp per point).
    pub fn log_likelihood(&self, data: &[SVector<f64, D>]) -> f64 {
        let comps = Components::new(self, 0.0);
        let mut lp = vec![0.0; self.components()];
        data.iter().map(|x| comps.log_sum_exp(x, &mut lp)).sum()
    }

    /// Whether a component holds fewer than `D + 1` of the `n` points it was fitted on (its weight
    /// times `n`): fewer points than it takes to determine a full covariance, so only `reg_covar`
    /// keeps that covariance invertible, and EM has shrunk it onto those points (the classic
    /// singularity of maximum likelihood for mixtures). Its likelihood is an artefact, and in GMR
    /// it makes a spike as narrow in time as `reg_covar` allows.
    pub fn degenerate(&self, n: usize) -> bool {
        self.weights.iter().any(|w| (w * n as f64) < (D + 1) as f64)
    }

    /// Log density at one point.
    pub fn log_pdf(&self, x: &SVector<f64, D>) -> f64 {
        let comps = Components::new(self, 0.0);
        let mut lp = vec![0.0; self.components()];
        comps.log_sum_exp(x, &mut lp)
    }

    /// The model of `x = m + s .* x'` when `self` models `x'`.
    fn unstandardise(&self, m: &SVector<f64, D>, s: &SVector<f64, D>) -> Gmm<D> {
        let sd = SMatrix::<f64, D, D>::from_diagonal(s);
        Gmm {
            weights: self.weights.clone(),
            means: self
                .means
                .iter()
                .map(|mu| m + mu.component_mul(s))
                .collect(),
            covariances: self.covariances.iter().map(|c| sd * c * sd).collect(),
        }
    }
}

/// Per-component constants of the E-step: inverse Cholesky factor and log normaliser.
struct Components<const D: usize> {
    /// `L^-1` (lower triangular), so the Mahalanobis distance is `|L^-1 (x - mu)|^2` without divisions.
    inv_l: Vec<SMatrix<f64, D, D>>,
    log_norm: Vec<f64>,
    means: Vec<SVector<f64, D>>,
}

impl<const D: usize> Components<D> {
    fn new(g: &Gmm<D>, reg: f64) -> Self {
        let mut inv_l = Vec::with_capacity(g.components());
        let mut log_norm = Vec::with_capacity(g.components());
        for (c, w) in g.covariances.iter().zip(&g.weights) {
            let l = cholesky_robust(c, reg);
            let logdet: f64 = (0..D).map(|i| l[(i, i)].ln()).sum::<f64>() * 2.0;
            inv_l.push(lower_inverse(&l));
            log_norm.push(w.max(f64::MIN_POSITIVE).ln() - 0.5 * (D as f64 * LN_2PI + logdet));
        }
        Self {
            inv_l,
            log_norm,
            means: g.means.clone(),
        }
    }

    /// Fills `lp[k] = exp(ln(alpha_k N(x; k)) - max)` and returns `(max, sum_k lp[k])`, so that
    /// `ln p(x) = max + ln(sum)` and the responsibilities are `lp[k] / sum`: the max-shifted
    /// log-sum-exp with one `exp` per component.
    #[inline]
    #[allow(clippy::needless_range_loop)] // k indexes four parallel per-component arrays
    fn shifted(&self, x: &SVector<f64, D>, lp: &mut [f64]) -> (f64, f64) {
        let mut max = f64::NEG_INFINITY;
        for k in 0..self.means.len() {
            let diff = x - self.means[k];
            let m = mahalanobis2(&self.inv_l[k], &diff);
            let v = self.log_norm[k] - 0.5 * m;
            lp[k] = v;
            if v > max {
                max = v;
            }
        }
        let mut sum = 0.0;
        for v in lp.iter_mut() {
            // A term below e^-40 = 4e-18 changes `sum` (at least 1: the maximum's own term) by less
            // than 4e-18 per component, and such a responsibility does not move the M-step; not
            // taking its `exp` saves EM most of its exponentials, which were most of its time
            // (far components, many in glibc's slow underflow path).
            let d = *v - max;
            *v = if d < -40.0 { 0.0 } else { d.exp() };
            sum += *v;
        }
        (max, sum)
    }

    #[inline]
    fn log_sum_exp(&self, x: &SVector<f64, D>, lp: &mut [f64]) -> f64 {
        let (max, sum) = self.shifted(x, lp);
        max + sum.ln()
    }
}

/// `|L^-1 d|^2` with the precomputed lower-triangular inverse factor.
#[inline]
fn mahalanobis2<const D: usize>(inv_l: &SMatrix<f64, D, D>, d: &SVector<f64, D>) -> f64 {
    let mut acc = 0.0;
    for i in 0..D {
        let mut y = 0.0;
        for j in 0..=i {
            y += inv_l[(i, j)] * d[j];
        }
        acc += y * y;
    }
    acc
}

/// Inverse of a lower-triangular matrix with a positive diagonal (forward substitution per column).
fn lower_inverse<const D: usize>(l: &SMatrix<f64, D, D>) -> SMatrix<f64, D, D> {
    let mut inv = SMatrix::<f64, D, D>::zeros();
    for c in 0..D {
        for i in c..D {
            let mut s = if i == c { 1.0 } else { 0.0 };
            for j in c..i {
                s -= l[(i, j)] * inv[(j, c)];
            }
            inv[(i, c)] = s / l[(i, i)];
        }
    }
    inv
}

/// Lower Cholesky factor of a symmetric matrix; if it is not positive definite, adds a growing ridge
/// until it is (a degenerate component must not stop the fit).
fn cholesky_robust<const D: usize>(c: &SMatrix<f64, D, D>, reg: f64) -> SMatrix<f64, D, D> {
    let mut ridge = reg.max(0.0);
    for _ in 0..30 {
        let m = c + SMatrix::<f64, D, D>::identity() * ridge;
        if let Some(ch) = m.cholesky() {
            return ch.l();
        }
        ridge = if ridge == 0.0 { 1e-12 } else { ridge * 10.0 };
    }
    SMatrix::<f64, D, D>::identity()
}

fn check<const D: usize>(data: &[SVector<f64, D>]) -> Result<(), GmmError> {
    if data.is_empty() {
        return Err(GmmError::NoData);
    }
    if let Some(i) = data.iter().position(|x| x.iter().any(|v| !v.is_finite())) {
        return Err(GmmError::NotFinite(i));
    }
    Ok(())
}

/// Mean and standard deviation per dimension (a zero deviation becomes 1: the dimension is constant).
fn standardiser<const D: usize>(data: &[SVector<f64, D>]) -> (SVector<f64, D>, SVector<f64, D>) {
    let n = data.len() as f64;
    let mean = data.iter().fold(SVector::<f64, D>::zeros(), |a, x| a + x) / n;
    let mut var = SVector::<f64, D>::zeros();
    for x in data {
        let d = x - mean;
        var += d.component_mul(&d);
    }
    let sd = (var / n).map(|v| if v > 1e-300 { v.sqrt() } else { 1.0 });
    (mean, sd)
}

/// Fits a `k`-component mixture to `data` by EM.
pub fn fit<const D: usize>(
    data: &[SVector<f64, D>],
    k: usize,
    opts: &EmOptions,
) -> Result<Fit<D>, GmmError> {
    check(data)?;
    let (m, s) = standardiser(data);
    let z: Vec<SVector<f64, D>> = data.iter().map(|x| (x - m).component_div(&s)).collect();
    fit_standardised(&z, k, opts, &m, &s)
}

fn fit_standardised<const D: usize>(
    z: &[SVector<f64, D>],
    k: usize,
    opts: &EmOptions,
    m: &SVector<f64, D>,
    s: &SVector<f64, D>,
) -> Result<Fit<D>, GmmError> {
    if k == 0 {
        return Err(GmmError::ZeroComponents);
    }
    let n = z.len();
    if n < k {
        return Err(GmmError::TooFewPoints { k, n });
    }
    let mut resp = initial_responsibilities(z, k, opts);
    let mut gmm = m_step(z, &resp, k, opts.reg_covar);
    let mut lp = vec![0.0; k];
    let mut prev = f64::NEG_INFINITY;
    let mut ll = f64::NEG_INFINITY;
    let mut converged = false;
    let mut iterations = 0;
    for it in 0..opts.max_iter.max(1) {
        iterations = it + 1;
        // E-step (also the log-likelihood of the current parameters).
        let comps = Components::new(&gmm, 0.0);
        ll = 0.0;
        for (i, x) in z.iter().enumerate() {
            let (max, sum) = comps.shifted(x, &mut lp);
            ll += max + sum.ln();
            let inv = 1.0 / sum;
            let row = &mut resp[i * k..(i + 1) * k];
            for (r, v) in row.iter_mut().zip(&lp) {
                *r = v * inv;
            }
        }
        if (ll - prev).abs() <= opts.tol * ll.abs() {
            converged = true;
            break;
        }
        prev = ll;
        gmm = m_step(z, &resp, k, opts.reg_covar);
    }
    let log_det_s: f64 = s.iter().map(|v| v.ln()).sum();
    let log_likelihood = ll - n as f64 * log_det_s;
    let bic = -2.0 * log_likelihood + parameter_count(k, D) as f64 * (n as f64).ln();
    Ok(Fit {
        gmm: gmm.unstandardise(m, s),
        log_likelihood,
        iterations,
        converged,
        bic,
    })
}

/// M-step from responsibilities (`resp[i * k + j]`), with `reg` added to every covariance diagonal.
fn m_step<const D: usize>(z: &[SVector<f64, D>], resp: &[f64], k: usize, reg: f64) -> Gmm<D> {
    let mut nk = vec![0.0; k];
    let mut sx = vec![SVector::<f64, D>::zeros(); k];
    let mut sxx = vec![SMatrix::<f64, D, D>::zeros(); k];
    for (i, x) in z.iter().enumerate() {
        let xxt = x * x.transpose();
        for j in 0..k {
            let r = resp[i * k + j];
            if r < 1e-300 {
                continue;
            }
            nk[j] += r;
            sx[j] += x * r;
            sxx[j] += xxt * r;
        }
    }
    let n = z.len() as f64;
    let mut weights = Vec::with_capacity(k);
    let mut means = Vec::with_capacity(k);
    let mut covariances = Vec::with_capacity(k);
    for j in 0..k {
        // An empty component keeps a tiny weight and a unit covariance at the data mean; EM may
        // revive it or leave it negligible.
        let w = nk[j].max(10.0 * f64::EPSILON);
        let mu = sx[j] / w;
        let mut c = sxx[j] / w - mu * mu.transpose();
        if nk[j] < 10.0 * f64::EPSILON {
            c = SMatrix::<f64, D, D>::identity();
        }
        c = (c + c.transpose()) * 0.5;
        for d in 0..D {
            c[(d, d)] += reg;
        }
        weights.push(w / n);
        means.push(mu);
        covariances.push(c);
    }
    let total: f64 = weights.iter().sum();
    weights.iter_mut().for_each(|w| *w /= total);
    Gmm {
        weights,
        means,
        covariances,
    }
}

/// One-hot responsibilities from the initialisation's hard labels.
fn initial_responsibilities<const D: usize>(
    z: &[SVector<f64, D>],
    k: usize,
    opts: &EmOptions,
) -> Vec<f64> {
    let labels = match opts.init {
        Init::TimeBins => time_bins(z, k),
        Init::KMeans { seed } => {
            let w = opts.kmeans_time_weight;
            let seed = seed.wrapping_add(k as u64);
            if w.is_finite() && w > 0.0 && w != 1.0 {
                let weighted: Vec<SVector<f64, D>> = z
                    .iter()
                    .map(|x| {
                        let mut y = *x;
                        y[0] *= w;
                        y
                    })
                    .collect();
                kmeans(&weighted, k, seed, opts.kmeans_iter)
            } else {
                kmeans(z, k, seed, opts.kmeans_iter)
            }
        }
    };
    let mut resp = vec![0.0; z.len() * k];
    for (i, l) in labels.iter().enumerate() {
        resp[i * k + l] = 1.0;
    }
    resp
}

fn time_bins<const D: usize>(z: &[SVector<f64, D>], k: usize) -> Vec<usize> {
    let (lo, hi) = z
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x[0]), b.max(x[0]))
        });
    let span = (hi - lo).max(1e-300);
    z.iter()
        .map(|x| (((x[0] - lo) / span * k as f64) as usize).min(k - 1))
        .collect()
}

/// k-means++ seeding, then Lloyd iterations; returns the labels.
fn kmeans<const D: usize>(z: &[SVector<f64, D>], k: usize, seed: u64, iters: usize) -> Vec<usize> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = z.len();
    let mut centres: Vec<SVector<f64, D>> = Vec::with_capacity(k);
    centres.push(z[rng.random_range(0..n)]);
    let mut d2: Vec<f64> = z.iter().map(|x| (x - centres[0]).norm_squared()).collect();
    while centres.len() < k {
        let total: f64 = d2.iter().sum();
        let next = if total <= 0.0 {
            rng.random_range(0..n)
        } else {
            let mut target = rng.random::<f64>() * total;
            let mut pick = n - 1;
            for (i, v) in d2.iter().enumerate() {
                target -= v;
                if target <= 0.0 {
                    pick = i;
                    break;
                }
            }
            pick
        };
        let c = z[next];
        centres.push(c);
        for (v, x) in d2.iter_mut().zip(z) {
            *v = v.min((x - c).norm_squared());
        }
    }
    let mut labels = vec![0usize; n];
    for it in 0..iters.max(1) {
        let mut changed = false;
        for (i, x) in z.iter().enumerate() {
            let mut best = (f64::INFINITY, 0);
            for (j, c) in centres.iter().enumerate() {
                let d = (x - c).norm_squared();
                if d < best.0 {
                    best = (d, j);
                }
            }
            if labels[i] != best.1 || it == 0 {
                changed |= labels[i] != best.1;
                labels[i] = best.1;
            }
        }
        if !changed && it > 0 {
            break;
        }
        let mut sums = vec![SVector::<f64, D>::zeros(); k];
        let mut counts = vec![0usize; k];
        for (x, &l) in z.iter().zip(&labels) {
            sums[l] += x;
            counts[l] += 1;
        }
        for j in 0..k {
            if counts[j] > 0 {
                centres[j] = sums[j] / counts[j] as f64;
            }
        }
    }
    labels
}

/// Fits K = 1..=kmax and keeps the whole BIC curve and the model with the smallest BIC among those
/// without a degenerate component ([`Gmm::degenerate`]; the curve keeps every K). The fits are
/// independent (each K has its own seed), so spreading them over `threads` worker threads gives the
/// same result as one thread.
pub fn bic_sweep<const D: usize>(
    data: &[SVector<f64, D>],
    kmax: usize,
    opts: &EmOptions,
    threads: usize,
) -> Result<BicSweep<D>, GmmError> {
    bic_sweep_scaled(data, 1.0, kmax, opts, threads)
}

/// [`bic_sweep`] for data that stand for `scale` times as many points drawn the same way: EM fits
/// the points as they are, and each fit's BIC is `-2 scale ln L + p ln(scale N)` (its
/// `log_likelihood` stays the points' own), the expectation of the BIC of the larger sample.
/// `scale` = 1 is [`bic_sweep`].
///
/// Why: BIC's penalty grows with `ln N` and the likelihood with `N`, so the K it picks depends on
/// how many points there are, not only on their distribution. A subsample of a large set (the
/// learner bounds the GMM's points, `LearnParams::gmm_max_points`) would otherwise get fewer
/// components than the whole set, and GMR's mean, linear within each component, would follow the
/// data more coarsely.
pub fn bic_sweep_scaled<const D: usize>(
    data: &[SVector<f64, D>],
    scale: f64,
    kmax: usize,
    opts: &EmOptions,
    threads: usize,
) -> Result<BicSweep<D>, GmmError> {
    check(data)?;
    let scale = if scale.is_finite() && scale > 0.0 {
        scale
    } else {
        1.0
    };
    if kmax == 0 {
        return Err(GmmError::ZeroComponents);
    }
    let kmax = kmax.min(data.len());
    let (m, s) = standardiser(data);
    let z: Vec<SVector<f64, D>> = data.iter().map(|x| (x - m).component_div(&s)).collect();
    let threads = threads.clamp(1, kmax);
    let mut fits: Vec<Option<Fit<D>>> = vec![None; kmax];
    if threads == 1 {
        for k in 1..=kmax {
            fits[k - 1] = Some(fit_standardised(&z, k, opts, &m, &s)?);
        }
    } else {
        let results: Vec<Vec<(usize, Result<Fit<D>, GmmError>)>> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..threads)
                .map(|w| {
                    let z = &z;
                    let (m, s) = (&m, &s);
                    // Largest K first, interleaved, so the workers finish at about the same time.
                    scope.spawn(move || {
                        (1..=kmax)
                            .rev()
                            .skip(w)
                            .step_by(threads)
                            .map(|k| (k, fit_standardised(z, k, opts, m, s)))
                            .collect::<Vec<_>>()
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_default())
                .collect()
        });
        for (k, r) in results.into_iter().flatten() {
            fits[k - 1] = Some(r?);
        }
    }
    let mut fits: Vec<Fit<D>> = fits.into_iter().flatten().collect();
    if fits.len() != kmax {
        return Err(GmmError::NoData);
    }
    if scale != 1.0 {
        let n = scale * data.len() as f64;
        for (i, f) in fits.iter_mut().enumerate() {
            f.bic = -2.0 * scale * f.log_likelihood + parameter_count(i + 1, D) as f64 * n.ln();
        }
    }
    let curve: Vec<(usize, f64)> = fits
        .iter()
        .enumerate()
        .map(|(i, f)| (i + 1, f.bic))
        .collect();
    // A fit with a degenerate component is not eligible (its likelihood is reg_covar's artefact,
    // and `scale` would multiply it).
    let (best_idx, _) =
        curve
            .iter()
            .enumerate()
            .fold((0, f64::INFINITY), |(bi, bv), (i, (_, v))| {
                if *v < bv && !fits[i].gmm.degenerate(data.len()) {
                    (i, *v)
                } else {
                    (bi, bv)
                }
            });
    let best = fits[best_idx].clone();
    Ok(BicSweep {
        curve,
        best_k: best_idx + 1,
        best,
    })
}

/// `iters` more EM iterations from `g` on `data` (its own standardisation), without the
/// initialisation or convergence test of [`fit`]: for a model found on a subsample, to move its
/// components to where the whole data put them.
pub fn refine<const D: usize>(
    data: &[SVector<f64, D>],
    g: &Gmm<D>,
    opts: &EmOptions,
    iters: usize,
) -> Result<Gmm<D>, GmmError> {
    check(data)?;
    let k = g.components();
    if k == 0 {
        return Err(GmmError::ZeroComponents);
    }
    let (m, s) = standardiser(data);
    let z: Vec<SVector<f64, D>> = data.iter().map(|x| (x - m).component_div(&s)).collect();
    let inv = s.map(|v| 1.0 / v);
    let di = SMatrix::<f64, D, D>::from_diagonal(&inv);
    let mut gz = Gmm {
        weights: g.weights.clone(),
        means: g
            .means
            .iter()
            .map(|mu| (mu - m).component_mul(&inv))
            .collect(),
        covariances: g.covariances.iter().map(|c| di * c * di).collect(),
    };
    let mut resp = vec![0.0; z.len() * k];
    let mut lp = vec![0.0; k];
    for _ in 0..iters {
        let comps = Components::new(&gz, 0.0);
        for (i, x) in z.iter().enumerate() {
            let (_, sum) = comps.shifted(x, &mut lp);
            let inv = 1.0 / sum;
            for (r, v) in resp[i * k..(i + 1) * k].iter_mut().zip(&lp) {
                *r = v * inv;
            }
        }
        gz = m_step(&z, &resp, k, opts.reg_covar);
    }
    Ok(gz.unstandardise(&m, &s))
}

/// Pools `runs` EM fits of `k` components into one mixture of `k * runs` components whose density is
/// the average of theirs (each run's weights divided by `runs`).
///
/// Why: EM reaches a different local optimum from each start, and where the data are several
/// trajectories each optimum places its component boundaries in time differently, so the GMR mean
/// of any one of them errs in its own places. Averaging the densities averages those errors out
/// (docs/learning.md, "Pooled EM runs"). Run 0 is `first` (the BIC sweep's model, already fitted);
/// run `r >= 1` starts from k-means++ with seed `seed + r * 2^32` (seed 0 under `Init::TimeBins`,
/// whose own start is the same every time), far from the `seed + K` the sweep itself uses; a run
/// that ends degenerate ([`Gmm::degenerate`]) is replaced by the run from seed
/// `seed + (r + runs) * 2^32`, then `r + 2 runs`, up to three times.
pub fn pooled_runs<const D: usize>(
    data: &[SVector<f64, D>],
    k: usize,
    opts: &EmOptions,
    first: &Gmm<D>,
    runs: usize,
) -> Result<Gmm<D>, GmmError> {
    pooled_runs_over(std::slice::from_ref(&data), k, opts, first, runs)
}

/// [`pooled_runs`] where run `r` fits `data[r % data.len()]` (`first` having been fitted on
/// `data[0]`): the runs can each see another sample of the same distribution, and the pooled
/// model then averages over the samples as well as over EM's optima.
pub fn pooled_runs_over<const D: usize, S: AsRef<[SVector<f64, D>]>>(
    data: &[S],
    k: usize,
    opts: &EmOptions,
    first: &Gmm<D>,
    runs: usize,
) -> Result<Gmm<D>, GmmError> {
    if runs <= 1 {
        return Ok(first.clone());
    }
    if data.is_empty() {
        return Err(GmmError::NoData);
    }
    let base = match opts.init {
        Init::KMeans { seed } => seed,
        Init::TimeBins => 0,
    };
    let mut prepared = Vec::with_capacity(data.len().min(runs));
    for d in data.iter().take(runs) {
        let d = d.as_ref();
        check(d)?;
        let (m, s) = standardiser(d);
        let z: Vec<SVector<f64, D>> = d.iter().map(|x| (x - m).component_div(&s)).collect();
        prepared.push((z, m, s));
    }
    let share = 1.0 / runs as f64;
    let mut pooled = Gmm {
        weights: Vec::with_capacity(k * runs),
        means: Vec::with_capacity(k * runs),
        covariances: Vec::with_capacity(k * runs),
    };
    let mut add = |g: &Gmm<D>| {
        pooled.weights.extend(g.weights.iter().map(|w| w * share));
        pooled.means.extend_from_slice(&g.means);
        pooled.covariances.extend_from_slice(&g.covariances);
    };
    add(first);
    for r in 1..runs {
        let (z, m, s) = &prepared[r % prepared.len()];
        // A degenerate run ([`Gmm::degenerate`]) is replaced by the run from the next unused seed
        // (`r + runs`, `r + 2 runs`, ...), at most `RETRIES` times; the last one is kept anyway.
        let mut g = None;
        for attempt in 0..=RETRIES {
            let o = EmOptions {
                init: Init::KMeans {
                    seed: base.wrapping_add(((r + attempt * runs) as u64) << 32),
                },
                ..*opts
            };
            let f = fit_standardised(z, k, &o, m, s)?.gmm;
            let done = !f.degenerate(z.len());
            g = Some(f);
            if done {
                break;
            }
        }
        if let Some(g) = g {
            add(&g);
        }
    }
    Ok(pooled)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};
    use rand_distr::{Distribution, StandardNormal};

    /// Samples from a 2-D mixture given by weights, means and Cholesky factors.
    fn sample_mixture(
        n: usize,
        comps: &[(f64, Vector2<f64>, Matrix2<f64>)],
        seed: u64,
    ) -> Vec<Vector2<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            let mut u: f64 = rng.random();
            let mut idx = comps.len() - 1;
            for (i, c) in comps.iter().enumerate() {
                if u < c.0 {
                    idx = i;
                    break;
                }
                u -= c.0;
            }
            let e = Vector2::new(
                StandardNormal.sample(&mut rng),
                StandardNormal.sample(&mut rng),
            );
            out.push(comps[idx].1 + comps[idx].2 * e);
        }
        out
    }

    fn three_components() -> Vec<(f64, Vector2<f64>, Matrix2<f64>)> {
        vec![
            (
                0.5,
                Vector2::new(0.0, 0.0),
                Matrix2::new(1.0, 0.0, 0.5, 0.5),
            ),
            (
                0.3,
                Vector2::new(6.0, 1.0),
                Matrix2::new(0.5, 0.0, -0.2, 0.8),
            ),
            (
                0.2,
                Vector2::new(2.0, 7.0),
                Matrix2::new(0.7, 0.0, 0.0, 0.3),
            ),
        ]
    }

    #[test]
    fn em_recovers_a_known_mixture() {
        let truth = three_components();
        let data = sample_mixture(6000, &truth, 1);
        let f = fit(&data, 3, &EmOptions::default()).unwrap();
        assert!(f.converged);
        for (w, mu, l) in &truth {
            // Match each true component to the nearest fitted mean.
            let j = (0..3)
                .min_by(|&a, &b| {
                    (f.gmm.means[a] - mu)
                        .norm()
                        .partial_cmp(&(f.gmm.means[b] - mu).norm())
                        .unwrap()
                })
                .unwrap();
            let cov = l * l.transpose();
            assert!(
                (f.gmm.weights[j] - w).abs() < 0.02,
                "weight {} vs {w}",
                f.gmm.weights[j]
            );
            assert!(
                (f.gmm.means[j] - mu).norm() < 0.06,
                "mean {} vs {mu}",
                f.gmm.means[j]
            );
            assert!(
                (f.gmm.covariances[j] - cov).norm() < 0.08,
                "cov {} vs {cov}",
                f.gmm.covariances[j]
            );
        }
    }

    #[test]
    fn bic_picks_the_true_number_of_components() {
        let data = sample_mixture(1500, &three_components(), 2);
        let sweep = bic_sweep(&data, 8, &EmOptions::default(), 2).unwrap();
        assert_eq!(sweep.curve.len(), 8);
        assert_eq!(sweep.best_k, 3, "curve {:?}", sweep.curve);
        // Same answer on one thread: the sweep is deterministic.
        let one = bic_sweep(&data, 8, &EmOptions::default(), 1).unwrap();
        assert_eq!(one.curve, sweep.curve);
    }

    #[test]
    fn bic_matches_the_formula() {
        let data = sample_mixture(500, &three_components(), 3);
        let f = fit(&data, 2, &EmOptions::default()).unwrap();
        let ll = f.gmm.log_likelihood(&data);
        assert!((ll - f.log_likelihood).abs() < 1e-6 * ll.abs());
        let p = parameter_count(2, 2) as f64;
        assert_eq!(parameter_count(2, 2), 11);
        assert!((f.bic - (-2.0 * ll + p * 500f64.ln())).abs() < 1e-6 * f.bic.abs());
    }

    #[test]
    fn far_points_do_not_underflow() {
        let g = Gmm::<2> {
            weights: vec![0.5, 0.5],
            means: vec![Vector2::new(0.0, 0.0), Vector2::new(1.0, 0.0)],
            covariances: vec![Matrix2::identity() * 1e-4, Matrix2::identity() * 1e-4],
        };
        let lp = g.log_pdf(&Vector2::new(100.0, 0.0));
        assert!(lp.is_finite() && lp < -1e7, "{lp}");
        // Closed form: the nearer component dominates.
        let expect = 0.5f64.ln() - LN_2PI - 0.5 * (1e-4f64 * 1e-4).ln() - 0.5 * 99.0 * 99.0 / 1e-4;
        assert!((lp - expect).abs() < 1e-6 * expect.abs());
    }

    #[test]
    fn pooled_runs_average_the_densities_of_independent_em_runs() {
        let data = sample_mixture(600, &three_components(), 4);
        let opts = EmOptions::default();
        let first = fit(&data, 6, &opts).unwrap().gmm;
        assert_eq!(pooled_runs(&data, 6, &opts, &first, 1).unwrap(), first);
        let pooled = pooled_runs(&data, 6, &opts, &first, 4).unwrap();
        assert_eq!(pooled.components(), 24);
        assert!((pooled.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // The runs, refitted one by one from the documented seeds: at 6 components on 3 clusters EM
        // has several optima, so the runs must not all be the same model.
        let runs: Vec<Gmm<2>> = std::iter::once(first.clone())
            .chain((1..4u64).map(|r| {
                fit(
                    &data,
                    6,
                    &EmOptions {
                        init: Init::KMeans {
                            seed: 7 + (r << 32),
                        },
                        ..opts
                    },
                )
                .unwrap()
                .gmm
            }))
            .collect();
        assert!(runs
            .iter()
            .skip(1)
            .any(|g| (g.means[0] - first.means[0]).norm() > 1e-3));
        for x in [
            Vector2::new(0.0, 0.0),
            Vector2::new(3.0, 4.0),
            Vector2::new(6.5, 0.5),
            Vector2::new(-4.0, 9.0),
        ] {
            let mean_density = runs.iter().map(|g| g.log_pdf(&x).exp()).sum::<f64>() / 4.0;
            let lp = pooled.log_pdf(&x);
            assert!(
                (lp - mean_density.ln()).abs() < 1e-9 * lp.abs().max(1.0),
                "{lp} vs {}",
                mean_density.ln()
            );
        }
    }

    #[test]
    fn a_component_on_fewer_than_d_plus_1_points_is_degenerate_and_bic_does_not_pick_it() {
        // One Gaussian cloud and one far point: a second component can shrink onto that point
        // until reg_covar stops it, and its likelihood then beats any honest model's.
        let mut data = sample_mixture(300, &three_components()[..1], 5);
        data.push(Vector2::new(40.0, -40.0));
        let opts = EmOptions::default();
        let two = fit(&data, 2, &opts).unwrap();
        assert!(two.gmm.degenerate(data.len()), "{:?}", two.gmm.weights);
        let one = fit(&data, 1, &opts).unwrap();
        assert!(!one.gmm.degenerate(data.len()));
        assert!(two.bic < one.bic, "the artefact wins on BIC alone");
        let sweep = bic_sweep(&data, 4, &opts, 1).unwrap();
        assert!(
            !sweep.best.gmm.degenerate(data.len()),
            "K = {}",
            sweep.best_k
        );
        assert_eq!(sweep.curve[1].1, two.bic, "the curve still shows every K");
    }

    #[test]
    fn a_scaled_sweep_counts_each_point_as_scale_points() {
        let data = sample_mixture(400, &three_components(), 6);
        let opts = EmOptions::default();
        let plain = bic_sweep(&data, 6, &opts, 1).unwrap();
        assert_eq!(bic_sweep_scaled(&data, 1.0, 6, &opts, 1).unwrap(), plain);
        let scaled = bic_sweep_scaled(&data, 5.0, 6, &opts, 2).unwrap();
        for (k, b) in &scaled.curve {
            let f = fit(&data, *k, &opts).unwrap();
            let want = -10.0 * f.log_likelihood + parameter_count(*k, 2) as f64 * 2000f64.ln();
            assert!(
                (b - want).abs() < 1e-9 * want.abs(),
                "K = {k}: {b} vs {want}"
            );
        }
        // The penalty weighs less against the likelihood: never fewer components.
        assert!(scaled.best_k >= plain.best_k);
    }

    #[test]
    fn refining_a_subsample_model_on_all_the_data_raises_its_likelihood_there() {
        let data = sample_mixture(3000, &three_components(), 7);
        let opts = EmOptions::default();
        let sub: Vec<Vector2<f64>> = data.iter().step_by(20).copied().collect();
        let g = fit(&sub, 3, &opts).unwrap().gmm;
        let same = refine(&data, &g, &opts, 0).unwrap();
        for (a, b) in same.means.iter().zip(&g.means) {
            assert!((a - b).norm() < 1e-12);
        }
        let (before, after) = (
            g.log_likelihood(&data),
            refine(&data, &g, &opts, 3).unwrap().log_likelihood(&data),
        );
        assert!(after > before, "{after} <= {before}");
    }

    #[test]
    fn rejects_bad_data() {
        let data: Vec<Vector2<f64>> = vec![];
        assert_eq!(
            fit(&data, 1, &EmOptions::default()).unwrap_err(),
            GmmError::NoData
        );
        let data = vec![Vector2::new(0.0, f64::NAN)];
        assert_eq!(
            fit(&data, 1, &EmOptions::default()).unwrap_err(),
            GmmError::NotFinite(0)
        );
        let data = vec![Vector2::new(0.0, 1.0)];
        assert!(matches!(
            fit(&data, 2, &EmOptions::default()),
            Err(GmmError::TooFewPoints { .. })
        ));
    }
}

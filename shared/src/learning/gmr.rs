//! Gaussian mixture regression with dimension 0 (time or phase) as the input and dimensions 1..D as
//! the outputs: the conditional mean (the paper's eq. 8) and the conditional covariance of the outputs
//! given the input.
//!
//! For a scalar input the per-component conditional covariance
//! `S_aa - S_at S_ta / S_tt` and gain `S_at / S_tt` do not depend on the query, so [`Gmr::new`]
//! precomputes them once; a query is then O(K D^2) without allocation, which is what the on-board
//! executor of the baseline needs (its forcing term is a GMR query every tick).

use crate::learning::gmm::Gmm;
use nalgebra::{SMatrix, SVector};

const LN_2PI: f64 = 1.837_877_066_409_345_3;

/// Precomputed conditioning of a [`Gmm`] on its first dimension.
#[derive(Debug, Clone, PartialEq)]
pub struct Gmr<const D: usize> {
    /// `ln alpha_k - 0.5 ln(2 pi S_tt,k)`.
    log_c: Vec<f64>,
    mu_t: Vec<f64>,
    inv_var_t: Vec<f64>,
    mu: Vec<SVector<f64, D>>,
    gain: Vec<SVector<f64, D>>,
    cond_cov: Vec<SMatrix<f64, D, D>>,
}

impl<const D: usize> Gmr<D> {
    pub fn new(gmm: &Gmm<D>) -> Self {
        let k = gmm.components();
        let mut g = Gmr {
            log_c: Vec::with_capacity(k),
            mu_t: Vec::with_capacity(k),
            inv_var_t: Vec::with_capacity(k),
            mu: Vec::with_capacity(k),
            gain: Vec::with_capacity(k),
            cond_cov: Vec::with_capacity(k),
        };
        for j in 0..k {
            let c = &gmm.covariances[j];
            let stt = c[(0, 0)].max(1e-300);
            let mut gain = SVector::<f64, D>::zeros();
            for a in 1..D {
                gain[a] = c[(a, 0)] / stt;
            }
            let mut cc = SMatrix::<f64, D, D>::zeros();
            for a in 1..D {
                for b in 1..D {
                    cc[(a, b)] = c[(a, b)] - c[(a, 0)] * c[(0, b)] / stt;
                }
            }
            let mut mu = gmm.means[j];
            mu[0] = 0.0;
            g.log_c
                .push(gmm.weights[j].max(f64::MIN_POSITIVE).ln() - 0.5 * (LN_2PI + stt.ln()));
            g.mu_t.push(gmm.means[j][0]);
            g.inv_var_t.push(1.0 / stt);
            g.mu.push(mu);
            g.gain.push(gain);
            g.cond_cov.push(cc);
        }
        g
    }

    /// Responsibility of component `k` in log form before normalisation.
    #[inline]
    fn log_h(&self, k: usize, t: f64) -> f64 {
        let d = t - self.mu_t[k];
        self.log_c[k] - 0.5 * d * d * self.inv_var_t[k]
    }

    /// Max-shifted normaliser of the responsibilities.
    #[inline]
    fn log_norm(&self, t: f64) -> f64 {
        let mut max = f64::NEG_INFINITY;
        for k in 0..self.mu_t.len() {
            max = max.max(self.log_h(k, t));
        }
        let mut s = 0.0;
        for k in 0..self.mu_t.len() {
            s += (self.log_h(k, t) - max).exp();
        }
        max + s.ln()
    }

    /// Conditional mean `E[a | t]` (entry 0 is set to `t`).
    #[inline]
    pub fn mean(&self, t: f64) -> SVector<f64, D> {
        let ln = self.log_norm(t);
        let mut out = SVector::<f64, D>::zeros();
        for k in 0..self.mu_t.len() {
            let beta = (self.log_h(k, t) - ln).exp();
            out += (self.mu[k] + self.gain[k] * (t - self.mu_t[k])) * beta;
        }
        out[0] = t;
        out
    }

    /// Conditional mean and covariance of the outputs given `t`. Row and column 0 of the covariance
    /// are zero (the input is known); entry 0 of the mean is `t`.
    pub fn predict(&self, t: f64) -> (SVector<f64, D>, SMatrix<f64, D, D>) {
        let ln = self.log_norm(t);
        let mut mean = SVector::<f64, D>::zeros();
        let mut second = SMatrix::<f64, D, D>::zeros();
        for k in 0..self.mu_t.len() {
            let beta = (self.log_h(k, t) - ln).exp();
            let m = self.mu[k] + self.gain[k] * (t - self.mu_t[k]);
            mean += m * beta;
            second += (self.cond_cov[k] + m * m.transpose()) * beta;
        }
        let mut cov = second - mean * mean.transpose();
        for a in 0..D {
            cov[(0, a)] = 0.0;
            cov[(a, 0)] = 0.0;
        }
        mean[0] = t;
        (mean, cov)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    #[test]
    fn single_component_is_the_gaussian_conditional() {
        // (t, a, b) jointly Gaussian: E[a,b | t] = mu_ab + S_ab,t / S_tt (t - mu_t).
        let cov = Matrix3::new(2.0, 0.6, -0.4, 0.6, 1.0, 0.1, -0.4, 0.1, 0.5);
        let g = Gmm::<3> {
            weights: vec![1.0],
            means: vec![Vector3::new(1.0, 2.0, 3.0)],
            covariances: vec![cov],
        };
        let r = Gmr::new(&g);
        let (m, c) = r.predict(2.0);
        assert!((m[1] - (2.0 + 0.3 * 1.0)).abs() < 1e-12);
        assert!((m[2] - (3.0 - 0.2 * 1.0)).abs() < 1e-12);
        assert!((c[(1, 1)] - (1.0 - 0.36 / 2.0)).abs() < 1e-12);
        assert!((c[(1, 2)] - (0.1 + 0.24 / 2.0)).abs() < 1e-12);
        assert!((c[(2, 2)] - (0.5 - 0.16 / 2.0)).abs() < 1e-12);
        assert_eq!(r.mean(2.0), m);
    }

    #[test]
    fn two_components_match_the_closed_form_mixture() {
        let c1 = Matrix3::new(1.0, 0.5, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0, 1.0);
        let c2 = Matrix3::new(0.5, -0.2, 0.1, -0.2, 0.4, 0.0, 0.1, 0.0, 0.3);
        let g = Gmm::<3> {
            weights: vec![0.3, 0.7],
            means: vec![Vector3::new(0.0, 1.0, 0.0), Vector3::new(2.0, -1.0, 0.5)],
            covariances: vec![c1, c2],
        };
        let t: f64 = 0.8;
        // Hand computation: beta_k ~ alpha_k N(t; mu_t, S_tt).
        let n = |x: f64, m: f64, v: f64| {
            (-(x - m) * (x - m) / (2.0 * v)).exp() / (2.0 * std::f64::consts::PI * v).sqrt()
        };
        let h1 = 0.3 * n(t, 0.0, 1.0);
        let h2 = 0.7 * n(t, 2.0, 0.5);
        let (b1, b2) = (h1 / (h1 + h2), h2 / (h1 + h2));
        let m1 = [1.0 + 0.5 * t, 0.0];
        let m2 = [
            -1.0 + (-0.2 / 0.5) * (t - 2.0),
            0.5 + (0.1 / 0.5) * (t - 2.0),
        ];
        let v1 = [1.0 - 0.25, 1.0];
        let v2 = [0.4 - 0.04 / 0.5, 0.3 - 0.01 / 0.5];
        let (m, c) = Gmr::new(&g).predict(t);
        for a in 0..2 {
            let mean = b1 * m1[a] + b2 * m2[a];
            let var = b1 * (v1[a] + m1[a] * m1[a]) + b2 * (v2[a] + m2[a] * m2[a]) - mean * mean;
            assert!((m[a + 1] - mean).abs() < 1e-12, "mean {a}");
            assert!((c[(a + 1, a + 1)] - var).abs() < 1e-12, "var {a}");
        }
    }

    #[test]
    fn query_far_from_every_component_stays_finite() {
        let g = Gmm::<3> {
            weights: vec![0.5, 0.5],
            means: vec![Vector3::new(0.0, 1.0, 0.0), Vector3::new(1.0, 2.0, 0.0)],
            covariances: vec![Matrix3::identity() * 1e-4, Matrix3::identity() * 1e-4],
        };
        let (m, c) = Gmr::new(&g).predict(50.0);
        assert!(m.iter().all(|v| v.is_finite()) && c.iter().all(|v| v.is_finite()));
        assert!((m[1] - 2.0).abs() < 1e-9);
    }
}

//! The extended position DMP of the paper (eq. 10-15), the phase and basis functions it shares with
//! the quaternion DMP ([`crate::learning::qdmp`]), and the forcing term both use.
//!
//! Transformation system (eq. 12), per axis, with `v = tau * xdot`:
//! `tau v' = K (g - x) - D v - K (g - x0) s + K f(s)`,  `tau x' = v`,
//! canonical system (eq. 10): `tau s' = -alpha s`, `s(0) = 1`, so `s(t) = exp(-alpha t / tau)`.
//! The forcing term carries no `(g - x0)` factor, so a new goal neither mirrors nor blows up the path
//! when `g ~ x0`; the `- K (g - x0) s` term removes the initial offset and vanishes with the phase, so
//! the system converges to `g` (critically damped with `D = 2 sqrt(K)`) from any start. `g` may change
//! during the run (a moving goal): every step uses the current one.
//!
//! Forcing term (eq. 11): `f(s) = sum_i w_i psi_i(s) / sum_i psi_i(s) * s` with Gaussian basis
//! functions `psi_i(s) = exp(-h_i (s - c_i)^2)` whose centres are spread evenly in time
//! (`c_i = exp(-alpha i / (N - 1))`) and whose widths give neighbours an overlap `psi_i(c_{i+1})`.
//! The weights are fitted to the target forcing term (eq. 13) either by the paper's per-basis locally
//! weighted regression (eq. 14-15) or by one global least-squares fit of all weights to the whole
//! target (the default: it reproduces the learned trajectory about ten times more closely, because
//! LWR ignores that neighbouring basis functions overlap).
//!
//! Rollouts integrate with classic RK4 on `(x, v)` with the phase evaluated exactly at each stage.
//!
//! A [`Coupling`] adds an acceleration `C(x, x')` to the transformation system, evaluated at every
//! RK4 stage: `tau v' = ... + tau^2 C` (the coupling term `C_t` of Ijspeert et al. 2013, Neural
//! Computation 25; the obstacle avoidance of `crate::models::avoidance` is one). [`Uncoupled`] adds nothing and steps
//! bit for bit as before.

use crate::learning::gmr::Gmr;
use crate::math::{local_quadratic, Vec3};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Gains of one transformation system, plus the decay of its canonical system.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    /// Canonical decay `alpha` (eq. 10).
    pub alpha: f64,
    /// Spring `K`.
    pub k: f64,
    /// Damper `D` (critical: `2 sqrt(K)`).
    pub d: f64,
}

impl Gains {
    /// Critically damped gains: `D = 2 sqrt(K)`.
    pub fn critical(alpha: f64, k: f64) -> Self {
        Self {
            alpha,
            k,
            d: 2.0 * k.sqrt(),
        }
    }

    /// Phase after `t` seconds of a run of time constant `tau`.
    #[inline]
    pub fn phase(&self, t: f64, tau: f64) -> f64 {
        (-self.alpha * t / tau).exp()
    }
}

/// The phase at the start, midpoint and end of one integration step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepPhases {
    pub s0: f64,
    pub sm: f64,
    pub s1: f64,
}

impl StepPhases {
    /// From the phase at the start and the phase at the end: the phase is exponential in time, so
    /// the midpoint's is their geometric mean (one `sqrt` instead of an `exp`).
    #[inline]
    pub fn between(s0: f64, s1: f64) -> Self {
        Self {
            s0,
            sm: (s0 * s1).sqrt(),
            s1,
        }
    }
}

/// How the basis weights are fitted to the target forcing term.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WeightFit {
    /// Per-basis locally weighted regression, the paper's eq. 15.
    Lwr,
    /// One least-squares fit of all weights to the whole target forcing term.
    LeastSquares,
}

/// Gaussian basis functions over the phase.
#[derive(Debug, Clone, PartialEq)]
pub struct Basis {
    centres: Vec<f64>,
    widths: Vec<f64>,
    /// Index spacing per unit of `-ln s`: centre `i` sits at `-ln s = i / per_log`.
    per_log: f64,
}

/// Beyond this exponent a basis function is below 3e-16 of its peak and is skipped: most of the 50
/// functions are negligible at any phase, and skipping them is what keeps a rollout step cheap.
const CUTOFF: f64 = 36.0;

impl Basis {
    /// `n` functions (at least 1) with centres evenly spaced in time over a run whose phase decays to
    /// `exp(-alpha)`, and widths such that `psi_i(c_{i+1}) = overlap` (0 < overlap < 1).
    pub fn new(n: usize, alpha: f64, overlap: f64) -> Self {
        let n = n.max(1);
        let overlap = overlap.clamp(1e-6, 1.0 - 1e-9);
        let centres: Vec<f64> = if n == 1 {
            vec![1.0]
        } else {
            (0..n)
                .map(|i| (-alpha * i as f64 / (n - 1) as f64).exp())
                .collect()
        };
        let mut widths = Vec::with_capacity(n);
        for i in 0..n {
            let gap = if n == 1 {
                1.0
            } else if i + 1 < n {
                centres[i] - centres[i + 1]
            } else {
                centres[i - 1] - centres[i]
            };
            widths.push(-overlap.ln() / (gap * gap).max(1e-300));
        }
        let per_log = if n > 1 && alpha > 0.0 {
            (n - 1) as f64 / alpha
        } else {
            0.0
        };
        Self {
            centres,
            widths,
            per_log,
        }
    }

    pub fn len(&self) -> usize {
        self.centres.len()
    }

    pub fn is_empty(&self) -> bool {
        self.centres.is_empty()
    }

    /// Unnormalised activations `psi_i(s)` into `out`.
    pub fn activations(&self, s: f64, out: &mut [f64]) {
        for (o, (c, h)) in out.iter_mut().zip(self.centres.iter().zip(&self.widths)) {
            let e = h * (s - c) * (s - c);
            *o = if e > CUTOFF { 0.0 } else { (-e).exp() };
        }
    }

    /// `sum_i w_i psi_i(s) / sum_i psi_i(s) * s` (eq. 11), without allocation. Only the functions
    /// around the phase are evaluated: starting at the centre nearest to `s` (centres are evenly
    /// spaced in `-ln s`), the walk goes outwards in both directions until a function falls below
    /// the cutoff; further ones are smaller still (their centres are further away and, towards
    /// s -> 0, narrower). If every function is negligible the nearest one's weight is used.
    #[inline]
    pub fn forcing(&self, s: f64, weights: &[Vec3]) -> Vec3 {
        let [f] = self.forcing_of([weights], s);
        f
    }

    /// [`Basis::forcing`] for two weight sets over this same basis at once (a skill's position and
    /// orientation DMPs share their basis): the activations, which are most of a rollout step's
    /// cost, are computed once. Each result equals `forcing(s, w)` exactly.
    #[inline]
    pub fn forcing_pair(&self, s: f64, a: &[Vec3], b: &[Vec3]) -> (Vec3, Vec3) {
        let [fa, fb] = self.forcing_of([a, b], s);
        (fa, fb)
    }

    #[inline]
    fn forcing_of<const M: usize>(&self, weights: [&[Vec3]; M], s: f64) -> [Vec3; M] {
        let n = self.centres.len();
        let start = if self.per_log > 0.0 && s > 0.0 {
            ((-s.ln() * self.per_log).round().max(0.0) as usize).min(n - 1)
        } else if s <= 0.0 {
            n - 1
        } else {
            0
        };
        let mut num = [[0.0; 3]; M];
        let mut den = 0.0;
        let mut add = |i: usize| -> bool {
            let c = self.centres[i];
            let e = self.widths[i] * (s - c) * (s - c);
            if e > CUTOFF {
                return false;
            }
            let p = (-e).exp();
            den += p;
            for (num, w) in num.iter_mut().zip(&weights) {
                let w = &w[i];
                num[0] += w[0] * p;
                num[1] += w[1] * p;
                num[2] += w[2] * p;
            }
            true
        };
        let mut i = start;
        loop {
            if !add(i) && i != start {
                break;
            }
            if i == 0 {
                break;
            }
            i -= 1;
        }
        let mut i = start + 1;
        while i < n && add(i) {
            i += 1;
        }
        if den <= 1e-300 {
            return weights.map(|w| {
                let w = w[start];
                [w[0] * s, w[1] * s, w[2] * s]
            });
        }
        let k = s / den;
        num.map(|v| [v[0] * k, v[1] * k, v[2] * k])
    }

    /// Eq. 11 summed over every function (the reference for the windowed [`Basis::forcing`]).
    pub fn forcing_all(&self, s: f64, weights: &[Vec3]) -> Vec3 {
        let mut psi = vec![0.0; self.len()];
        self.activations(s, &mut psi);
        let den: f64 = psi.iter().sum();
        let mut out = [0.0; 3];
        for (p, w) in psi.iter().zip(weights) {
            for a in 0..3 {
                out[a] += w[a] * p * s / den;
            }
        }
        out
    }

    /// Fits weights to target forcing values `fd` at phases `s`.
    pub fn fit(&self, s: &[f64], fd: &[Vec3], how: WeightFit) -> Vec<Vec3> {
        let n = self.len();
        let mut psi = vec![0.0; n];
        match how {
            WeightFit::Lwr => {
                // w_i = s^T Psi_i f_d / s^T Psi_i s  (eq. 15), per axis.
                let mut num = vec![[0.0; 3]; n];
                let mut den = vec![0.0; n];
                for (si, f) in s.iter().zip(fd) {
                    self.activations(*si, &mut psi);
                    for i in 0..n {
                        let p = psi[i] * si;
                        den[i] += p * si;
                        for a in 0..3 {
                            num[i][a] += p * f[a];
                        }
                    }
                }
                (0..n)
                    .map(|i| {
                        if den[i] > 1e-300 {
                            [num[i][0] / den[i], num[i][1] / den[i], num[i][2] / den[i]]
                        } else {
                            [0.0; 3]
                        }
                    })
                    .collect()
            }
            WeightFit::LeastSquares => {
                // Normal equations of min |Phi w - f_d|^2 with Phi_ti = psi_i(s_t) s_t / sum_j psi_j(s_t),
                // with a tiny ridge so unexcited functions get zero weight instead of a singular solve.
                let mut a = DMatrix::<f64>::zeros(n, n);
                let mut b = [
                    DVector::<f64>::zeros(n),
                    DVector::<f64>::zeros(n),
                    DVector::<f64>::zeros(n),
                ];
                let mut phi = vec![0.0; n];
                for (si, f) in s.iter().zip(fd) {
                    self.activations(*si, &mut psi);
                    let den: f64 = psi.iter().sum();
                    if den <= 1e-300 {
                        continue;
                    }
                    for i in 0..n {
                        phi[i] = psi[i] * si / den;
                    }
                    for i in 0..n {
                        if phi[i] == 0.0 {
                            continue;
                        }
                        for j in i..n {
                            a[(i, j)] += phi[i] * phi[j];
                        }
                        for ax in 0..3 {
                            b[ax][i] += phi[i] * f[ax];
                        }
                    }
                }
                for i in 0..n {
                    for j in 0..i {
                        a[(i, j)] = a[(j, i)];
                    }
                }
                let trace: f64 = (0..n).map(|i| a[(i, i)]).sum();
                let ridge = 1e-10 * trace.max(1e-300) / n as f64;
                for i in 0..n {
                    a[(i, i)] += ridge;
                }
                let Some(ch) = a.cholesky() else {
                    return self.fit(s, fd, WeightFit::Lwr);
                };
                let sol: Vec<DVector<f64>> = b.iter().map(|bv| ch.solve(bv)).collect();
                (0..n).map(|i| [sol[0][i], sol[1][i], sol[2][i]]).collect()
            }
        }
    }
}

/// A forcing term `f(s)`: basis functions with weights (UDMP), or the GMR `E[f | s]` of a GMM over
/// stacked `(s, f)` pairs (the baseline of the paper's reference [12]).
///
/// The GMR term does not vanish by itself: at the end of a demonstration the target forcing term is
/// `(g - x0) s(T)`, a few millimetres, and GMR extrapolates it. Without help the baseline would settle
/// `f(0)` away from its goal. So below `gate` (the phase at the end of the demonstrated duration) it
/// fades linearly with `s`: unchanged over the demonstrated motion, zero at rest.
#[derive(Debug, Clone, PartialEq)]
pub enum Forcing {
    Basis { basis: Basis, weights: Vec<Vec3> },
    Gmr { gmr: Gmr<4>, gate: f64 },
}

impl Forcing {
    #[inline]
    pub fn at(&self, s: f64) -> Vec3 {
        match self {
            Forcing::Basis { basis, weights } => basis.forcing(s, weights),
            Forcing::Gmr { gmr, gate } => {
                let m = gmr.mean(s);
                let k = if s < *gate { s / gate } else { 1.0 };
                [m[1] * k, m[2] * k, m[3] * k]
            }
        }
    }
}

/// Target values for a forcing term: phases and `f_d` at every sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Targets {
    pub s: Vec<f64>,
    pub f: Vec<Vec3>,
}

/// The target forcing term (eq. 13) of a trajectory sampled every `dt` seconds, learned with time
/// constant `tau` (normally the trajectory's duration): `f_d = (tau^2 x'' - K (g - x) + D tau x'
/// + K (g - x0) s) / K`, derivatives from a local quadratic over `2 * smooth_half + 1` samples
/// (1 = central differences). Returns the targets and the velocity `x'(0)`.
pub fn position_targets(
    x: &[Vec3],
    dt: f64,
    tau: f64,
    gains: &Gains,
    smooth_half: usize,
) -> (Targets, Vec3) {
    let n = x.len();
    let (val, d1, d2) = local_quadratic(x, dt, smooth_half);
    let x0 = val[0];
    let g = val[n - 1];
    let mut s = Vec::with_capacity(n);
    let mut f = Vec::with_capacity(n);
    for i in 0..n {
        let si = gains.phase(i as f64 * dt, tau);
        let mut fi = [0.0; 3];
        for a in 0..3 {
            fi[a] = (tau * tau * d2[i][a] - gains.k * (g[a] - val[i][a])
                + gains.d * tau * d1[i][a]
                + gains.k * (g[a] - x0[a]) * si)
                / gains.k;
        }
        s.push(si);
        f.push(fi);
    }
    (Targets { s, f }, d1[0])
}

/// An acceleration added to the transformation system (m/s^2, in the DMP's frame), from the
/// position (m) and velocity (m/s) at each integration stage and the goal the step heads for.
pub trait Coupling {
    fn acceleration(&self, x: &Vec3, xdot: &Vec3, goal: &Vec3) -> Vec3;
}

/// No coupling: the plain DMP.
#[derive(Debug, Clone, Copy, Default)]
pub struct Uncoupled;

impl Coupling for Uncoupled {
    #[inline]
    fn acceleration(&self, _: &Vec3, _: &Vec3, _: &Vec3) -> Vec3 {
        [0.0; 3]
    }
}

/// The extended position DMP: gains plus forcing term.
#[derive(Debug, Clone, PartialEq)]
pub struct PositionDmp {
    pub gains: Gains,
    pub forcing: Forcing,
}

/// One running position DMP: the state of eq. 12 between steps. Stepping allocates nothing.
#[derive(Debug, Clone, PartialEq)]
pub struct PositionRun {
    dmp: PositionDmp,
    tau: f64,
    x0: Vec3,
    x: Vec3,
    /// `v = tau * x'`.
    v: Vec3,
    t: f64,
    /// The phase and the forcing term at the end of the last step, which is the start of the next.
    s_next: f64,
    f_next: Vec3,
}

impl PositionDmp {
    /// Starts a run at `x0` with velocity `xdot0` (m/s) and time constant `tau` (seconds; the learned
    /// duration reproduces the demonstration's timing, a larger one slows it down).
    pub fn start(&self, x0: Vec3, xdot0: Vec3, tau: f64) -> PositionRun {
        PositionRun {
            dmp: self.clone(),
            tau,
            x0,
            x: x0,
            v: [xdot0[0] * tau, xdot0[1] * tau, xdot0[2] * tau],
            t: 0.0,
            s_next: 1.0,
            f_next: self.forcing.at(1.0),
        }
    }
}

impl PositionRun {
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn deriv(
        &self,
        x: &Vec3,
        v: &Vec3,
        g: &Vec3,
        vg: &Vec3,
        s: f64,
        f: &Vec3,
        coupling: &(impl Coupling + ?Sized),
    ) -> (Vec3, Vec3) {
        let gn = &self.dmp.gains;
        let it = 1.0 / self.tau;
        let mut dx = [0.0; 3];
        for a in 0..3 {
            dx[a] = v[a] * it;
        }
        let c = coupling.acceleration(x, &dx, g);
        let mut dv = [0.0; 3];
        for a in 0..3 {
            // The damper acts on the velocity relative to the goal's (`vg = tau g'`, zero for a goal
            // at rest): a goal moving at constant speed is then followed without lag. The
            // coupling's acceleration `c` enters as `tau v' = ... + tau^2 c` (`v = tau x'`).
            dv[a] = (gn.k * (g[a] - x[a]) - gn.d * (v[a] - vg[a]) - gn.k * (g[a] - self.x0[a]) * s
                + gn.k * f[a])
                * it
                + self.tau * c[a];
        }
        (dx, dv)
    }

    /// Advances `dt` seconds towards goal `g` (RK4; the goal is held over the step).
    pub fn step(&mut self, g: &Vec3, dt: f64) {
        self.step_moving(g, &[0.0; 3], dt);
    }

    /// Advances `dt` seconds towards a goal `g` that moves at `gdot` (m/s), fed forward into the
    /// damper. Without it, the critically damped system follows a goal ramp with the steady lag
    /// `(D / K) tau |g'|` (about 1 s times the goal's speed for the default gains and a 10 s skill).
    pub fn step_moving(&mut self, g: &Vec3, gdot: &Vec3, dt: f64) {
        let ph = self.phases(dt);
        let fm = self.dmp.forcing.at(ph.sm);
        let f1 = self.dmp.forcing.at(ph.s1);
        self.step_forced(g, gdot, dt, &ph, fm, f1);
    }

    /// The phases of the next step of `dt`.
    #[inline]
    pub fn phases(&self, dt: f64) -> StepPhases {
        StepPhases::between(self.s_next, self.dmp.gains.phase(self.t + dt, self.tau))
    }

    pub fn forcing(&self) -> &Forcing {
        &self.dmp.forcing
    }

    /// [`PositionRun::step_moving`] with the forcing term at the step's midpoint and end already
    /// evaluated (`fm`, `f1` at `ph` = [`PositionRun::phases`]`(dt)`): a caller that evaluates
    /// several forcing terms over one basis does it once for all of them.
    pub fn step_forced(
        &mut self,
        g: &Vec3,
        gdot: &Vec3,
        dt: f64,
        ph: &StepPhases,
        fm: Vec3,
        f1: Vec3,
    ) {
        self.step_coupled(g, gdot, dt, ph, fm, f1, &Uncoupled);
    }

    /// [`PositionRun::step_forced`] with `coupling`'s acceleration added at every stage.
    #[allow(clippy::too_many_arguments)]
    pub fn step_coupled(
        &mut self,
        g: &Vec3,
        gdot: &Vec3,
        dt: f64,
        ph: &StepPhases,
        fm: Vec3,
        f1: Vec3,
        coupling: &(impl Coupling + ?Sized),
    ) {
        let vg = [gdot[0] * self.tau, gdot[1] * self.tau, gdot[2] * self.tau];
        let StepPhases { s0, sm, s1 } = *ph;
        let f0 = self.f_next;
        self.f_next = f1;
        self.s_next = s1;
        let (x, v) = (self.x, self.v);
        let (k1x, k1v) = self.deriv(&x, &v, g, &vg, s0, &f0, coupling);
        let x2 = add_scaled(&x, &k1x, 0.5 * dt);
        let v2 = add_scaled(&v, &k1v, 0.5 * dt);
        let (k2x, k2v) = self.deriv(&x2, &v2, g, &vg, sm, &fm, coupling);
        let x3 = add_scaled(&x, &k2x, 0.5 * dt);
        let v3 = add_scaled(&v, &k2v, 0.5 * dt);
        let (k3x, k3v) = self.deriv(&x3, &v3, g, &vg, sm, &fm, coupling);
        let x4 = add_scaled(&x, &k3x, dt);
        let v4 = add_scaled(&v, &k3v, dt);
        let (k4x, k4v) = self.deriv(&x4, &v4, g, &vg, s1, &f1, coupling);
        for a in 0..3 {
            self.x[a] += dt / 6.0 * (k1x[a] + 2.0 * k2x[a] + 2.0 * k3x[a] + k4x[a]);
            self.v[a] += dt / 6.0 * (k1v[a] + 2.0 * k2v[a] + 2.0 * k3v[a] + k4v[a]);
        }
        self.t += dt;
    }

    pub fn position(&self) -> Vec3 {
        self.x
    }

    /// `x'` in m/s.
    pub fn velocity(&self) -> Vec3 {
        [
            self.v[0] / self.tau,
            self.v[1] / self.tau,
            self.v[2] / self.tau,
        ]
    }

    /// The phase now (kept from the last step's end).
    pub fn phase(&self) -> f64 {
        self.s_next
    }

    pub fn time(&self) -> f64 {
        self.t
    }
}

#[inline]
fn add_scaled(a: &Vec3, b: &Vec3, k: f64) -> Vec3 {
    [a[0] + b[0] * k, a[1] + b[1] * k, a[2] + b[2] * k]
}

/// Fits a basis-function forcing term to one trajectory sampled every `dt` seconds, learned with
/// `tau` = its duration: `targets(samples, dt, tau, gains)` gives the target forcing term (eq. 13
/// for positions, eq. 18 solved for `f` for orientations) and the start velocity, and the weights
/// are fitted to it. Shared by [`learn_position`] and [`crate::learning::qdmp::learn_orientation`].
pub fn learn_forcing<T>(
    samples: &[T],
    dt: f64,
    gains: &Gains,
    basis_n: usize,
    overlap: f64,
    how: WeightFit,
    targets: impl FnOnce(&[T], f64, f64, &Gains) -> (Targets, Vec3),
) -> (Forcing, Vec3) {
    let tau = dt * samples.len().saturating_sub(1) as f64;
    let (t, v0) = targets(samples, dt, tau, gains);
    let basis = Basis::new(basis_n, gains.alpha, overlap);
    let weights = basis.fit(&t.s, &t.f, how);
    (Forcing::Basis { basis, weights }, v0)
}

/// Learns a basis-function position DMP from one trajectory sampled every `dt` seconds.
pub fn learn_position(
    x: &[Vec3],
    dt: f64,
    gains: Gains,
    basis_n: usize,
    overlap: f64,
    how: WeightFit,
) -> (PositionDmp, Vec3) {
    let (forcing, v0) = learn_forcing(x, dt, &gains, basis_n, overlap, how, |x, dt, tau, g| {
        position_targets(x, dt, tau, g, 1)
    });
    (PositionDmp { gains, forcing }, v0)
}

/// Test fixtures shared by the DMP tests.
#[cfg(test)]
pub(crate) mod testutil {
    /// Samples of a 4 s demonstration at 100 Hz.
    pub const N: usize = 401;
    pub const DT: f64 = 0.01;

    /// The minimum-jerk profile `10u^3 - 15u^4 + 6u^5` and the bump `sin^2(pi u)` at every sample
    /// `u = i / (N - 1)`: smooth (zero velocity and acceleration at both ends for the profile, zero at
    /// both ends for the bump), the shape both DMP test demonstrations are made of.
    pub fn min_jerk_and_bump() -> Vec<(f64, f64)> {
        (0..N)
            .map(|i| {
                let u = i as f64 / (N - 1) as f64;
                let mj = 10.0 * u.powi(3) - 15.0 * u.powi(4) + 6.0 * u.powi(5);
                let bump = (std::f64::consts::PI * u).sin().powi(2);
                (mj, bump)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth minimum-jerk-like 3-D path with a bump, sampled at 100 Hz over 4 s.
    fn demo() -> (Vec<Vec3>, f64) {
        let x = testutil::min_jerk_and_bump()
            .into_iter()
            .map(|(mj, bump)| [0.5 + 0.7 * mj, 0.1 * bump, 0.2 - 0.1 * mj + 0.05 * bump])
            .collect();
        (x, testutil::DT)
    }

    fn run(
        dmp: &PositionDmp,
        x0: Vec3,
        v0: Vec3,
        tau: f64,
        g: Vec3,
        steps: usize,
        dt: f64,
    ) -> Vec<Vec3> {
        let mut r = dmp.start(x0, v0, tau);
        let mut out = vec![r.position()];
        for _ in 0..steps {
            r.step(&g, dt);
            out.push(r.position());
        }
        out
    }

    fn rmse(a: &[Vec3], b: &[Vec3]) -> f64 {
        let n = a.len().min(b.len());
        let s: f64 = (0..n)
            .map(|i| (0..3).map(|k| (a[i][k] - b[i][k]).powi(2)).sum::<f64>())
            .sum();
        (s / n as f64).sqrt()
    }

    #[test]
    fn reproduces_a_smooth_demonstration() {
        let (x, dt) = demo();
        let gains = Gains::critical(4.0, 400.0);
        for (how, tol) in [(WeightFit::LeastSquares, 2e-4), (WeightFit::Lwr, 3e-3)] {
            let (dmp, v0) = learn_position(&x, dt, gains, 50, 0.5, how);
            let out = run(&dmp, x[0], v0, 4.0, x[400], 400, dt);
            let e = rmse(&out, &x);
            assert!(e < tol, "{how:?}: rmse {e}");
        }
    }

    #[test]
    fn converges_to_the_goal_from_another_start_and_to_a_new_goal() {
        let (x, dt) = demo();
        let (dmp, _) = learn_position(
            &x,
            dt,
            Gains::critical(4.0, 400.0),
            50,
            0.5,
            WeightFit::LeastSquares,
        );
        let g = [1.4, -0.3, 0.5];
        // The phase term K (g - x0) s fades as s -> 0: after 3 tau, s = exp(-12) ~ 6e-6.
        let out = run(&dmp, [0.3, 0.2, 0.0], [0.0; 3], 4.0, g, 1200, dt);
        let last = out[out.len() - 1];
        for a in 0..3 {
            assert!(
                (last[a] - g[a]).abs() < 1e-4,
                "axis {a}: {} vs {}",
                last[a],
                g[a]
            );
        }
        // The goal equal to the start is no special case for the extended DMP (no g - x0 factor).
        let out = run(&dmp, x[0], [0.0; 3], 4.0, x[0], 1200, dt);
        assert!(out
            .iter()
            .all(|p| p.iter().all(|v| v.is_finite() && v.abs() < 5.0)));
        let last = out[out.len() - 1];
        assert!((0..3).all(|a| (last[a] - x[0][a]).abs() < 1e-4));
    }

    #[test]
    fn tracks_a_goal_moved_mid_rollout() {
        let (x, dt) = demo();
        let (dmp, v0) = learn_position(
            &x,
            dt,
            Gains::critical(4.0, 400.0),
            50,
            0.5,
            WeightFit::LeastSquares,
        );
        let mut r = dmp.start(x[0], v0, 4.0);
        let g1 = x[400];
        let g2 = [g1[0] + 0.1, g1[1] - 0.05, g1[2] + 0.02];
        for i in 0..1200 {
            let g = if i < 200 { g1 } else { g2 };
            r.step(&g, dt);
        }
        let p = r.position();
        for a in 0..3 {
            assert!((p[a] - g2[a]).abs() < 1e-4, "axis {a}");
        }
    }

    #[test]
    fn temporal_scaling_keeps_the_path() {
        let (x, dt) = demo();
        let (dmp, v0) = learn_position(
            &x,
            dt,
            Gains::critical(4.0, 400.0),
            50,
            0.5,
            WeightFit::LeastSquares,
        );
        // Twice as slow: tau = 8 s, 800 steps; sample every other step and compare with the demo.
        let out = run(
            &dmp,
            x[0],
            [v0[0] / 2.0, v0[1] / 2.0, v0[2] / 2.0],
            8.0,
            x[400],
            800,
            dt,
        );
        let every_other: Vec<Vec3> = out.iter().step_by(2).copied().collect();
        let e = rmse(&every_other, &x);
        assert!(e < 5e-4, "rmse {e}");
    }

    #[test]
    fn the_midpoint_phase_is_the_geometric_mean_of_the_ends() {
        let g = Gains::critical(4.6, 400.0);
        for (t, dt, tau) in [(0.0, 0.02, 10.0), (3.3, 0.01, 12.0), (25.0, 0.1, 9.0)] {
            let ph = StepPhases::between(g.phase(t, tau), g.phase(t + dt, tau));
            let exact = g.phase(t + 0.5 * dt, tau);
            assert!(
                (ph.sm - exact).abs() <= 4.0 * f64::EPSILON * exact,
                "{} vs {exact}",
                ph.sm
            );
        }
    }

    #[test]
    fn windowed_forcing_equals_the_full_sum() {
        for (n, alpha, overlap) in [
            (50, 4.6, 0.5),
            (50, 0.05, 0.5),
            (50, 1.0, 0.8),
            (7, 3.0, 0.3),
        ] {
            let basis = Basis::new(n, alpha, overlap);
            let w: Vec<Vec3> = (0..n)
                .map(|i| [(i as f64).sin(), 1.0 + i as f64, -(i as f64) * 0.5])
                .collect();
            let w2: Vec<Vec3> = w.iter().map(|v| [v[2], 3.0 * v[0], v[1] - 7.0]).collect();
            for k in 0..=400 {
                let s = (-alpha * 1.3 * k as f64 / 400.0).exp();
                let a = basis.forcing(s, &w);
                // Two weight sets at once: each exactly as alone.
                assert_eq!(basis.forcing_pair(s, &w, &w2), (a, basis.forcing(s, &w2)));
                let b = basis.forcing_all(s, &w);
                if b.iter().any(|v| !v.is_finite()) {
                    // Far past the last centre every function is below the cutoff: no reference.
                    continue;
                }
                for ax in 0..3 {
                    assert!(
                        (a[ax] - b[ax]).abs() <= 1e-12 * (1.0 + b[ax].abs()),
                        "n {n} alpha {alpha} s {s}: {a:?} vs {b:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn least_squares_fits_a_target_in_the_span_exactly() {
        let basis = Basis::new(10, 3.0, 0.5);
        let w: Vec<Vec3> = (0..10).map(|i| [i as f64, -(i as f64), 1.0]).collect();
        let s: Vec<f64> = (0..300).map(|i| (-3.0 * i as f64 / 299.0).exp()).collect();
        let f: Vec<Vec3> = s.iter().map(|si| basis.forcing(*si, &w)).collect();
        let fit = basis.fit(&s, &f, WeightFit::LeastSquares);
        for i in 0..10 {
            for a in 0..3 {
                assert!(
                    (fit[i][a] - w[i][a]).abs() < 1e-4,
                    "w[{i}][{a}] = {}",
                    fit[i][a]
                );
            }
        }
    }
}

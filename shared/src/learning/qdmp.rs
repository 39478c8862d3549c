//! The unit-quaternion DMP of the paper (eq. 16-20).
//!
//! State: orientation `q` and scaled angular velocity `eta = tau * omega` (omega in the base frame,
//! `q' = 1/2 omega * q`). Transformation system (eq. 18):
//! `tau eta' = K e(g, q) - D eta - K e(g, q0) s + K f(s)` with `e(g, q) = 2 log(g * conj(q))`, the
//! rotation vector from `q` to `g` taken the short way ([`crate::math::rotation_error`]): antipodal
//! inputs (`q` vs `-q`, `g` vs `-g`) give the same motion. The same error convention is used for the
//! imitation targets and the rollout.
//!
//! Integration: eq. 19's exponential map keeps `q` on the unit sphere. Within a step, the rotation
//! increment `rho` (so that `q(t + h) = exp(rho / 2) * q(t)`) and `eta` are integrated with RK4
//! (`rho' = eta / tau`), which is second order on the rotation group and fourth order in `eta`.

use crate::learning::dmp::{Forcing, Gains, StepPhases, Targets};
use crate::math::{qexp, qmul, qnormalize, rotation_error, Quat, Vec3};

/// Scaled angular velocity `omega(t)` and its derivative from a quaternion trajectory sampled every
/// `dt`: central differences of the short-way rotation between neighbours (one-sided at the ends).
// Index loops over samples read like the central differences they implement.
#[allow(clippy::needless_range_loop)]
pub fn angular_velocity(q: &[Quat], dt: f64) -> (Vec<Vec3>, Vec<Vec3>) {
    let n = q.len();
    let mut w = vec![[0.0; 3]; n];
    if n < 2 {
        return (w, vec![[0.0; 3]; n]);
    }
    for i in 0..n {
        let (a, b) = if i == 0 {
            (0, 1)
        } else if i == n - 1 {
            (n - 2, n - 1)
        } else {
            (i - 1, i + 1)
        };
        let e = rotation_error(&q[b], &q[a]);
        let h = (b - a) as f64 * dt;
        w[i] = [e[0] / h, e[1] / h, e[2] / h];
    }
    let mut dw = vec![[0.0; 3]; n];
    for i in 0..n {
        let (a, b) = if i == 0 {
            (0, 1)
        } else if i == n - 1 {
            (n - 2, n - 1)
        } else {
            (i - 1, i + 1)
        };
        let h = (b - a) as f64 * dt;
        for k in 0..3 {
            dw[i][k] = (w[b][k] - w[a][k]) / h;
        }
    }
    (w, dw)
}

/// Target forcing term of an orientation trajectory (eq. 18 solved for f):
/// `f_d = (tau^2 omega' - K e(g, q) + D tau omega + K e(g, q0) s) / K`. Returns the targets and `omega(0)`.
pub fn orientation_targets(q: &[Quat], dt: f64, tau: f64, gains: &Gains) -> (Targets, Vec3) {
    let n = q.len();
    let (w, dw) = angular_velocity(q, dt);
    let g = q[n - 1];
    let e0 = rotation_error(&g, &q[0]);
    let mut s = Vec::with_capacity(n);
    let mut f = Vec::with_capacity(n);
    for i in 0..n {
        let si = gains.phase(i as f64 * dt, tau);
        let e = rotation_error(&g, &q[i]);
        let mut fi = [0.0; 3];
        for a in 0..3 {
            fi[a] = (tau * tau * dw[i][a] - gains.k * e[a]
                + gains.d * tau * w[i][a]
                + gains.k * e0[a] * si)
                / gains.k;
        }
        s.push(si);
        f.push(fi);
    }
    (Targets { s, f }, w[0])
}

/// The quaternion DMP: gains plus forcing term.
#[derive(Debug, Clone, PartialEq)]
pub struct OrientationDmp {
    pub gains: Gains,
    pub forcing: Forcing,
}

/// One running quaternion DMP. Stepping allocates nothing.
#[derive(Debug, Clone, PartialEq)]
pub struct OrientationRun {
    dmp: OrientationDmp,
    tau: f64,
    q0: Quat,
    q: Quat,
    /// `eta = tau * omega`.
    eta: Vec3,
    t: f64,
    /// The phase and the forcing term at the end of the last step, which is the start of the next.
    s_next: f64,
    f_next: Vec3,
    /// The goal of the last step and `e(g, q0)` for it (recomputed only when the goal changes).
    e0: Option<(Quat, Vec3)>,
}

impl OrientationDmp {
    /// Starts at `q0` with angular velocity `omega0` (rad/s, base frame) and time constant `tau`.
    pub fn start(&self, q0: Quat, omega0: Vec3, tau: f64) -> OrientationRun {
        let q0 = qnormalize(&q0).unwrap_or([1.0, 0.0, 0.0, 0.0]);
        OrientationRun {
            dmp: self.clone(),
            tau,
            q0,
            q: q0,
            eta: [omega0[0] * tau, omega0[1] * tau, omega0[2] * tau],
            t: 0.0,
            s_next: 1.0,
            f_next: self.forcing.at(1.0),
            e0: None,
        }
    }
}

impl OrientationRun {
    #[inline]
    fn deriv(&self, rho: &Vec3, eta: &Vec3, g: &Quat, e0: &Vec3, s: f64, f: &Vec3) -> (Vec3, Vec3) {
        let gn = &self.dmp.gains;
        let it = 1.0 / self.tau;
        let q = qmul(&qexp(&[0.5 * rho[0], 0.5 * rho[1], 0.5 * rho[2]]), &self.q);
        let e = rotation_error(g, &q);
        let mut dr = [0.0; 3];
        let mut de = [0.0; 3];
        for a in 0..3 {
            dr[a] = eta[a] * it;
            de[a] = (gn.k * e[a] - gn.d * eta[a] - gn.k * e0[a] * s + gn.k * f[a]) * it;
        }
        (dr, de)
    }

    /// Advances `dt` seconds towards goal orientation `g`.
    pub fn step(&mut self, g: &Quat, dt: f64) {
        let ph = self.phases(dt);
        let fm = self.dmp.forcing.at(ph.sm);
        let f1 = self.dmp.forcing.at(ph.s1);
        self.step_forced(g, dt, &ph, fm, f1);
    }

    /// The phases of the next step of `dt`.
    #[inline]
    pub fn phases(&self, dt: f64) -> StepPhases {
        StepPhases::between(self.s_next, self.dmp.gains.phase(self.t + dt, self.tau))
    }

    pub fn forcing(&self) -> &Forcing {
        &self.dmp.forcing
    }

    /// [`OrientationRun::step`] with the forcing term at the step's midpoint and end already
    /// evaluated (see [`crate::learning::dmp::PositionRun::step_forced`]).
    pub fn step_forced(&mut self, g: &Quat, dt: f64, ph: &StepPhases, fm: Vec3, f1: Vec3) {
        let e0 = match self.e0 {
            Some((goal, e0)) if goal == *g => e0,
            _ => {
                let e0 = rotation_error(g, &self.q0);
                self.e0 = Some((*g, e0));
                e0
            }
        };
        let StepPhases { s0, sm, s1 } = *ph;
        let f0 = self.f_next;
        self.f_next = f1;
        self.s_next = s1;
        let z = [0.0; 3];
        let eta = self.eta;
        let (k1r, k1e) = self.deriv(&z, &eta, g, &e0, s0, &f0);
        let r2 = axpy(&z, &k1r, 0.5 * dt);
        let e2 = axpy(&eta, &k1e, 0.5 * dt);
        let (k2r, k2e) = self.deriv(&r2, &e2, g, &e0, sm, &fm);
        let r3 = axpy(&z, &k2r, 0.5 * dt);
        let e3 = axpy(&eta, &k2e, 0.5 * dt);
        let (k3r, k3e) = self.deriv(&r3, &e3, g, &e0, sm, &fm);
        let r4 = axpy(&z, &k3r, dt);
        let e4 = axpy(&eta, &k3e, dt);
        let (k4r, k4e) = self.deriv(&r4, &e4, g, &e0, s1, &f1);
        let mut rho = [0.0; 3];
        for a in 0..3 {
            rho[a] = dt / 6.0 * (k1r[a] + 2.0 * k2r[a] + 2.0 * k3r[a] + k4r[a]);
            self.eta[a] += dt / 6.0 * (k1e[a] + 2.0 * k2e[a] + 2.0 * k3e[a] + k4e[a]);
        }
        // eq. 19: q(t + dt) = exp(rho / 2) * q(t), re-normalised against round-off.
        let q = qmul(&qexp(&[0.5 * rho[0], 0.5 * rho[1], 0.5 * rho[2]]), &self.q);
        self.q = qnormalize(&q).unwrap_or(self.q);
        self.t += dt;
    }

    pub fn orientation(&self) -> Quat {
        self.q
    }

    /// Angular velocity in rad/s (base frame).
    pub fn angular_velocity(&self) -> Vec3 {
        [
            self.eta[0] / self.tau,
            self.eta[1] / self.tau,
            self.eta[2] / self.tau,
        ]
    }

    /// The phase now (kept from the last step's end).
    pub fn phase(&self) -> f64 {
        self.s_next
    }
}

#[inline]
fn axpy(a: &Vec3, b: &Vec3, k: f64) -> Vec3 {
    [a[0] + b[0] * k, a[1] + b[1] * k, a[2] + b[2] * k]
}

/// Learns a basis-function quaternion DMP from one orientation trajectory sampled every `dt`.
pub fn learn_orientation(
    q: &[Quat],
    dt: f64,
    gains: Gains,
    basis_n: usize,
    overlap: f64,
    how: crate::learning::dmp::WeightFit,
) -> (OrientationDmp, Vec3) {
    let (forcing, w0) = crate::learning::dmp::learn_forcing(
        q,
        dt,
        &gains,
        basis_n,
        overlap,
        how,
        orientation_targets,
    );
    (OrientationDmp { gains, forcing }, w0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learning::dmp::{testutil, WeightFit};
    use crate::math::{from_rpy, qdot, qneg};

    /// A smooth orientation path of the same minimum-jerk + bump shape as the position tests'.
    fn demo() -> (Vec<Quat>, f64) {
        let q = testutil::min_jerk_and_bump()
            .into_iter()
            .map(|(mj, bump)| from_rpy(0.3 * mj + 0.1 * bump, -0.2 * mj, 0.8 * mj - 0.2 * bump))
            .collect();
        (q, testutil::DT)
    }

    fn angle(a: &Quat, b: &Quat) -> f64 {
        crate::math::norm3(&rotation_error(a, b))
    }

    #[test]
    fn reproduces_a_smooth_orientation_demonstration() {
        let (q, dt) = demo();
        let (dmp, w0) = learn_orientation(
            &q,
            dt,
            Gains::critical(4.0, 400.0),
            50,
            0.5,
            WeightFit::LeastSquares,
        );
        let mut r = dmp.start(q[0], w0, 4.0);
        let mut worst: f64 = 0.0;
        for (i, qi) in q.iter().enumerate().skip(1) {
            r.step(&q[400], dt);
            worst = worst.max(angle(&r.orientation(), qi));
            let _ = i;
        }
        assert!(worst < 1e-3, "max error {worst} rad");
    }

    #[test]
    fn converges_with_antipodal_start_and_goal() {
        let (q, dt) = demo();
        let (dmp, _) = learn_orientation(
            &q,
            dt,
            Gains::critical(4.0, 400.0),
            50,
            0.5,
            WeightFit::LeastSquares,
        );
        let g = from_rpy(0.5, 0.4, -1.0);
        let start = from_rpy(-0.2, 0.1, 2.0);
        // Same rotations given with opposite signs: the motions must agree and reach g.
        let mut a = dmp.start(start, [0.0; 3], 4.0);
        let mut b = dmp.start(qneg(&start), [0.0; 3], 4.0);
        let ng = qneg(&g);
        for _ in 0..1200 {
            a.step(&g, dt);
            b.step(&ng, dt);
            assert!(qdot(&a.orientation(), &b.orientation()).abs() > 1.0 - 1e-9);
        }
        assert!(angle(&a.orientation(), &g) < 1e-4);
        assert!(crate::math::norm3(&a.angular_velocity()) < 1e-3);
    }

    #[test]
    fn tracks_a_goal_orientation_moved_mid_rollout() {
        let (q, dt) = demo();
        let (dmp, w0) = learn_orientation(
            &q,
            dt,
            Gains::critical(4.0, 400.0),
            50,
            0.5,
            WeightFit::LeastSquares,
        );
        let mut r = dmp.start(q[0], w0, 4.0);
        let g2 = qmul(&from_rpy(0.0, 0.1, 0.2), &q[400]);
        for i in 0..1200 {
            let g = if i < 150 { q[400] } else { g2 };
            r.step(&g, dt);
        }
        assert!(angle(&r.orientation(), &g2) < 1e-4);
    }

    #[test]
    fn temporal_scaling_keeps_the_orientation_path() {
        let (q, dt) = demo();
        let (dmp, w0) = learn_orientation(
            &q,
            dt,
            Gains::critical(4.0, 400.0),
            50,
            0.5,
            WeightFit::LeastSquares,
        );
        let mut r = dmp.start(q[0], [w0[0] / 3.0, w0[1] / 3.0, w0[2] / 3.0], 12.0);
        let mut worst: f64 = 0.0;
        for i in 1..=1200 {
            r.step(&q[400], dt);
            if i % 3 == 0 {
                worst = worst.max(angle(&r.orientation(), &q[i / 3]));
            }
        }
        assert!(worst < 2e-3, "max error {worst} rad");
    }
}

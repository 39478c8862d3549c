//! Thrusters: geometry, first-order response with saturation, and thrust allocation from a body
//! wrench by pseudo-inverse with redistribution of saturated thrusters.

use nalgebra::{DMatrix, DVector, Vector3, Vector6};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThrusterSpec {
    /// Position in the body frame relative to the centre of gravity (m).
    pub position: [f64; 3],
    /// Direction of positive thrust in the body frame (normalised on use).
    pub direction: [f64; 3],
    /// Largest thrust along `direction` (N).
    pub max_forward_n: f64,
    /// Largest thrust against `direction` (N, a positive number).
    pub max_reverse_n: f64,
    /// Time constant of the first-order thrust response (s).
    pub time_constant_s: f64,
}

/// The 6 x N matrix B with tau = B u: column i is [d_i; r_i x d_i].
pub fn allocation_matrix(thrusters: &[ThrusterSpec]) -> DMatrix<f64> {
    let mut b = DMatrix::zeros(6, thrusters.len());
    for (i, t) in thrusters.iter().enumerate() {
        let d = Vector3::from(t.direction).normalize();
        let m = Vector3::from(t.position).cross(&d);
        for r in 0..3 {
            b[(r, i)] = d[r];
            b[(r + 3, i)] = m[r];
        }
    }
    b
}

/// Result of one allocation.
#[derive(Debug, Clone, PartialEq)]
pub struct Allocation {
    /// Commanded thrust per thruster (N), within limits.
    pub thrusts: Vec<f64>,
    /// The wrench these thrusts produce (body frame).
    pub achieved: Vector6<f64>,
    /// True when at least one thruster hit its limit.
    pub saturated: bool,
}

/// Allocation by the redistributed pseudo-inverse: solve the unconstrained least-norm problem; clamp
/// the thrusters that exceed their limits, fix them, and solve again for the rest with what the
/// fixed ones leave over; repeat until no free thruster exceeds a limit. Far from saturation this is
/// exactly B^+ tau.
#[derive(Debug, Clone)]
pub struct ThrustAllocator {
    b: DMatrix<f64>,
    pinv: DMatrix<f64>,
    min: Vec<f64>,
    max: Vec<f64>,
}

fn pinv(m: &DMatrix<f64>) -> DMatrix<f64> {
    // The SVD of a 6 x N matrix always succeeds; a failure would be a NaN in the profile, which
    // validation rejects. Fall back to zero (no thrust) rather than panicking on a control path.
    m.clone()
        .pseudo_inverse(1e-9)
        .unwrap_or_else(|_| DMatrix::zeros(m.ncols(), m.nrows()))
}

impl ThrustAllocator {
    pub fn new(thrusters: &[ThrusterSpec]) -> Self {
        let b = allocation_matrix(thrusters);
        let pinv = pinv(&b);
        Self {
            b,
            pinv,
            min: thrusters.iter().map(|t| -t.max_reverse_n).collect(),
            max: thrusters.iter().map(|t| t.max_forward_n).collect(),
        }
    }

    pub fn matrix(&self) -> &DMatrix<f64> {
        &self.b
    }

    pub fn allocate(&self, tau: &Vector6<f64>) -> Allocation {
        let n = self.b.ncols();
        let tau_d = DVector::from_column_slice(tau.as_slice());
        let mut u = &self.pinv * &tau_d;
        let mut fixed = vec![false; n];
        let mut saturated = false;
        for _ in 0..n {
            let violating: Vec<usize> = (0..n)
                .filter(|&i| !fixed[i] && (u[i] > self.max[i] + 1e-9 || u[i] < self.min[i] - 1e-9))
                .collect();
            if violating.is_empty() {
                break;
            }
            saturated = true;
            for &i in &violating {
                u[i] = u[i].clamp(self.min[i], self.max[i]);
                fixed[i] = true;
            }
            let free: Vec<usize> = (0..n).filter(|&i| !fixed[i]).collect();
            if free.is_empty() {
                break;
            }
            let mut rest = tau_d.clone();
            for i in (0..n).filter(|&i| fixed[i]) {
                rest -= self.b.column(i) * u[i];
            }
            let bf = self.b.select_columns(free.iter());
            let uf = pinv(&bf) * rest;
            for (k, &i) in free.iter().enumerate() {
                u[i] = uf[k];
            }
        }
        for i in 0..n {
            u[i] = u[i].clamp(self.min[i], self.max[i]);
        }
        let achieved_d = &self.b * &u;
        let achieved = Vector6::from_column_slice(achieved_d.as_slice());
        Allocation {
            thrusts: u.iter().copied().collect(),
            achieved,
            saturated,
        }
    }
}

/// The thrusters' actual thrust, following the commands with a first-order lag.
#[derive(Debug, Clone)]
pub struct ThrusterBank {
    specs: Vec<ThrusterSpec>,
    thrust: Vec<f64>,
}

impl ThrusterBank {
    pub fn new(specs: &[ThrusterSpec]) -> Self {
        Self {
            specs: specs.to_vec(),
            thrust: vec![0.0; specs.len()],
        }
    }

    pub fn thrusts(&self) -> &[f64] {
        &self.thrust
    }

    /// Advances every thruster by `dt` towards its (clamped) command. The exact solution of the
    /// first-order lag over the step, so any step size is stable.
    pub fn step(&mut self, commands: &[f64], dt: f64) {
        for (i, spec) in self.specs.iter().enumerate() {
            let cmd = commands.get(i).copied().unwrap_or(0.0);
            let cmd = if cmd.is_finite() {
                cmd.clamp(-spec.max_reverse_n, spec.max_forward_n)
            } else {
                0.0
            };
            let a = 1.0 - (-dt / spec.time_constant_s).exp();
            self.thrust[i] += (cmd - self.thrust[i]) * a;
        }
    }

    /// The body-frame wrench of the current thrusts.
    pub fn wrench(&self) -> Vector6<f64> {
        let mut w = Vector6::zeros();
        for (spec, t) in self.specs.iter().zip(&self.thrust) {
            let f = Vector3::from(spec.direction).normalize() * *t;
            let m = Vector3::from(spec.position).cross(&f);
            w += Vector6::new(f.x, f.y, f.z, m.x, m.y, m.z);
        }
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Four horizontal thrusters vectored at 45 deg and three vertical ones (the seed's 7).
    fn seven() -> Vec<ThrusterSpec> {
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let h = |x: f64, y: f64, dx: f64, dy: f64| ThrusterSpec {
            position: [x, y, 0.0],
            direction: [dx, dy, 0.0],
            max_forward_n: 100.0,
            max_reverse_n: 80.0,
            time_constant_s: 0.2,
        };
        let v = |x: f64, y: f64| ThrusterSpec {
            position: [x, y, -0.2],
            direction: [0.0, 0.0, 1.0],
            max_forward_n: 100.0,
            max_reverse_n: 80.0,
            time_constant_s: 0.2,
        };
        vec![
            h(0.8, 0.5, s, -s),
            h(0.8, -0.5, s, s),
            h(-0.8, 0.5, s, s),
            h(-0.8, -0.5, s, -s),
            v(0.6, 0.45),
            v(0.6, -0.45),
            v(-0.8, 0.0),
        ]
    }

    #[test]
    fn unsaturated_allocation_is_exact() {
        let a = ThrustAllocator::new(&seven());
        let tau = Vector6::new(30.0, -20.0, 15.0, 3.0, -4.0, 5.0);
        let r = a.allocate(&tau);
        assert!(!r.saturated);
        assert!((r.achieved - tau).norm() < 1e-9, "{}", r.achieved - tau);
    }

    #[test]
    fn saturated_allocation_respects_limits_and_keeps_the_reachable_part() {
        let a = ThrustAllocator::new(&seven());
        // Far more surge than the thrusters can give, plus a small yaw moment.
        let tau = Vector6::new(1000.0, 0.0, 0.0, 0.0, 0.0, 5.0);
        let r = a.allocate(&tau);
        assert!(r.saturated);
        for t in &r.thrusts {
            assert!(*t <= 100.0 + 1e-9 && *t >= -80.0 - 1e-9);
        }
        // Full forward authority: every horizontal thruster contributes to surge at its limit.
        assert!(
            r.achieved[0] > 0.95 * 4.0 * 80.0 * std::f64::consts::FRAC_1_SQRT_2,
            "{}",
            r.achieved[0]
        );
        // Heave and the other axes are not disturbed by the saturation.
        assert!(r.achieved[2].abs() < 1e-6 && r.achieved[3].abs() < 1e-6);
    }

    #[test]
    fn first_order_response_reaches_63_percent_after_one_time_constant() {
        let specs = seven();
        let mut bank = ThrusterBank::new(&specs);
        let cmd = vec![50.0; 7];
        for _ in 0..200 {
            bank.step(&cmd, 0.001);
        }
        let expected = 50.0 * (1.0 - (-1.0f64).exp());
        assert!((bank.thrusts()[0] - expected).abs() < 1e-9);
        // Commands beyond the limit are clamped.
        for _ in 0..10_000 {
            bank.step(&[1e6; 7], 0.01);
        }
        assert!((bank.thrusts()[0] - 100.0).abs() < 1e-6);
    }
}

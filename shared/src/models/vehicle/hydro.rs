//! Fossen's 6-DOF model of a vehicle in water (Fossen 2011, "Handbook of Marine Craft Hydrodynamics
//! and Motion Control", ch. 6-8):
//!
//! ```text
//! M_RB nu_dot + M_A nu_r_dot + C_RB(nu) nu + C_A(nu_r) nu_r + D(nu_r) nu_r + g(eta) = tau
//! nu_r = nu - nu_c,   D(nu_r) = D_L + D_NL |nu_r|
//! ```
//!
//! with diagonal added mass and damping, the body origin at the centre of gravity, and an
//! irrotational current whose body-frame derivative is neglected (it is the product of a slowly
//! varying current and the body rate).
//!
//! Added mass in a rigid-body engine. Applying `-M_A nu_dot` as a force computed from the previous
//! step's acceleration is an explicit algebraic loop that diverges when M_A is comparable to the
//! mass (the work-class vehicle's added mass is about twice its mass). Instead, the engine's body is
//! given the *augmented* inertia: rotational added mass is folded into the inertia tensor exactly
//! (both are diagonal in body axes), and the translational mass is set to `m + a_mean` with
//! `a_mean` the mean of the three translational added masses. The remaining anisotropy is folded
//! into the wrench handed to the engine (see [`Hydrodynamics::integrator_wrench`]) so that the
//! engine's scalar-mass Newton-Euler integration produces exactly Fossen's acceleration. Nothing
//! depends on a previous acceleration, so the scheme is as stable as the engine's own integration.

use nalgebra::{Rotation3, Vector3, Vector6};

use super::profile::VehicleProfile;
use super::G;

/// The hydrodynamic and rigid-body parameters of a vehicle body in water of a given density.
#[derive(Debug, Clone, PartialEq)]
pub struct Hydrodynamics {
    pub mass: f64,
    pub inertia: Vector3<f64>,
    pub added_mass: Vector6<f64>,
    pub linear_damping: Vector6<f64>,
    pub quadratic_damping: Vector6<f64>,
    /// Weight W = m g (N).
    pub weight: f64,
    /// Buoyancy B = rho V g (N).
    pub buoyancy: f64,
    /// Centre of buoyancy in the body frame (m).
    pub r_b: Vector3<f64>,
}

/// A wrench for a rigid-body integrator with scalar mass `integrator_mass` and inertia
/// `inertia + rotational added mass`, body frame, about the centre of gravity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntegratorWrench {
    pub force: Vector3<f64>,
    pub torque: Vector3<f64>,
}

fn lin(v: &Vector6<f64>) -> Vector3<f64> {
    Vector3::new(v[0], v[1], v[2])
}
fn ang(v: &Vector6<f64>) -> Vector3<f64> {
    Vector3::new(v[3], v[4], v[5])
}
fn six(a: Vector3<f64>, b: Vector3<f64>) -> Vector6<f64> {
    Vector6::new(a.x, a.y, a.z, b.x, b.y, b.z)
}

impl Hydrodynamics {
    pub fn from_profile(p: &VehicleProfile, density: f64) -> Self {
        Self {
            mass: p.mass_kg,
            inertia: Vector3::from(p.inertia_kg_m2),
            added_mass: Vector6::from(p.added_mass),
            linear_damping: Vector6::from(p.linear_damping),
            quadratic_damping: Vector6::from(p.quadratic_damping),
            weight: p.mass_kg * G,
            buoyancy: density * p.displaced_volume_m3 * G,
            r_b: Vector3::from(p.centre_of_buoyancy_m),
        }
    }

    fn a11(&self) -> Vector3<f64> {
        lin(&self.added_mass)
    }
    fn a22(&self) -> Vector3<f64> {
        ang(&self.added_mass)
    }

    /// Mean translational added mass: what the integrator's scalar mass carries.
    pub fn mean_translational_added_mass(&self) -> f64 {
        self.a11().sum() / 3.0
    }

    /// The scalar mass to give the rigid-body integrator.
    pub fn integrator_mass(&self) -> f64 {
        self.mass + self.mean_translational_added_mass()
    }

    /// The principal inertia to give the rigid-body integrator: I + diag(K, M, N) added mass.
    pub fn integrator_inertia(&self) -> Vector3<f64> {
        self.inertia + self.a22()
    }

    /// Restoring forces g(eta) as a body-frame wrench acting on the body (i.e. `-g(eta)`):
    /// weight at the centre of gravity, buoyancy at the centre of buoyancy. `world_from_body`
    /// rotates body vectors into NED.
    pub fn restoring(&self, world_from_body: &Rotation3<f64>) -> Vector6<f64> {
        let down = world_from_body.inverse() * Vector3::z();
        let f_g = down * self.weight;
        let f_b = -down * self.buoyancy;
        six(f_g + f_b, self.r_b.cross(&f_b))
    }

    /// Damping as a wrench on the body: `-(D_L + D_NL |nu_r|) nu_r`.
    pub fn damping(&self, nu_r: &Vector6<f64>) -> Vector6<f64> {
        Vector6::from_fn(|i, _| {
            -(self.linear_damping[i] + self.quadratic_damping[i] * nu_r[i].abs()) * nu_r[i]
        })
    }

    /// Added-mass Coriolis and centripetal terms as a wrench on the body: `-C_A(nu_r) nu_r` with
    /// C_A for diagonal M_A (Fossen 2011 eq. 6.43).
    pub fn added_mass_coriolis(&self, nu_r: &Vector6<f64>) -> Vector6<f64> {
        let a1 = self.a11().component_mul(&lin(nu_r));
        let a2 = self.a22().component_mul(&ang(nu_r));
        let w = ang(nu_r);
        let v = lin(nu_r);
        six(a1.cross(&w), a1.cross(&v) + a2.cross(&w))
    }

    /// Rigid-body Coriolis and centripetal terms as a wrench on the body: `-C_RB(nu) nu` for the
    /// origin at the centre of gravity.
    pub fn rigid_body_coriolis(&self, nu: &Vector6<f64>) -> Vector6<f64> {
        let v = lin(nu);
        let w = ang(nu);
        let iw = self.inertia.component_mul(&w);
        six(-(w.cross(&v)) * self.mass, -w.cross(&iw))
    }

    /// Fossen's body-frame acceleration nu_dot under the external wrench `tau` (thrust and any other
    /// applied load, body frame, about the CG), for a current `nu_c` (body frame, irrotational).
    pub fn acceleration(
        &self,
        nu: &Vector6<f64>,
        nu_c: &Vector3<f64>,
        world_from_body: &Rotation3<f64>,
        tau: &Vector6<f64>,
    ) -> Vector6<f64> {
        let nu_r = six(lin(nu) - nu_c, ang(nu));
        let rhs = tau
            + self.restoring(world_from_body)
            + self.damping(&nu_r)
            + self.added_mass_coriolis(&nu_r)
            + self.rigid_body_coriolis(nu);
        let m = Vector6::new(
            self.mass,
            self.mass,
            self.mass,
            self.inertia.x,
            self.inertia.y,
            self.inertia.z,
        ) + self.added_mass;
        rhs.component_div(&m)
    }

    /// The wrench to hand to a rigid-body integrator whose body has scalar mass
    /// [`Self::integrator_mass`] and inertia [`Self::integrator_inertia`], so that its Newton-Euler
    /// integration (which supplies `m_int (w x v)` and `w x (I_int w)` itself) yields Fossen's
    /// acceleration. `tau` is the external wrench (thrust etc.); `nu_c` the body-frame current.
    ///
    /// Translation: Fossen gives `(m + A11) v_dot = G` with `G = tau_f + restoring + damping
    /// - m (w x v) + (A11 v_r) x w`; the integrator gives `m_int (v_dot + w x v) = F`, hence
    /// `F = m_int (m + A11)^-1 G + m_int (w x v)`.
    /// Rotation: the integrator's gyroscopic term `w x ((I + A22) w)` equals Fossen's rigid-body and
    /// rotational added-mass terms, so the torque is the external torque plus restoring, damping and
    /// the Munk moment `(A11 v_r) x v_r`.
    pub fn integrator_wrench(
        &self,
        nu: &Vector6<f64>,
        nu_c: &Vector3<f64>,
        world_from_body: &Rotation3<f64>,
        tau: &Vector6<f64>,
    ) -> IntegratorWrench {
        let v = lin(nu);
        let w = ang(nu);
        let v_r = v - nu_c;
        let nu_r = six(v_r, w);
        let loads = tau + self.restoring(world_from_body) + self.damping(&nu_r);
        let a1v = self.a11().component_mul(&v_r);
        let g = lin(&loads) - w.cross(&v) * self.mass + a1v.cross(&w);
        let m_int = self.integrator_mass();
        let scale = Vector3::from_fn(|i, _| m_int / (self.mass + self.a11()[i]));
        let force = g.component_mul(&scale) + w.cross(&v) * m_int;
        let torque = ang(&loads) + a1v.cross(&v_r);
        IntegratorWrench { force, torque }
    }

    /// Restoring moment about the body x axis when heeled by `roll` (rad) at zero pitch, for a
    /// neutrally balanced body: the hand formula `-B * BG * sin(roll)`.
    pub fn righting_moment_hand(&self, roll: f64) -> f64 {
        -self.buoyancy * (-self.r_b.z) * roll.sin()
    }

    /// Linearised roll natural frequency (rad/s) for small angles: sqrt(B BG / (I_xx + K_pdot)).
    pub fn roll_natural_frequency(&self) -> f64 {
        (self.buoyancy * (-self.r_b.z) / (self.inertia.x + self.added_mass[3])).sqrt()
    }

    /// Steady speed along body axis `i` (0..3) under a constant force `f` in still water: the root of
    /// `D_L u + D_NL u |u| = f`.
    pub fn terminal_speed(&self, i: usize, f: f64) -> f64 {
        let (a, b) = (self.quadratic_damping[i], self.linear_damping[i]);
        let s = f.signum();
        let f = f.abs();
        if a <= 0.0 {
            return s * f / b;
        }
        s * (-b + (b * b + 4.0 * a * f).sqrt()) / (2.0 * a)
    }

    /// Mass matrix diagonal (rigid body plus added mass).
    pub fn total_mass_diagonal(&self) -> Vector6<f64> {
        Vector6::new(
            self.mass,
            self.mass,
            self.mass,
            self.inertia.x,
            self.inertia.y,
            self.inertia.z,
        ) + self.added_mass
    }

    /// Kinetic energy of the body including the added mass: 0.5 nu_r^T M nu_r (J).
    pub fn kinetic_energy(&self, nu: &Vector6<f64>) -> f64 {
        let m = self.total_mass_diagonal();
        0.5 * (0..6).map(|i| m[i] * nu[i] * nu[i]).sum::<f64>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn body() -> Hydrodynamics {
        Hydrodynamics {
            mass: 13.5,
            inertia: Vector3::new(0.26, 0.23, 0.37),
            added_mass: Vector6::new(6.357, 7.121, 18.686, 0.186, 0.135, 0.222),
            linear_damping: Vector6::new(13.7, 0.0, 33.0, 0.0, 0.8, 0.0),
            quadratic_damping: Vector6::new(141.0, 217.0, 190.0, 1.192, 0.47, 1.5),
            weight: 13.5 * G,
            buoyancy: 1028.0 * 0.0134 * G,
            r_b: Vector3::new(0.0, 0.0, -0.01),
        }
    }

    #[test]
    fn restoring_wrench_matches_the_hand_calculation() {
        let h = body();
        // Level: net vertical force W - B (down positive), no moment.
        let level = h.restoring(&Rotation3::identity());
        assert!((level[2] - (h.weight - h.buoyancy)).abs() < 1e-9);
        assert!(ang(&level).norm() < 1e-12);
        // Heeled by 20 deg: righting moment -B BG sin(phi) about x.
        let phi = 20f64.to_radians();
        let r = Rotation3::from_euler_angles(phi, 0.0, 0.0);
        let m = h.restoring(&r)[3];
        assert!((m - h.righting_moment_hand(phi)).abs() < 1e-9, "{m}");
        assert!((m - (-1028.0 * 0.0134 * G * 0.01 * phi.sin())).abs() < 1e-9);
    }

    #[test]
    fn integrator_wrench_reproduces_fossen_acceleration() {
        let h = body();
        let nu = Vector6::new(0.4, -0.2, 0.1, 0.3, -0.2, 0.5);
        let nu_c = Vector3::new(0.1, 0.05, 0.0);
        let r = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7).to_rotation_matrix();
        let tau = Vector6::new(20.0, -5.0, 3.0, 0.5, 0.2, -0.4);
        let fossen = h.acceleration(&nu, &nu_c, &r, &tau);
        // The integrator: scalar mass m_int, inertia I + A22, Newton-Euler in the body frame.
        let wr = h.integrator_wrench(&nu, &nu_c, &r, &tau);
        let v = lin(&nu);
        let w = ang(&nu);
        let m_int = h.integrator_mass();
        let i_int = h.integrator_inertia();
        let v_dot = wr.force / m_int - w.cross(&v);
        let w_dot = (wr.torque - w.cross(&i_int.component_mul(&w))).component_div(&i_int);
        // Fossen's rotational equation with diagonal inertia: the same gyroscopic terms.
        for i in 0..3 {
            assert!(
                (v_dot[i] - fossen[i]).abs() < 1e-12,
                "lin {i}: {} vs {}",
                v_dot[i],
                fossen[i]
            );
            assert!(
                (w_dot[i] - fossen[i + 3]).abs() < 1e-12,
                "ang {i}: {} vs {}",
                w_dot[i],
                fossen[i + 3]
            );
        }
    }

    #[test]
    fn terminal_speed_balances_the_damping() {
        let h = body();
        let u = h.terminal_speed(0, 40.0);
        let d = h.damping(&Vector6::new(u, 0.0, 0.0, 0.0, 0.0, 0.0))[0];
        assert!((d + 40.0).abs() < 1e-9);
        assert!(h.terminal_speed(1, -10.0) < 0.0);
    }

    #[test]
    fn coriolis_terms_do_no_work() {
        // C(nu) is skew-symmetric, so nu^T C(nu) nu = 0 (energy conservation of the inertial terms).
        let h = body();
        let nu = Vector6::new(0.4, -0.2, 0.1, 0.3, -0.2, 0.5);
        assert!(nu.dot(&h.added_mass_coriolis(&nu)).abs() < 1e-12);
        assert!(nu.dot(&h.rigid_body_coriolis(&nu)).abs() < 1e-12);
    }
}

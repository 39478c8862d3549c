//! The divergence check of every tick: the physics must stay within the range a real vehicle can
//! reach, or the simulation is latched as diverged.

use nalgebra::Vector3;
use thiserror::Error;

use super::{BodyPart, SimError, Simulation};
use crate::convert::vec_na;

/// The physics left the range a real vehicle can reach: a numerical explosion (or a bug feeding
/// one), caught at the first tick it shows so that no NaN or 1e14 m value reaches a recording,
/// a status message or a skill.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("the simulation diverged at t = {t:.2} s: {reason}")]
pub struct Divergence {
    /// Simulation time of the first tick that failed the check (s).
    pub t: f64,
    pub reason: DivergenceReason,
}

/// Bounds of the divergence check. A work-class vehicle does about 1.5 m/s and 1 rad/s and its arm
/// joints at most a few rad/s, so these are one order of magnitude beyond anything physical, and
/// far below where the explosion ends (6.7e14 m was seen when torques accumulated).
pub const DIVERGENCE_MAX_SPEED_M_S: f64 = 20.0;
pub const DIVERGENCE_MAX_RATE_RAD_S: f64 = 30.0;
/// The tool cannot be further from the manipulator base than the arm's reach; joints pulled apart
/// by more than this factor mean the multibody has come apart numerically.
pub const DIVERGENCE_MAX_REACH_FACTOR: f64 = 1.5;

/// Which bound of the divergence check a state broke, with the values that broke it.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DivergenceReason {
    #[error(
        "{body}: non-finite state (position {position:?}, velocity {velocity:?}, rate {rate:?})"
    )]
    NonFinite {
        body: BodyPart,
        position: Vector3<f64>,
        velocity: Vector3<f64>,
        rate: Vector3<f64>,
    },
    /// Speed (m/s) beyond [`DIVERGENCE_MAX_SPEED_M_S`].
    #[error("{body}: speed {speed:.3e} m/s (bound {bound} m/s)", bound = DIVERGENCE_MAX_SPEED_M_S)]
    Speed { body: BodyPart, speed: f64 },
    /// Rotation rate (rad/s) beyond [`DIVERGENCE_MAX_RATE_RAD_S`].
    #[error("{body}: rotation rate {rate:.3e} rad/s (bound {bound} rad/s)", bound = DIVERGENCE_MAX_RATE_RAD_S)]
    Rate { body: BodyPart, rate: f64 },
    /// The tool's distance from the manipulator base (m) beyond [`DIVERGENCE_MAX_REACH_FACTOR`]
    /// times the arm's reach (m), or not finite.
    #[error("tool {distance:.3e} m from the manipulator base (reach {reach:.2} m)")]
    Reach { distance: f64, reach: f64 },
}

/// Checks one rigid body's state: finite and within the speed bounds.
fn check_body(
    body: BodyPart,
    pos: &Vector3<f64>,
    v: &Vector3<f64>,
    w: &Vector3<f64>,
) -> Result<(), DivergenceReason> {
    if !pos
        .iter()
        .chain(v.iter())
        .chain(w.iter())
        .all(|x| x.is_finite())
    {
        return Err(DivergenceReason::NonFinite {
            body,
            position: *pos,
            velocity: *v,
            rate: *w,
        });
    }
    if v.norm() > DIVERGENCE_MAX_SPEED_M_S {
        return Err(DivergenceReason::Speed {
            body,
            speed: v.norm(),
        });
    }
    if w.norm() > DIVERGENCE_MAX_RATE_RAD_S {
        return Err(DivergenceReason::Rate {
            body,
            rate: w.norm(),
        });
    }
    Ok(())
}

impl Simulation {
    /// The divergence check of every tick: vehicle and arm links finite and within physical speed
    /// bounds, the tool within reach of the manipulator base.
    pub(super) fn check_state(&self) -> Result<(), DivergenceReason> {
        if let Some(rb) = self.world.bodies.get(self.h.vehicle) {
            check_body(
                BodyPart::Vehicle,
                &vec_na(rb.translation()),
                &vec_na(rb.linvel()),
                &vec_na(rb.angvel()),
            )?;
        }
        for (i, h) in self.h.links.iter().enumerate() {
            if let Some(rb) = self.world.bodies.get(*h) {
                check_body(
                    BodyPart::ArmLink(i),
                    &vec_na(rb.translation()),
                    &vec_na(rb.linvel()),
                    &vec_na(rb.angvel()),
                )?;
            }
        }
        if self.config.arm_enabled {
            let reach = (self.ee_isometry_world().translation.vector
                - self.arm_base_isometry().translation.vector)
                .norm();
            let bound = DIVERGENCE_MAX_REACH_FACTOR * self.arm.reach();
            if !reach.is_finite() || reach > bound {
                return Err(DivergenceReason::Reach {
                    distance: reach,
                    reach: self.arm.reach(),
                });
            }
        }
        Ok(())
    }

    /// The first divergence seen, if any (latched: once diverged, always diverged).
    pub fn divergence(&self) -> Option<&Divergence> {
        self.diverged.as_ref()
    }

    /// `Err` once the simulation has diverged; callers that record or act on the state check it.
    pub fn check(&self) -> Result<(), SimError> {
        self.diverged
            .clone()
            .map_or(Ok(()), |d| Err(SimError::Diverged(d)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SimConfig;
    use crate::sim::ControlInput;
    use shared::models::scene::Scene;

    #[test]
    fn the_divergence_check_passes_physical_states_and_names_the_body_of_a_runaway_one() {
        let z = Vector3::zeros();
        assert!(check_body(
            BodyPart::Vehicle,
            &Vector3::new(0.0, 0.0, 100.0),
            &Vector3::new(1.5, 0.0, 0.0),
            &Vector3::new(0.0, 0.0, 1.0)
        )
        .is_ok());
        let nan = check_body(
            BodyPart::ArmLink(2),
            &Vector3::new(f64::NAN, 0.0, 0.0),
            &z,
            &z,
        )
        .unwrap_err();
        assert!(
            matches!(
                nan,
                DivergenceReason::NonFinite {
                    body: BodyPart::ArmLink(2),
                    ..
                }
            ),
            "{nan:?}"
        );
        assert_eq!(
            nan.to_string(),
            format!(
                "arm link 3: non-finite state (position {:?}, velocity {z:?}, rate {z:?})",
                Vector3::new(f64::NAN, 0.0, 0.0)
            )
        );
        let fast =
            check_body(BodyPart::Vehicle, &z, &Vector3::new(6.7e14, 0.0, 0.0), &z).unwrap_err();
        assert_eq!(
            fast,
            DivergenceReason::Speed {
                body: BodyPart::Vehicle,
                speed: 6.7e14
            }
        );
        assert_eq!(
            fast.to_string(),
            "vehicle: speed 6.700e14 m/s (bound 20 m/s)"
        );
        let spin =
            check_body(BodyPart::ArmLink(5), &z, &z, &Vector3::new(0.0, 0.0, 1e3)).unwrap_err();
        assert_eq!(
            spin.to_string(),
            "arm link 6: rotation rate 1.000e3 rad/s (bound 30 rad/s)"
        );
        let inf = check_body(
            BodyPart::Vehicle,
            &z,
            &Vector3::new(f64::INFINITY, 0.0, 0.0),
            &z,
        )
        .unwrap_err();
        assert!(
            matches!(
                inf,
                DivergenceReason::NonFinite {
                    body: BodyPart::Vehicle,
                    ..
                }
            ),
            "{inf:?}"
        );
        let far = DivergenceReason::Reach {
            distance: 6.7e14,
            reach: 1.6,
        };
        assert_eq!(
            far.to_string(),
            "tool 6.700e14 m from the manipulator base (reach 1.60 m)"
        );
    }

    #[test]
    fn a_fresh_simulation_passes_the_check_and_a_latched_divergence_is_an_error() {
        let mut sim = Simulation::new(SimConfig::default(), Scene::default(), 1).unwrap();
        for _ in 0..50 {
            sim.tick(&ControlInput::station_keeping());
        }
        assert!(sim.check().is_ok() && sim.divergence().is_none());
        sim.diverged = Some(Divergence {
            t: 1.0,
            reason: DivergenceReason::Speed {
                body: BodyPart::Vehicle,
                speed: 6.7e14,
            },
        });
        let e = sim.check().unwrap_err().to_string();
        assert_eq!(
            e,
            "the simulation diverged at t = 1.00 s: vehicle: speed 6.700e14 m/s (bound 20 m/s)"
        );
        assert!(sim
            .status("rov1")
            .alerts
            .iter()
            .any(|a| a.contains("diverged")));
    }
}

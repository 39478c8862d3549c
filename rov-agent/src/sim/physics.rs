//! The rapier world of a simulation, copyable mid-run.
//!
//! rapier keeps its state in its sets, islands, broad and narrow phase (all `Clone`, and what its
//! snapshots hold) and its pipelines only as workspace (rapier 0.36's own words; a pipeline that
//! comes into existence re-primes what it memoises). A copy clones the state and starts fresh
//! pipelines, as a restored snapshot does, and continues bit for bit like the original (the test
//! `a_copied_simulation_continues_bit_for_bit_like_the_original` in `sim/tests.rs` checks it). The
//! latency experiment copies the vehicle after its station-keeping warm-up instead of simulating
//! the same warm-up again for every run that shares it.

use rapier3d::prelude::{CollisionPipeline, PhysicsPipeline, PhysicsWorld};
use std::ops::{Deref, DerefMut};

pub(crate) struct Physics(pub(crate) PhysicsWorld);

impl Clone for Physics {
    fn clone(&self) -> Self {
        let w = &self.0;
        Self(PhysicsWorld {
            gravity: w.gravity,
            integration_parameters: w.integration_parameters,
            physics_pipeline: PhysicsPipeline::new(),
            collision_pipeline: CollisionPipeline::new(),
            islands: w.islands.clone(),
            broad_phase: w.broad_phase.clone(),
            narrow_phase: w.narrow_phase.clone(),
            bodies: w.bodies.clone(),
            colliders: w.colliders.clone(),
            impulse_joints: w.impulse_joints.clone(),
            multibody_joints: w.multibody_joints.clone(),
            soft_bodies: w.soft_bodies.clone(),
            ccd_solver: w.ccd_solver.clone(),
        })
    }
}

impl Deref for Physics {
    type Target = PhysicsWorld;
    fn deref(&self) -> &PhysicsWorld {
        &self.0
    }
}

impl DerefMut for Physics {
    fn deref_mut(&mut self) -> &mut PhysicsWorld {
        &mut self.0
    }
}

#[cfg(test)]
mod tests {
    use crate::{ArmCommand, ControlInput, SimConfig, Simulation};
    use shared::models::scene::Scene;

    /// Every body's pose and velocity, bit for bit.
    fn state_bits(sim: &Simulation) -> Vec<u32> {
        sim.world
            .bodies
            .iter()
            .flat_map(|(_, b)| {
                let p = b.position();
                let mut v: Vec<f32> = p.translation.to_array().to_vec();
                v.extend(p.rotation.to_array());
                v.extend(b.linvel().to_array());
                v.extend(b.angvel().to_array());
                v.into_iter().map(f32::to_bits).collect::<Vec<_>>()
            })
            .collect()
    }

    /// The copy is taken mid-sway in the strong current with the arm moving; from then on the
    /// original and the copy get the same inputs, and every body of both stays the same to the last
    /// bit, as do the status reports (positions, joints, thrusts, the current's turbulence).
    #[test]
    fn a_copied_simulation_continues_bit_for_bit_like_the_original() {
        let config = SimConfig {
            current: shared::models::vehicle::current::CurrentConfig::named("strong").unwrap(),
            ..SimConfig::default()
        };
        let mut sim = Simulation::new(config, Scene::default(), 5).unwrap();
        let ready = sim.joints();
        let input = |tick: u32| {
            let mut joints = ready;
            for (i, q) in joints.iter_mut().enumerate() {
                *q += 0.4 * (0.01 * f64::from(tick) + i as f64).sin();
            }
            ControlInput {
                arm: ArmCommand::Joints(joints),
                ..ControlInput::station_keeping()
            }
        };
        for tick in 0..400 {
            sim.tick(&input(tick));
        }
        let mut copy = sim.clone();
        let mut diverged_from_start = false;
        let start = state_bits(&sim);
        for tick in 400..1000 {
            sim.tick(&input(tick));
            copy.tick(&input(tick));
            let now = state_bits(&sim);
            assert_eq!(now, state_bits(&copy), "tick {tick}");
            diverged_from_start |= now != start;
        }
        assert!(diverged_from_start, "the bodies never moved");
        assert_eq!(
            serde_json::to_string(&sim.status("rov")).unwrap(),
            serde_json::to_string(&copy.status("rov")).unwrap()
        );
    }
}

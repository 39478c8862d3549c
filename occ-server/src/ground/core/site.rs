//! The work site the ground holds (`GET /api/v1/scene`) and a valve moved in it
//! (`PUT /api/v1/scene/valves/{id}`): the ground's site changes, and every provisioned vehicle
//! that is alive is told to move the valve in its simulation.

use super::{GroundCore, GroundError};
use crate::ground::GroundEvent;
use shared::models::scene::Scene;
use shared::pose::Pose;
use shared::wire::protocol::Command;
use std::sync::Arc;

/// A valve moved: the site now, and the command that carries the move to each vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct ValveMoved {
    pub scene: Scene,
    /// (vehicle, command id), one per provisioned vehicle alive when the valve moved.
    pub commands: Vec<(String, String)>,
}

impl GroundCore {
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Moves valve `id` onto whichever panel's face holds `pose`. Refused, with nothing changed
    /// and nothing sent, when the site has no such valve or no panel holds the pose.
    pub fn move_valve(
        &mut self,
        now: f64,
        id: &str,
        pose: Pose,
    ) -> Result<ValveMoved, GroundError> {
        self.check_active()?;
        self.scene.move_valve(id, pose)?;
        self.out
            .events
            .push(GroundEvent::Scene(Arc::new(self.scene.clone())));
        let vehicles: Vec<String> = self
            .fleet
            .list()
            .into_iter()
            .filter(|v| v.alive && v.verified)
            .map(|v| v.id)
            .collect();
        let commands = vehicles
            .into_iter()
            .map(|v| {
                let command = Command::MoveValve {
                    valve_id: id.to_string(),
                    pose,
                };
                let c = self.send(now, &v, command, None, None);
                (v, c)
            })
            .collect();
        Ok(ValveMoved {
            scene: self.scene.clone(),
            commands,
        })
    }
}

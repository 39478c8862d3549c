//! The predictive display's ground side: every teleoperation sample the core sends and every
//! status it believes go through the vehicle's [`Predictor`] (`shared::models::predict`), and
//! each prediction it makes is a [`GroundEvent::Prediction`]: the console draws it as the ghost
//! arm, and the latency experiment's predictive operator reads the same events. Part of
//! [`GroundCore`]'s step; no I/O, time an argument.

use super::GroundCore;
use crate::ground::GroundEvent;
use shared::models::predict::{Observed, Prediction, Predictor, PredictorConfig};
use shared::wire::protocol::{GripperCommand, Status, TeleopSample};

/// One vehicle being flown: its predictor and the gripper command last sent.
pub(super) struct Flying {
    predictor: Predictor,
    gripper: Option<GripperCommand>,
}

impl Flying {
    fn new() -> Self {
        Self {
            predictor: Predictor::new(PredictorConfig::default()),
            gripper: None,
        }
    }

    fn event(&self, vehicle: &str, prediction: Prediction) -> GroundEvent {
        GroundEvent::Prediction {
            vehicle: vehicle.to_string(),
            prediction: Box::new(prediction),
            gripper: self.gripper,
        }
    }
}

impl GroundCore {
    /// The one-way delay the prediction assumes: half the configured round trip, else half the
    /// measured command round trip, else none.
    fn one_way_delay_s(&self) -> f64 {
        let configured = self.tracker.link().round_trip_s;
        if configured > 0.0 {
            0.5 * configured
        } else {
            self.tracker.srtt().map_or(0.0, |rtt| 0.5 * rtt)
        }
    }

    /// The vehicle's predictor (made on first use), assuming the link's delay as it is now.
    fn flying_for(&mut self, vehicle: &str) -> &mut Flying {
        let delay = self.one_way_delay_s();
        let flying = self
            .flying
            .entry(vehicle.to_string())
            .or_insert_with(Flying::new);
        flying.predictor.set_delay(delay);
        flying
    }

    /// A teleoperation sample left for `vehicle` at `now`.
    pub(super) fn predict_sent(&mut self, now: f64, vehicle: &str, sample: &TeleopSample) {
        let flying = self.flying_for(vehicle);
        let changed = sample.gripper.is_some() && sample.gripper != flying.gripper;
        if sample.gripper.is_some() {
            flying.gripper = sample.gripper;
        }
        if let Some(prediction) = flying.predictor.sent(now, &sample.master_sample(), changed) {
            let event = flying.event(vehicle, prediction);
            self.out.events.push(event);
        }
    }

    /// A believed status of `vehicle` arrived at `now`: the prediction's anchor and its check.
    /// Returns the prediction's event while the vehicle is flown (it follows the status's).
    pub(super) fn predict_status(
        &mut self,
        now: f64,
        vehicle: &str,
        status: &Status,
    ) -> Option<GroundEvent> {
        let flying = self.flying_for(vehicle);
        let observed = Observed {
            received_at: now,
            pose: status.pose,
            ee: status.ee,
            ee_base: status.ee_base,
            joints: status.joints.clone(),
        };
        let prediction = flying.predictor.observed(observed)?;
        Some(flying.event(vehicle, prediction))
    }
}

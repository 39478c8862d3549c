//! The predictive display's model: where the teleoperation input already sent will put the arm
//! (and the vehicle) once it has crossed the uplink, from what the ground knows: every sample it
//! sent and when, the latest (delayed) status, and the link's one-way delay.
//!
//! The arm's target is replayed on the ground with the vehicle's own mapping
//! (`shared::models::teleop`, seed eq. 2) and kinematics (`shared::models::kinematics`): every sample
//! sent moves a replica of the target by the same increment the vehicle will apply when the sample
//! arrives, and the damped-least-squares IK places the arm there within its joint limits (a target
//! out of reach is pulled back to where the arm can be, as the vehicle's mapping anchors on it).
//! The replica is anchored on the arm the status shows once the vehicle has applied all the input
//! and the status shows the arm at rest (or, failing that, `settle_s` later), so that the ghost
//! meets the live arm when the hand stops, and a correction read from the delayed picture starts
//! from the arm the picture shows. What the model cannot know, the vehicle's sway in the current and the
//! arm's servo lag and sag, shows as the disagreement of each earlier prediction with the status
//! that reports the same moment.
//!
//! In vehicle mode the body-frame velocity the mapping commands (eq. 1) is integrated over the
//! samples still in flight on top of the status's pose (heading is not predicted).
//!
//! Pure and synchronous: times are arguments (the ground's clock), nothing is read or sent.

use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

use super::kinematics::{solve_ik, ArmModel, IkError, IkOptions, Joints, N_JOINTS};
use super::teleop::{MasterSample, Teleop, TeleopConfig, TeleopOutput};
use crate::pose::Pose;

/// How the predictor is set up: the vehicle's mapping and arm, and how long the arm takes to
/// settle once the last increment has arrived.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictorConfig {
    pub teleop: TeleopConfig,
    pub arm: ArmModel,
    /// The IK the replica is placed by: the vehicle's own (`rov_agent` `SimConfig::ik`: 40
    /// damped-least-squares iterations per control tick from the previous joints, no restarts),
    /// run for the two control ticks (50 Hz) between two samples (25 Hz).
    pub ik: IkOptions,
    /// Once the last input that moved the target has arrived, the arm counts as settled (the
    /// replica anchored on the status again) when the status shows it at rest: its end effector
    /// slower than `rest_speed_m_s` (and `rest_rate_rad_s`) over `rest_window_s`...
    pub rest_speed_m_s: f64,
    pub rest_rate_rad_s: f64,
    pub rest_window_s: f64,
    /// ... or at the latest this long after the input arrived, s.
    pub settle_s: f64,
    /// Predictions stop this long (and a round trip) after the last sample sent, once the ghost has
    /// met the arm, s.
    pub idle_after_s: f64,
}

impl Default for PredictorConfig {
    fn default() -> Self {
        Self {
            teleop: TeleopConfig::default(),
            arm: ArmModel::work_class(),
            ik: IkOptions {
                max_iterations: 80,
                restarts: false,
                ..IkOptions::default()
            },
            rest_speed_m_s: 0.01,
            rest_rate_rad_s: 0.02,
            rest_window_s: 0.3,
            settle_s: 3.0,
            idle_after_s: 2.0,
        }
    }
}

/// What a status tells the predictor: the delayed picture.
#[derive(Debug, Clone, PartialEq)]
pub struct Observed {
    /// When it arrived (ground clock, s).
    pub received_at: f64,
    /// Vehicle pose in the world.
    pub pose: Pose,
    /// End effector in the world.
    pub ee: Pose,
    /// End effector in the manipulator base frame.
    pub ee_base: Pose,
    /// Joint angles (rad); fewer than six: none reported.
    pub joints: Vec<f64>,
}

/// The predicted picture at one moment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Prediction {
    /// When it was made (ground clock, s).
    pub t: f64,
    /// When the last sample sent takes effect on the vehicle (ground clock, s): the moment the
    /// prediction is for.
    pub effective_at: f64,
    /// How far ahead of the delayed picture the prediction reaches (s): from the moment the
    /// latest status shows to `effective_at`, never negative.
    pub horizon_s: f64,
    /// The one-way delay assumed (s).
    pub delay_s: f64,
    /// Predicted end effector in the manipulator base frame.
    pub ee_base: Pose,
    /// Predicted end effector in the world (the predicted vehicle pose with the arm's mount).
    pub ee: Pose,
    /// Predicted vehicle pose in the world.
    pub vehicle: Pose,
    /// Joint angles that put the arm there.
    pub joints: Vec<f64>,
    /// False when the commanded target is out of the arm's reach (the ghost shows the closest).
    pub reachable: bool,
    /// True while input sent recently has not yet been applied and tracked: the ghost leads the
    /// live arm. False: the ghost is the live arm.
    pub flying: bool,
    /// Distance between the latest status's end effector and what was predicted for the moment it
    /// shows (m), once there is such a prediction.
    pub disagreement_m: Option<f64>,
    /// The same for orientation (rad).
    pub disagreement_rad: Option<f64>,
}

/// The predictor of one vehicle.
#[derive(Debug, Clone)]
pub struct Predictor {
    config: PredictorConfig,
    ik: IkOptions,
    mapping: Teleop,
    /// The replica of the vehicle's arm target, once anchored on a status.
    target: Option<Pose>,
    joints: Joints,
    reachable: bool,
    latest: Option<Observed>,
    delay_s: f64,
    /// When the last sample was sent, and the last one that moved anything (ground clock).
    last_sent_at: Option<f64>,
    last_motion_at: Option<f64>,
    /// Vehicle-mode velocities in flight: (sent at, body-frame velocity).
    velocities: VecDeque<(f64, [f64; 3])>,
    /// Earlier predictions of the end effector (base frame), by the moment they are for.
    history: VecDeque<(f64, Pose)>,
    /// The arm in recent statuses, by the moment each shows: whether it is at rest.
    recent: VecDeque<(f64, Pose)>,
    /// All input has arrived and the arm has settled, as of the latest status.
    settled: bool,
    disagreement: Option<(f64, f64)>,
}

impl Predictor {
    pub fn new(config: PredictorConfig) -> Self {
        let ik = config.ik;
        Self {
            mapping: Teleop::new(config.teleop),
            joints: config.arm.ready,
            config,
            ik,
            target: None,
            reachable: true,
            latest: None,
            delay_s: 0.0,
            last_sent_at: None,
            last_motion_at: None,
            velocities: VecDeque::new(),
            history: VecDeque::new(),
            recent: VecDeque::new(),
            settled: true,
            disagreement: None,
        }
    }

    /// The link's one-way delay as configured or measured (s).
    pub fn set_delay(&mut self, one_way_s: f64) {
        if one_way_s.is_finite() && one_way_s >= 0.0 {
            self.delay_s = one_way_s;
        }
    }

    pub fn delay_s(&self) -> f64 {
        self.delay_s
    }

    /// The moment the latest status shows (ground clock): its arrival less one delay.
    fn shown_at(&self) -> Option<f64> {
        self.latest.as_ref().map(|s| s.received_at - self.delay_s)
    }

    /// A sample was sent to the vehicle at `now`. Returns the prediction it leads to (none before
    /// the first status).
    pub fn sent(
        &mut self,
        now: f64,
        sample: &MasterSample,
        gripper_changed: bool,
    ) -> Option<Prediction> {
        self.anchor();
        self.last_sent_at = Some(now);
        let anchor = self.target.unwrap_or(Pose::IDENTITY);
        let moved = match self.mapping.step(sample, &anchor) {
            TeleopOutput::Idle => false,
            TeleopOutput::Arm(next) => {
                let moved = (next.translation() - anchor.translation()).norm() > 1e-9
                    || next.rotation().angle_to(&anchor.rotation()) > 1e-9;
                if moved && self.target.is_some() {
                    self.place(next);
                }
                moved
            }
            TeleopOutput::Vehicle { velocity, .. } => {
                self.velocities.push_back((now, velocity));
                velocity.iter().any(|v| *v != 0.0)
            }
        };
        if moved || gripper_changed {
            self.last_motion_at = Some(now);
            self.settled = false;
        }
        let prediction = self.prediction(now)?;
        self.history
            .push_back((prediction.effective_at, prediction.ee_base));
        Some(prediction)
    }

    /// A status arrived. Returns the prediction as it stands now while something is being flown
    /// (samples sent within `idle_after_s` and a round trip) and until the ghost has met the arm,
    /// else None.
    pub fn observed(&mut self, status: Observed) -> Option<Prediction> {
        let now = status.received_at;
        let shows = now - self.delay_s;
        // The earlier prediction for the moment this status shows: the newest one due by then.
        while self.history.len() > 1 && self.history.get(1).is_some_and(|(at, _)| *at <= shows) {
            self.history.pop_front();
        }
        if let Some((at, predicted)) = self.history.front() {
            if *at <= shows {
                let pos = (predicted.translation() - status.ee_base.translation()).norm();
                let rot = predicted.rotation().angle_to(&status.ee_base.rotation());
                self.disagreement = Some((pos, rot));
            }
        }
        self.recent.push_back((shows, status.ee_base));
        while self.recent.len() > 2
            && self
                .recent
                .get(1)
                .is_some_and(|(at, _)| *at <= shows - self.config.rest_window_s)
        {
            self.recent.pop_front();
        }
        self.latest = Some(status);
        // Once settled, settled until the next input moves something (a delay that grows later
        // does not make old input pending again).
        self.settled = self.settled || self.settles();
        if self.settled {
            // All input has arrived and the arm has had time to track it: the ghost is the arm.
            self.target = None;
            self.velocities.clear();
        }
        let active = self.last_sent_at.is_some_and(|t| {
            now - t <= self.config.idle_after_s + 2.0 * self.delay_s || !self.settled
        });
        if !active {
            return None;
        }
        self.anchor();
        self.prediction(now)
    }

    /// Whether everything sent has arrived by the moment the latest status shows and the arm has
    /// come to rest since (or had `settle_s` to).
    fn settles(&self) -> bool {
        let Some(shows) = self.shown_at() else {
            return false;
        };
        let Some(motion) = self.last_motion_at else {
            return true;
        };
        let arrived = motion + self.delay_s;
        if shows >= arrived + self.config.settle_s {
            return true;
        }
        let (Some((t0, p0)), Some((t1, p1))) = (self.recent.front(), self.recent.back()) else {
            return false;
        };
        let span = t1 - t0;
        *t0 >= arrived
            && span >= self.config.rest_window_s
            && (p1.translation() - p0.translation()).norm() / span < self.config.rest_speed_m_s
            && p1.rotation().angle_to(&p0.rotation()) / span < self.config.rest_rate_rad_s
    }

    /// Anchors the replica on the latest status when it has none.
    fn anchor(&mut self) {
        if self.target.is_some() {
            return;
        }
        let Some(status) = &self.latest else {
            return;
        };
        if status.joints.len() >= N_JOINTS {
            self.joints = std::array::from_fn(|i| status.joints[i]);
        }
        self.target = Some(status.ee_base);
        self.reachable = true;
    }

    /// Moves the replica to `target`, as far as the arm reaches (the vehicle's mapping anchors on
    /// where the arm can be when the target is out of reach).
    fn place(&mut self, target: Pose) {
        match solve_ik(&self.config.arm, &target, &self.joints, &self.ik) {
            Ok(solution) => {
                self.joints = solution.joints;
                self.reachable = true;
                self.target = Some(target);
            }
            Err(IkError::Unreachable { best, .. }) => {
                self.joints = best;
                self.reachable = false;
                self.target = Some(Pose::from_isometry(&self.config.arm.forward(&best)));
            }
            Err(IkError::InvalidTarget) => {}
        }
    }

    /// The predicted picture at `now`, once a status has anchored the replica.
    pub fn prediction(&self, now: f64) -> Option<Prediction> {
        let status = self.latest.as_ref()?;
        let ee_base = self.target.unwrap_or(status.ee_base);
        let shows = status.received_at - self.delay_s;
        let effective_at = self.last_sent_at.unwrap_or(now) + self.delay_s;
        // The vehicle: the status's pose moved by the body-frame velocities still in flight.
        let vehicle_iso = status.pose.to_isometry();
        let mut offset = Vector3::zeros();
        let pending: Vec<&(f64, [f64; 3])> = self
            .velocities
            .iter()
            .filter(|(at, _)| at + self.delay_s > shows)
            .collect();
        for (i, (at, v)) in pending.iter().enumerate() {
            let until = pending
                .get(i + 1)
                .map_or(effective_at - self.delay_s, |n| n.0);
            offset += Vector3::from(*v) * (until - at).max(0.0);
        }
        let vehicle = Isometry3::from_parts(
            (vehicle_iso.translation.vector + vehicle_iso.rotation * offset).into(),
            vehicle_iso.rotation,
        );
        // The arm's mount on the vehicle, from the status itself (world ee = pose * mount * ee_base).
        let mount = vehicle_iso.inverse()
            * status.ee.to_isometry()
            * status.ee_base.to_isometry().inverse();
        let ee = vehicle * mount * ee_base.to_isometry();
        let joints = if self.target.is_some() || status.joints.len() < N_JOINTS {
            self.joints.to_vec()
        } else {
            status.joints.clone()
        };
        Some(Prediction {
            t: now,
            effective_at,
            horizon_s: (effective_at - shows).max(0.0),
            delay_s: self.delay_s,
            ee_base,
            ee: Pose::from_isometry(&ee),
            vehicle: Pose::from_isometry(&vehicle),
            joints,
            reachable: self.reachable,
            flying: self.target.is_some() && !self.settled,
            disagreement_m: self.disagreement.map(|d| d.0),
            disagreement_rad: self.disagreement.map(|d| d.1),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::teleop::TeleopTarget;

    fn hand(p: [f64; 3], engaged: bool) -> MasterSample {
        MasterSample {
            position: p,
            orientation: [1.0, 0.0, 0.0, 0.0],
            target: TeleopTarget::Arm,
            engaged,
        }
    }

    /// A status of the arm at its ready pose on a vehicle at the origin, arriving at `at`.
    fn status_at(arm: &ArmModel, joints: &Joints, at: f64) -> Observed {
        let ee_base = Pose::from_isometry(&arm.forward(joints));
        let mount = Isometry3::translation(0.5, 0.0, 0.3);
        Observed {
            received_at: at,
            pose: Pose::IDENTITY,
            ee: Pose::from_isometry(&(mount * ee_base.to_isometry())),
            ee_base,
            joints: joints.to_vec(),
        }
    }

    #[test]
    fn the_ghost_leads_by_k_arm_times_the_hand_and_meets_the_arm_when_input_stops() {
        let config = PredictorConfig::default();
        let arm = config.arm.clone();
        let k = config.teleop.k_arm;
        let mut p = Predictor::new(config);
        p.set_delay(1.0);
        let ready = arm.ready;
        let start = Pose::from_isometry(&arm.forward(&ready));
        p.observed(status_at(&arm, &ready, 0.0));
        // The hand moves 2 cm forward over 0.4 s at 25 Hz; the vehicle has seen none of it.
        let mut last = None;
        for i in 0..=10 {
            let x = 0.002 * f64::from(i);
            last = p.sent(1.0 + 0.04 * f64::from(i), &hand([x, 0.0, 0.0], true), false);
        }
        let g = last.expect("a prediction once a status anchored it");
        let lead = g.ee_base.translation() - start.translation();
        assert!((lead.x - k * 0.02).abs() < 1e-9, "{lead:?}");
        assert!(lead.y.abs() < 1e-9 && lead.z.abs() < 1e-9);
        assert!(g.flying && g.reachable);
        // Horizon: the last sample (sent at 1.4 s) takes effect at 2.4 s; the status shows -1 s.
        assert!((g.effective_at - 2.4).abs() < 1e-9);
        assert!((g.horizon_s - 3.4).abs() < 1e-9, "{}", g.horizon_s);
        // The ghost's joints put the tool where it says (the same kinematics).
        let q: Joints = std::array::from_fn(|i| g.joints[i]);
        assert!((arm.forward(&q).translation.vector - g.ee_base.translation()).norm() < 2e-3);
        // The world ghost is the base-frame ghost on the status's mount.
        let world = g.ee.translation() - Vector3::new(0.5, 0.0, 0.3);
        assert!((world - g.ee_base.translation()).norm() < 1e-9);

        // The arm gets there: statuses showing it at the ghost. Input keeps coming, unmoving.
        let there = solve_ik(&arm, &g.ee_base, &ready, &IkOptions::default())
            .expect("reachable")
            .joints;
        let mut t = 1.44;
        let mut at_rest = None;
        while t < 6.0 {
            p.sent(t, &hand([0.02, 0.0, 0.0], true), false);
            if let Some(g) = p.observed(status_at(&arm, &there, t)) {
                at_rest = Some(g);
            }
            t += 0.04;
        }
        let g = at_rest.expect("predictions while samples are sent");
        assert!(!g.flying, "settled: the ghost is the live arm");
        let live = arm.forward(&there).translation.vector;
        assert!((g.ee_base.translation() - live).norm() < 1e-9);
        // The prediction for the moment the statuses show was right: the disagreement is the IK's.
        assert!(g.disagreement_m.expect("compared") < 2e-3, "{g:?}");
        // Input stops: no more predictions after the idle time.
        assert!(p.observed(status_at(&arm, &there, 20.0)).is_none());
    }

    #[test]
    fn a_target_out_of_reach_is_pulled_back_to_where_the_arm_can_be() {
        let config = PredictorConfig::default();
        let arm = config.arm.clone();
        let mut p = Predictor::new(config);
        p.set_delay(0.5);
        p.observed(status_at(&arm, &arm.ready, 0.0));
        // 0.1 m of hand four times over (clutching back between): 1.6 m of arm travel forward.
        let mut g = None;
        for stroke in 0..4 {
            let t0 = f64::from(stroke);
            p.sent(t0, &hand([-0.1, 0.0, 0.0], false), false);
            p.sent(t0 + 0.04, &hand([-0.1, 0.0, 0.0], true), false);
            g = p.sent(t0 + 0.5, &hand([0.1, 0.0, 0.0], true), false);
        }
        let g = g.expect("prediction");
        assert!(!g.reachable);
        let reach = g.ee_base.translation().norm();
        assert!(reach <= arm.reach() + 0.2, "{reach}");
        // Backing the hand off moves the ghost back at once (no wound-up target).
        p.sent(4.0, &hand([0.1, 0.0, 0.0], true), false);
        let back = p
            .sent(4.1, &hand([0.05, 0.0, 0.0], true), false)
            .expect("prediction");
        assert!(back.ee_base.translation().x < g.ee_base.translation().x - 0.1);
    }

    #[test]
    fn vehicle_mode_integrates_the_commanded_velocity_in_flight() {
        let config = PredictorConfig::default();
        let arm = config.arm.clone();
        let c = config.teleop;
        let mut p = Predictor::new(config);
        p.set_delay(2.0);
        p.observed(status_at(&arm, &arm.ready, 0.0));
        let mut s = hand([0.0; 3], true);
        s.target = TeleopTarget::Vehicle;
        p.sent(0.0, &s, false);
        s.position = [0.05, 0.0, 0.0];
        let mut g = None;
        for i in 1..=25 {
            g = p.sent(0.04 * f64::from(i), &s, false);
        }
        // 0.96 s at k_rov (0.05 - dead band) forward (the first interval at zero speed).
        let g = g.expect("prediction");
        let v = c.k_rov * (0.05 - c.dead_band);
        assert!(
            (g.vehicle.position[0] - v * 0.96).abs() < 1e-9,
            "{:?}",
            g.vehicle
        );
        assert!(g.vehicle.position[1].abs() < 1e-12);
    }

    #[test]
    fn the_same_inputs_give_the_same_predictions() {
        let run = || {
            let config = PredictorConfig::default();
            let arm = config.arm.clone();
            let mut p = Predictor::new(config);
            p.set_delay(1.0);
            p.observed(status_at(&arm, &arm.ready, 0.0));
            (0..50)
                .filter_map(|i| {
                    let t = 0.04 * f64::from(i);
                    p.sent(
                        t,
                        &hand([0.001 * f64::from(i), -0.0005 * f64::from(i), 0.0], true),
                        false,
                    )
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(), run());
    }
}

//! A simulated human operator for direct teleoperation over a delayed link.
//!
//! The operator sees only what the link delivers: delayed status (the end effector in the arm base
//! frame, the gripper state) and delayed video frames (the valve handle's grasp pose relative to the
//! vehicle at the time the frame was taken). It acts only through the master device: a hand position in
//! the 0.2 x 0.2 x 0.13 m workspace of the CLAF_mini (seed Table 1), a handle orientation, an engage
//! (clutch) switch and the gripper button. The heteromorphic mapping (seed eq. 2, in `shared::teleop`)
//! turns device displacements into arm targets; this module does not know how, it only knows the gain
//! `k_arm`, as a person knows how far the arm goes for a given hand motion.
//!
//! Behaviour, every step with its source (see `docs/experiment.md` for the full argument):
//! - Intermittent, discrete corrections (Craik 1947; Navas & Stark 1968; Meyer et al. 1988): look at
//!   the latest picture, decide, make one aimed hand movement, look again.
//! - A decision takes a reaction time (Card, Moran & Newell 1983, Model Human Processor: perceive 100 ms
//!   + decide 70 ms + act 70 ms ~ 0.24 s).
//! - An aimed movement lasts Fitts' time (Fitts 1954; Shannon form, MacKenzie 1992), follows a
//!   minimum-jerk profile (Flash & Hogan 1985), never exceeds a hand speed limit, and lands with an
//!   open-loop error whose spread grows with the amplitude (Schmidt et al. 1979; Meyer et al. 1988),
//!   plus a small tremor floor.
//! - Move and wait (Ferrell 1965; Sheridan & Ferrell 1963): after a movement the operator waits until
//!   the picture shows its result (a status frame stamped after the movement ended, with the arm at rest)
//!   before the next correction. At zero delay the wait is only the arm's own settling; at delay d it is
//!   a round trip 2d more, so completion time grows with delay times the number of corrective moves.
//! - A workspace smaller than the task is handled by indexing: release the clutch, recentre the hand,
//!   engage again (standard master-device practice).
//! - When the picture shows the jaws on the handle within the operator's own (tighter than required)
//!   acceptance, close the gripper and wait to see the grasp; if it did not take, open and correct again.
//!
//! Pure and deterministic: time is an argument, randomness comes from a seeded ChaCha RNG.

use crate::pose::Pose;
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Everything that makes this operator who it is. Defaults are the cited values of
/// `docs/experiment.md`; `k_arm` and `arm_base_in_vehicle` must match the vehicle being flown.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OperatorParams {
    /// Time from seeing a picture to starting the hand movement it calls for (s).
    pub reaction_time_s: f64,
    /// Fitts' law intercept a (s): MT = a + b log2(A/W + 1).
    pub fitts_a_s: f64,
    /// Fitts' law slope b (s/bit).
    pub fitts_b_s_per_bit: f64,
    /// Highest hand speed on the master device (m/s).
    pub max_hand_speed_m_s: f64,
    /// Highest wrist rotation rate on the master handle (rad/s).
    pub max_wrist_rate_rad_s: f64,
    /// Open-loop endpoint error: standard deviation per axis as a fraction of the movement amplitude.
    pub endpoint_sd_fraction: f64,
    /// Endpoint error floor per axis at the hand (m): tremor and device resolution.
    pub endpoint_sd_floor_m: f64,
    /// Rotation endpoint error as a fraction of the rotation amplitude.
    pub rotation_sd_fraction: f64,
    /// Rotation error floor per axis (rad).
    pub rotation_sd_floor_rad: f64,
    /// How well the operator judges, from the video, where the jaws are relative to the handle:
    /// standard deviation per axis in the arm frame (m).
    pub perception_sd_m: f64,
    /// The same for orientation, per axis (rad).
    pub perception_sd_rad: f64,
    /// Arm displacement per hand displacement (seed eq. 2's k_arm); must match the mapping in use.
    pub k_arm: f64,
    /// Half extents of the master workspace (m): the CLAF_mini's 0.2 x 0.2 x 0.13 m.
    pub workspace_half_m: [f64; 3],
    /// Time to release the clutch, recentre the hand and engage again (s), on top of the hand travel.
    pub clutch_time_s: f64,
    /// The operator closes the gripper only when the picture shows the jaws within this distance (m)...
    pub accept_position_m: f64,
    /// ... and this angle (rad) of the handle.
    pub accept_angle_rad: f64,
    /// The arm counts as "at rest" in the picture when it moves slower than this (m/s)...
    pub still_speed_m_s: f64,
    /// ... over this much picture time (s).
    pub still_window_s: f64,
    /// Longest the operator waits for the arm to come to rest once the result of a move is visible (s).
    pub max_settle_wait_s: f64,
    /// Grasp attempts before the operator gives up.
    pub max_grasp_attempts: u32,
    /// Where the manipulator base sits in the vehicle body frame (known mounting geometry).
    pub arm_base_in_vehicle: Pose,
}

impl Default for OperatorParams {
    fn default() -> Self {
        Self {
            reaction_time_s: 0.25,
            fitts_a_s: 0.1,
            fitts_b_s_per_bit: 0.15,
            max_hand_speed_m_s: 0.5,
            max_wrist_rate_rad_s: 2.0,
            endpoint_sd_fraction: 0.05,
            endpoint_sd_floor_m: 0.0005,
            rotation_sd_fraction: 0.05,
            rotation_sd_floor_rad: 0.2_f64.to_radians(),
            perception_sd_m: 0.001,
            perception_sd_rad: 0.3_f64.to_radians(),
            k_arm: 4.0,
            workspace_half_m: [0.1, 0.1, 0.065],
            clutch_time_s: 0.5,
            accept_position_m: 0.005,
            accept_angle_rad: 1.5_f64.to_radians(),
            still_speed_m_s: 0.01,
            still_window_s: 0.3,
            max_settle_wait_s: 3.0,
            max_grasp_attempts: 5,
            arm_base_in_vehicle: Pose::IDENTITY,
        }
    }
}

/// A status frame as it reaches the operator's screen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StatusView {
    /// Vehicle time the status was taken (s); consoles overlay it on the picture.
    pub stamp: f64,
    /// End effector in the manipulator base frame.
    pub ee_base: Pose,
    /// Gripper opening, 0 closed .. 1 open.
    pub gripper_opening: f64,
    /// The vehicle's grasp check.
    pub grasped: bool,
}

/// A video frame as the operator reads it: where the handle's grasp pose is relative to the vehicle
/// body at the time the frame was taken.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VideoView {
    pub stamp: f64,
    pub target_in_vehicle: Pose,
}

/// Gripper button state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GripperButton {
    Open,
    Close,
}

/// One sample of the master device, as the console reads it at its input rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HandSample {
    pub t: f64,
    /// Hand position relative to the workspace centre (m), axes aligned with the arm base frame.
    pub position: [f64; 3],
    /// Handle orientation relative to its neutral pose, `[w, x, y, z]`; mapped 1:1.
    pub orientation: [f64; 4],
    /// Clutch engaged: only while engaged does hand motion move the arm.
    pub engaged: bool,
    pub gripper: GripperButton,
}

/// What the operator is doing, for logs and plots.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activity {
    /// Waiting for the picture to show the result of the last action.
    Waiting,
    /// Deciding (reaction time).
    Reacting,
    /// Making an aimed hand movement.
    Moving,
    /// Releasing the clutch and recentring the hand.
    Clutching,
    /// Gripper closed, waiting to see whether the grasp took.
    Grasping,
    /// Sees the handle gripped: finished.
    Done,
    /// Gave up after too many failed grasps.
    GaveUp,
}

/// Counters of what the operator did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct OperatorStats {
    /// Aimed (corrective) hand movements made.
    pub moves: u32,
    /// Times the clutch was used to recentre the hand.
    pub clutches: u32,
    /// Times the gripper was closed.
    pub grasp_attempts: u32,
    /// Device samples produced (one per `step`).
    pub samples: u64,
    /// Total time spent waiting for the picture to show a result (s).
    pub waiting_s: f64,
    /// When the operator saw the grasp succeed (its own clock), if it did.
    pub done_at: Option<f64>,
}

#[derive(Debug, Clone, Copy)]
enum Action {
    Move { hand_delta: Vector3<f64>, rot_delta: Vector3<f64> },
    Grasp,
}

#[derive(Debug, Clone, Copy)]
enum State {
    /// Waiting for a picture that shows the state after `since` (operator time of the last action).
    Waiting { since: f64, result_seen_at: Option<f64> },
    Reacting { until: f64, action: Action },
    Clutching { start: f64, end: f64, from: Vector3<f64>, to: Vector3<f64>, then: Action },
    Moving {
        start: f64,
        end: f64,
        from: Vector3<f64>,
        to: Vector3<f64>,
        rot_from: UnitQuaternion<f64>,
        rot_to: UnitQuaternion<f64>,
    },
    Grasping { since: f64 },
    Done,
    GaveUp,
}

/// The operator. Feed it what the link delivers (`see_status`, `see_video`) and call `step` at the
/// console's input rate; each call returns the device sample the console sends.
#[derive(Debug, Clone)]
pub struct Operator {
    params: OperatorParams,
    rng: ChaCha8Rng,
    state: State,
    hand: Vector3<f64>,
    handle: UnitQuaternion<f64>,
    engaged: bool,
    gripper: GripperButton,
    statuses: VecDeque<StatusView>,
    video: Option<VideoView>,
    stats: OperatorStats,
    last_t: f64,
    /// The one-way latency the console shows (age of the newest status on arrival); the operator
    /// assumes the uplink takes as long, so a result can show only in frames stamped one latency
    /// after the hand stopped.
    latency_s: f64,
}

/// Minimum-jerk position fraction at normalised time tau in [0, 1] (Flash & Hogan 1985).
pub fn minimum_jerk(tau: f64) -> f64 {
    let s = tau.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

/// Peak speed of a minimum-jerk movement of amplitude `a` over `duration`: 1.875 a / T.
pub const MINIMUM_JERK_PEAK: f64 = 1.875;

impl Operator {
    pub fn new(params: OperatorParams, seed: u64) -> Self {
        Self {
            params,
            rng: ChaCha8Rng::seed_from_u64(seed),
            state: State::Waiting { since: f64::NEG_INFINITY, result_seen_at: None },
            hand: Vector3::zeros(),
            handle: UnitQuaternion::identity(),
            engaged: true,
            gripper: GripperButton::Open,
            statuses: VecDeque::new(),
            video: None,
            stats: OperatorStats::default(),
            last_t: 0.0,
            latency_s: 0.0,
        }
    }

    pub fn params(&self) -> &OperatorParams {
        &self.params
    }

    pub fn stats(&self) -> OperatorStats {
        self.stats
    }

    pub fn activity(&self) -> Activity {
        match self.state {
            State::Waiting { .. } => Activity::Waiting,
            State::Reacting { .. } => Activity::Reacting,
            State::Clutching { .. } => Activity::Clutching,
            State::Moving { .. } => Activity::Moving,
            State::Grasping { .. } => Activity::Grasping,
            State::Done => Activity::Done,
            State::GaveUp => Activity::GaveUp,
        }
    }

    /// True once the operator has seen the handle gripped, or has given up.
    pub fn is_finished(&self) -> bool {
        matches!(self.state, State::Done | State::GaveUp)
    }

    /// The latency the console shows (s, one way).
    pub fn latency_estimate(&self) -> f64 {
        self.latency_s
    }

    /// A status frame arrived on the screen at time `now`. Frames older than the newest are ignored.
    pub fn see_status(&mut self, now: f64, status: StatusView) {
        if self.statuses.back().is_some_and(|s| s.stamp >= status.stamp) {
            return;
        }
        self.latency_s = (now - status.stamp).max(0.0);
        self.statuses.push_back(status);
        // Keep enough history to judge stillness over the window, and no more.
        let horizon = status.stamp - 4.0 * self.params.still_window_s.max(1.0);
        while self.statuses.len() > 2 && self.statuses.get(1).is_some_and(|s| s.stamp < horizon) {
            self.statuses.pop_front();
        }
    }

    /// A video frame arrived on the screen.
    pub fn see_video(&mut self, _now: f64, frame: VideoView) {
        if self.video.is_none_or(|v| v.stamp < frame.stamp) {
            self.video = Some(frame);
        }
    }

    /// Advance the operator to time `t` (seconds, the ground's clock) and read the device.
    pub fn step(&mut self, t: f64) -> HandSample {
        let dt = (t - self.last_t).max(0.0);
        self.last_t = t;
        if matches!(self.state, State::Waiting { .. } | State::Grasping { .. }) {
            self.stats.waiting_s += dt;
        }
        // Several transitions may fall within one step (e.g. a move ends and its result is already on
        // screen at zero delay); the loop stops at the first state that lasts beyond `t`.
        for _ in 0..8 {
            if !self.advance(t) {
                break;
            }
        }
        self.stats.samples += 1;
        let q = self.handle.quaternion();
        HandSample {
            t,
            position: [self.hand.x, self.hand.y, self.hand.z],
            orientation: [q.w, q.i, q.j, q.k],
            engaged: self.engaged,
            gripper: self.gripper,
        }
    }

    /// One state transition if due at `t`; returns whether the state changed.
    fn advance(&mut self, t: f64) -> bool {
        match self.state {
            State::Waiting { since, result_seen_at } => {
                let Some(latest) = self.statuses.back().copied() else { return false };
                if self.video.is_none() || latest.stamp < since {
                    return false;
                }
                let seen_at = result_seen_at.unwrap_or(t);
                if result_seen_at.is_none() {
                    self.state = State::Waiting { since, result_seen_at: Some(t) };
                }
                let settled = self.arm_at_rest(since) || t - seen_at >= self.params.max_settle_wait_s;
                if !settled {
                    return result_seen_at.is_none();
                }
                let action = self.decide();
                self.state = State::Reacting { until: t + self.params.reaction_time_s, action };
                true
            }
            State::Reacting { until, action } => {
                if t < until {
                    return false;
                }
                self.start(until, action);
                true
            }
            State::Clutching { start, end, from, to, then } => {
                if t < end {
                    let tau = (t - start) / (end - start);
                    self.hand = from + (to - from) * minimum_jerk(tau);
                    return false;
                }
                self.hand = to;
                self.engaged = true;
                self.start_move(end, then);
                true
            }
            State::Moving { start, end, from, to, rot_from, rot_to } => {
                let tau = if end > start { (t - start) / (end - start) } else { 1.0 };
                let s = minimum_jerk(tau);
                self.hand = from + (to - from) * s;
                self.handle = rot_from.slerp(&rot_to, s);
                if t < end {
                    return false;
                }
                self.state = State::Waiting { since: end + self.latency_s, result_seen_at: None };
                true
            }
            State::Grasping { since } => {
                let Some(latest) = self.statuses.back().copied() else { return false };
                // The grasp shows in a frame taken after the button was pressed, once the jaws have
                // closed (or closed on the handle).
                if latest.stamp < since || !(latest.grasped || latest.gripper_opening < 0.05) {
                    return false;
                }
                if latest.grasped {
                    self.stats.done_at = Some(t);
                    self.state = State::Done;
                } else if self.stats.grasp_attempts >= self.params.max_grasp_attempts {
                    self.gripper = GripperButton::Open;
                    self.state = State::GaveUp;
                } else {
                    // Missed: open again and correct from the next picture.
                    self.gripper = GripperButton::Open;
                    self.state = State::Waiting { since: t + self.latency_s, result_seen_at: None };
                }
                true
            }
            State::Done | State::GaveUp => false,
        }
    }

    /// Whether the picture shows the arm at rest after `since`.
    fn arm_at_rest(&self, since: f64) -> bool {
        let Some(latest) = self.statuses.back() else { return false };
        let window = self.params.still_window_s;
        // The newest frame taken at least `window` before the latest one, and after the action.
        let Some(earlier) = self.statuses.iter().rev().find(|s| s.stamp <= latest.stamp - window) else {
            return false;
        };
        if earlier.stamp < since && since.is_finite() {
            return false;
        }
        let span = latest.stamp - earlier.stamp;
        let moved = (latest.ee_base.translation() - earlier.ee_base.translation()).norm();
        span > 0.0 && moved / span < self.params.still_speed_m_s
    }

    /// What the latest picture calls for: the perceived error of the jaws relative to the handle, in
    /// the arm base frame, with the operator's perception error.
    fn decide(&mut self) -> Action {
        let (Some(status), Some(video)) = (self.statuses.back().copied(), self.video) else {
            return Action::Move { hand_delta: Vector3::zeros(), rot_delta: Vector3::zeros() };
        };
        let base_in_vehicle: Isometry3<f64> = self.params.arm_base_in_vehicle.to_isometry();
        let target_in_base = base_in_vehicle.inverse() * video.target_in_vehicle.to_isometry();
        let ee = status.ee_base.to_isometry();
        let pos_err = target_in_base.translation.vector - ee.translation.vector
            + self.gauss3(self.params.perception_sd_m);
        // Rotation the jaws still need, in the base frame: target * ee^-1 (scaled axis is antipodal-safe).
        let rot_err = (target_in_base.rotation * ee.rotation.inverse()).scaled_axis()
            + self.gauss3(self.params.perception_sd_rad);
        if pos_err.norm() < self.params.accept_position_m && rot_err.norm() < self.params.accept_angle_rad {
            return Action::Grasp;
        }
        Action::Move { hand_delta: pos_err / self.params.k_arm, rot_delta: rot_err }
    }

    fn start(&mut self, t: f64, action: Action) {
        match action {
            Action::Grasp => {
                self.gripper = GripperButton::Close;
                self.stats.grasp_attempts += 1;
                self.state = State::Grasping { since: t + self.latency_s };
            }
            Action::Move { hand_delta, .. } => {
                let goal = self.hand + hand_delta;
                if self.fits(&goal) {
                    self.start_move(t, action);
                } else {
                    // Index: release, bring the hand back so that the whole move fits (as far as the
                    // workspace allows), engage again.
                    let mut to = -hand_delta * 0.5;
                    for i in 0..3 {
                        let h = self.params.workspace_half_m[i] * 0.9;
                        to[i] = to[i].clamp(-h, h);
                    }
                    let travel = (to - self.hand).norm();
                    let duration = self.params.clutch_time_s
                        + MINIMUM_JERK_PEAK * travel / self.params.max_hand_speed_m_s;
                    self.engaged = false;
                    self.stats.clutches += 1;
                    self.state = State::Clutching { start: t, end: t + duration, from: self.hand, to, then: action };
                }
            }
        }
    }

    fn fits(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|i| p[i].abs() <= self.params.workspace_half_m[i])
    }

    /// Start an aimed movement at `t`: Fitts' duration, speed limits, open-loop endpoint error.
    fn start_move(&mut self, t: f64, action: Action) {
        let Action::Move { hand_delta, rot_delta } = action else {
            self.start(t, action);
            return;
        };
        let p = self.params.clone();
        // Clamp to the workspace: what does not fit is left for the next correction.
        let mut goal = self.hand + hand_delta;
        for i in 0..3 {
            goal[i] = goal[i].clamp(-p.workspace_half_m[i], p.workspace_half_m[i]);
        }
        let planned = goal - self.hand;
        let amplitude = planned.norm();
        let angle = rot_delta.norm();
        // Open-loop error grows with amplitude (impulse variability), with a floor.
        let sd = (p.endpoint_sd_fraction * amplitude).hypot(p.endpoint_sd_floor_m);
        let rot_sd = (p.rotation_sd_fraction * angle).hypot(p.rotation_sd_floor_rad);
        // The device's mechanical stops bound where the hand can land.
        let mut landed = self.hand + planned + self.gauss3(sd);
        for i in 0..3 {
            landed[i] = landed[i].clamp(-p.workspace_half_m[i], p.workspace_half_m[i]);
        }
        let rot_landed = rot_delta + self.gauss3(rot_sd);
        // Fitts: target width = the acceptance region mapped back to the hand.
        let width = 2.0 * p.accept_position_m / p.k_arm;
        let fitts = p.fitts_a_s + p.fitts_b_s_per_bit * (amplitude / width + 1.0).log2();
        let by_speed = MINIMUM_JERK_PEAK * amplitude / p.max_hand_speed_m_s;
        let by_wrist = MINIMUM_JERK_PEAK * angle / p.max_wrist_rate_rad_s;
        let duration = fitts.max(by_speed).max(by_wrist);
        self.stats.moves += 1;
        self.state = State::Moving {
            start: t,
            end: t + duration,
            from: self.hand,
            to: landed,
            rot_from: self.handle,
            rot_to: UnitQuaternion::from_scaled_axis(rot_landed) * self.handle,
        };
    }

    fn gauss3(&mut self, sd: f64) -> Vector3<f64> {
        let mut v = Vector3::zeros();
        for i in 0..3 {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            v[i] = z * sd;
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An ideal closed-loop plant: the arm target follows hand displacements times k_arm (eq. 2) and
    /// handle rotations 1:1; the jaws move to the target with a first-order lag and a speed limit; a
    /// pure delay each way; status every 50 ms, video every 100 ms; the grasp takes when the jaws close
    /// within 1 cm and 3 degrees of the handle.
    struct Plant {
        delay: f64,
        k_arm: f64,
        tau: f64,
        max_speed: f64,
        target: Isometry3<f64>,
        cmd: Isometry3<f64>,
        ee: Isometry3<f64>,
        last_hand: Option<HandSample>,
        opening: f64,
        grasped: bool,
        uplink: VecDeque<(f64, HandSample)>,
        status_down: VecDeque<(f64, StatusView)>,
        video_down: VecDeque<(f64, VideoView)>,
    }

    impl Plant {
        fn new(delay: f64, tau: f64) -> Self {
            let ee = Pose::new([0.6, 0.0, 0.3], [1.0, 0.0, 0.0, 0.0]).to_isometry();
            let target = Isometry3::from_parts(
                nalgebra::Translation3::new(1.0, 0.25, 0.45),
                UnitQuaternion::from_euler_angles(0.0, 0.2, -0.3),
            );
            Self {
                delay,
                k_arm: 4.0,
                tau,
                max_speed: 0.3,
                target,
                cmd: ee,
                ee,
                last_hand: None,
                opening: 1.0,
                grasped: false,
                uplink: VecDeque::new(),
                status_down: VecDeque::new(),
                video_down: VecDeque::new(),
            }
        }

        fn apply(&mut self, h: HandSample) {
            if let Some(prev) = self.last_hand {
                if h.engaged && prev.engaged {
                    let d = Vector3::from(h.position) - Vector3::from(prev.position);
                    self.cmd.translation.vector += self.k_arm * d;
                    let q = Pose::new([0.0; 3], h.orientation).rotation();
                    let qp = Pose::new([0.0; 3], prev.orientation).rotation();
                    self.cmd.rotation = q * qp.inverse() * self.cmd.rotation;
                }
            }
            let closing = h.gripper == GripperButton::Close;
            if !closing {
                self.opening = 1.0;
                self.grasped = false;
            } else if self.opening > 0.0 && !self.grasped {
                self.opening = 0.0;
                let (pe, ae) = self.error();
                self.grasped = pe < 0.01 && ae < 3f64.to_radians();
            }
            self.last_hand = Some(h);
        }

        fn error(&self) -> (f64, f64) {
            let pe = (self.ee.translation.vector - self.target.translation.vector).norm();
            let ae = self.ee.rotation.angle_to(&self.target.rotation);
            (pe, ae)
        }

        fn tick(&mut self, t: f64, dt: f64) {
            while self.uplink.front().is_some_and(|(at, _)| *at <= t + 1e-9) {
                if let Some((_, h)) = self.uplink.pop_front() {
                    self.apply(h);
                }
            }
            let alpha = if self.tau > 0.0 { (dt / self.tau).min(1.0) } else { 1.0 };
            let mut step = (self.cmd.translation.vector - self.ee.translation.vector) * alpha;
            if step.norm() > self.max_speed * dt {
                step *= self.max_speed * dt / step.norm();
            }
            if !self.grasped {
                self.ee.translation.vector += step;
                self.ee.rotation = self.ee.rotation.slerp(&self.cmd.rotation, alpha);
            }
        }
    }

    /// Runs operator + plant on one clock at 100 Hz; returns (operator's done time, stats, final error).
    fn run(delay: f64, tau: f64, seed: u64) -> (Option<f64>, OperatorStats, (f64, f64)) {
        let mut op = Operator::new(OperatorParams::default(), seed);
        let mut plant = Plant::new(delay, tau);
        let dt = 0.01;
        for k in 0..(300.0 / dt) as u64 {
            let t = k as f64 * dt;
            plant.tick(t, dt);
            if k % 5 == 0 {
                let s = StatusView {
                    stamp: t,
                    ee_base: Pose::from_isometry(&plant.ee),
                    gripper_opening: plant.opening,
                    grasped: plant.grasped,
                };
                plant.status_down.push_back((t + delay, s));
            }
            if k % 10 == 0 {
                let v = VideoView { stamp: t, target_in_vehicle: Pose::from_isometry(&plant.target) };
                plant.video_down.push_back((t + delay, v));
            }
            while plant.status_down.front().is_some_and(|(at, _)| *at <= t + 1e-9) {
                if let Some((_, s)) = plant.status_down.pop_front() {
                    op.see_status(t, s);
                }
            }
            while plant.video_down.front().is_some_and(|(at, _)| *at <= t + 1e-9) {
                if let Some((_, v)) = plant.video_down.pop_front() {
                    op.see_video(t, v);
                }
            }
            if k % 4 == 0 {
                let h = op.step(t);
                plant.uplink.push_back((t + delay, h));
            }
            if op.is_finished() {
                break;
            }
        }
        (op.stats().done_at, op.stats(), plant.error())
    }

    #[test]
    fn minimum_jerk_profile_has_its_closed_form_properties() {
        assert_eq!(minimum_jerk(0.0), 0.0);
        assert!((minimum_jerk(1.0) - 1.0).abs() < 1e-12);
        assert!((minimum_jerk(0.5) - 0.5).abs() < 1e-12);
        // Peak speed 1.875 at the midpoint (numerical derivative).
        let h = 1e-6;
        let v = (minimum_jerk(0.5 + h) - minimum_jerk(0.5 - h)) / (2.0 * h);
        assert!((v - MINIMUM_JERK_PEAK).abs() < 1e-6, "{v}");
    }

    #[test]
    fn at_zero_delay_the_operator_is_quick_and_succeeds() {
        let mut times = Vec::new();
        for seed in 0..20 {
            let (done, stats, (pe, ae)) = run(0.0, 0.15, seed);
            let done = done.unwrap_or_else(|| panic!("seed {seed} did not finish: {stats:?}"));
            assert!(pe < 0.01 && ae < 3f64.to_radians(), "seed {seed}: {pe} m {ae} rad");
            assert!(stats.moves <= 8, "seed {seed}: {stats:?}");
            times.push(done);
        }
        times.sort_by(f64::total_cmp);
        let median = times[times.len() / 2];
        // A 0.5 m, 20 degree reach with a 0.3 m/s arm: a few seconds, not tens.
        assert!(median < 8.0, "median {median} s, {times:?}");
    }

    #[test]
    fn completion_time_grows_by_one_round_trip_per_corrective_move() {
        // With an instant plant (no lag), one seed makes the same decisions at every delay, so the
        // only difference is waiting: T(d) = T(0) + d + N * 2d: the first picture arrives one way late,
        // then N = moves + grasp attempts each wait a round trip for their result, up to the sampling
        // of status (50 ms) and input (40 ms) per wait.
        for seed in [1, 2, 3] {
            let (t0, s0, _) = run(0.0, 0.0, seed);
            let t0 = t0.expect("finishes at zero delay");
            for delay in [0.3, 1.0, 3.0] {
                let (td, sd, (pe, _)) = run(delay, 0.0, seed);
                let td = td.expect("finishes under delay");
                assert_eq!((sd.moves, sd.grasp_attempts), (s0.moves, s0.grasp_attempts), "same decisions");
                assert!(pe < 0.01);
                let waits = f64::from(sd.moves + sd.grasp_attempts);
                let expected = t0 + delay + waits * 2.0 * delay;
                assert!((td - expected).abs() <= 0.1 * waits + 0.1, "seed {seed} d {delay}: {td} vs {expected}");
            }
        }
    }

    #[test]
    fn one_seed_repeats_exactly() {
        let a = run(1.0, 0.15, 7);
        let b = run(1.0, 0.15, 7);
        assert_eq!(a.0, b.0);
        assert_eq!(a.1, b.1);
    }

    #[test]
    fn a_move_larger_than_the_workspace_is_indexed_with_the_clutch() {
        let mut params = OperatorParams::default();
        params.k_arm = 1.0; // 0.5 m reach needs more than the 0.2 m workspace
        let mut op = Operator::new(params, 3);
        let mut plant = Plant::new(0.0, 0.0);
        plant.k_arm = 1.0;
        let dt = 0.01;
        let mut disengaged_motion = false;
        for k in 0..20_000u64 {
            let t = k as f64 * dt;
            plant.tick(t, dt);
            if k % 5 == 0 {
                op.see_status(t, StatusView { stamp: t, ee_base: Pose::from_isometry(&plant.ee), gripper_opening: plant.opening, grasped: plant.grasped });
                op.see_video(t, VideoView { stamp: t, target_in_vehicle: Pose::from_isometry(&plant.target) });
            }
            if k % 4 == 0 {
                let h = op.step(t);
                for i in 0..3 {
                    assert!(h.position[i].abs() <= op.params().workspace_half_m[i] + 1e-12, "{h:?}");
                }
                disengaged_motion |= !h.engaged;
                plant.apply(h);
            }
            if op.is_finished() {
                break;
            }
        }
        assert!(op.stats().clutches >= 1 && disengaged_motion);
        assert!(op.stats().done_at.is_some(), "{:?}", op.stats());
    }
}

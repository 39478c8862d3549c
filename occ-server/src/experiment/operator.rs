//! A simulated human operator for direct teleoperation over a delayed link.
//!
//! The operator sees only what the link delivers: delayed status (the end effector in the arm base
//! frame, the gripper state) and delayed video frames (the valve handle's grasp pose relative to the
//! vehicle at the time the frame was taken). It acts only through the master device: a hand position in
//! the 0.2 x 0.2 x 0.13 m workspace of the CLAF_mini (seed Table 1), a handle orientation, an engage
//! (clutch) switch and the gripper button. The heteromorphic mapping (seed eq. 2, in `shared::models::teleop`)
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
//! - When a picture taken after the arm came to rest shows the jaws on the handle within the operator's
//!   own (tighter than required) acceptance, close the gripper and wait to see the grasp. A stale
//!   picture (taken before the last movement ended) can justify a correction, never a grasp. Once the
//!   grasp shows, check it on a picture taken after it took; if it did not take, or the picture shows
//!   the jaws off the handle by more than the task allows, open and correct again.
//!
//! - With a predictive display ([`Aid::Predictive`], Sheridan 1993; Hu et al. 2016): after each
//!   movement the operator looks first at the ghost of the arm, which shows where the input already
//!   sent puts the jaws, against the handle in the latest (delayed) picture, and corrects from it at
//!   once, without waiting a round trip for the arm's own motion. What the ghost cannot show, the
//!   vehicle's sway and whether the jaws are really on the handle, it still reads from the delayed
//!   picture: every grasp waits for a fresh picture taken after the arm came to rest, and every grasp's
//!   result is seen through the link.
//!
//! Pure and deterministic: time is an argument, randomness comes from a seeded ChaCha RNG.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use shared::pose::Pose;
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
    /// After a grasp, the operator accepts it only when a picture taken after it took shows the jaws
    /// within this distance (m)...
    pub verify_position_m: f64,
    /// ... and this angle (rad) of the handle; otherwise opens and tries again.
    pub verify_angle_rad: f64,
    /// Grasp attempts before the operator gives up.
    pub max_grasp_attempts: u32,
    /// With a predictive display: corrections in a row decided on the ghost before the operator
    /// looks at the delayed picture again.
    pub max_predicted_moves: u32,
    /// With a predictive display: the ghost knows the arm, not the vehicle's sway, which moves the
    /// handle in the arm's frame. The operator reads the sway from the last two pictures (how
    /// fast the handle moved relative to the vehicle) and acts on the ghost only when the error it
    /// shows exceeds this many times how far the sway may have taken the handle by the time the
    /// correction lands (the picture's age plus one latency).
    pub sway_margin: f64,
    /// With a predictive display: how long after a movement ends the operator waits for the ghost
    /// to show it before reading the delayed picture instead (s).
    pub prediction_wait_s: f64,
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
            // The task's 1 cm / 3 degrees less a margin for reading the picture (the perception
            // error's ~2 sigma): a careful pilot does not report a grip that may be out of tolerance.
            verify_position_m: 0.008,
            verify_angle_rad: 2.4_f64.to_radians(),
            max_grasp_attempts: 5,
            max_predicted_moves: 4,
            prediction_wait_s: 0.5,
            sway_margin: 2.0,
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
    /// End effector in the world frame (the vehicle's navigation combined with the arm's encoders,
    /// as consoles show it): the operator judges whether the jaws are at rest relative to the
    /// (fixed) panel from it, not only whether the arm is at rest on a swaying vehicle.
    pub ee_world: Pose,
    /// Gripper opening, 0 closed .. 1 open.
    pub gripper_opening: f64,
    /// The vehicle's grasp check.
    pub grasped: bool,
}

/// A video frame as the operator reads it: where the handle's grasp pose and the jaws are relative to
/// the vehicle body at the time the frame was taken (the work camera sees both in one picture).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VideoView {
    pub stamp: f64,
    pub target_in_vehicle: Pose,
    /// The jaws (tool centre point) in the same picture.
    pub jaws_in_vehicle: Pose,
}

/// The predictive display's ghost as the operator reads it: where the input already sent puts the
/// jaws (manipulator base frame), and when the ghost was drawn (ground clock).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PredictedView {
    pub made_at: f64,
    pub ee_base: Pose,
}

/// What the operator's console offers beyond the delayed picture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Aid {
    /// The delayed picture only.
    None,
    /// A predictive display: the ghost arm over the delayed picture (`shared::models::predict`).
    Predictive,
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
    /// The grasp took; waiting for a picture taken after it to check the jaws are on the handle.
    Verifying,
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
    /// Of the aimed movements, those decided on the predictive display's ghost.
    pub predicted_moves: u32,
    /// Grasps that took but that the check on the next picture showed off the handle (re-tried).
    pub rejected_grasps: u32,
    /// Device samples produced (one per `step`).
    pub samples: u64,
    /// Total time spent waiting for the picture to show a result (s).
    pub waiting_s: f64,
    /// When the operator saw the grasp succeed (its own clock), if it did.
    pub done_at: Option<f64>,
}

#[derive(Debug, Clone, Copy)]
enum Action {
    Move {
        hand_delta: Vector3<f64>,
        rot_delta: Vector3<f64>,
    },
    Grasp,
}

#[derive(Debug, Clone, Copy)]
enum State {
    /// Waiting for a picture that shows the state after `since` (vehicle time at which the last
    /// action's result can show). `need_fresh`: the last look at a stale picture put the jaws on the
    /// handle; wait for a picture taken after `since` before deciding again.
    Waiting {
        since: f64,
        result_seen_at: Option<f64>,
        need_fresh: bool,
    },
    Reacting {
        until: f64,
        action: Action,
    },
    Clutching {
        start: f64,
        end: f64,
        from: Vector3<f64>,
        to: Vector3<f64>,
        then: Action,
    },
    Moving {
        start: f64,
        end: f64,
        from: Vector3<f64>,
        to: Vector3<f64>,
        rot_from: UnitQuaternion<f64>,
        rot_to: UnitQuaternion<f64>,
    },
    Grasping {
        since: f64,
    },
    /// The status stamped `since` showed the grasp; a picture at least as new decides.
    Verifying {
        since: f64,
    },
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
    /// The picture before `video`, to see whether the handle holds still relative to the vehicle.
    previous_video: Option<VideoView>,
    stats: OperatorStats,
    last_t: f64,
    /// The one-way latency the console shows (age of the newest status on arrival); the operator
    /// assumes the uplink takes as long, so a result can show only in frames stamped one latency
    /// after the hand stopped.
    latency_s: f64,
    aid: Aid,
    /// The predictive display's latest ghost.
    prediction: Option<PredictedView>,
    /// The end of the last movement, while the ghost has not yet been consulted about it.
    look_ahead: Option<f64>,
    /// Corrections decided on the ghost since the last look at the delayed picture.
    predicted_in_a_row: u32,
}

/// The handle's grasp pose relative to the jaws, both in one frame: position offset, and the rotation
/// the jaws still need (target * jaws^-1 as a scaled axis, antipodal-safe).
fn offset(target: &Isometry3<f64>, jaws: &Isometry3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    (
        target.translation.vector - jaws.translation.vector,
        (target.rotation * jaws.rotation.inverse()).scaled_axis(),
    )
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
        Self::with_aid(params, seed, Aid::None)
    }

    /// An operator whose console offers `aid`.
    pub fn with_aid(params: OperatorParams, seed: u64, aid: Aid) -> Self {
        Self {
            aid,
            prediction: None,
            look_ahead: None,
            predicted_in_a_row: 0,
            params,
            rng: ChaCha8Rng::seed_from_u64(seed),
            state: State::Waiting {
                since: f64::NEG_INFINITY,
                result_seen_at: None,
                need_fresh: false,
            },
            hand: Vector3::zeros(),
            handle: UnitQuaternion::identity(),
            engaged: true,
            gripper: GripperButton::Open,
            statuses: VecDeque::new(),
            video: None,
            previous_video: None,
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
            State::Verifying { .. } => Activity::Verifying,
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
        if self
            .statuses
            .back()
            .is_some_and(|s| s.stamp >= status.stamp)
        {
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

    /// The predictive display drew a new ghost (ignored without [`Aid::Predictive`]).
    pub fn see_prediction(&mut self, view: PredictedView) {
        if self.aid == Aid::Predictive {
            self.prediction = Some(view);
        }
    }

    /// A video frame arrived on the screen.
    pub fn see_video(&mut self, _now: f64, frame: VideoView) {
        if self.video.is_none_or(|v| v.stamp < frame.stamp) {
            self.previous_video = self.video.replace(frame);
        }
    }

    /// Advance the operator to time `t` (seconds, the ground's clock) and read the device.
    pub fn step(&mut self, t: f64) -> HandSample {
        let dt = (t - self.last_t).max(0.0);
        self.last_t = t;
        if matches!(
            self.state,
            State::Waiting { .. } | State::Grasping { .. } | State::Verifying { .. }
        ) {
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
            State::Waiting {
                since,
                result_seen_at,
                need_fresh,
            } => {
                if let Some(moved_at) = self.look_ahead {
                    // Predictive display: the ghost shows the movement's result at once.
                    let drawn = self.prediction.is_some_and(|p| p.made_at >= moved_at);
                    if !drawn && t - moved_at < self.params.prediction_wait_s {
                        return false;
                    }
                    self.look_ahead = None;
                    if let Some(action) = drawn.then(|| self.decide_predicted()).flatten() {
                        self.state = State::Reacting {
                            until: t + self.params.reaction_time_s,
                            action,
                        };
                    }
                    return true;
                }
                let Some(latest) = self.statuses.back().copied() else {
                    return false;
                };
                let Some(video) = self.video else {
                    return false;
                };
                if latest.stamp < since || (need_fresh && video.stamp < since) {
                    return false;
                }
                let seen_at = result_seen_at.unwrap_or(t);
                if result_seen_at.is_none() {
                    self.state = State::Waiting {
                        since,
                        result_seen_at: Some(t),
                        need_fresh,
                    };
                }
                let settled =
                    self.arm_at_rest(since) || t - seen_at >= self.params.max_settle_wait_s;
                if !settled {
                    return result_seen_at.is_none();
                }
                match self.decide(since) {
                    Some(action) => {
                        self.state = State::Reacting {
                            until: t + self.params.reaction_time_s,
                            action,
                        };
                    }
                    None => {
                        // The stale picture says "on the handle": look again at a fresh one.
                        self.state = State::Waiting {
                            since,
                            result_seen_at: Some(seen_at),
                            need_fresh: true,
                        };
                    }
                }
                true
            }
            State::Reacting { until, action } => {
                if t < until {
                    return false;
                }
                self.start(until, action);
                true
            }
            State::Clutching {
                start,
                end,
                from,
                to,
                then,
            } => {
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
            State::Moving {
                start,
                end,
                from,
                to,
                rot_from,
                rot_to,
            } => {
                let tau = if end > start {
                    (t - start) / (end - start)
                } else {
                    1.0
                };
                let s = minimum_jerk(tau);
                self.hand = from + (to - from) * s;
                self.handle = rot_from.slerp(&rot_to, s);
                if t < end {
                    return false;
                }
                self.state = State::Waiting {
                    since: end + self.latency_s,
                    result_seen_at: None,
                    need_fresh: false,
                };
                if self.aid == Aid::Predictive {
                    self.look_ahead = Some(end);
                }
                true
            }
            State::Grasping { since } => {
                let Some(latest) = self.statuses.back().copied() else {
                    return false;
                };
                // The grasp shows in a frame taken after the button was pressed, once the jaws have
                // closed (or closed on the handle).
                if latest.stamp < since || !(latest.grasped || latest.gripper_opening < 0.05) {
                    return false;
                }
                if latest.grasped {
                    self.state = State::Verifying {
                        since: latest.stamp,
                    };
                } else {
                    self.missed(t);
                }
                true
            }
            State::Verifying { since } => {
                // The grip is lost again (the jaws slipped off): a miss.
                if let Some(latest) = self.statuses.back().copied() {
                    if latest.stamp > since && !latest.grasped {
                        self.missed(t);
                        return true;
                    }
                }
                let Some(video) = self.video else {
                    return false;
                };
                if video.stamp < since {
                    return false;
                }
                let (pos_err, rot_err) = self.picture_offset(&video);
                let pos_err = pos_err + self.gauss3(self.params.perception_sd_m);
                let rot_err = rot_err + self.gauss3(self.params.perception_sd_rad);
                if pos_err.norm() <= self.params.verify_position_m
                    && rot_err.norm() <= self.params.verify_angle_rad
                {
                    self.stats.done_at = Some(t);
                    self.state = State::Done;
                } else {
                    self.stats.rejected_grasps += 1;
                    self.missed(t);
                }
                true
            }
            State::Done | State::GaveUp => false,
        }
    }

    /// A grasp that did not take or was off: open again and correct from the next picture, or give
    /// up after the last attempt.
    fn missed(&mut self, t: f64) {
        self.gripper = GripperButton::Open;
        self.state = if self.stats.grasp_attempts >= self.params.max_grasp_attempts {
            State::GaveUp
        } else {
            State::Waiting {
                since: t + self.latency_s,
                result_seen_at: None,
                need_fresh: false,
            }
        };
    }

    /// What a picture shows: the handle's grasp pose relative to the jaws, in the arm base frame
    /// (position offset, and the rotation the jaws still need as a scaled axis), without reading error.
    fn picture_offset(&self, video: &VideoView) -> (Vector3<f64>, Vector3<f64>) {
        let base_in_vehicle: Isometry3<f64> = self.params.arm_base_in_vehicle.to_isometry();
        let target = base_in_vehicle.inverse() * video.target_in_vehicle.to_isometry();
        let jaws = base_in_vehicle.inverse() * video.jaws_in_vehicle.to_isometry();
        offset(&target, &jaws)
    }

    /// Whether the picture shows the jaws at rest relative to the panel after `since`.
    fn arm_at_rest(&self, since: f64) -> bool {
        let Some(latest) = self.statuses.back() else {
            return false;
        };
        let window = self.params.still_window_s;
        // The newest frame taken at least `window` before the latest one, and after the action.
        let Some(earlier) = self
            .statuses
            .iter()
            .rev()
            .find(|s| s.stamp <= latest.stamp - window)
        else {
            return false;
        };
        if earlier.stamp < since && since.is_finite() {
            return false;
        }
        let span = latest.stamp - earlier.stamp;
        // In the world frame: an arm at rest on a drifting vehicle still moves the jaws off the handle.
        let moved = (latest.ee_world.translation() - earlier.ee_world.translation()).norm();
        span > 0.0 && moved / span < self.params.still_speed_m_s
    }

    /// What the latest picture calls for: the perceived error of the jaws relative to the handle, in
    /// the arm base frame, with the operator's perception error. A picture taken after `since` (the
    /// result of the last action) shows the jaws and the handle together, and the offset is read from
    /// it alone. An older picture (a slow video stream) still shows where the handle is; the jaws are
    /// then placed by the newest status (dead reckoning), good enough for a correction but not for a
    /// grasp: `None` means "on the handle, but wait for a fresh picture before closing".
    fn decide(&mut self, since: f64) -> Option<Action> {
        self.predicted_in_a_row = 0;
        let (Some(status), Some(video)) = (self.statuses.back().copied(), self.video) else {
            return Some(Action::Move {
                hand_delta: Vector3::zeros(),
                rot_delta: Vector3::zeros(),
            });
        };
        let fresh = video.stamp >= since;
        let (pos_err, rot_err) = if fresh {
            self.picture_offset(&video)
        } else {
            let base_in_vehicle: Isometry3<f64> = self.params.arm_base_in_vehicle.to_isometry();
            let target = base_in_vehicle.inverse() * video.target_in_vehicle.to_isometry();
            offset(&target, &status.ee_base.to_isometry())
        };
        let pos_err = pos_err + self.gauss3(self.params.perception_sd_m);
        let rot_err = rot_err + self.gauss3(self.params.perception_sd_rad);
        if pos_err.norm() < self.params.accept_position_m
            && rot_err.norm() < self.params.accept_angle_rad
        {
            return fresh.then_some(Action::Grasp);
        }
        Some(Action::Move {
            hand_delta: pos_err / self.params.k_arm,
            rot_delta: rot_err,
        })
    }

    /// What the predictive display calls for: the ghost's jaws against the handle in the latest
    /// picture (whatever its age: the ghost is drawn over it), read with the same perception error.
    /// A correction when they are apart; `None` when they are together (then the delayed picture
    /// decides whether to grasp), when there is no picture yet, or after `max_predicted_moves`
    /// corrections in a row on the ghost alone, or when the error is within what the vehicle's sway
    /// (which the ghost does not know) may have moved the handle since the picture.
    fn decide_predicted(&mut self) -> Option<Action> {
        let (Some(ghost), Some(video)) = (self.prediction, self.video) else {
            return None;
        };
        if self.predicted_in_a_row >= self.params.max_predicted_moves {
            return None;
        }
        let base_in_vehicle: Isometry3<f64> = self.params.arm_base_in_vehicle.to_isometry();
        let target = base_in_vehicle.inverse() * video.target_in_vehicle.to_isometry();
        let (pos_err, rot_err) = offset(&target, &ghost.ee_base.to_isometry());
        let pos_err = pos_err + self.gauss3(self.params.perception_sd_m);
        let rot_err = rot_err + self.gauss3(self.params.perception_sd_rad);
        if pos_err.norm() < self.params.accept_position_m
            && rot_err.norm() < self.params.accept_angle_rad
        {
            return None;
        }
        // The vehicle sways: the handle moves in the arm's frame, and the ghost cannot know where
        // it will be. Two pictures tell how fast; an error smaller than the sway's reach is the
        // delayed picture's to judge.
        let before = self.previous_video?;
        let gap = video.stamp - before.stamp;
        let moved =
            (video.target_in_vehicle.translation() - before.target_in_vehicle.translation()).norm();
        let sway_speed = if gap > 0.0 {
            moved / gap
        } else {
            f64::INFINITY
        };
        let reach = sway_speed * ((self.last_t - video.stamp).max(0.0) + self.latency_s);
        if pos_err.norm() <= self.params.sway_margin * reach {
            return None;
        }
        self.predicted_in_a_row += 1;
        self.stats.predicted_moves += 1;
        Some(Action::Move {
            hand_delta: pos_err / self.params.k_arm,
            rot_delta: rot_err,
        })
    }

    fn start(&mut self, t: f64, action: Action) {
        match action {
            Action::Grasp => {
                self.gripper = GripperButton::Close;
                self.stats.grasp_attempts += 1;
                self.state = State::Grasping {
                    since: t + self.latency_s,
                };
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
                    self.state = State::Clutching {
                        start: t,
                        end: t + duration,
                        from: self.hand,
                        to,
                        then: action,
                    };
                }
            }
        }
    }

    fn fits(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|i| p[i].abs() <= self.params.workspace_half_m[i])
    }

    /// Start an aimed movement at `t`: Fitts' duration, speed limits, open-loop endpoint error.
    fn start_move(&mut self, t: f64, action: Action) {
        let Action::Move {
            hand_delta,
            rot_delta,
        } = action
        else {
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
        /// Distance within which the grasp check says "on the handle" (a loose check, as the
        /// vehicle's physical one is: the bar between the jaws).
        capture_m: f64,
        /// Displacement of the jaws the first time they close (a base jolt while closing).
        jolt_on_first_close: Vector3<f64>,
        closes: u32,
    }

    impl Plant {
        fn new(tau: f64) -> Self {
            let ee = Pose::new([0.6, 0.0, 0.3], [1.0, 0.0, 0.0, 0.0]).to_isometry();
            let target = Isometry3::from_parts(
                nalgebra::Translation3::new(1.0, 0.25, 0.45),
                UnitQuaternion::from_euler_angles(0.0, 0.2, -0.3),
            );
            Self {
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
                capture_m: 0.01,
                jolt_on_first_close: Vector3::zeros(),
                closes: 0,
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
                self.closes += 1;
                if self.closes == 1 {
                    self.ee.translation.vector += self.jolt_on_first_close;
                    self.cmd.translation.vector += self.jolt_on_first_close;
                }
                let (pe, ae) = self.error();
                self.grasped = pe < self.capture_m && ae < 3f64.to_radians();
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
            let alpha = if self.tau > 0.0 {
                (dt / self.tau).min(1.0)
            } else {
                1.0
            };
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
        let (op, plant) = run_with(Plant::new(tau), delay, seed, |_| true, 300.0);
        (op.stats().done_at, op.stats(), plant.error())
    }

    /// The same with a given plant, a video stream that sends a frame stamped t only when
    /// `video_on(t)`, for at most `duration` seconds; returns the operator and the plant.
    fn run_with(
        plant: Plant,
        delay: f64,
        seed: u64,
        video_on: impl Fn(f64) -> bool,
        duration: f64,
    ) -> (Operator, Plant) {
        run_aided(plant, delay, seed, Aid::None, video_on, duration)
    }

    /// The ideal predictive display of this plant: every hand sample moves the ghost by the
    /// mapping's increment the moment it is sent (what the plant will do once it arrives).
    struct Ghost {
        k_arm: f64,
        last: Option<HandSample>,
        pose: Isometry3<f64>,
    }

    impl Ghost {
        fn sent(&mut self, h: HandSample) {
            if let Some(prev) = self.last {
                if h.engaged && prev.engaged {
                    let d = Vector3::from(h.position) - Vector3::from(prev.position);
                    self.pose.translation.vector += self.k_arm * d;
                    let q = Pose::new([0.0; 3], h.orientation).rotation();
                    let qp = Pose::new([0.0; 3], prev.orientation).rotation();
                    self.pose.rotation = q * qp.inverse() * self.pose.rotation;
                }
            }
            self.last = Some(h);
        }
    }

    /// [`run_with`] with the console's `aid`: with a predictive display the operator sees the
    /// plant's ghost after every sample it sends.
    fn run_aided(
        mut plant: Plant,
        delay: f64,
        seed: u64,
        aid: Aid,
        video_on: impl Fn(f64) -> bool,
        duration: f64,
    ) -> (Operator, Plant) {
        let mut op = Operator::with_aid(OperatorParams::default(), seed, aid);
        let mut ghost = Ghost {
            k_arm: plant.k_arm,
            last: None,
            pose: plant.cmd,
        };
        let dt = 0.01;
        for k in 0..(duration / dt) as u64 {
            let t = k as f64 * dt;
            plant.tick(t, dt);
            if k % 5 == 0 {
                let s = StatusView {
                    stamp: t,
                    ee_base: Pose::from_isometry(&plant.ee),
                    ee_world: Pose::from_isometry(&plant.ee),
                    gripper_opening: plant.opening,
                    grasped: plant.grasped,
                };
                plant.status_down.push_back((t + delay, s));
            }
            if k % 10 == 0 && video_on(t) {
                let v = VideoView {
                    stamp: t,
                    target_in_vehicle: Pose::from_isometry(&plant.target),
                    jaws_in_vehicle: Pose::from_isometry(&plant.ee),
                };
                plant.video_down.push_back((t + delay, v));
            }
            while plant
                .status_down
                .front()
                .is_some_and(|(at, _)| *at <= t + 1e-9)
            {
                if let Some((_, s)) = plant.status_down.pop_front() {
                    op.see_status(t, s);
                }
            }
            while plant
                .video_down
                .front()
                .is_some_and(|(at, _)| *at <= t + 1e-9)
            {
                if let Some((_, v)) = plant.video_down.pop_front() {
                    op.see_video(t, v);
                }
            }
            if k % 4 == 0 {
                let h = op.step(t);
                plant.uplink.push_back((t + delay, h));
                ghost.sent(h);
                op.see_prediction(PredictedView {
                    made_at: t,
                    ee_base: Pose::from_isometry(&ghost.pose),
                });
            }
            if op.is_finished() {
                break;
            }
        }
        (op, plant)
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
            assert!(
                pe < 0.01 && ae < 3f64.to_radians(),
                "seed {seed}: {pe} m {ae} rad"
            );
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
                assert_eq!(
                    (sd.moves, sd.grasp_attempts),
                    (s0.moves, s0.grasp_attempts),
                    "same decisions"
                );
                assert!(pe < 0.01);
                let waits = f64::from(sd.moves + sd.grasp_attempts);
                let expected = t0 + delay + waits * 2.0 * delay;
                assert!(
                    (td - expected).abs() <= 0.1 * waits + 0.1,
                    "seed {seed} d {delay}: {td} vs {expected}"
                );
            }
        }
    }

    #[test]
    fn a_predictive_display_saves_round_trips_on_free_motion_but_not_on_the_grasp() {
        // With the ghost the operator corrects its own hand's errors at once; it still waits a
        // round trip for the picture before each grasp and for the grasp's result. Without sway
        // (this plant's handle holds still) and with an instant plant every correction is seen
        // in the ghost, so at delay d: T = T(0) + d + (looks + grasps) 2d, looks <= grasps + 1.
        for seed in [1, 2, 3] {
            let aided = |delay: f64| {
                let (op, plant) = run_aided(
                    Plant::new(0.0),
                    delay,
                    seed,
                    Aid::Predictive,
                    |_| true,
                    300.0,
                );
                (op.stats(), plant.error())
            };
            let (s0, _) = aided(0.0);
            let t0 = s0.done_at.expect("finishes at zero delay");
            for delay in [1.0, 3.0] {
                let (plain, _, _) = run(delay, 0.0, seed);
                let plain = plain.expect("the unaided operator finishes");
                let (s, (pe, ae)) = aided(delay);
                let t = s
                    .done_at
                    .unwrap_or_else(|| panic!("seed {seed} d {delay}: {s:?}"));
                assert!(pe < 0.01 && ae < 3f64.to_radians(), "{pe} m {ae} rad");
                assert!(s.predicted_moves >= 1, "{s:?}");
                assert!(
                    t < plain,
                    "seed {seed} d {delay}: {t} s aided, {plain} s unaided"
                );
                // The round trips it still waits: one per grasp attempt and one per look at the
                // delayed picture before a grasp.
                let waits = (t - t0 - delay) / (2.0 * delay);
                assert!(
                    waits <= f64::from(2 * s.grasp_attempts) + 1.0 + 0.2,
                    "seed {seed} d {delay}: {waits:.2} round trips, {s:?}"
                );
            }
        }
    }

    #[test]
    fn the_predictive_operator_repeats_exactly() {
        let go = || {
            let (op, plant) = run_aided(Plant::new(0.15), 1.0, 7, Aid::Predictive, |_| true, 300.0);
            (op.stats(), plant.error())
        };
        assert_eq!(go(), go());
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
        // 0.5 m reach needs more than the 0.2 m workspace.
        let params = OperatorParams {
            k_arm: 1.0,
            ..OperatorParams::default()
        };
        let mut op = Operator::new(params, 3);
        let mut plant = Plant::new(0.0);
        plant.k_arm = 1.0;
        let dt = 0.01;
        let mut disengaged_motion = false;
        for k in 0..20_000u64 {
            let t = k as f64 * dt;
            plant.tick(t, dt);
            if k % 5 == 0 {
                let ee = Pose::from_isometry(&plant.ee);
                op.see_status(
                    t,
                    StatusView {
                        stamp: t,
                        ee_base: ee,
                        ee_world: ee,
                        gripper_opening: plant.opening,
                        grasped: plant.grasped,
                    },
                );
                op.see_video(
                    t,
                    VideoView {
                        stamp: t,
                        target_in_vehicle: Pose::from_isometry(&plant.target),
                        jaws_in_vehicle: ee,
                    },
                );
            }
            if k % 4 == 0 {
                let h = op.step(t);
                for i in 0..3 {
                    assert!(
                        h.position[i].abs() <= op.params().workspace_half_m[i] + 1e-12,
                        "{h:?}"
                    );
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

    #[test]
    fn a_stale_picture_justifies_corrections_but_never_a_grasp() {
        // Video for the first second only: the operator still sees where the handle was and corrects
        // by dead reckoning from the status, but never closes on a picture older than its last move.
        let (op, _) = run_with(Plant::new(0.15), 0.3, 4, |t| t < 1.0, 60.0);
        assert!(op.stats().moves >= 1, "{:?}", op.stats());
        assert_eq!(op.stats().grasp_attempts, 0, "{:?}", op.stats());
        assert_eq!(op.activity(), Activity::Waiting);
        // The same with the video back after 20 s: a fresh picture, then the grasp.
        let (op, plant) = run_with(
            Plant::new(0.15),
            0.3,
            4,
            |t| !(1.0..20.0).contains(&t),
            120.0,
        );
        let done = op.stats().done_at.expect("grasps once the video is back");
        assert!(done > 20.0, "{done}");
        let (pe, ae) = plant.error();
        assert!(pe < 0.01 && ae < 3f64.to_radians(), "{pe} m {ae} rad");
    }

    #[test]
    fn a_grasp_the_next_picture_shows_off_the_handle_is_opened_and_retried() {
        // A loose grasp check (2.5 cm) and a 15 mm jolt of the jaws as they first close: the vehicle
        // says "grasped", the picture after it shows the jaws off by more than the task allows.
        for delay in [0.0, 1.0] {
            let mut plant = Plant::new(0.15);
            plant.capture_m = 0.025;
            plant.jolt_on_first_close = Vector3::new(0.0, 0.015, 0.0);
            let (op, plant) = run_with(plant, delay, 6, |_| true, 300.0);
            let stats = op.stats();
            assert!(stats.done_at.is_some(), "delay {delay}: {stats:?}");
            assert_eq!(stats.rejected_grasps, 1, "delay {delay}: {stats:?}");
            assert!(stats.grasp_attempts >= 2, "delay {delay}: {stats:?}");
            let (pe, ae) = plant.error();
            assert!(
                pe < 0.01 && ae < 3f64.to_radians(),
                "delay {delay}: {pe} m {ae} rad"
            );
        }
    }
}

//! Wire messages. Every message carries the protocol version `v`; a message of an unknown version is
//! rejected with a clear error, never a panic. JSON on the wire. `docs/protocol.md` is the reference.
//!
//! - Ground to vehicle, on `rov/<id>/cmd/<kind>`: a [`SignedCommand`] (HMAC-SHA256 tag with the
//!   vehicle's key, sequence number, command id) wrapping one [`Command`].
//! - Vehicle to ground: [`Reply`] on `rov/<id>/reply` (acknowledgement, progress, result), [`Status`]
//!   on `rov/<id>/status` (which also repeats the latest command states), both authenticated with
//!   the vehicle's key by a [`DownlinkAuth`] attachment; video frames on `rov/<id>/video` with a
//!   [`VideoFrameMeta`] attachment.
//!
//! The vehicle runs every command through a [`CommandGate`] (authenticity, replay, idempotence);
//! the ground tracks and retransmits with a [`CommandTracker`].

use crate::pose::Pose;
use serde::{Deserialize, Serialize};
use thiserror::Error;

mod auth;
mod chunks;
mod downlink;
mod fence;
mod gate;
mod tracker;
mod upload;

pub use auth::{canonical_json, skill_sha256, AuthKey, AuthKeyError};
pub use chunks::{
    chunk_count, Assembly, Chunk, ChunkError, ChunkSender, CHUNK_DATA_BYTES, CHUNK_FRAME_VERSION,
    MAX_EARLY_CHUNKS, MAX_UPLOAD_BYTES,
};
pub use downlink::{DownlinkAuth, DownlinkReject, DownlinkSigner, DownlinkVerifier, ReplayWindow};
pub use fence::Fence;
pub use gate::{CommandGate, GateCounters, RejectReason, Verdict, REMEMBERED_COMMANDS};
pub use tracker::{CommandTracker, LinkHint, RetransmitPolicy, TrackedCommand, UploadProgress};
pub use upload::{CompactSkill, SkillUpload, UploadError};

/// The protocol version this build speaks.
pub const PROTOCOL_VERSION: u32 = 1;

#[derive(Debug, Error)]
pub enum ProtocolError {
    #[error("malformed message: {0}")]
    Malformed(String),
    #[error("unsupported protocol version {found} (this build speaks {PROTOCOL_VERSION})")]
    UnsupportedVersion { found: u64 },
    #[error("message has no protocol version field `v`")]
    MissingVersion,
}

/// What the vehicle is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Dynamic positioning holds the commanded pose; the arm holds its joints.
    StationKeeping,
    /// The operator flies vehicle and arm through the heteromorphic mapping (eq. 1-2).
    Teleoperation,
    /// A learned skill runs on board.
    Skill,
    /// Failsafe: hold station where the vehicle is, arm frozen, until the operator acts.
    Hold,
}

/// Gripper state as reported in status.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct GripperStatus {
    /// 0 = closed, 1 = fully open.
    pub opening: f64,
    /// True while the jaws hold the valve bar: the grip is a physical hold that ties the arm, and
    /// the vehicle with it, to the panel.
    pub grasped: bool,
    /// Clamping force of the jaws on the bar (N); 0 when they hold nothing.
    #[serde(default)]
    pub grip_force_n: f64,
    /// While grasped: what the bar exerts on the jaws, world frame (NED), force [N] then torque
    /// [N m] about the grip point on the bar's axis. The arm carries it to the vehicle.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold_wrench: Option<[f64; 6]>,
    /// While grasped: how far the jaws have slid along the bar since they closed (m, signed along
    /// the bar's axis). A pull beyond the jaws' friction slides them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slid_m: Option<f64>,
    /// While grasped: the id of the valve held (`GET /scene`'s `valves`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub valve: Option<String>,
}

/// Vehicle status, published on `rov/<id>/status` (contracts: at least v, vehicle, t, mode, pose, ee).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    pub v: u32,
    pub vehicle: String,
    /// Simulation (vehicle) time in seconds.
    pub t: f64,
    pub mode: Mode,
    /// Vehicle body pose in the world frame (NED).
    pub pose: Pose,
    /// End-effector pose in the world frame.
    pub ee: Pose,
    /// End-effector pose in the manipulator base frame (the frame demonstrations are recorded in).
    #[serde(default)]
    pub ee_base: Pose,
    /// Body-frame velocity [u, v, w, p, q, r] (m/s, rad/s).
    #[serde(default)]
    pub velocity: [f64; 6],
    /// Depth of the vehicle origin, metres.
    #[serde(default)]
    pub depth_m: f64,
    /// Roll, pitch, yaw (rad), ZYX convention.
    #[serde(default)]
    pub rpy: [f64; 3],
    /// Manipulator joint angles (rad).
    #[serde(default)]
    pub joints: Vec<f64>,
    #[serde(default)]
    pub gripper: GripperStatus,
    /// Thrust of each thruster (N).
    #[serde(default)]
    pub thrust_n: Vec<f64>,
    /// Ocean current at the vehicle, world frame (m/s).
    #[serde(default)]
    pub current: [f64; 3],
    /// Where dynamic positioning holds the vehicle (world NED, m) while it holds station: in station
    /// keeping, in hold, while a skill runs, and in teleoperation with the dead-man released.
    /// Absent while the vehicle flies under teleoperation. `pose.position` minus this is the
    /// station-keeping error.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold_position: Option<[f64; 3]>,
    /// Active alerts in words (e.g. "link lost: holding station").
    #[serde(default)]
    pub alerts: Vec<String>,
    /// Status sequence number, increasing by one per message.
    #[serde(default)]
    pub seq: u64,
    /// The latest state of the vehicle's most recent commands. Status flows at 10 Hz or more, so
    /// the ground converges on every command's state even when individual replies are lost.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub commands: Vec<CommandReport>,
    /// Commands the vehicle's gate accepted and refused, by cause (forged, replayed, ...).
    #[serde(default)]
    pub command_gate: GateCounters,
    /// This run of the vehicle: microseconds since the Unix epoch when it started (the first
    /// sequence number of its downlink). It changes at every restart, which tells the ground that
    /// the commands the vehicle held before are gone. 0: not reported.
    #[serde(default)]
    pub boot: u64,
    /// The fence of the OCC whose commands the vehicle's gate accepts now (standby OCC pairs);
    /// absent while it has only been commanded by a single OCC.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obeys: Option<Fence>,
}

/// How close is close enough at the end of a skill.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tolerance {
    pub position_m: f64,
    pub orientation_rad: f64,
}

impl Default for Tolerance {
    /// 1 cm and ~3 degrees: what closing a gripper on a valve handle allows.
    fn default() -> Self {
        Self {
            position_m: 0.01,
            orientation_rad: 0.05,
        }
    }
}

/// What teleoperation input moves (eq. 1-2 map the master device onto the arm or the vehicle): the
/// same type the vehicle's mapping uses, so the wire and the mapping cannot disagree.
pub use crate::models::teleop::TeleopTarget;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GripperCommand {
    Open,
    Close,
}

/// One sample of the operator's master device as it travels from the console to the vehicle: the
/// WebSocket message's body, the ground's input and the command's fields are this one type.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TeleopSample {
    /// Master-device position relative to its centre, metres.
    pub master: [f64; 3],
    /// Master-device orientation, unit quaternion `[w, x, y, z]` (identity when left out).
    #[serde(default = "identity_quaternion")]
    pub master_orientation: [f64; 4],
    /// What the master drives (the arm when left out).
    #[serde(default = "arm_target")]
    pub target: TeleopTarget,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gripper: Option<GripperCommand>,
    /// Operator's enabling switch; false makes the vehicle hold.
    pub deadman: bool,
}

fn identity_quaternion() -> [f64; 4] {
    [1.0, 0.0, 0.0, 0.0]
}

fn arm_target() -> TeleopTarget {
    TeleopTarget::Arm
}

/// Master-device workspace half-extents (0.2 x 0.2 x 0.13 m, centred).
pub const MASTER_HALF_EXTENT_M: [f64; 3] = [0.1, 0.1, 0.065];

/// Why a teleoperation sample is refused before it is sent.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum TeleopSampleError {
    #[error("master and master_orientation must be finite")]
    NotFinite,
    #[error("master position outside the 0.2 x 0.2 x 0.13 m master workspace")]
    OutsideWorkspace,
    #[error("master_orientation is a zero quaternion")]
    ZeroOrientation,
}

impl TeleopSample {
    /// The sample the vehicle is sent to make it hold: master centred, switch released.
    pub fn released() -> Self {
        Self {
            master: [0.0; 3],
            master_orientation: identity_quaternion(),
            target: TeleopTarget::Arm,
            gripper: None,
            deadman: false,
        }
    }

    /// The master-device sample the mapping (`shared::models::teleop`) reads: the enabling switch
    /// is its clutch. The vehicle applies it, the ground's predictive display replays it.
    pub fn master_sample(&self) -> crate::models::teleop::MasterSample {
        crate::models::teleop::MasterSample {
            position: self.master,
            orientation: self.master_orientation,
            target: self.target,
            engaged: self.deadman,
        }
    }

    /// Finite, inside the master's workspace, with a usable orientation.
    pub fn check(&self) -> Result<(), TeleopSampleError> {
        if self
            .master
            .iter()
            .chain(&self.master_orientation)
            .any(|v| !v.is_finite())
        {
            return Err(TeleopSampleError::NotFinite);
        }
        if self
            .master
            .iter()
            .zip(MASTER_HALF_EXTENT_M)
            .any(|(v, h)| v.abs() > h + 1e-9)
        {
            return Err(TeleopSampleError::OutsideWorkspace);
        }
        if self.master_orientation.iter().map(|v| v * v).sum::<f64>() < 1e-12 {
            return Err(TeleopSampleError::ZeroOrientation);
        }
        Ok(())
    }
}

/// One message on the vehicle network as both cores see it: the key it is published on, its
/// payload and, for video frames, the [`VideoFrameMeta`] attachment (JSON). The zenoh adapters and
/// the experiment's simulated link carry exactly this, so a frame has one format everywhere.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Message {
    pub key: String,
    pub payload: Vec<u8>,
    pub attachment: Option<Vec<u8>>,
}

impl Message {
    pub fn new(key: String, payload: Vec<u8>) -> Self {
        Self {
            key,
            payload,
            attachment: None,
        }
    }

    /// A video frame: the encoded image as payload, its metadata as attachment.
    pub fn video(vehicle: &str, meta: &VideoFrameMeta, image: Vec<u8>) -> Self {
        Self {
            key: crate::wire::keys::video(vehicle),
            payload: image,
            attachment: serde_json::to_vec(meta).ok(),
        }
    }

    /// Bytes the message carries (payload and attachment), what a link is charged for it.
    pub fn len(&self) -> usize {
        self.payload.len() + self.attachment.as_ref().map_or(0, Vec::len)
    }

    /// Bytes it occupies on a link: key, payload, attachment and framing
    /// ([`crate::wire::link::wire_bytes`]).
    pub fn wire_bytes(&self) -> usize {
        crate::wire::link::wire_bytes(
            &self.key,
            self.payload.len(),
            self.attachment.as_ref().map_or(0, Vec::len),
        )
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The largest single nudge of a running skill's target, metres: a correction of what the
/// operator sees, not a new target (that is a new execute).
pub const MAX_NUDGE_M: f64 = 0.10;

/// One command from the OCC. The `kind` tag names it on the wire and in the key
/// `rov/<id>/cmd/<kind>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Command {
    /// The learned skill, sent once; the vehicle caches it by id and content hash. This is the
    /// upload's header: the skill's compact form ([`SkillUpload`]) follows in `chunks` binary
    /// [`Chunk`] frames of this command's id on `rov/<id>/cmd/chunk`.
    UploadSkill {
        skill_id: String,
        /// SHA-256 of the skill's JSON upload document ([`skill_sha256`]), hex.
        sha256: String,
        /// Size of the compact form, bytes.
        bytes: usize,
        /// Chunks it crosses in ([`chunk_count`] of `bytes`).
        chunks: u16,
    },
    /// Execute a cached skill with its goal at `target` (world frame).
    Execute {
        skill_id: String,
        /// Hash of the skill version meant; the vehicle refuses a different cached version.
        sha256: String,
        target: Pose,
        #[serde(default)]
        tolerance: Tolerance,
        /// Give up (result `failed`) when not done this many seconds after the vehicle accepts it.
        deadline_s: f64,
        /// The upload this execute was sent right behind (the ground does not wait for its
        /// result). A vehicle that lacks the skill keeps the execute until that upload arrives,
        /// within `deadline_s`, instead of refusing it.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        upload: Option<String>,
        /// Bend the skill's path off the site's panels (`shared::models::avoidance`): the ground
        /// found that the skill's own path would run into one and that the bent one keeps clear.
        /// Absent (false) on the wire for every other execute.
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        avoid_panels: bool,
    },
    /// Stop the running skill at once (or the named command only, if it is the one running).
    Abort {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        command_id: Option<String>,
    },
    /// Supervised autonomy: move the running skill's target by `offset` (world frame, metres) without
    /// restarting it (its DMP's goal moves and the path bends towards the new goal). Refused with
    /// the reason when no skill runs (or another than `command_id`), the jaws are already closing,
    /// the offset is over [`MAX_NUDGE_M`] or the new target is out of reach.
    Nudge {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        command_id: Option<String>,
        offset: [f64; 3],
    },
    /// Pause the running skill: the arm holds where the skill had it (relative to the vehicle),
    /// the vehicle keeps station, the deadline stops counting.
    Pause {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        command_id: Option<String>,
    },
    /// Resume a paused skill where it stopped.
    Resume {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        command_id: Option<String>,
    },
    /// Master-device input for the heteromorphic mapping (eq. 1-2). A stream: never acknowledged
    /// or retransmitted; the next sample replaces it.
    Teleop(TeleopSample),
    SetMode {
        mode: Mode,
    },
    /// A simulated vehicle moves valve `valve_id` of its site to `pose` (world frame), onto
    /// whichever panel's face holds it (`PUT /api/v1/scene/valves/{id}`). Refused with the reason
    /// when its site has no such valve or no panel holds the pose.
    MoveValve {
        valve_id: String,
        pose: Pose,
    },
    /// A standby OCC that took over tells the vehicle its fence at once, with nothing else to do:
    /// from this command on the vehicle refuses the commands of the OCC it replaced.
    Fence,
}

impl Command {
    /// The last chunk of the command key: `rov/<id>/cmd/<kind>`.
    pub fn kind(&self) -> &'static str {
        match self {
            Command::UploadSkill { .. } => "upload_skill",
            Command::Execute { .. } => "execute",
            Command::Abort { .. } => "abort",
            Command::Nudge { .. } => "nudge",
            Command::Pause { .. } => "pause",
            Command::Resume { .. } => "resume",
            Command::Teleop { .. } => "teleop",
            Command::SetMode { .. } => "set_mode",
            Command::MoveValve { .. } => "move_valve",
            Command::Fence => "fence",
        }
    }

    /// Acknowledged, retransmitted until acknowledged, and deduplicated by command id. Teleop input
    /// is a stream where only the newest sample matters, so it is none of these.
    pub fn is_tracked(&self) -> bool {
        !matches!(self, Command::Teleop { .. })
    }
}

/// A command as it crosses the link: `{"v", "vehicle", "command_id", "seq", "command", "tag"}`.
/// `tag` = hex HMAC-SHA256 with the vehicle's key over the canonical JSON of every other field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignedCommand {
    pub v: u32,
    pub vehicle: String,
    /// Unique per command; a retransmission repeats it (that is what makes it idempotent).
    pub command_id: String,
    /// Strictly increasing per sender and per transmission (a retransmission gets a new one).
    pub seq: u64,
    /// The sender's fence when it is one of a standby OCC pair (absent from a single OCC).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fence: Option<Fence>,
    pub command: Command,
    pub tag: String,
}

impl SignedCommand {
    /// Builds and signs a command.
    pub fn sign(
        key: &AuthKey,
        vehicle: &str,
        command_id: &str,
        seq: u64,
        command: Command,
    ) -> Self {
        Self::sign_fenced(key, vehicle, command_id, seq, None, command)
    }

    /// Builds and signs a command of an OCC holding `fence` (the tag covers it).
    pub fn sign_fenced(
        key: &AuthKey,
        vehicle: &str,
        command_id: &str,
        seq: u64,
        fence: Option<Fence>,
        command: Command,
    ) -> Self {
        let mut msg = SignedCommand {
            v: PROTOCOL_VERSION,
            vehicle: vehicle.to_string(),
            command_id: command_id.to_string(),
            seq,
            fence,
            command,
            tag: String::new(),
        };
        msg.tag = key.tag_message(&msg.unsigned_value());
        msg
    }

    /// The message as JSON without its tag: what the tag covers.
    fn unsigned_value(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self).unwrap_or(serde_json::Value::Null);
        if let Some(obj) = v.as_object_mut() {
            obj.remove("tag");
        }
        v
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }
}

/// Final error between the reached and the commanded pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FinalError {
    pub position_m: f64,
    pub orientation_rad: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    Succeeded,
    Failed,
    Aborted,
}

/// The state of one command, as the ground sees it (and the HTTP API reports it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandState {
    Sent,
    Acknowledged,
    Running,
    Succeeded,
    Failed,
    Aborted,
}

impl CommandState {
    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            CommandState::Succeeded | CommandState::Failed | CommandState::Aborted
        )
    }

    /// Position in the life cycle: states only ever move forward.
    fn rank(self) -> u8 {
        match self {
            CommandState::Sent => 0,
            CommandState::Acknowledged => 1,
            CommandState::Running => 2,
            _ => 3,
        }
    }

    /// True when moving from `self` to `next` is progress (never back, never out of a final state).
    pub fn can_become(self, next: CommandState) -> bool {
        !self.is_terminal()
            && (next.rank() > self.rank() || (next == self && next == CommandState::Running))
    }
}

impl From<Outcome> for CommandState {
    fn from(o: Outcome) -> Self {
        match o {
            Outcome::Succeeded => CommandState::Succeeded,
            Outcome::Failed => CommandState::Failed,
            Outcome::Aborted => CommandState::Aborted,
        }
    }
}

/// What a reply says.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ReplyBody {
    /// The command passed the gate. `duplicate` when it was a retransmission of one already
    /// accepted (acknowledged again, not executed again).
    Ack {
        #[serde(default)]
        duplicate: bool,
    },
    /// A running skill's progress, 0..1, with the current error to the target.
    Progress {
        progress: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        error: Option<FinalError>,
        /// The skill is paused by the operator ([`Command::Pause`]).
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        paused: bool,
        /// What the execute is doing: absent from vehicles that do not report it.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        phase: Option<ExecutePhase>,
    },
    /// The chunks of an upload the vehicle holds (indices, ascending): an upload's
    /// acknowledgement, sent again as chunks arrive. `header_missing`: the chunks came but their
    /// header did not (it was lost): not an acknowledgement of the upload, which the ground keeps
    /// sending until one is.
    Chunks {
        held: Vec<u16>,
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        header_missing: bool,
    },
    /// The command is over.
    Result {
        outcome: Outcome,
        #[serde(default)]
        final_error: Option<FinalError>,
        #[serde(default)]
        reason: Option<String>,
    },
}

/// What a running execute is doing. A target out of the arm's reach from where the vehicle is
/// makes it fly to a standoff first (`transit`), settle there (`settle`), then run the skill's
/// motion (`skill`) and close the jaws (`grasp`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExecutePhase {
    Transit,
    Settle,
    Skill,
    Grasp,
}

/// Vehicle to ground on `rov/<id>/reply`:
/// `{"v", "vehicle", "command_id", "t", "kind": "ack"|"progress"|"result", ...}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reply {
    pub v: u32,
    pub vehicle: String,
    pub command_id: String,
    /// Vehicle time, seconds.
    pub t: f64,
    #[serde(flatten)]
    pub body: ReplyBody,
}

impl Reply {
    pub fn new(vehicle: &str, command_id: &str, t: f64, body: ReplyBody) -> Self {
        Self {
            v: PROTOCOL_VERSION,
            vehicle: vehicle.to_string(),
            command_id: command_id.to_string(),
            t,
            body,
        }
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// The command state this reply implies.
    pub fn state(&self) -> CommandState {
        match &self.body {
            ReplyBody::Ack { .. } | ReplyBody::Chunks { .. } => CommandState::Acknowledged,
            ReplyBody::Progress { .. } => CommandState::Running,
            ReplyBody::Result { outcome, .. } => (*outcome).into(),
        }
    }

    /// The same information as a status entry.
    pub fn report(&self) -> CommandReport {
        let (mut paused, mut phase) = (false, None);
        let (progress, final_error, reason) = match &self.body {
            ReplyBody::Ack { .. } | ReplyBody::Chunks { .. } => (0.0, None, None),
            ReplyBody::Progress {
                progress,
                error,
                paused: p,
                phase: ph,
            } => {
                paused = *p;
                phase = *ph;
                (*progress, *error, None)
            }
            ReplyBody::Result {
                outcome,
                final_error,
                reason,
            } => (
                if *outcome == Outcome::Succeeded {
                    1.0
                } else {
                    0.0
                },
                *final_error,
                reason.clone(),
            ),
        };
        CommandReport {
            command_id: self.command_id.clone(),
            state: self.state(),
            progress,
            final_error,
            reason,
            paused,
            phase,
        }
    }
}

/// One command's latest state, repeated in every status.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandReport {
    pub command_id: String,
    pub state: CommandState,
    #[serde(default)]
    pub progress: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_error: Option<FinalError>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// A running skill the operator paused.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub paused: bool,
    /// What a running execute is doing (transit, settle, skill, grasp).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phase: Option<ExecutePhase>,
}

/// Metadata of a video frame, sent as the zenoh attachment of the sample on `rov/<id>/video` (the
/// payload is the encoded image; its encoding is set on the sample, e.g. `image/png`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VideoFrameMeta {
    pub v: u32,
    pub vehicle: String,
    /// Frame number, increasing by one per frame sent (gaps = frames dropped on the way).
    pub seq: u64,
    /// Vehicle time of the capture, seconds.
    pub t: f64,
    /// "png" or "jpeg".
    pub format: String,
    pub width: u32,
    pub height: u32,
}

/// Reads the `v` field of a JSON message and rejects versions this build does not speak.
pub fn check_version(value: &serde_json::Value) -> Result<(), ProtocolError> {
    check_version_field(value.get("v"))
}

fn check_version_field(v: Option<&serde_json::Value>) -> Result<(), ProtocolError> {
    match v {
        None => Err(ProtocolError::MissingVersion),
        Some(v) => match v.as_u64() {
            Some(found) if found == u64::from(PROTOCOL_VERSION) => Ok(()),
            Some(found) => Err(ProtocolError::UnsupportedVersion { found }),
            None => Err(ProtocolError::Malformed(format!(
                "`v` is not a version number: {v}"
            ))),
        },
    }
}

/// Decodes a versioned JSON message: the version is checked before the shape.
///
/// Without building a JSON tree: a first pass reads only the `v` field (skipping the rest), the
/// second the message itself. At a hundred vehicles' status at 20 Hz the tree (and its drop) was
/// a cost of its own. Anything that is not an object with one non-null `v` takes the tree path,
/// which says what is wrong with it.
pub fn decode<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, ProtocolError> {
    #[derive(Deserialize)]
    struct Head {
        v: Option<serde_json::Value>,
    }
    match serde_json::from_slice::<Head>(bytes) {
        Ok(Head { v: Some(v) }) => {
            check_version_field(Some(&v))?;
            serde_json::from_slice(bytes).map_err(|e| ProtocolError::Malformed(e.to_string()))
        }
        // No `v`, a null one, or not an object: the tree says which.
        _ => {
            let value: serde_json::Value = serde_json::from_slice(bytes)
                .map_err(|e| ProtocolError::Malformed(e.to_string()))?;
            decode_value(value)
        }
    }
}

/// [`decode`] for a message already parsed as JSON.
pub fn decode_value<T: serde::de::DeserializeOwned>(
    value: serde_json::Value,
) -> Result<T, ProtocolError> {
    check_version(&value)?;
    serde_json::from_value(value).map_err(|e| ProtocolError::Malformed(e.to_string()))
}

/// [`decode`] for a message already parsed as JSON that the caller keeps (read in place, not
/// parsed again).
pub fn decode_ref<T: serde::de::DeserializeOwned>(
    value: &serde_json::Value,
) -> Result<T, ProtocolError> {
    check_version(value)?;
    T::deserialize(value).map_err(|e| ProtocolError::Malformed(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decoding_without_a_tree_says_what_the_tree_said() {
        // Each message decoded both ways: from bytes (a pass for `v`, then the shape) and from
        // a parsed tree (the reference); same result, same words.
        for text in [
            r#"{"v": 1, "vehicle": "x"}"#,
            r#"{"v": 7, "vehicle": "x"}"#,
            r#"{"v": null}"#,
            r#"{"v": "one"}"#,
            r#"{"vehicle": "x"}"#,
            r#"[1, 2]"#,
            r#"{"v": 1, "v": 2}"#,
            r#"{"v": 1, "vehicle": "rov-9", "t": 1.5, "mode": "hold", "extra": {"a": [1]},
                "pose": {"position": [0, 0, 95], "orientation": [1, 0, 0, 0]},
                "ee": {"position": [1, 0, 96], "orientation": [1, 0, 0, 0]}}"#,
        ] {
            let fast = decode::<Status>(text.as_bytes()).map_err(|e| e.to_string());
            let tree = serde_json::from_str::<serde_json::Value>(text)
                .map_err(|e| e.to_string())
                .and_then(|v| decode_value::<Status>(v).map_err(|e| e.to_string()));
            match (&fast, &tree) {
                (Err(a), Err(b)) => {
                    // The shape's errors may differ in where they point; the kind must not.
                    let kind = |e: &str| e.split(':').next().unwrap_or("").to_string();
                    assert_eq!(kind(a), kind(b), "{text}: {a} vs {b}");
                }
                _ => assert_eq!(fast, tree, "{text}"),
            }
        }
    }

    #[test]
    fn unknown_version_is_a_clear_error() {
        let err = decode::<Status>(br#"{"v": 7, "vehicle": "x"}"#).unwrap_err();
        assert!(
            err.to_string().contains("unsupported protocol version 7"),
            "{err}"
        );
        assert!(matches!(
            decode::<Status>(br#"{"vehicle": "x"}"#),
            Err(ProtocolError::MissingVersion)
        ));
        assert!(matches!(
            decode::<Status>(b"not json"),
            Err(ProtocolError::Malformed(_))
        ));
    }

    #[test]
    fn messages_have_the_documented_json_shape() {
        let key = AuthKey::derive(b"site secret for the tests", "rov-1").unwrap();
        let exec = Command::Execute {
            skill_id: "valve-turn".into(),
            sha256: "ab".into(),
            target: Pose::new([2.0, 0.5, 96.0], [1.0, 0.0, 0.0, 0.0]),
            tolerance: Tolerance::default(),
            deadline_s: 120.0,
            upload: None,
            avoid_panels: false,
        };
        let m = SignedCommand::sign(&key, "rov-1", "c-1", 7, exec);
        let v: serde_json::Value = serde_json::from_slice(&m.to_bytes()).unwrap();
        assert_eq!(v["v"], 1);
        assert_eq!(v["command"]["kind"], "execute");
        assert_eq!(v["command"]["target"]["position"][2], 96.0);
        assert_eq!(v["tag"].as_str().unwrap().len(), 64);
        assert_eq!(m.command.kind(), "execute");
        let r: Reply = decode(
            br#"{"v":1,"vehicle":"rov-1","command_id":"c-1","t":3.5,"kind":"result","outcome":"failed",
                 "final_error":null,"reason":"target out of reach"}"#,
        )
        .unwrap();
        assert_eq!(r.state(), CommandState::Failed);
        assert_eq!(r.report().reason.as_deref(), Some("target out of reach"));
        let ack = serde_json::to_value(Reply::new(
            "rov-1",
            "c-1",
            1.0,
            ReplyBody::Ack { duplicate: false },
        ))
        .unwrap();
        assert_eq!(ack["kind"], "ack");
        let teleop: Command = serde_json::from_str(
            r#"{"kind":"teleop","master":[0.01,0,0],"master_orientation":[1,0,0,0],"target":"arm","deadman":true}"#,
        )
        .unwrap();
        assert!(!teleop.is_tracked());
        assert!(decode::<Reply>(br#"{"v":2,"vehicle":"x"}"#).is_err());
    }

    #[test]
    fn minimal_contract_status_decodes() {
        let text = r#"{"v": 1, "vehicle": "rov-9", "t": 1.5, "mode": "station_keeping",
            "pose": {"position": [0, 0, 95], "orientation": [1, 0, 0, 0]},
            "ee": {"position": [1, 0, 96], "orientation": [1, 0, 0, 0]}}"#;
        let s: Status = decode(text.as_bytes()).unwrap();
        assert_eq!(s.vehicle, "rov-9");
        assert_eq!(s.mode, Mode::StationKeeping);
    }
}

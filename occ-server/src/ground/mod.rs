//! The ground side of the protocol: everything the OCC decides about vehicles.
//!
//! - [`core`]: [`GroundCore`], one synchronous step (`step(now, inbox) -> output`), time an
//!   argument, no I/O. It signs and tracks commands (retransmitting each until acknowledged, RFC
//!   6298 timing), uploads a skill before the first execution that needs it, forwards teleoperation
//!   with the rate limit and the dead-man ([`teleop`]), and keeps the vehicle list, liveliness and
//!   alerts ([`fleet`]), and believes only status and replies that authenticate as their vehicle's
//!   ([`trust`]). The server and the latency experiment both run it.
//! - [`net`]: [`Ground`], the thin zenoh adapter around the core (subscriptions in, publications
//!   out, a timer), used by the server.
//!
//! The core lives in `occ-server` rather than in `shared` because it is the OCC's own decision
//! logic (as `rov_agent::core::AgentCore` is the vehicle's), and it holds no zenoh type: the
//! experiment drives it on its simulated clock through `shared::wire::link`.

pub mod core;
pub mod fleet;
pub mod keystore;
pub mod lease;
pub mod net;
pub mod peer;
pub mod teleop;
pub mod trust;

pub use self::core::Ros2Refusals;
pub use self::core::{
    CommandRecord, ExecuteRequest, GroundConfig, GroundCore, GroundError, GroundOutput, Incoming,
    PairConfig, PairView, ValveMoved, JOURNAL_VERSION,
};
pub use fleet::{AlertLevel, VehicleInfo, VehicleKind};
pub use keystore::KeyStore;
pub use net::{next_event, Ground, GroundClock};
pub use teleop::ClientId;
pub use trust::AuthCounters;

use shared::models::scene::Scene;
use shared::wire::protocol::{Status, TrackedCommand, VideoFrameMeta};
use std::sync::Arc;

/// What the ground learns, as it learns it.
#[derive(Debug, Clone)]
pub enum GroundEvent {
    Status {
        vehicle: String,
        status: Arc<Status>,
        /// The status exactly as received (other vehicles may send more fields than we know),
        /// passed on to the console and the recording without being serialised again.
        raw: Arc<serde_json::value::RawValue>,
        received_s: f64,
    },
    /// A ROS 2 vehicle's pose (`raw`: as the console is shown it, in place of a status).
    Ros2Pose {
        vehicle: String,
        pose: shared::pose::Pose,
        raw: Arc<serde_json::value::RawValue>,
        received_s: f64,
    },
    /// A video frame: `format` from its metadata ("png" when a vehicle sends none).
    Video {
        vehicle: String,
        format: String,
        meta: Option<VideoFrameMeta>,
        data: Arc<Vec<u8>>,
        received_s: f64,
    },
    Command(TrackedCommand),
    /// The work site changed (a valve moved): the whole site as it is now.
    Scene(Arc<Scene>),
    Vehicle {
        vehicle: String,
        alive: bool,
    },
    Alert {
        vehicle: Option<String>,
        level: AlertLevel,
        message: String,
    },
    /// The predictive display: where the teleoperation input already sent will put the arm and
    /// the vehicle (`shared::models::predict`), made for every sample sent and for every status
    /// while a vehicle is flown; `gripper` is the gripper command last sent.
    Prediction {
        vehicle: String,
        prediction: Box<shared::models::predict::Prediction>,
        gripper: Option<shared::wire::protocol::GripperCommand>,
    },
    /// The vehicle was told to hold because its teleoperation input stopped or its console left.
    Held {
        vehicle: String,
        reason: String,
    },
    /// This OCC of a standby pair took over or stepped down.
    Role {
        role: lease::Role,
        said: String,
    },
}

#[cfg(test)]
mod tests;

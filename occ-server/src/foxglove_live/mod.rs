//! Foxglove's live connection: the Foxglove SDK's WebSocket server (watch only: no client
//! publishing, no services, no parameters), fed with what the console sees, after the link's
//! delay, as Foxglove's well-known message types. Channels (docs/ecosystem.md):
//!
//! - per vehicle `/<id>/pose` and `/<id>/ee` (foxglove.PoseInFrame, frame `world`: NED),
//!   `/<id>/camera` (foxglove.CompressedImage), `/<id>/status` (the status JSON as received);
//!   a ROS 2 vehicle (its PoseStamped through rmw_zenoh) has `/<name>/pose`, `/<name>/status`,
//!   its frame in `/tf` and its hull in `/scene`;
//! - `/tf` (foxglove.FrameTransforms): `map` (z up) -> `world` (NED) -> `<id>` (the vehicle body)
//!   -> `<id>/arm_base` -> `<id>/link1..6` -> `<id>/ee`;
//! - `/scene` (foxglove.SceneUpdate): seabed, every panel and valve handle (with its id), each
//!   vehicle's hull and the path its end effector flew, and the skill its latest execute runs
//!   (`<id>/skill/demonstrations`, `<id>/skill/band`, `<id>/skill/path`: the demonstrations, the
//!   GMR band as its mean and ±2 sigma ellipsoids, and the generalised path, in the world frame,
//!   from the execute handler's [`ActiveSkill`]; replaced when the next execute is accepted);
//! - `/link` (JSON): the emulated link's configuration and statistics, once a second.
//!
//! `skill` builds the active skill's entities. The adapter only translates; which events exist and when is the ground's and the gateway's.

mod skill;

use crate::active_skill::ActiveSkill;
use crate::gateway::{link_config_json, link_stats_json, Gateway};
use crate::ground::{next_event, GroundEvent};
use foxglove::messages::{
    Color, CompressedImage, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms,
    LinePrimitive, Point3, Pose as FxPose, PoseInFrame, Quaternion, SceneEntity, SceneUpdate,
    TextPrimitive, Timestamp, Vector3,
};
use foxglove::{Channel, Context, RawChannel, Schema, WebSocketServerHandle};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use shared::models::kinematics::{ArmModel, Joints};
use shared::models::scene::Scene;
use shared::pose::Pose;
use shared::wire::protocol::Status;
use skill::{skill_deletions, skill_entities};
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::net::SocketAddr;
use std::sync::Arc;
use tokio::sync::broadcast;
use tokio::task::JoinHandle;

/// The root frame Foxglove's 3D panel displays in: z up, x north.
pub const MAP_FRAME: &str = "map";
/// The world frame of every pose on the wire (NED).
pub const WORLD_FRAME: &str = "world";
/// End-effector positions kept per vehicle for its drawn path (about 50 s at 20 Hz).
const PATH_POINTS: usize = 1000;
/// A vehicle's scene entities (hull, path) are sent again at most this often (s).
const SCENE_PERIOD_S: f64 = 0.5;
/// The active skills' drawings go out when an execute is accepted and again this often, so a
/// client that subscribes later draws them too; slower than the site's second because they are
/// tens of kilobytes per vehicle and change only with the next execute.
const SKILL_RESEND: std::time::Duration = std::time::Duration::from_secs(3);

/// Why the live connection could not start.
#[derive(Debug, thiserror::Error)]
pub enum FoxgloveLiveError {
    #[error("Foxglove live connection: cannot listen on {addr}: {reason}")]
    Listen { addr: SocketAddr, reason: String },
}

/// The running server and the task that feeds it.
pub struct FoxgloveLive {
    /// Where Foxglove connects (`ws://ADDR`).
    pub addr: SocketAddr,
    handle: Option<WebSocketServerHandle>,
    tasks: Vec<JoinHandle<()>>,
}

impl FoxgloveLive {
    /// Listens on `addr` (port 0: any free port, see [`FoxgloveLive::addr`]) and feeds Foxglove from
    /// the ground's events, the gateway's link statistics, and `skills`, each accepted execute's
    /// drawing (`crate::active_skill::ActiveSkills`).
    pub async fn start(
        addr: SocketAddr,
        gateway: Arc<Gateway>,
        scene: Scene,
        skills: broadcast::Receiver<Arc<ActiveSkill>>,
    ) -> Result<Self, FoxgloveLiveError> {
        // A context of its own: two servers in one process (tests) never share channels.
        let ctx = Context::new();
        let handle = ctx
            .websocket_server()
            .name(format!("occ-server {}", env!("CARGO_PKG_VERSION")))
            .bind(addr.ip().to_string(), addr.port())
            .tokio_runtime(&tokio::runtime::Handle::current())
            .start()
            .await
            .map_err(|e| FoxgloveLiveError::Listen {
                addr,
                reason: e.to_string(),
            })?;
        let bound = SocketAddr::new(addr.ip(), handle.port());
        let feed = Feed::new(&ctx, scene);
        let events = gateway.ground.subscribe();
        let tasks = vec![
            tokio::spawn(feed.run(events, skills)),
            tokio::spawn(link_ticker(ctx.clone(), gateway)),
        ];
        Ok(Self {
            addr: bound,
            handle: Some(handle),
            tasks,
        })
    }

    /// Stops feeding and closes every Foxglove connection.
    pub async fn stop(mut self) {
        for t in &self.tasks {
            t.abort();
        }
        if let Some(h) = self.handle.take() {
            h.stop().wait().await;
        }
    }
}

/// A JSON channel (schema-less JSON: Foxglove shows it in Raw Messages and plots its fields).
fn json_channel(ctx: &Arc<Context>, topic: &str, schema_name: &str) -> Option<Arc<RawChannel>> {
    ctx.channel_builder(topic)
        .message_encoding("json")
        .schema(Schema::new(
            schema_name,
            "jsonschema",
            b"{\"type\":\"object\"}".to_vec(),
        ))
        .build_raw()
        .map_err(|e| tracing::warn!("Foxglove channel {topic}: {e}"))
        .ok()
}

/// The link's configuration and statistics on `/link`, once a second.
async fn link_ticker(ctx: Arc<Context>, gateway: Arc<Gateway>) {
    let Some(channel) = json_channel(&ctx, "/link", "udmp.LinkStats") else {
        return;
    };
    let mut tick = tokio::time::interval(std::time::Duration::from_secs(1));
    loop {
        tick.tick().await;
        let (Ok(config), Ok(stats)) = (gateway.link_config(), gateway.link_stats()) else {
            continue;
        };
        let body = serde_json::json!({"config": link_config_json(&config), "stats": link_stats_json(&stats)});
        channel.log(body.to_string().as_bytes());
    }
}

/// One vehicle's channels and what its drawing needs.
struct VehicleChannels {
    pose: Channel<PoseInFrame>,
    ee: Channel<PoseInFrame>,
    camera: Channel<CompressedImage>,
    status: Option<Arc<RawChannel>>,
    path: VecDeque<Point3>,
    last_scene_t: f64,
}

/// A ROS 2 vehicle's channels.
struct Ros2Channels {
    pose: Channel<PoseInFrame>,
    status: Option<Arc<RawChannel>>,
    last_scene_t: f64,
}

/// Turns ground events into Foxglove messages.
struct Feed {
    ctx: Arc<Context>,
    tf: Channel<FrameTransforms>,
    scene_channel: Channel<SceneUpdate>,
    scene: Scene,
    arm: ArmModel,
    vehicles: HashMap<String, VehicleChannels>,
    /// ROS 2 vehicles (their pose only): `/<name>/pose`, `/<name>/status`, their hull.
    ros2: HashMap<String, Ros2Channels>,
    /// Per vehicle, the entities of its latest execute's skill, kept to send again.
    skills: BTreeMap<String, Vec<SceneEntity>>,
}

impl Feed {
    fn new(ctx: &Arc<Context>, scene: Scene) -> Self {
        Self {
            ctx: ctx.clone(),
            tf: ctx.channel_builder("/tf").build(),
            scene_channel: ctx.channel_builder("/scene").build(),
            scene,
            arm: ArmModel::work_class(),
            vehicles: HashMap::new(),
            ros2: HashMap::new(),
            skills: BTreeMap::new(),
        }
    }

    async fn run(
        mut self,
        mut events: broadcast::Receiver<GroundEvent>,
        mut skills: broadcast::Receiver<Arc<ActiveSkill>>,
    ) {
        // Foxglove keeps no message for a client that connects later: the site goes out again
        // every second, so a new client draws it within one.
        let mut site = tokio::time::interval(std::time::Duration::from_secs(1));
        let mut skill_resend = tokio::time::interval(SKILL_RESEND);
        // No more executes once the API has gone (shutdown): the feed goes on without them.
        let mut skills_open = true;
        loop {
            let event = tokio::select! {
                _ = site.tick() => {
                    if self.scene_channel.has_sinks() {
                        self.log_site();
                    }
                    continue;
                }
                _ = skill_resend.tick() => {
                    if self.scene_channel.has_sinks() {
                        self.log_skills();
                    }
                    continue;
                }
                drawing = skills.recv(), if skills_open => {
                    match drawing {
                        Ok(d) => self.on_active_skill(&d),
                        Err(broadcast::error::RecvError::Lagged(n)) => {
                            tracing::debug!("Foxglove feed lagged: {n} executes' drawings skipped");
                        }
                        Err(broadcast::error::RecvError::Closed) => skills_open = false,
                    }
                    continue;
                }
                event = next_event(&mut events, "Foxglove feed") => event,
            };
            let Some(event) = event else { break };
            match event {
                GroundEvent::Status {
                    vehicle,
                    status,
                    raw,
                    received_s,
                } => self.on_status(&vehicle, &status, raw.get().as_bytes(), received_s),
                GroundEvent::Ros2Pose {
                    vehicle,
                    pose,
                    raw,
                    received_s,
                } => self.on_ros2_pose(&vehicle, &pose, raw.get().as_bytes(), received_s),
                GroundEvent::Scene(scene) => {
                    self.scene = (*scene).clone();
                    self.log_site();
                }
                GroundEvent::Video {
                    vehicle,
                    format,
                    data,
                    ..
                } => {
                    let channels = self.channels(&vehicle);
                    // Copied only when someone watches (a frame is kilobytes, per vehicle).
                    if channels.camera.has_sinks() {
                        channels.camera.log(&CompressedImage {
                            timestamp: Some(Timestamp::now()),
                            frame_id: vehicle.clone(),
                            data: data.as_slice().to_vec().into(),
                            format,
                        });
                    }
                }
                _ => {}
            }
        }
    }

    fn channels(&mut self, vehicle: &str) -> &mut VehicleChannels {
        let ctx = &self.ctx;
        self.vehicles
            .entry(vehicle.to_string())
            .or_insert_with(|| VehicleChannels {
                pose: ctx.channel_builder(format!("/{vehicle}/pose")).build(),
                ee: ctx.channel_builder(format!("/{vehicle}/ee")).build(),
                camera: ctx.channel_builder(format!("/{vehicle}/camera")).build(),
                status: json_channel(ctx, &format!("/{vehicle}/status"), "udmp.Status"),
                path: VecDeque::new(),
                last_scene_t: f64::NEG_INFINITY,
            })
    }

    /// Every status of every vehicle comes here: the transforms (kinematics) and the scene (the
    /// path's copy) are built only when a client subscribed to them.
    fn on_status(&mut self, vehicle: &str, status: &Status, raw: &[u8], received_s: f64) {
        let now = Timestamp::now();
        if self.tf.has_sinks() {
            let transforms = self.frames(vehicle, status, now);
            self.tf.log(&FrameTransforms { transforms });
        }
        let scene_watched = self.scene_channel.has_sinks();
        let channels = self.channels(vehicle);
        for (channel, pose) in [(&channels.pose, &status.pose), (&channels.ee, &status.ee)] {
            channel.log(&PoseInFrame {
                timestamp: Some(now),
                frame_id: WORLD_FRAME.into(),
                pose: Some(fx_pose(pose)),
            });
        }
        if let Some(c) = &channels.status {
            c.log(raw);
        }
        let [x, y, z] = status.ee.position;
        channels.path.push_back(Point3 { x, y, z });
        if channels.path.len() > PATH_POINTS {
            channels.path.pop_front();
        }
        if scene_watched && received_s - channels.last_scene_t >= SCENE_PERIOD_S {
            channels.last_scene_t = received_s;
            let path: Vec<Point3> = channels.path.iter().cloned().collect();
            self.scene_channel.log(&SceneUpdate {
                deletions: vec![],
                entities: vehicle_entities(vehicle, path, now),
            });
        }
    }

    /// A ROS 2 vehicle's pose: its pose and status channels, its frame and its hull (no arm,
    /// camera or path: a ROS 2 vehicle tells us its pose only).
    fn on_ros2_pose(&mut self, vehicle: &str, pose: &Pose, raw: &[u8], received_s: f64) {
        let now = Timestamp::now();
        if self.tf.has_sinks() {
            let transforms = vec![
                transform(now, MAP_FRAME, WORLD_FRAME, &ned_in_map()),
                transform(now, WORLD_FRAME, vehicle, &pose.to_isometry()),
            ];
            self.tf.log(&FrameTransforms { transforms });
        }
        let ctx = &self.ctx;
        let channels = self
            .ros2
            .entry(vehicle.to_string())
            .or_insert_with(|| Ros2Channels {
                pose: ctx.channel_builder(format!("/{vehicle}/pose")).build(),
                status: json_channel(ctx, &format!("/{vehicle}/status"), "udmp.Ros2Status"),
                last_scene_t: f64::NEG_INFINITY,
            });
        channels.pose.log(&PoseInFrame {
            timestamp: Some(now),
            frame_id: WORLD_FRAME.into(),
            pose: Some(fx_pose(pose)),
        });
        if let Some(c) = &channels.status {
            c.log(raw);
        }
        if self.scene_channel.has_sinks() && received_s - channels.last_scene_t >= SCENE_PERIOD_S {
            channels.last_scene_t = received_s;
            let hull = vehicle_entities(vehicle, Vec::new(), now)
                .into_iter()
                .filter(|e| e.id.ends_with("/hull"))
                .collect();
            self.scene_channel.log(&SceneUpdate {
                deletions: vec![],
                entities: hull,
            });
        }
    }

    /// An accepted execute's skill replaces the vehicle's previous one: the parts it does not
    /// draw (a skill without a band) are deleted, the others replaced by id.
    fn on_active_skill(&mut self, drawing: &ActiveSkill) {
        let now = Timestamp::now();
        let entities = skill_entities(drawing, now);
        if self.scene_channel.has_sinks() {
            self.scene_channel.log(&SceneUpdate {
                deletions: skill_deletions(&drawing.vehicle, &entities, now),
                entities: entities.clone(),
            });
        }
        self.skills.insert(drawing.vehicle.clone(), entities);
    }

    /// Every vehicle's active skill again, for clients that subscribed since.
    fn log_skills(&mut self) {
        if self.skills.is_empty() {
            return;
        }
        let now = Timestamp::now();
        let entities = self
            .skills
            .values_mut()
            .flatten()
            .map(|e| {
                e.timestamp = Some(now);
                e.clone()
            })
            .collect();
        self.scene_channel.log(&SceneUpdate {
            deletions: vec![],
            entities,
        });
    }

    /// world -> vehicle -> arm base -> links -> end effector, from one status. The links come from
    /// the work-class arm's kinematics, and only when they agree with the status's own end effector
    /// (a vehicle with another arm gets the chain without them).
    fn frames(&self, vehicle: &str, status: &Status, now: Timestamp) -> Vec<FrameTransform> {
        let body = status.pose.to_isometry();
        let ee_base = status.ee_base.to_isometry();
        let arm_base_world = status.ee.to_isometry() * ee_base.inverse();
        let arm_base = body.inverse() * arm_base_world;
        let mut out = vec![
            transform(now, MAP_FRAME, WORLD_FRAME, &ned_in_map()),
            transform(now, WORLD_FRAME, vehicle, &body),
            transform(now, vehicle, &format!("{vehicle}/arm_base"), &arm_base),
        ];
        let links = Joints::try_from(status.joints.as_slice())
            .ok()
            .filter(|q| {
                let tip = self.arm.forward(q);
                (tip.translation.vector - ee_base.translation.vector).norm() < 1e-3
            })
            .map(|q| self.arm.link_poses(&q));
        match links {
            Some(links) => {
                let mut parent = format!("{vehicle}/arm_base");
                let mut parent_pose = Isometry3::identity();
                for (i, link) in links.iter().enumerate() {
                    let child = format!("{vehicle}/link{}", i + 1);
                    out.push(transform(
                        now,
                        &parent,
                        &child,
                        &(parent_pose.inverse() * link),
                    ));
                    parent = child;
                    parent_pose = *link;
                }
                out.push(transform(
                    now,
                    &parent,
                    &format!("{vehicle}/ee"),
                    &(parent_pose.inverse() * ee_base),
                ));
            }
            None => out.push(transform(
                now,
                &format!("{vehicle}/arm_base"),
                &format!("{vehicle}/ee"),
                &ee_base,
            )),
        }
        out
    }

    /// The site itself: seabed, every panel and every valve handle, in the world frame, kept
    /// until replaced.
    fn log_site(&self) {
        let s = &self.scene;
        let centre = s.panel().pose.position;
        let seabed = CubePrimitive {
            pose: Some(fx_pose(&Pose {
                position: [centre[0], centre[1], s.seabed_depth_m + 0.05],
                orientation: [1.0, 0.0, 0.0, 0.0],
            })),
            size: Some(Vector3 {
                x: 20.0,
                y: 20.0,
                z: 0.1,
            }),
            color: Some(rgba(0.45, 0.40, 0.30, 1.0)),
        };
        let panels = s.panels.iter().map(|p| {
            let [t, w, h] = p.size_m;
            CubePrimitive {
                pose: Some(fx_pose(&p.pose)),
                size: Some(Vector3 { x: t, y: w, z: h }),
                color: Some(rgba(0.75, 0.7, 0.2, 1.0)),
            }
        });
        // Each handle bar lies along its valve pose's z axis, as foxglove's cylinder does.
        let valves = s
            .valves
            .iter()
            .map(|v| CylinderPrimitive {
                pose: Some(fx_pose(&v.pose)),
                size: Some(Vector3 {
                    x: 2.0 * s.handle_radius_m,
                    y: 2.0 * s.handle_radius_m,
                    z: s.handle_length_m,
                }),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: Some(rgba(0.9, 0.2, 0.6, 1.0)),
            })
            .collect();
        // Each valve's id beside it, so an operator can name it in `PUT /scene/valves/{id}`.
        let labels = s
            .valves
            .iter()
            .map(|v| {
                let mut at = v.pose;
                at.position[2] -= 0.5 * s.handle_length_m + 0.08;
                TextPrimitive {
                    pose: Some(fx_pose(&at)),
                    billboard: true,
                    font_size: 14.0,
                    scale_invariant: true,
                    color: Some(rgba(1.0, 1.0, 1.0, 1.0)),
                    text: v.id.clone(),
                }
            })
            .collect();
        self.scene_channel.log(&SceneUpdate {
            deletions: vec![],
            entities: vec![SceneEntity {
                timestamp: Some(Timestamp::now()),
                frame_id: WORLD_FRAME.into(),
                id: "site".into(),
                cubes: std::iter::once(seabed).chain(panels).collect(),
                cylinders: valves,
                texts: labels,
                ..Default::default()
            }],
        });
    }
}

/// A vehicle's hull (in its own frame, so it moves with the transforms) and its end effector's
/// path (in the world frame).
fn vehicle_entities(vehicle: &str, path: Vec<Point3>, now: Timestamp) -> Vec<SceneEntity> {
    let hull = SceneEntity {
        timestamp: Some(now),
        frame_id: vehicle.into(),
        id: format!("{vehicle}/hull"),
        frame_locked: true,
        cubes: vec![CubePrimitive {
            pose: Some(fx_pose(&Pose::IDENTITY)),
            // A work-class vehicle's frame, about 2.5 x 1.5 x 1.4 m.
            size: Some(Vector3 {
                x: 2.5,
                y: 1.5,
                z: 1.4,
            }),
            color: Some(rgba(0.9, 0.75, 0.1, 0.35)),
        }],
        ..Default::default()
    };
    let path = SceneEntity {
        timestamp: Some(now),
        frame_id: WORLD_FRAME.into(),
        id: format!("{vehicle}/path"),
        lines: vec![LinePrimitive {
            // 0 = LINE_STRIP.
            r#type: 0,
            pose: Some(fx_pose(&Pose::IDENTITY)),
            thickness: 0.01,
            scale_invariant: false,
            points: path,
            color: Some(rgba(0.2, 0.9, 0.3, 1.0)),
            ..Default::default()
        }],
        ..Default::default()
    };
    vec![hull, path]
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

fn fx_pose(p: &Pose) -> FxPose {
    let [w, x, y, z] = p.orientation;
    FxPose {
        position: Some(Vector3 {
            x: p.position[0],
            y: p.position[1],
            z: p.position[2],
        }),
        orientation: Some(Quaternion { x, y, z, w }),
    }
}

/// NED seen from a z-up map with x north: half a turn about x (y east -> -y, z down -> up).
fn ned_in_map() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), std::f64::consts::PI),
    )
}

fn transform(now: Timestamp, parent: &str, child: &str, iso: &Isometry3<f64>) -> FrameTransform {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    FrameTransform {
        timestamp: Some(now),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Some(Vector3 {
            x: t.x,
            y: t.y,
            z: t.z,
        }),
        rotation: Some(Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }),
    }
}

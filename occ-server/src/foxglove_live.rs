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
//! The adapter only translates; which events exist and when is the ground's and the gateway's.

use crate::active_skill::ActiveSkill;
use crate::gateway::{link_config_json, link_stats_json, Gateway};
use crate::ground::GroundEvent;
use foxglove::messages::{
    Color, CompressedImage, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms,
    KeyValuePair, LinePrimitive, Point3, Pose as FxPose, PoseInFrame, Quaternion, SceneEntity,
    SceneEntityDeletion, SceneUpdate, SpherePrimitive, TextPrimitive, Timestamp, Vector3,
};
use foxglove::{Channel, Context, RawChannel, Schema, WebSocketServerHandle};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use shared::models::kinematics::{ArmModel, Joints};
use shared::models::scene::Scene;
use shared::pose::Pose;
use shared::wire::protocol::Status;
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
/// The parts of a vehicle's active skill, each the entity `<vehicle>/skill/<part>`.
const SKILL_PARTS: [&str; 3] = ["demonstrations", "band", "path"];
/// Points per drawn line of a skill at most: a demonstration recorded at 50-100 Hz has thousands,
/// more than a 3D view can tell apart at arm's scale.
const SKILL_LINE_POINTS: usize = 300;
/// Ellipsoids along the band: enough to read its spread as a tube.
const BAND_ELLIPSOIDS: usize = 40;
/// The smallest drawn ellipsoid axis (m): the band's spread is nil where every demonstration
/// starts and ends, and a zero-size primitive does not draw.
const BAND_MIN_SIZE_M: f64 = 0.002;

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
                event = events.recv() => event,
            };
            match event {
                Ok(GroundEvent::Status {
                    vehicle,
                    status,
                    raw,
                    received_s,
                }) => self.on_status(&vehicle, &status, raw.get().as_bytes(), received_s),
                Ok(GroundEvent::Ros2Pose {
                    vehicle,
                    pose,
                    raw,
                    received_s,
                }) => self.on_ros2_pose(&vehicle, &pose, raw.get().as_bytes(), received_s),
                Ok(GroundEvent::Scene(scene)) => {
                    self.scene = (*scene).clone();
                    self.log_site();
                }
                Ok(GroundEvent::Video {
                    vehicle,
                    format,
                    data,
                    ..
                }) => {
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
                Ok(_) => {}
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    tracing::debug!("Foxglove feed lagged: {n} ground events skipped");
                }
                Err(broadcast::error::RecvError::Closed) => break,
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

/// The id of part `part` (one of [`SKILL_PARTS`]) of `vehicle`'s active skill.
fn skill_entity_id(vehicle: &str, part: &str) -> String {
    format!("{vehicle}/skill/{part}")
}

/// An execute's skill as scene entities in the world frame: its demonstrations (one thin line
/// each, in the order the `demonstrations` metadata names them), its GMR band (the mean line and
/// ellipsoids of ±2 sigma along the arm base's axes) and the generalised path. A part with nothing
/// to draw is left out.
fn skill_entities(d: &ActiveSkill, now: Timestamp) -> Vec<SceneEntity> {
    let entity = |part: &str| SceneEntity {
        timestamp: Some(now),
        frame_id: WORLD_FRAME.into(),
        id: skill_entity_id(&d.vehicle, part),
        metadata: vec![
            key_value("skill", &d.skill_id),
            key_value("command", &d.command_id),
        ],
        ..Default::default()
    };
    let mut out = Vec::new();
    let demos: Vec<_> = d
        .demonstrations
        .iter()
        .filter(|demo| demo.position.len() >= 2)
        .collect();
    if !demos.is_empty() {
        let mut e = entity("demonstrations");
        let ids: Vec<&str> = demos.iter().map(|demo| demo.id.as_str()).collect();
        e.metadata.push(key_value("demonstrations", &ids.join(",")));
        e.lines = demos
            .iter()
            .map(|demo| line_strip(&demo.position, 0.004, rgba(0.65, 0.75, 0.9, 0.8)))
            .collect();
        out.push(e);
    }
    if let Some(band) = d.band.as_ref().filter(|b| b.mean.len() >= 2) {
        let mut e = entity("band");
        e.lines = vec![line_strip(&band.mean, 0.008, rgba(0.25, 0.5, 1.0, 1.0))];
        e.spheres = spread(band.mean.len().min(band.sigma.len()), BAND_ELLIPSOIDS)
            .into_iter()
            .map(|i| {
                let [sx, sy, sz] = band.sigma[i].map(|s| (4.0 * s).max(BAND_MIN_SIZE_M));
                SpherePrimitive {
                    pose: Some(fx_pose(&Pose::new(band.mean[i], band.axes))),
                    // Diameters: 2 sigma either side of the mean.
                    size: Some(Vector3 {
                        x: sx,
                        y: sy,
                        z: sz,
                    }),
                    color: Some(rgba(0.25, 0.5, 1.0, 0.15)),
                }
            })
            .collect();
        out.push(e);
    }
    if d.path.len() >= 2 {
        let mut e = entity("path");
        e.lines = vec![line_strip(&d.path, 0.012, rgba(1.0, 0.55, 0.1, 1.0))];
        out.push(e);
    }
    out
}

/// Deletions of the parts of `vehicle`'s skill that `entities` does not replace.
fn skill_deletions(
    vehicle: &str,
    entities: &[SceneEntity],
    now: Timestamp,
) -> Vec<SceneEntityDeletion> {
    SKILL_PARTS
        .iter()
        .map(|part| skill_entity_id(vehicle, part))
        .filter(|id| !entities.iter().any(|e| &e.id == id))
        .map(|id| SceneEntityDeletion {
            timestamp: Some(now),
            // 0 = MATCHING_ID.
            r#type: 0,
            id,
        })
        .collect()
}

/// A line through `points` (world frame), at most [`SKILL_LINE_POINTS`] of them, first and last
/// kept.
fn line_strip(points: &[[f64; 3]], thickness: f64, color: Color) -> LinePrimitive {
    LinePrimitive {
        // 0 = LINE_STRIP.
        r#type: 0,
        pose: Some(fx_pose(&Pose::IDENTITY)),
        thickness,
        scale_invariant: false,
        points: spread(points.len(), SKILL_LINE_POINTS)
            .into_iter()
            .map(|i| {
                let [x, y, z] = points[i];
                Point3 { x, y, z }
            })
            .collect(),
        color: Some(color),
        ..Default::default()
    }
}

/// At most `max` indices into `n` items, evenly spread, the first and the last among them.
fn spread(n: usize, max: usize) -> Vec<usize> {
    let max = max.max(2);
    if n <= max {
        return (0..n).collect();
    }
    (0..max).map(|i| i * (n - 1) / (max - 1)).collect()
}

fn key_value(key: &str, value: &str) -> KeyValuePair {
    KeyValuePair {
        key: key.into(),
        value: value.into(),
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::active_skill::{WorldBand, WorldDemo};
    use shared::learning::demo::Trajectory;
    use shared::learning::skill::GmrBand;

    const H: f64 = std::f64::consts::FRAC_1_SQRT_2;

    /// The arm base 10 m north at 90 m depth, turned a quarter turn about down: its x axis points
    /// east.
    fn base() -> Pose {
        Pose::new([10.0, 0.0, 90.0], [H, 0.0, 0.0, H])
    }

    fn demo(points: &[[f64; 3]]) -> Trajectory {
        Trajectory {
            t: (0..points.len()).map(|i| i as f64).collect(),
            position: points.to_vec(),
            orientation: vec![[1.0, 0.0, 0.0, 0.0]; points.len()],
        }
    }

    fn drawing(with_band: bool) -> ActiveSkill {
        let band = GmrBand {
            t: vec![0.0, 1.0],
            position_mean: vec![[0.0; 3], [1.0, 0.0, 0.0]],
            position_var: vec![[0.01, 0.0, 0.0], [0.0, 0.04, 0.0]],
            orientation_mean: vec![[1.0, 0.0, 0.0, 0.0]; 2],
            orientation_var: vec![[0.0; 3]; 2],
        };
        ActiveSkill {
            vehicle: "rov-1".into(),
            command_id: "cmd-7".into(),
            skill_id: "skill-3".into(),
            demonstrations: vec![
                WorldDemo::place(&base(), "demo-a", &demo(&[[0.0; 3], [1.0, 0.0, 0.0]])),
                // A single sample is no line: left out.
                WorldDemo::place(&base(), "demo-b", &demo(&[[0.0; 3]])),
                WorldDemo::place(
                    &base(),
                    "demo-c",
                    &demo(&[[0.0; 3], [0.0, 2.0, 0.0], [0.0, 2.0, 0.5]]),
                ),
            ],
            band: with_band.then(|| WorldBand::place(&base(), &band)),
            path: (0..500)
                .map(|i| [10.0 + i as f64 * 1e-3, 0.0, 90.0])
                .collect(),
        }
    }

    fn at(p: &Point3) -> [f64; 3] {
        [p.x, p.y, p.z]
    }

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        (0..3).all(|i| (a[i] - b[i]).abs() < 1e-9)
    }

    fn meta<'a>(e: &'a SceneEntity, key: &str) -> Option<&'a str> {
        e.metadata
            .iter()
            .find(|kv| kv.key == key)
            .map(|kv| kv.value.as_str())
    }

    #[test]
    fn an_active_skill_draws_its_demonstrations_band_and_path_in_the_world_foxglove() {
        let entities = skill_entities(&drawing(true), Timestamp::now());
        let ids: Vec<&str> = entities.iter().map(|e| e.id.as_str()).collect();
        assert_eq!(
            ids,
            [
                "rov-1/skill/demonstrations",
                "rov-1/skill/band",
                "rov-1/skill/path"
            ]
        );
        for e in &entities {
            assert_eq!(e.frame_id, WORLD_FRAME);
            assert!(!e.frame_locked, "{}", e.id);
            assert_eq!(meta(e, "command"), Some("cmd-7"));
            assert_eq!(meta(e, "skill"), Some("skill-3"));
        }

        let demos = &entities[0];
        assert_eq!(meta(demos, "demonstrations"), Some("demo-a,demo-c"));
        assert_eq!(demos.lines.len(), 2);
        // Base x (1 m) is world east; base y (2 m) is world south; base z stays down.
        assert!(close(at(&demos.lines[0].points[1]), [10.0, 1.0, 90.0]));
        assert!(close(at(&demos.lines[1].points[2]), [8.0, 0.0, 90.5]));

        let band = &entities[1];
        assert_eq!(band.lines.len(), 1);
        assert!(close(at(&band.lines[0].points[1]), [10.0, 1.0, 90.0]));
        assert_eq!(band.spheres.len(), 2);
        let size = |s: &SpherePrimitive| {
            let v = s.size.expect("size");
            [v.x, v.y, v.z]
        };
        // ±2 sigma along the base's axes: sigma 0.1 m along x is 0.4 m across.
        assert!(close(
            size(&band.spheres[0]),
            [0.4, BAND_MIN_SIZE_M, BAND_MIN_SIZE_M]
        ));
        assert!(close(
            size(&band.spheres[1]),
            [BAND_MIN_SIZE_M, 0.8, BAND_MIN_SIZE_M]
        ));
        let pose = band.spheres[1].pose.expect("pose");
        let p = pose.position.expect("position");
        assert!(close([p.x, p.y, p.z], [10.0, 1.0, 90.0]));
        let q = pose.orientation.expect("orientation");
        assert!(close([q.x, q.y, q.z - H], [0.0; 3]) && (q.w - H).abs() < 1e-9);

        // The path, thinned to what a view can show, keeps its ends.
        let path = &entities[2].lines[0].points;
        assert_eq!(path.len(), SKILL_LINE_POINTS);
        assert!(close(at(&path[0]), [10.0, 0.0, 90.0]));
        assert!(close(at(&path[SKILL_LINE_POINTS - 1]), [10.499, 0.0, 90.0]));

        // Nothing of the previous skill stays when every part is replaced.
        assert!(skill_deletions("rov-1", &entities, Timestamp::now()).is_empty());
    }

    #[test]
    fn a_skill_without_a_band_deletes_the_previous_band_foxglove() {
        let entities = skill_entities(&drawing(false), Timestamp::now());
        assert_eq!(entities.len(), 2);
        let deletions = skill_deletions("rov-1", &entities, Timestamp::now());
        let deleted: Vec<(&str, i32)> = deletions
            .iter()
            .map(|d| (d.id.as_str(), d.r#type))
            .collect();
        assert_eq!(deleted, [("rov-1/skill/band", 0)]);
    }

    #[test]
    fn thinning_keeps_the_ends_and_spreads_the_rest_foxglove() {
        assert_eq!(spread(10, 4), [0, 3, 6, 9]);
        assert_eq!(spread(3, 300), [0, 1, 2]);
        assert_eq!(spread(5, 1), [0, 4]);
        assert!(spread(0, 300).is_empty());
    }
}

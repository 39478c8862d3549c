//! The emulated satellite link between the ground-side and the vehicle-side zenoh networks.
//!
//! The emulator holds one zenoh session in each network (each listens on its own endpoint; nothing
//! else connects the two networks). It subscribes `rov/**` on both sides and re-publishes every
//! sample on the other side once the link model ([`shared::wire::link`]) says it has arrived: uplink =
//! ground to vehicle (commands), downlink = vehicle to ground (status, video, replies). Vehicle
//! liveliness tokens (`rov/<id>/alive`) are mirrored onto the ground network after the downlink delay.
//! Key, payload, encoding, attachment, priority and congestion control are kept. A ROS 2 vehicle's
//! pose (`0/<name>/pose/geometry_msgs::msg::dds_::PoseStamped_/*`, rmw_zenoh's key) crosses the
//! downlink like a status and arrives under `rov/<name>/ros2/pose` (`keys::ros2::ground_pose`), so
//! the ground reads as vehicles only what came over the link; its pose publisher's rmw_zenoh
//! liveliness token is mirrored as `rov/<name>/ros2/alive`.
//!
//! The ground side is a zenoh router: the OCC's sessions and anything else on the ground network
//! (an rmw_zenoh ROS 2 node, a second tool) connect to it and it routes between them, as
//! rmw_zenoh's `rmw_zenohd` does. The vehicle side is a peer, as before.
//!
//! Timing: a dedicated forwarder thread sleeps on a condition variable until the model's next event
//! time (or until a new message is offered) and publishes what is due. Tokio's timer wheel has a
//! resolution of one millisecond, which alone would use up the whole error budget of a delivery;
//! a futex wait wakes within tens of microseconds. Subscriber callbacks only offer messages to the
//! model and store their payloads; they never block on the network.

use crate::zenoh_net::{open, open_peer, resolve_port_zero, RouteCache, ZenohError};
use shared::wire::keys;
use shared::wire::link::{
    wire_bytes, Direction, Link, LinkConfig, LinkConfigError, LinkStats, MsgMeta, Outage, Profile,
    TrafficClass,
};
use shared::wire::netcfg::SessionMode;
use std::collections::HashMap;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use thiserror::Error;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::{Locality, Sample, SampleKind};
use zenoh::{Session, Wait};

#[derive(Debug, Error)]
pub enum EmulatorError {
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
    #[error("invalid link configuration: {0}")]
    Config(#[from] LinkConfigError),
    #[error("cannot start the link forwarder: {0}")]
    Thread(String),
}

/// Where the emulator listens and how the link starts.
#[derive(Debug, Clone)]
pub struct EmulatorConfig {
    /// The vehicle-side network's endpoint (`--vehicle-listen`); `tcp/127.0.0.1:0` picks a free port.
    pub vehicle_listen: String,
    /// The ground-side network's endpoint; `tcp/127.0.0.1:0` picks a free port.
    pub ground_listen: String,
    pub link: LinkConfig,
    /// Seed of the link's random numbers (jitter, loss).
    pub seed: u64,
    /// Keep a record of every delivery (for tests and experiments; grows without bound).
    pub record_deliveries: bool,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            vehicle_listen: shared::wire::netcfg::DEFAULT_VEHICLE_ENDPOINT.to_string(),
            ground_listen: shared::wire::netcfg::DEFAULT_GROUND_ENDPOINT.to_string(),
            link: LinkConfig::default(),
            seed: 1,
            record_deliveries: false,
        }
    }
}

/// One delivery as it happened.
#[derive(Debug, Clone, PartialEq)]
pub struct DeliveryRecord {
    pub direction: Direction,
    pub key: String,
    pub bytes: usize,
    pub class: TrafficClass,
    /// Model time the message was offered, seconds since the emulator's epoch.
    pub offered_at: f64,
    /// Model delivery time.
    pub deliver_at: f64,
    /// When the emulator actually published it on the far side.
    pub published_at: f64,
}

enum Payload {
    Put {
        payload: ZBytes,
        encoding: Encoding,
        attachment: Option<ZBytes>,
        priority: Priority,
        congestion: CongestionControl,
    },
    Delete,
    AliveUp,
    AliveDown,
}

struct Pending {
    direction: Direction,
    key: String,
    payload: Payload,
}

struct State {
    link: Link,
    pending: HashMap<u64, Pending>,
    next_id: u64,
    stop: bool,
    log: Option<Vec<DeliveryRecord>>,
    /// The time the forwarder sleeps until (infinity: until notified; NaN: awake). A new message
    /// wakes it only when the model's next event moved before that, so a busy link does not
    /// cost a wake-up per message.
    sleeping_until: f64,
}

struct Shared {
    state: Mutex<State>,
    wake: Condvar,
    epoch: Instant,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic while holding the lock cannot leave the model half-updated in a way that matters
        // more than stopping the link; keep going with the data as it is.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn now(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    fn offer(
        &self,
        direction: Direction,
        key: String,
        bytes: usize,
        class: TrafficClass,
        reliable: bool,
        payload: Payload,
    ) {
        let mut st = self.lock();
        if st.stop {
            return;
        }
        let now = self.now();
        let id = st.next_id;
        st.next_id += 1;
        let mut meta = MsgMeta::new(id, bytes, class);
        meta.reliable = reliable;
        let offer = st.link.direction(direction).offer(now, meta);
        if let shared::wire::link::Offer::Accepted { evicted } = offer {
            for e in evicted {
                st.pending.remove(&e);
            }
            st.pending.insert(
                id,
                Pending {
                    direction,
                    key,
                    payload,
                },
            );
            let wake = st
                .link
                .next_event_time()
                .is_some_and(|t| t < st.sleeping_until);
            drop(st);
            if wake {
                self.wake.notify_one();
            }
        }
    }
}

/// The running emulator. Dropping it stops the forwarder; [`LinkEmulator::stop`] also closes the
/// sessions.
pub struct LinkEmulator {
    shared: Arc<Shared>,
    ground: Session,
    vehicle: Session,
    ground_endpoint: String,
    vehicle_endpoint: String,
    forwarder: Option<std::thread::JoinHandle<()>>,
    _subscribers: Vec<Subscriber<()>>,
}

impl LinkEmulator {
    /// Opens both sessions, subscribes both sides and starts the forwarder.
    pub async fn start(config: EmulatorConfig) -> Result<LinkEmulator, EmulatorError> {
        config.link.validate()?;
        let ground_endpoint = resolve_port_zero(&config.ground_listen)?;
        let vehicle_endpoint = resolve_port_zero(&config.vehicle_listen)?;
        let ground = open(SessionMode::Router, &[&ground_endpoint], &[]).await?;
        let vehicle = open_peer(&[&vehicle_endpoint], &[]).await?;
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                link: Link::new(config.link, config.seed),
                pending: HashMap::new(),
                next_id: 0,
                stop: false,
                log: config.record_deliveries.then(Vec::new),
                sleeping_until: f64::NAN,
            }),
            wake: Condvar::new(),
            epoch: Instant::now(),
        });
        let zerr = |e: zenoh::Error| EmulatorError::Zenoh(ZenohError::Other(e.to_string()));
        let mut subscribers = Vec::new();
        for (session, direction) in [
            (&ground, Direction::Uplink),
            (&vehicle, Direction::Downlink),
        ] {
            let sh = shared.clone();
            let sub = session
                .declare_subscriber(keys::ALL)
                // Only what other nodes of this network publish: never our own re-publications.
                .allowed_origin(Locality::Remote)
                .callback(move |sample: Sample| {
                    let key = sample.key_expr().as_str().to_string();
                    forward_sample(&sh, direction, key, sample)
                })
                .await
                .map_err(zerr)?;
            subscribers.push(sub);
        }
        let sh = shared.clone();
        let ros2_poses = vehicle
            .declare_subscriber(keys::ros2::vehicle_poses())
            .allowed_origin(Locality::Remote)
            .callback(move |sample: Sample| {
                let name = keys::ros2::vehicle_of_pose_key(sample.key_expr().as_str());
                if let Some(key) = name.map(keys::ros2::ground_pose) {
                    forward_sample(&sh, Direction::Downlink, key, sample);
                }
            })
            .await
            .map_err(zerr)?;
        subscribers.push(ros2_poses);
        // Liveliness tokens mirrored onto the ground network: our vehicles' under their own key,
        // a ROS 2 vehicle's pose publisher token (rmw_zenoh's) as `rov/<name>/ros2/alive`.
        let mirrored: [(String, GroundKey); 2] = [
            (keys::ALL.to_string(), |key| Some(key.to_string())),
            (keys::ros2::all_tokens(), |key| {
                keys::ros2::vehicle_of_pose_token(key).map(keys::ros2::ground_alive)
            }),
        ];
        for (expr, ground_key) in mirrored {
            let sh = shared.clone();
            let alive = vehicle
                .liveliness()
                .declare_subscriber(expr)
                .history(true)
                .callback(move |sample: Sample| {
                    let Some(key) = ground_key(sample.key_expr().as_str()) else {
                        return;
                    };
                    let bytes = wire_bytes(&key, 0, 0);
                    let payload = match sample.kind() {
                        SampleKind::Put => Payload::AliveUp,
                        SampleKind::Delete => Payload::AliveDown,
                    };
                    // Liveliness rides zenoh's reliable transport: delayed, never lost at random.
                    sh.offer(
                        Direction::Downlink,
                        key,
                        bytes,
                        TrafficClass::Control,
                        true,
                        payload,
                    );
                })
                .await
                .map_err(zerr)?;
            subscribers.push(alive);
        }
        let (g, v, sh) = (ground.clone(), vehicle.clone(), shared.clone());
        let forwarder = std::thread::Builder::new()
            .name("link-forwarder".into())
            .spawn(move || forward_loop(&sh, &g, &v))
            .map_err(|e| EmulatorError::Thread(e.to_string()))?;
        Ok(LinkEmulator {
            shared,
            ground,
            vehicle,
            ground_endpoint,
            vehicle_endpoint,
            forwarder: Some(forwarder),
            _subscribers: subscribers,
        })
    }

    /// Where the ground-side network listens (the OCC's session connects here).
    pub fn ground_endpoint(&self) -> &str {
        &self.ground_endpoint
    }

    /// Where the vehicle-side network listens (agents and other vehicles connect here).
    pub fn vehicle_endpoint(&self) -> &str {
        &self.vehicle_endpoint
    }

    /// The instant model time 0 corresponds to.
    pub fn epoch(&self) -> Instant {
        self.shared.epoch
    }

    /// Model time now, seconds.
    pub fn now_s(&self) -> f64 {
        self.shared.now()
    }

    pub fn config(&self) -> LinkConfig {
        self.shared.lock().link.config()
    }

    /// Reconfigures the link while it runs (messages in the air keep their arrival times).
    pub fn set_config(&self, config: LinkConfig) -> Result<(), LinkConfigError> {
        config.validate()?;
        let mut st = self.shared.lock();
        let now = self.shared.now();
        for id in st.link.set_config(now, config) {
            st.pending.remove(&id);
        }
        drop(st);
        self.shared.wake.notify_one();
        Ok(())
    }

    /// Loads a preset.
    pub fn set_profile(&self, profile: Profile) -> Result<(), LinkConfigError> {
        self.set_config(profile.config())
    }

    /// Takes one direction down for `duration_s` starting `start_in_s` from now.
    pub fn schedule_outage(
        &self,
        direction: Direction,
        start_in_s: f64,
        duration_s: f64,
    ) -> Result<(), LinkConfigError> {
        let mut config = self.config();
        let start_s = self.now_s() + start_in_s.max(0.0);
        let d = match direction {
            Direction::Uplink => &mut config.uplink,
            Direction::Downlink => &mut config.downlink,
        };
        d.outages
            .retain(|o| o.start_s + o.duration_s > start_s - 3600.0);
        d.outages.push(Outage {
            start_s,
            duration_s,
        });
        self.set_config(config)
    }

    pub fn stats(&self) -> LinkStats {
        let mut st = self.shared.lock();
        let now = self.shared.now();
        // Bring the model to now so queue depth and rate are current.
        st.link.uplink.advance_to(now);
        st.link.downlink.advance_to(now);
        st.link.stats()
    }

    /// Every delivery so far, when recording was enabled.
    pub fn deliveries(&self) -> Vec<DeliveryRecord> {
        self.shared.lock().log.clone().unwrap_or_default()
    }

    /// Stops forwarding and closes both sessions.
    pub async fn stop(mut self) {
        self.stop_forwarder();
        let _ = self.ground.close().await;
        let _ = self.vehicle.close().await;
    }

    fn stop_forwarder(&mut self) {
        self.shared.lock().stop = true;
        self.shared.wake.notify_all();
        if let Some(f) = self.forwarder.take() {
            let _ = f.join();
        }
    }
}

impl Drop for LinkEmulator {
    fn drop(&mut self) {
        self.stop_forwarder();
    }
}

/// The ground-side key a vehicle-side liveliness token is mirrored under (None: not mirrored).
type GroundKey = fn(&str) -> Option<String>;

/// Offers `sample` to the link, to be published under `key` on the other side.
fn forward_sample(shared: &Shared, direction: Direction, key: String, sample: Sample) {
    let class = TrafficClass::for_key(&key);
    let (bytes, payload) = match sample.kind() {
        SampleKind::Put => {
            let att = sample.attachment().cloned();
            let bytes = wire_bytes(
                &key,
                sample.payload().len(),
                att.as_ref().map_or(0, ZBytes::len),
            );
            let payload = Payload::Put {
                payload: sample.payload().clone(),
                encoding: sample.encoding().clone(),
                attachment: att,
                priority: sample.priority(),
                congestion: sample.congestion_control(),
            };
            (bytes, payload)
        }
        SampleKind::Delete => (wire_bytes(&key, 0, 0), Payload::Delete),
    };
    shared.offer(direction, key, bytes, class, false, payload);
}

/// The forwarder: wait for the next event, publish what arrived, repeat.
fn forward_loop(shared: &Shared, ground: &Session, vehicle: &Session) {
    let mut tokens: HashMap<String, LivelinessToken> = HashMap::new();
    let mut publishers: Publishers = HashMap::new();
    let mut routes = Routes {
        ground: RouteCache::new(ground.clone()),
        vehicle: RouteCache::new(vehicle.clone()),
    };
    let recording = shared.lock().log.is_some();
    let mut due: Vec<(Pending, shared::wire::link::Delivered)> = Vec::new();
    loop {
        {
            let mut st = shared.lock();
            loop {
                if st.stop {
                    return;
                }
                let now = shared.now();
                let State { link, pending, .. } = &mut *st;
                for dir in [Direction::Uplink, Direction::Downlink] {
                    let d = link.direction(dir);
                    while let Some(delivered) = d.poll(now) {
                        if let Some(p) = pending.remove(&delivered.meta.id) {
                            due.push((p, delivered));
                        }
                    }
                    for lost in d.take_lost() {
                        pending.remove(&lost.meta.id);
                    }
                }
                if !due.is_empty() {
                    break;
                }
                let next = st.link.next_event_time();
                st.sleeping_until = next.unwrap_or(f64::INFINITY);
                st = match next {
                    Some(t) => {
                        let wait = Duration::from_secs_f64((t - now).clamp(0.0, 3600.0));
                        shared
                            .wake
                            .wait_timeout(st, wait)
                            .unwrap_or_else(|p| p.into_inner())
                            .0
                    }
                    None => shared.wake.wait(st).unwrap_or_else(|p| p.into_inner()),
                };
                st.sleeping_until = f64::NAN;
            }
        }
        // Within one round, every message but the last of its direction and priority goes into
        // zenoh's current batch; the last one is express, which sends that batch at once. A burst
        // then costs one write instead of one per message, and nothing waits for batching.
        let mut last_of_group: HashMap<(Direction, u8), usize> = HashMap::new();
        for (i, (p, _)) in due.iter().enumerate() {
            last_of_group.insert((p.direction, p.priority_code()), i);
        }
        let mut records = Vec::new();
        for (i, (p, d)) in due.drain(..).enumerate() {
            let session = match p.direction {
                Direction::Uplink => vehicle,
                Direction::Downlink => ground,
            };
            let express = last_of_group.get(&(p.direction, p.priority_code())) == Some(&i);
            publish(
                session,
                p.direction,
                &p.key,
                p.payload,
                express,
                &mut publishers,
                &mut tokens,
                &mut routes,
            );
            if recording {
                records.push(DeliveryRecord {
                    direction: p.direction,
                    key: p.key,
                    bytes: d.meta.bytes,
                    class: d.meta.class,
                    offered_at: d.offered_at,
                    deliver_at: d.deliver_at,
                    published_at: shared.now(),
                });
            }
        }
        if recording {
            let mut st = shared.lock();
            if let Some(log) = st.log.as_mut() {
                log.extend(records);
            }
        }
    }
}

/// Declared publishers by (direction, key, priority, congestion control, express): declaring once
/// saves resolving the key on every message.
type Publishers = HashMap<(Direction, String, u8, bool, bool), Publisher<'static>>;

/// At most this many cached publishers (keys are per vehicle and kind, so this is generous).
const MAX_PUBLISHERS: usize = 4096;

impl Pending {
    fn priority_code(&self) -> u8 {
        match &self.payload {
            Payload::Put { priority, .. } => *priority as u8,
            _ => 0,
        }
    }
}

/// Both sides' declared keys: each data key is declared where it arrives and where it is published
/// again ([`RouteCache`]).
struct Routes {
    ground: RouteCache,
    vehicle: RouteCache,
}

#[allow(clippy::too_many_arguments)]
fn publish(
    session: &Session,
    direction: Direction,
    key: &str,
    payload: Payload,
    express: bool,
    publishers: &mut Publishers,
    tokens: &mut HashMap<String, LivelinessToken>,
    routes: &mut Routes,
) {
    let result = match payload {
        Payload::Put {
            payload,
            encoding,
            attachment,
            priority,
            congestion,
        } => {
            let block = congestion == CongestionControl::Block;
            let cache_key = (direction, key.to_string(), priority as u8, block, express);
            if !publishers.contains_key(&cache_key) {
                if publishers.len() >= MAX_PUBLISHERS {
                    publishers.clear();
                }
                let (from, to) = match direction {
                    Direction::Uplink => (&mut routes.ground, &mut routes.vehicle),
                    Direction::Downlink => (&mut routes.vehicle, &mut routes.ground),
                };
                from.declared(key);
                let builder = match to.declared(key) {
                    Some(declared) => session.declare_publisher(declared.clone()),
                    None => session.declare_publisher(key.to_string()),
                };
                match builder
                    .priority(priority)
                    .congestion_control(congestion)
                    .express(express)
                    .allowed_destination(Locality::Remote)
                    .wait()
                {
                    Ok(p) => {
                        publishers.insert(cache_key.clone(), p);
                    }
                    Err(e) => {
                        tracing::warn!(key, error = %e, "link emulator could not declare a publisher");
                        return;
                    }
                }
            }
            match publishers.get(&cache_key) {
                Some(publisher) => {
                    let mut put = publisher.put(payload).encoding(encoding);
                    if let Some(a) = attachment {
                        put = put.attachment(a);
                    }
                    put.wait()
                }
                None => Ok(()),
            }
        }
        Payload::Delete => session
            .delete(key)
            .allowed_destination(Locality::Remote)
            .wait(),
        Payload::AliveUp => match session.liveliness().declare_token(key).wait() {
            Ok(token) => {
                tokens.insert(key.to_string(), token);
                Ok(())
            }
            Err(e) => Err(e),
        },
        Payload::AliveDown => {
            // Dropping the token undeclares it on the ground network.
            tokens.remove(key);
            Ok(())
        }
    };
    if let Err(e) = result {
        tracing::warn!(key, error = %e, "link emulator could not re-publish a message");
    }
}

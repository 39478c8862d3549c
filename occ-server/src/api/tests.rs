//! The HTTP layer without sockets: `Router::oneshot` requests against an `AppState` whose gateway is
//! the real ground core on a manual clock ([`Ground::detached`]), with the real vehicle core
//! (`AgentCore` and its simulation) on the other side of an instantaneous link. Everything the
//! server decides runs; only zenoh and TCP are left out.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use crate::active_skill::{ActiveSkill, ActiveSkills};
use crate::auth::{Leases, OperatorToken};
use crate::config::ServeArgs;
use crate::gateway::Gateway;
use crate::ground::{Ground, GroundClock, GroundConfig, Incoming, KeyStore};
use crate::recording::Recordings;
use crate::state::AppState;
use crate::store::Store;
use axum::body::Body;
use axum::http::{Request, StatusCode};
use axum::Router;
use rov_agent::core::{AgentCore, CoreConfig};
use rov_agent::{SimConfig, Simulation};
use serde_json::{json, Value};
use shared::wire::protocol::{AuthKey, Message};
use std::sync::Arc;
use tokio::sync::{broadcast, mpsc, watch};
use tower::ServiceExt;

const TOKEN: &str = "oneshot-test-token";
const SECRET: &[u8] = b"oneshot test site secret........";

struct Bench {
    app: Router,
    ground: Ground,
    clock: GroundClock,
    uplink: mpsc::UnboundedReceiver<Message>,
    sim: Simulation,
    vehicle: AgentCore,
    data: std::path::PathBuf,
    _stop: watch::Sender<bool>,
    /// What the execute handler hands Foxglove's live connection.
    drawings: broadcast::Receiver<Arc<ActiveSkill>>,
}

impl Bench {
    fn new(tag: &str) -> Self {
        Self::at_site(tag, shared::models::scene::Scene::default())
    }

    /// The bench with ground and vehicle on `scene`.
    fn at_site(tag: &str, scene: shared::models::scene::Scene) -> Self {
        let data = std::env::temp_dir().join(format!(
            "occ-oneshot-{tag}-{}-{:x}",
            std::process::id(),
            rand::random::<u64>()
        ));
        let args = ServeArgs {
            data: Some(data),
            token: Some(TOKEN.into()),
            no_agent: true,
            no_record: true,
            ..Default::default()
        };
        let config = args.resolve().expect("valid configuration");
        std::fs::create_dir_all(&config.data).unwrap();
        let data = config.data.clone();
        let (store, _) = Store::open(&config.data).unwrap();
        crate::bundled::ensure_bundled_demos(&store);
        let clock = GroundClock::manual();
        let keys = KeyStore {
            site_secret: Some(SECRET.to_vec()),
            ..KeyStore::default()
        };
        let (ground, uplink) = Ground::detached(
            GroundConfig {
                keys,
                first_seq: Some(1),
                scene: scene.clone(),
                ..GroundConfig::default()
            },
            clock.clone(),
        );
        let (stop, stopping) = watch::channel(false);
        let experiments = Arc::new(crate::experiment::job::LatencyJobs::new(
            config.data.join("experiments"),
            1,
        ));
        let active_skills = ActiveSkills::default();
        let drawings = active_skills.subscribe();
        let state = Arc::new(AppState {
            config,
            store,
            token: OperatorToken::new(TOKEN),
            leases: Leases::default(),
            gateway: Arc::new(Gateway::without_link(ground.clone())),
            live: Arc::new(crate::live::LiveHub::new(16)),
            recordings: Arc::new(Recordings::default()),
            telemetry: None,
            replay: Arc::new(crate::replay::Catalog::new(&data.join("recordings"))),
            stopping,
            started: std::time::Instant::now(),
            experiments,
            site_writes: tokio::sync::Mutex::new(()),
            active_skills,
        });
        let sim = Simulation::new(SimConfig::default(), scene, 1).unwrap();
        let mut core_config = CoreConfig::new("rov-1", AuthKey::derive(SECRET, "rov-1").unwrap());
        core_config.video_hz = 0.0;
        let vehicle = AgentCore::new(core_config);
        // The vehicle's liveliness token, as its agent declares it on joining.
        ground.deliver(vec![Incoming::Liveliness {
            vehicle: "rov-1".into(),
            alive: true,
        }]);
        Self {
            app: crate::api::router(state),
            ground,
            clock,
            uplink,
            sim,
            vehicle,
            data,
            _stop: stop,
            drawings,
        }
    }

    /// One control tick of the vehicle; the ground's clock follows the vehicle's.
    fn tick(&mut self) {
        let mut inbox = Vec::new();
        while let Ok(m) = self.uplink.try_recv() {
            inbox.push(m);
        }
        let before = self.sim.time();
        let out = self.vehicle.step(&mut self.sim, inbox);
        self.clock.advance(self.sim.time() - before);
        self.ground
            .deliver(out.messages.into_iter().map(Incoming::Sample).collect());
    }

    /// A UDMP skill learned through the router from the bundled demonstrations: its id.
    async fn learn_bundled(&self) -> Value {
        let (code, demos) = self.call("GET", "/demonstrations", None, None).await;
        assert_eq!(code, StatusCode::OK);
        let ids: Vec<Value> = demos
            .as_array()
            .unwrap()
            .iter()
            .map(|d| d["id"].clone())
            .collect();
        let (code, skill) = self
            .call(
                "POST",
                "/skills",
                Some(json!({"name": "grip", "demonstrations": ids, "method": "udmp"})),
                Some(TOKEN),
            )
            .await;
        assert_eq!(code, StatusCode::CREATED, "{skill}");
        skill["id"].clone()
    }

    async fn call(
        &self,
        method: &str,
        path: &str,
        body: Option<Value>,
        token: Option<&str>,
    ) -> (StatusCode, Value) {
        let mut req = Request::builder()
            .method(method)
            .uri(format!("/api/v1{path}"));
        if let Some(t) = token {
            req = req.header("authorization", format!("Bearer {t}"));
        }
        let req = match body {
            Some(b) => req
                .header("content-type", "application/json")
                .body(Body::from(b.to_string())),
            None => req.body(Body::empty()),
        };
        let resp = self.app.clone().oneshot(req.unwrap()).await.unwrap();
        let code = resp.status();
        let bytes = axum::body::to_bytes(resp.into_body(), 1 << 24)
            .await
            .unwrap();
        (code, serde_json::from_slice(&bytes).unwrap_or(Value::Null))
    }
}

#[tokio::test]
async fn an_execute_through_the_router_runs_on_the_vehicle_core_and_succeeds() {
    let mut b = Bench::new("execute");
    let skill = b.learn_bundled().await;
    let (_, scene) = b.call("GET", "/scene", None, None).await;
    let execute = json!({"skill": skill, "target": scene["valve"]});

    // Before the vehicle has said anything, the ground cannot check the target's reach.
    let (code, e) = b
        .call(
            "POST",
            "/vehicles/rov-1/execute",
            Some(execute.clone()),
            Some(TOKEN),
        )
        .await;
    assert!(code.is_client_error(), "{code} {e}");
    let (code, _) = b
        .call(
            "POST",
            "/vehicles/rov-1/execute",
            Some(execute.clone()),
            Some("wrong-token"),
        )
        .await;
    assert_eq!(code, StatusCode::UNAUTHORIZED);
    for _ in 0..20 {
        b.tick();
    }
    let (code, v) = b.call("GET", "/vehicles", None, None).await;
    assert_eq!(code, StatusCode::OK, "{v}");
    assert!(
        v.as_array()
            .unwrap()
            .iter()
            .any(|v| v["id"] == "rov-1" && v["status"]["v"] == 1),
        "{v}"
    );

    let (code, r) = b
        .call(
            "POST",
            "/vehicles/rov-1/execute",
            Some(execute),
            Some(TOKEN),
        )
        .await;
    assert_eq!(code, StatusCode::ACCEPTED, "{r}");
    let id = r["command_id"].as_str().unwrap().to_string();
    // The accepted execute handed its drawing over once: every bundled demonstration, the band,
    // and the path it asked for, ending at the valve.
    let drawn = b.drawings.try_recv().expect("the execute's drawing");
    assert!(b.drawings.try_recv().is_err(), "one drawing per execute");
    assert_eq!(
        (drawn.vehicle.as_str(), drawn.command_id.as_str()),
        ("rov-1", id.as_str())
    );
    assert_eq!(drawn.skill_id, skill.as_str().unwrap());
    let (_, demos) = b.call("GET", "/demonstrations", None, None).await;
    assert_eq!(drawn.demonstrations.len(), demos.as_array().unwrap().len());
    assert!(drawn.band.as_ref().is_some_and(|band| band.mean.len() > 10));
    let end = drawn.path.last().unwrap();
    let valve = &scene["valve"]["position"];
    let off: f64 = (0..3)
        .map(|i| (end[i] - valve[i].as_f64().unwrap()).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(off < 0.05, "the path ends {off:.3} m from the valve");
    let mut last = Value::Null;
    // 60 s of vehicle time at most; the skill takes about 12 s.
    for _ in 0..6000 {
        b.tick();
        if b.sim.ticks().is_multiple_of(50) {
            last = b
                .call("GET", &format!("/commands/{id}"), None, None)
                .await
                .1;
            if last["state"] != "sent"
                && last["state"] != "acknowledged"
                && last["state"] != "running"
            {
                break;
            }
        }
    }
    assert_eq!(last["state"], "succeeded", "{last}");
    assert!(
        last["final_error"]["position_m"].as_f64().unwrap() < 0.01,
        "{last}"
    );
    // The skill crossed once before the execute: both are in the command list.
    let (_, list) = b.call("GET", "/commands", None, None).await;
    let kinds: Vec<&str> = list
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|c| c["kind"].as_str())
        .collect();
    assert!(
        kinds.contains(&"upload_skill") && kinds.contains(&"execute"),
        "{kinds:?}"
    );
    // No link emulator here: its endpoints say so instead of failing inside.
    let (code, _) = b.call("GET", "/link", None, None).await;
    assert_eq!(code, StatusCode::SERVICE_UNAVAILABLE);
}

#[tokio::test]
async fn a_valve_moved_through_the_router_moves_in_the_vehicle_simulation_and_is_kept() {
    let mut b = Bench::new("scene");
    for _ in 0..20 {
        b.tick();
    }
    let (code, site) = b.call("GET", "/scene", None, None).await;
    assert_eq!(code, StatusCode::OK);
    assert_eq!(
        site["valve"],
        json!({"position": site["valves"][0]["position"], "orientation": site["valves"][0]["orientation"]})
    );
    assert_eq!(site["valves"].as_array().unwrap().len(), 4, "{site}");
    let mut pose = json!({"position": site["valves"][1]["position"], "orientation": site["valves"][1]["orientation"]});
    pose["position"][1] = json!(0.8);

    let (code, _) = b
        .call("PUT", "/scene/valves/valve-2", Some(pose.clone()), None)
        .await;
    assert_eq!(code, StatusCode::UNAUTHORIZED);
    let (code, e) = b
        .call(
            "PUT",
            "/scene/valves/valve-9",
            Some(pose.clone()),
            Some(TOKEN),
        )
        .await;
    assert_eq!(code, StatusCode::NOT_FOUND, "{e}");
    let open_water = json!({"position": [20.0, 0.0, 95.0], "orientation": [1.0, 0.0, 0.0, 0.0]});
    let (code, e) = b
        .call(
            "PUT",
            "/scene/valves/valve-2",
            Some(open_water),
            Some(TOKEN),
        )
        .await;
    assert_eq!(code, StatusCode::UNPROCESSABLE_ENTITY, "{e}");
    assert!(
        e["error"]
            .as_str()
            .is_some_and(|m| m.contains("not on the face of any of the site's 2 panels")),
        "{e}"
    );
    // Nothing changed by the refusals: the vehicle's site and the ground's are the default one.
    assert_eq!(b.sim.scene(), &shared::models::scene::Scene::default());

    let (code, r) = b
        .call(
            "PUT",
            "/scene/valves/valve-2",
            Some(pose.clone()),
            Some(TOKEN),
        )
        .await;
    assert_eq!(code, StatusCode::OK, "{r}");
    assert_eq!(r["valve"]["panel"], "panel-1");
    assert_eq!(r["commands"][0]["vehicle"], "rov-1", "{r}");
    let id = r["commands"][0]["command_id"].as_str().unwrap().to_string();
    for _ in 0..5 {
        b.tick();
    }
    assert_eq!(b.sim.scene().valves[1].pose.position[1], 0.8);
    let (_, c) = b.call("GET", &format!("/commands/{id}"), None, None).await;
    assert_eq!(c["state"], "succeeded", "{c}");

    // Kept in the data folder: a server started on it has the moved valve.
    let (store, _) = Store::open(&b.data).unwrap();
    let kept = store.load_scene().unwrap().unwrap();
    assert_eq!(kept.valves[1].pose.position[1], 0.8);
    let (_, now) = b.call("GET", "/scene", None, None).await;
    assert_eq!(now["valves"][1]["position"][1], 0.8);
}

#[tokio::test]
async fn a_plan_says_from_where_an_execute_would_run_and_how_close_its_path_comes_to_the_panels() {
    let mut b = Bench::new("plan");
    let skill = b.learn_bundled().await;
    let (_, site) = b.call("GET", "/scene", None, None).await;
    let plan = |target: &Value| json!({"skill": skill, "target": target});
    let (code, _) = b
        .call(
            "POST",
            "/vehicles/rov-1/plan",
            Some(plan(&site["valve"])),
            None,
        )
        .await;
    assert_eq!(code, StatusCode::UNAUTHORIZED);
    let (code, e) = b
        .call(
            "POST",
            "/vehicles/rov-1/plan",
            Some(plan(&site["valve"])),
            Some(TOKEN),
        )
        .await;
    assert_eq!(code, StatusCode::CONFLICT, "no status yet: {e}");
    for _ in 0..20 {
        b.tick();
    }
    let (code, here) = b
        .call(
            "POST",
            "/vehicles/rov-1/plan",
            Some(plan(&site["valve"])),
            Some(TOKEN),
        )
        .await;
    assert_eq!(code, StatusCode::OK, "{here}");
    assert_eq!(here["approach"], "here");
    assert!(
        here["station"].is_null() && here["conflict"].is_null(),
        "{here}"
    );
    let least = here["clearance_m"].as_f64().unwrap();
    assert!(least > 0.02, "{least}");
    // The path ends at the valve, in the world.
    let last = here["path_world"]
        .as_array()
        .unwrap()
        .last()
        .unwrap()
        .clone();
    let valve = &site["valve"]["position"];
    let d: f64 = (0..3)
        .map(|i| (last[i].as_f64().unwrap() - valve[i].as_f64().unwrap()).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(d < 0.01, "the path ends {d} m from the valve");
    // valve-4, on the other panel: from a standoff, facing west.
    let v4 = json!({"position": site["valves"][3]["position"], "orientation": site["valves"][3]["orientation"]});
    let (code, far) = b
        .call("POST", "/vehicles/rov-1/plan", Some(plan(&v4)), Some(TOKEN))
        .await;
    assert_eq!(code, StatusCode::OK, "{far}");
    assert_eq!(far["approach"], "standoff");
    assert!(far["station"]["position"].is_array(), "{far}");
    assert!(far["clearance_m"].as_f64().unwrap() > 0.02, "{far}");
    // Open water: refused, naming why.
    let (code, e) = b
        .call(
            "POST",
            "/vehicles/rov-1/plan",
            Some(plan(
                &json!({"position": [20.0, 0.0, 95.0], "orientation": [1.0, 0.0, 0.0, 0.0]}),
            )),
            Some(TOKEN),
        )
        .await;
    assert_eq!(code, StatusCode::UNPROCESSABLE_ENTITY, "{e}");
    assert!(
        e["error"]
            .as_str()
            .unwrap()
            .contains("no station serves it"),
        "{e}"
    );
}

/// A box under the valve that the skill's own path would run into: the plan bends the path, the
/// execute is sent bent and the vehicle grips the valve without touching the box; with the box
/// up to the handle the execute is refused, saying why bending did not serve.
#[tokio::test]
async fn an_execute_whose_path_would_run_into_a_box_is_bent_off_it_and_grips() {
    let mut b = Bench::at_site("bent", crate::reach::test_sites::with_bracket(2.20, 95.74));
    let skill = b.learn_bundled().await;
    for _ in 0..20 {
        b.tick();
    }
    let (_, site) = b.call("GET", "/scene", None, None).await;
    let request = json!({"skill": skill, "target": site["valve"]});
    let (code, plan) = b
        .call(
            "POST",
            "/vehicles/rov-1/plan",
            Some(request.clone()),
            Some(TOKEN),
        )
        .await;
    assert_eq!(code, StatusCode::OK, "{plan}");
    assert!(plan["conflict"].is_null(), "{plan}");
    let unbent = plan["avoided"]["message"].as_str().unwrap_or_default();
    assert!(unbent.contains("the gripper would come"), "{plan}");
    assert!(plan["clearance_m"].as_f64().unwrap() >= 0.01, "{plan}");
    let (code, r) = b
        .call(
            "POST",
            "/vehicles/rov-1/execute",
            Some(request),
            Some(TOKEN),
        )
        .await;
    assert_eq!(code, StatusCode::ACCEPTED, "{r}");
    let id = r["command_id"].as_str().unwrap().to_string();
    let mut last = Value::Null;
    let mut touched = false;
    for _ in 0..6000 {
        b.tick();
        touched |= !b.sim.panel_contacts().is_empty() && !b.sim.gripper().grasped;
        if b.sim.ticks().is_multiple_of(50) {
            last = b
                .call("GET", &format!("/commands/{id}"), None, None)
                .await
                .1;
            if !["sent", "acknowledged", "running"].contains(&last["state"].as_str().unwrap_or(""))
            {
                break;
            }
        }
    }
    assert_eq!(last["state"], "succeeded", "{last}");
    assert_eq!(b.sim.gripper().valve.as_deref(), Some("valve-1"));
    assert!(!touched, "the arm touched a panel on the way");

    let mut b = Bench::at_site(
        "unbendable",
        crate::reach::test_sites::with_bracket(2.20, 95.64),
    );
    let skill = b.learn_bundled().await;
    for _ in 0..20 {
        b.tick();
    }
    let (_, site) = b.call("GET", "/scene", None, None).await;
    let (code, e) = b
        .call(
            "POST",
            "/vehicles/rov-1/execute",
            Some(json!({"skill": skill, "target": site["valve"]})),
            Some(TOKEN),
        )
        .await;
    assert_eq!(code, StatusCode::UNPROCESSABLE_ENTITY, "{e}");
    let said = e["error"].as_str().unwrap_or_default();
    assert!(
        said.contains("does not keep off the panels") && said.contains("bent off the panels"),
        "{said}"
    );
}

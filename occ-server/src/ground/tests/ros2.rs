//! ROS 2 vehicles in the ground core: listed from their pose, watch only, refused when they claim
//! one of our names or send what does not decode, alive while their rmw_zenoh token is there (or,
//! without one, while their poses keep coming).

use super::*;
use shared::wire::ros2::{encode, Header, PoseStamped, RosPose, Time};

fn ros2_pose(name: &str, x: f64, frame: &str) -> Incoming {
    let msg = PoseStamped {
        header: Header {
            stamp: Time {
                sec: 1_700_000_000,
                nanosec: 0,
            },
            frame_id: frame.into(),
        },
        pose: RosPose::from(&Pose::new([x, 1.0, 90.0], [1.0, 0.0, 0.0, 0.0])),
    };
    Incoming::Sample(Message::new(
        keys::ros2::ground_pose(name),
        encode(&msg).expect("CDR"),
    ))
}

fn vehicle_events(out: &GroundOutput) -> Vec<(String, bool)> {
    out.events
        .iter()
        .filter_map(|e| match e {
            GroundEvent::Vehicle { vehicle, alive } => Some((vehicle.clone(), *alive)),
            _ => None,
        })
        .collect()
}

#[test]
fn a_ros2_pose_lists_a_watch_only_vehicle_that_goes_when_its_poses_stop() {
    let mut g = core();
    let out = g.step(0.0, vec![ros2_pose("auv_7", 3.0, "world_ned")]);
    assert_eq!(vehicle_events(&out), [("auv_7".to_string(), true)]);
    assert!(out.events.iter().any(|e| matches!(e,
        GroundEvent::Ros2Pose { vehicle, pose, .. } if vehicle == "auv_7" && pose.position[0] == 3.0)));
    let v = g.vehicle("auv_7").expect("listed");
    assert_eq!(v.kind, VehicleKind::Ros2);
    assert!(v.alive && !v.verified);
    let shown: serde_json::Value =
        serde_json::from_str(v.raw_status.as_deref().expect("shown").get()).expect("JSON");
    assert_eq!(shown["pose"]["position"][0], 3.0);
    assert_eq!(shown["frame_id"], "world_ned");
    assert_eq!(shown["stamp_s"], 1_700_000_000.0);
    // Watch only, even with a site secret that would derive it a key.
    let refused = g.set_mode(0.1, "auv_7", Mode::Hold).unwrap_err();
    assert_eq!(refused, GroundError::Ros2WatchOnly("auv_7".into()));
    assert!(refused.to_string().contains("watch only"));
    // Its poses stop: alerted once, listed as not alive, and back with the next pose.
    let wake = g.next_wakeup().expect("a stale check");
    assert!((wake - 3.001).abs() < 1e-9, "{wake}");
    let out = g.step(wake, Vec::new());
    assert_eq!(vehicle_events(&out), [("auv_7".to_string(), false)]);
    assert!(alerts(&out)
        .iter()
        .any(|a| a.contains("no ROS 2 pose from auv_7")));
    assert!(!g.vehicle("auv_7").expect("listed").alive);
    let out = g.step(5.0, vec![ros2_pose("auv_7", 4.0, "world_ned")]);
    assert_eq!(vehicle_events(&out), [("auv_7".to_string(), true)]);
}

#[test]
fn a_ros2_pose_under_one_of_our_names_or_undecodable_is_refused_counted_and_alerted() {
    let mut g = core();
    let mut keys = g.config().keys.clone();
    keys.vehicles.insert("rov-1".into(), vehicle_key("rov-1"));
    g.set_keys(keys);
    g.step(
        0.0,
        vec![signed_with(vehicle_key("rov-2"), status_at("rov-2", 1.0))],
    );
    // Our names, and their ROS names: rov-1 provisioned, rov-2 seen speaking our protocol.
    for (i, name) in ["rov-1", "rov_1", "rov_2"].iter().enumerate() {
        let out = g.step(0.1 * i as f64, vec![ros2_pose(name, 9.0, "world_ned")]);
        assert!(
            alerts(&out)
                .iter()
                .any(|a| a.contains("claims the name of a vehicle of ours")),
            "{name}: {:?}",
            alerts(&out)
        );
        assert_eq!(g.ros2_refusals(name).name_taken, 1);
    }
    assert_eq!(
        g.vehicle("rov-2").expect("listed").kind,
        VehicleKind::Native
    );
    assert!(g.vehicle("rov_1").is_none() && g.vehicle("rov_2").is_none());
    // Wrong frame, garbage: refused with the reason; alerted on the first and every 100th.
    let out = g.step(1.0, vec![ros2_pose("auv_8", 1.0, "map")]);
    assert!(alerts(&out)
        .iter()
        .any(|a| a.contains("\"map\" is not world_ned")));
    let garbage = Incoming::Sample(Message::new(
        keys::ros2::ground_pose("auv_8"),
        vec![1, 2, 3],
    ));
    let out = g.step(1.1, vec![garbage]);
    assert!(
        alerts(&out).is_empty(),
        "the second refusal is counted, not alerted"
    );
    assert_eq!(g.ros2_refusals("auv_8").undecodable, 2);
    assert!(g.vehicle("auv_8").is_none());
}

#[test]
fn a_ros2_vehicle_with_a_liveliness_token_stays_alive_through_silence_and_goes_with_its_token() {
    let mut g = core();
    let token = |alive| Incoming::Ros2Liveliness {
        vehicle: "auv_7".into(),
        alive,
    };
    let out = g.step(0.0, vec![token(true), ros2_pose("auv_7", 3.0, "world_ned")]);
    assert_eq!(vehicle_events(&out), [("auv_7".to_string(), true)]);
    // A link outage: no pose for 10 s, but its token is there. Alerted, still alive.
    let out = g.step(10.0, Vec::new());
    assert!(
        alerts(&out)
            .iter()
            .any(|a| a == "no ROS 2 pose from auv_7 for 10.0 s"),
        "{:?}",
        alerts(&out)
    );
    assert!(vehicle_events(&out).is_empty());
    assert!(g.vehicle("auv_7").expect("listed").alive);
    // Its publisher goes away (the vehicle's process ended): not alive.
    let out = g.step(11.0, vec![token(false)]);
    assert_eq!(vehicle_events(&out), [("auv_7".to_string(), false)]);
    assert!(!g.vehicle("auv_7").expect("listed").alive);
    // A token under one of our names changes nothing of ours.
    let out = g.step(
        12.0,
        vec![Incoming::Ros2Liveliness {
            vehicle: "rov_9".into(),
            alive: true,
        }],
    );
    assert_eq!(
        vehicle_events(&out),
        [("rov_9".to_string(), true)],
        "not ours: listed"
    );
    g.step(
        12.5,
        vec![signed_with(vehicle_key("rov-3"), status_at("rov-3", 1.0))],
    );
    let out = g.step(
        13.0,
        vec![Incoming::Ros2Liveliness {
            vehicle: "rov_3".into(),
            alive: true,
        }],
    );
    assert!(vehicle_events(&out).is_empty());
    assert!(g.vehicle("rov_3").is_none());
}

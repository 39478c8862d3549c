//! The ground core on an explicit clock, against the vehicle's real command gate.

use super::*;
use shared::pose::Pose;
use shared::wire::keys;
use shared::wire::protocol::{
    AuthKey, Command, CommandGate, CommandState, CompactSkill, DownlinkSigner, Message, Mode,
    Outcome, Reply, ReplyBody, RetransmitPolicy, SkillUpload, Status, TeleopSample, Tolerance,
    Verdict,
};
use std::sync::atomic::{AtomicU64, Ordering};

const SECRET: &[u8] = b"ground core test site secret....";

fn core() -> GroundCore {
    let config = GroundConfig {
        keys: KeyStore {
            site_secret: Some(SECRET.to_vec()),
            ..KeyStore::default()
        },
        retransmit: RetransmitPolicy {
            initial_rto_s: 2.0,
            ..RetransmitPolicy::default()
        },
        ..GroundConfig::default()
    };
    GroundCore::new(config, 100)
}

fn gate(vehicle: &str) -> CommandGate {
    CommandGate::new(vehicle, AuthKey::derive(SECRET, vehicle).expect("key"))
}

/// What the vehicle's gate makes of the messages: (key kind, command id, command) of each accepted.
fn accepted(gate: &mut CommandGate, messages: &[Message]) -> Vec<(String, Command)> {
    messages
        .iter()
        .filter(|m| !m.key.ends_with("/cmd/chunk"))
        .map(|m| match gate.check(&m.payload) {
            Verdict::Execute(c) => {
                assert_eq!(
                    m.key,
                    keys::cmd(&c.vehicle, c.command.kind()),
                    "published on its kind's key"
                );
                (c.command_id, c.command)
            }
            other => panic!("the vehicle's gate refused {}: {other:?}", m.key),
        })
        .collect()
}

/// Downlink sequence numbers: increasing across every message the tests sign.
static DOWNLINK_SEQ: AtomicU64 = AtomicU64::new(1);

/// Signs as the vehicle's agent does, with `key`.
fn signed_message(key: AuthKey, m: Message) -> Message {
    let seq = DOWNLINK_SEQ.fetch_add(1, Ordering::Relaxed);
    DownlinkSigner::new(key, seq).sign(m)
}

/// [`signed_message`], as the ground receives it.
fn signed_with(key: AuthKey, m: Message) -> Incoming {
    Incoming::Sample(signed_message(key, m))
}

fn vehicle_key(vehicle: &str) -> AuthKey {
    AuthKey::derive(SECRET, vehicle).expect("key")
}

fn reply(vehicle: &str, id: &str, t: f64, body: ReplyBody) -> Incoming {
    signed_with(
        vehicle_key(vehicle),
        Message::new(
            keys::reply(vehicle),
            Reply::new(vehicle, id, t, body).to_bytes(),
        ),
    )
}

fn done(vehicle: &str, id: &str, t: f64) -> Incoming {
    reply(
        vehicle,
        id,
        t,
        ReplyBody::Result {
            outcome: Outcome::Succeeded,
            final_error: None,
            reason: None,
        },
    )
}

/// An upload the ground handles as it handles any: it never looks inside a skill.
fn opaque_skill() -> SkillUpload {
    SkillUpload {
        sha256: "5e".repeat(32),
        skill: CompactSkill(b"any bytes".to_vec()),
    }
}

fn request() -> ExecuteRequest {
    ExecuteRequest {
        skill_id: "grip".into(),
        target: Pose::IDENTITY,
        tolerance: Tolerance::default(),
        deadline_s: 60.0,
        avoid_panels: false,
    }
}

#[test]
fn an_execute_goes_right_behind_its_skills_upload_and_names_it() {
    let mut g = core();
    let mut vehicle = gate("rov-1");
    let sha = g.register_skill("grip", opaque_skill());
    let exec = g.execute(0.0, "rov-1", request()).expect("accepted");
    let out = g.step(0.0, Vec::new());
    let sent = accepted(&mut vehicle, &out.messages);
    // Both at once, the upload first: the vehicle keeps an execute that names its upload until
    // the skill has landed, so the first use costs one round trip, not two.
    let [(upload, Command::UploadSkill { sha256, .. }), (
        id,
        Command::Execute {
            sha256: exec_sha,
            upload: named,
            ..
        },
    )] = &sent[..]
    else {
        panic!("{sent:?}")
    };
    assert_eq!((sha256, exec_sha), (&sha, &sha));
    assert_eq!((id, named.as_ref()), (&exec, Some(upload)));
    assert_eq!(
        g.command(&exec).map(|c| (c.state, c.attempts)),
        Some((CommandState::Sent, 1))
    );
    g.step(
        0.5,
        vec![
            reply("rov-1", upload, 0.4, ReplyBody::Ack { duplicate: false }),
            done("rov-1", upload, 0.4),
        ],
    );
    // The round trip was measured on the upload (0.5 s): the execute's timer follows RFC 6298.
    assert_eq!(g.round_trip_s(), Some(0.5));

    // The same skill again: no second upload, and the execute names none.
    let again = g.execute(1.0, "rov-1", request()).expect("accepted");
    let sent = accepted(&mut vehicle, &g.step(1.0, Vec::new()).messages);
    assert!(
        matches!(&sent[..], [(id, Command::Execute { upload: None, .. })] if *id == again),
        "{sent:?}"
    );
}

#[test]
fn an_execute_fails_with_its_upload() {
    let mut g = core();
    let mut vehicle = gate("rov-1");
    g.register_skill("grip", opaque_skill());
    let exec = g.execute(0.0, "rov-1", request()).expect("accepted");
    let sent = accepted(&mut vehicle, &g.step(0.0, Vec::new()).messages);
    let upload = sent[0].0.clone();
    let refused = reply(
        "rov-1",
        &upload,
        0.4,
        ReplyBody::Result {
            outcome: Outcome::Failed,
            final_error: None,
            reason: Some("skill content does not match its sha256".into()),
        },
    );
    g.step(0.5, vec![refused]);
    let c = g.command(&exec).expect("tracked");
    assert_eq!(c.state, CommandState::Failed);
    assert_eq!(
        c.reason.as_deref(),
        Some("skill upload failed: skill content does not match its sha256")
    );
}

#[test]
fn an_unacknowledged_command_is_retransmitted_with_backoff_and_signed_anew() {
    let mut g = core();
    let mut vehicle = gate("rov-1");
    let id = g.set_mode(0.0, "rov-1", Mode::Hold).expect("accepted");
    assert_eq!(
        accepted(&mut vehicle, &g.step(0.0, Vec::new()).messages).len(),
        1
    );
    assert_eq!(g.next_wakeup(), Some(2.0), "initial RTO");
    assert!(g.step(1.999, Vec::new()).messages.is_empty());
    let resent = g.step(2.0, Vec::new()).messages;
    // The gate sees a retransmission of an accepted id: it answers again and does not execute twice.
    assert!(
        matches!(vehicle.check(&resent[0].payload), Verdict::Duplicate { .. }),
        "new sequence number, same id"
    );
    assert_eq!(g.command(&id).map(|c| c.attempts), Some(2));
    assert_eq!(g.next_wakeup(), Some(6.0), "the timeout doubled");
    g.step(
        6.5,
        vec![reply("rov-1", &id, 6.4, ReplyBody::Ack { duplicate: true })],
    );
    assert_eq!(
        g.command(&id).map(|c| c.state),
        Some(CommandState::Acknowledged)
    );
    assert_eq!(
        g.round_trip_s(),
        None,
        "Karn: an ack of a retransmitted command is not a sample"
    );
    assert!(
        g.step(100.0, Vec::new()).messages.is_empty(),
        "acknowledged: never sent again"
    );
}

#[test]
fn a_reply_on_another_vehicles_key_changes_nothing() {
    let mut g = core();
    let id = g.set_mode(0.0, "rov-1", Mode::Hold).expect("accepted");
    g.step(0.0, Vec::new());
    // rov-2, authentic as itself, speaks for rov-1.
    let forged = signed_with(
        vehicle_key("rov-2"),
        Message::new(
            keys::reply("rov-2"),
            Reply::new(
                "rov-1",
                &id,
                0.1,
                ReplyBody::Result {
                    outcome: Outcome::Succeeded,
                    final_error: None,
                    reason: None,
                },
            )
            .to_bytes(),
        ),
    );
    g.step(0.2, vec![forged]);
    assert_eq!(g.command(&id).map(|c| c.state), Some(CommandState::Sent));
}

#[test]
fn teleop_is_rate_limited_and_the_deadman_holds_the_vehicle_when_input_stops() {
    let mut g = core();
    let mut vehicle = gate("rov-1");
    let console = ClientId(7);
    let flying = TeleopSample {
        deadman: true,
        ..TeleopSample::released()
    };
    let mut forwarded = 0;
    for i in 0..100 {
        // 200 Hz input for half a second.
        let t = f64::from(i) * 0.005;
        g.teleop(t, console, "rov-1", flying).expect("valid");
        forwarded += accepted(&mut vehicle, &g.step(t, Vec::new()).messages).len();
    }
    assert_eq!(forwarded, 13, "25 Hz over 0.495 s: 0, 0.04, ..., 0.48");
    let bad = TeleopSample {
        master: [0.5, 0.0, 0.0],
        ..flying
    };
    assert!(matches!(
        g.teleop(0.5, console, "rov-1", bad),
        Err(GroundError::BadTeleop(_))
    ));
    assert_eq!(
        g.next_wakeup().map(|t| (t * 1e3).round()),
        Some(996.0),
        "last input 0.495 s + 0.5 s + 1 ms"
    );
    assert!(g.step(0.99, Vec::new()).messages.is_empty());
    let out = g.step(1.0, Vec::new());
    let sent = accepted(&mut vehicle, &out.messages);
    assert!(
        matches!(
            &sent[..],
            [
                (_, Command::Teleop(TeleopSample { deadman: false, .. })),
                (_, Command::SetMode { mode: Mode::Hold })
            ]
        ),
        "{sent:?}"
    );
    assert!(out.events.iter().any(
        |e| matches!(e, GroundEvent::Held { reason, .. } if reason == "teleop input stopped")
    ));
    assert!(
        g.step(5.0, Vec::new())
            .messages
            .iter()
            .all(|m| !m.key.ends_with("/teleop")),
        "held once"
    );
    g.client_gone(5.0, console);
    assert!(
        g.step(5.0, Vec::new())
            .messages
            .iter()
            .all(|m| !m.key.ends_with("/teleop")),
        "already released"
    );
}

#[test]
fn a_lost_vehicle_is_alerted_and_gets_its_skill_uploaded_again() {
    let mut g = core();
    let mut vehicle = gate("rov-1");
    g.register_skill("grip", opaque_skill());
    g.step(
        0.0,
        vec![Incoming::Liveliness {
            vehicle: "rov-1".into(),
            alive: true,
        }],
    );
    g.execute(0.0, "rov-1", request()).expect("accepted");
    let sent = accepted(&mut vehicle, &g.step(0.0, Vec::new()).messages);
    let (upload, execute) = (sent[0].0.clone(), sent[1].0.clone());
    // The skill lands and the execute runs to its end before the vehicle is lost.
    g.step(0.5, vec![done("rov-1", &upload, 0.4)]);
    g.step(0.6, vec![done("rov-1", &execute, 0.55)]);
    let out = g.step(
        1.0,
        vec![Incoming::Liveliness {
            vehicle: "rov-1".into(),
            alive: false,
        }],
    );
    assert!(out.events.iter().any(|e| matches!(e, GroundEvent::Alert { level: AlertLevel::Error, message, .. } if message.contains("lost"))));
    assert_eq!(g.vehicle("rov-1").map(|v| v.alive), Some(false));
    g.execute(2.0, "rov-1", request()).expect("accepted");
    let sent = accepted(&mut vehicle, &g.step(2.0, Vec::new()).messages);
    assert!(
        matches!(
            &sent[..],
            [
                (_, Command::UploadSkill { .. }),
                (_, Command::Execute { .. })
            ]
        ),
        "uploaded again: {sent:?}"
    );
}

#[test]
fn requests_the_ground_cannot_sign_or_send_are_refused_with_the_reason() {
    let mut g = GroundCore::new(GroundConfig::default(), 1);
    assert_eq!(
        g.set_mode(0.0, "rov-1", Mode::Hold),
        Err(GroundError::NotProvisioned("rov-1".into()))
    );
    let mut g = core();
    assert!(matches!(
        g.set_mode(0.0, "bad/id", Mode::Hold),
        Err(GroundError::BadVehicle(_))
    ));
    assert_eq!(
        g.execute(0.0, "rov-1", request()),
        Err(GroundError::UnknownSkill("grip".into()))
    );
    g.register_skill("grip", opaque_skill());
    let late = ExecuteRequest {
        deadline_s: 0.0,
        ..request()
    };
    assert!(matches!(
        g.execute(0.0, "rov-1", late),
        Err(GroundError::BadTarget(_))
    ));
    assert!(
        g.step(0.0, Vec::new()).messages.is_empty(),
        "nothing refused was sent"
    );
}

/// A nudge, pause or resume crosses as its own signed command on its kind's key, is tracked to the
/// vehicle's verdict like any other, and a nudge over 0.1 m or another command is refused unsent.
#[test]
fn supervision_commands_are_signed_tracked_and_bounded() {
    let mut g = core();
    let mut gate = gate("rov-1");
    let nudge = Command::Nudge {
        command_id: Some("x".into()),
        offset: [0.0, 0.04, 0.0],
    };
    let n = g.supervise(0.0, "rov-1", nudge.clone()).unwrap();
    let p = g
        .supervise(0.0, "rov-1", Command::Pause { command_id: None })
        .unwrap();
    let out = g.step(0.0, Vec::new());
    let sent = accepted(&mut gate, &out.messages);
    assert_eq!(
        sent,
        vec![
            (n.clone(), nudge),
            (p.clone(), Command::Pause { command_id: None })
        ]
    );
    g.step(1.0, vec![done("rov-1", &n, 1.0)]);
    assert_eq!(
        g.command(&n).map(|c| c.state),
        Some(CommandState::Succeeded)
    );
    assert_eq!(g.command(&p).map(|c| c.kind.as_str()), Some("pause"));
    let far = Command::Nudge {
        command_id: None,
        offset: [0.0, 0.08, 0.08],
    };
    assert!(matches!(
        g.supervise(2.0, "rov-1", far),
        Err(GroundError::BadSupervision(e)) if e.contains("at most 0.1 m (got 0.113 m)")
    ));
    assert!(matches!(
        g.supervise(2.0, "rov-1", Command::Abort { command_id: None }),
        Err(GroundError::BadSupervision(e)) if e == "abort is not a supervision command"
    ));
    // A paused skill's progress shows in its record.
    g.register_skill("grip", opaque_skill());
    let x = g.execute(3.0, "rov-1", request()).unwrap();
    let paused = ReplyBody::Progress {
        progress: 0.4,
        error: None,
        paused: true,
        phase: None,
    };
    g.step(4.0, vec![reply("rov-1", &x, 4.0, paused)]);
    let c = g.command(&x).unwrap();
    assert!(c.paused && c.state == CommandState::Running, "{c:?}");
    let resumed = ReplyBody::Progress {
        progress: 0.45,
        error: None,
        paused: false,
        phase: None,
    };
    g.step(5.0, vec![reply("rov-1", &x, 5.0, resumed)]);
    assert!(!g.command(&x).unwrap().paused);
}

fn succeeded(vehicle: &str, id: &str) -> Message {
    Message::new(
        keys::reply(vehicle),
        Reply::new(
            vehicle,
            id,
            1.0,
            ReplyBody::Result {
                outcome: Outcome::Succeeded,
                final_error: Some(shared::wire::protocol::FinalError {
                    position_m: 0.0,
                    orientation_rad: 0.0,
                }),
                reason: None,
            },
        )
        .to_bytes(),
    )
}

fn status_at(vehicle: &str, x: f64) -> Message {
    let mut s: Status = shared::wire::protocol::decode(
        format!(
            r#"{{"v": 1, "vehicle": "{vehicle}", "t": 1.0, "mode": "skill",
                "pose": {{"position": [{x}, 0, 95], "orientation": [1, 0, 0, 0]}},
                "ee": {{"position": [{x}, 0, 96], "orientation": [1, 0, 0, 0]}}}}"#
        )
        .as_bytes(),
    )
    .expect("status");
    s.seq = 1;
    Message::new(keys::status(vehicle), serde_json::to_vec(&s).expect("json"))
}

fn alerts(out: &GroundOutput) -> Vec<String> {
    out.events
        .iter()
        .filter_map(|e| match e {
            GroundEvent::Alert { message, .. } => Some(message.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn forged_and_replayed_downlink_is_dropped_counted_and_alerted_and_the_real_result_counts() {
    // rov-1 provisioned with its own key (`occ-server vehicles add`): nothing unsigned is shown.
    let mut g = core();
    let mut keys = g.config().keys.clone();
    keys.vehicles.insert("rov-1".into(), vehicle_key("rov-1"));
    g.set_keys(keys);
    let id = g.set_mode(0.0, "rov-1", Mode::Hold).expect("accepted");
    g.step(0.0, Vec::new());
    let stranger = AuthKey::derive(b"another site's secret, not ours", "rov-1").expect("key");
    // A node on the vehicle network: rov-1's result signed with another key, the same unsigned,
    // and a status 500 m away.
    let out = g.step(
        0.5,
        vec![
            signed_with(stranger.clone(), succeeded("rov-1", &id)),
            Incoming::Sample(succeeded("rov-1", &id)),
            signed_with(stranger, status_at("rov-1", 500.0)),
        ],
    );
    assert_eq!(g.command(&id).map(|c| c.state), Some(CommandState::Sent));
    assert!(
        g.vehicle("rov-1").is_none_or(|v| v.status.is_none()),
        "the forged status is not shown"
    );
    let said = alerts(&out);
    assert!(
        said.iter().any(|a| a.contains("rov/rov-1/reply")
            && a.contains("claiming to be rov-1")
            && a.contains("does not verify")),
        "{said:?}"
    );
    assert!(
        said.iter().any(|a| a.contains("carries no authentication")),
        "{said:?}"
    );
    let c = g.auth_counters("rov-1");
    assert_eq!((c.bad_tag, c.unsigned, c.accepted), (2, 1, 0));

    // The real vehicle's status and result: believed.
    let real = signed_with(vehicle_key("rov-1"), succeeded("rov-1", &id));
    g.step(
        1.0,
        vec![
            signed_with(vehicle_key("rov-1"), status_at("rov-1", 2.0)),
            real.clone(),
        ],
    );
    assert_eq!(
        g.command(&id).map(|c| c.state),
        Some(CommandState::Succeeded)
    );
    let v = g.vehicle("rov-1").expect("listed");
    assert!(v.verified);
    assert_eq!(v.status.map(|s| s.pose.position[0]), Some(2.0));
    // Captured and sent again: a replay.
    let out = g.step(1.1, vec![real]);
    assert_eq!(g.auth_counters("rov-1").replayed, 1);
    assert!(alerts(&out).iter().any(|a| a.contains("replay")));
}

#[test]
fn a_vehicle_with_other_credentials_fails_the_command_at_the_first_retransmission_with_the_cause() {
    let mut g = core();
    let id = g.set_mode(0.0, "rov-2", Mode::Hold).expect("accepted");
    g.step(0.0, Vec::new());
    let theirs = AuthKey::derive(b"the vehicle's own, other secret!", "rov-2").expect("key");
    for i in 1..=30 {
        let t = f64::from(i) * 0.05;
        g.step(
            t,
            vec![signed_with(theirs.clone(), status_at("rov-2", 1.0))],
        );
    }
    assert_eq!(g.command(&id).map(|c| c.state), Some(CommandState::Sent));
    // The first retransmission is due at the initial RTO, 2 s.
    let out = g.step(2.0, Vec::new());
    let c = g.command(&id).expect("tracked");
    assert_eq!(c.state, CommandState::Failed);
    let reason = c.reason.clone().unwrap_or_default();
    assert!(
        reason.contains("rov-2")
            && reason.contains("other credentials")
            && reason.contains("30 with a tag that does not verify")
            && reason.contains("occ-server vehicles add rov-2"),
        "{reason}"
    );
    assert!(out.messages.is_empty(), "not retransmitted");
    // A vehicle that is merely silent is retransmitted to as before.
    let id = g.set_mode(3.0, "rov-3", Mode::Hold).expect("accepted");
    g.step(3.0, Vec::new());
    assert_eq!(g.step(5.0, Vec::new()).messages.len(), 1);
    assert_eq!(g.command(&id).map(|c| c.state), Some(CommandState::Sent));
}

#[test]
fn vehicles_without_credentials_are_watch_only_and_revoked_ones_are_refused() {
    let key = AuthKey::derive(b"provisioned key of rov-7 .......", "rov-7").expect("key");
    let mut keys = KeyStore::default();
    keys.vehicles.insert("rov-7".into(), key.clone());
    let mut g = GroundCore::new(
        GroundConfig {
            keys: keys.clone(),
            ..GroundConfig::default()
        },
        1,
    );
    // A stranger: listed from its status, not verified, commands refused with the way out.
    g.step(0.0, vec![Incoming::Sample(status_at("auv-9", 3.0))]);
    let v = g.vehicle("auv-9").expect("listed");
    assert!(!v.verified && v.status.is_some());
    let refused = g.set_mode(0.0, "auv-9", Mode::Hold).unwrap_err();
    assert_eq!(refused, GroundError::NotProvisioned("auv-9".into()));
    assert!(refused
        .to_string()
        .contains("occ-server vehicles add auv-9"));
    // Provisioned: verified, commandable.
    g.step(0.1, vec![signed_with(key.clone(), status_at("rov-7", 1.0))]);
    assert!(g.vehicle("rov-7").expect("listed").verified);
    assert!(g.set_mode(0.1, "rov-7", Mode::Hold).is_ok());
    // Revoked while running: refused, and its traffic dropped.
    keys.vehicles.remove("rov-7");
    keys.revoked.insert("rov-7".into());
    g.set_keys(keys);
    assert_eq!(
        g.set_mode(0.2, "rov-7", Mode::Hold),
        Err(GroundError::Revoked("rov-7".into()))
    );
    let out = g.step(0.3, vec![signed_with(key, status_at("rov-7", 9.0))]);
    assert_eq!(g.auth_counters("rov-7").revoked, 1);
    assert!(alerts(&out).iter().any(|a| a.contains("revoked")));
    let v = g.vehicle("rov-7").expect("listed");
    assert!(!v.verified);
    assert_eq!(v.status.map(|s| s.pose.position[0]), Some(1.0));
}

#[test]
fn with_a_site_secret_an_unsigned_stranger_is_shown_until_its_id_has_authenticated() {
    let mut g = core();
    // Another vendor's vehicle, no attachment: shown, watch only.
    g.step(0.0, vec![Incoming::Sample(status_at("auv-3", 4.0))]);
    let v = g.vehicle("auv-3").expect("listed");
    assert!(!v.verified);
    assert_eq!(v.status.map(|s| s.pose.position[0]), Some(4.0));
    // Once the id authenticates, unsigned messages under it are forgeries.
    g.step(
        0.1,
        vec![signed_with(vehicle_key("auv-3"), status_at("auv-3", 5.0))],
    );
    assert!(g.vehicle("auv-3").expect("listed").verified);
    g.step(0.2, vec![Incoming::Sample(status_at("auv-3", 500.0))]);
    let v = g.vehicle("auv-3").expect("listed");
    assert_eq!(v.status.map(|s| s.pose.position[0]), Some(5.0));
    assert_eq!(g.auth_counters("auv-3").unsigned, 2);
}

mod recovery;
mod ros2;
mod uplink;

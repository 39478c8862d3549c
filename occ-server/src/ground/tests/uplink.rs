//! The retransmission timer on the links of the profiles: a learned skill's upload and the execute
//! that waits for it cross each profile's link (loss taken out, delay, jitter, rate and queues
//! kept), and the vehicle's command gate answers each the moment it arrives. A ground that knows
//! its link sends nothing twice; one that does not resends the upload on the narrow links.

use super::*;
use crate::experiment::simlink::SimLink;
use shared::learning::demo::DemonstrationSet;
use shared::learning::skill::{learn, LearnParams};
use shared::wire::link::{Direction, Profile};
use shared::wire::protocol::LinkHint;

struct Run {
    uplink_messages: u64,
    uplink_bytes: u64,
    downlink_bytes: u64,
    upload_bytes: u64,
    /// When the ground knew the execute had succeeded, s.
    done_at: f64,
}

/// What the server uploads: the skill learned from the bundled demonstrations, without its plot band.
fn learned_skill() -> SkillUpload {
    let demos = DemonstrationSet::bundled().expect("bundled demonstrations");
    let (skill, _) = learn(&demos, &LearnParams::default()).expect("learns");
    SkillUpload::of(&skill).expect("upload")
}

fn run(profile: Profile, skill: &SkillUpload, knows_link: bool) -> Run {
    let mut link_config = profile.config();
    link_config.uplink.loss = 0.0;
    link_config.downlink.loss = 0.0;
    let mut config = GroundConfig {
        keys: KeyStore {
            site_secret: Some(SECRET.to_vec()),
            ..KeyStore::default()
        },
        ..GroundConfig::default()
    };
    if knows_link {
        // What the server tells its ground about the emulated link.
        config.link = LinkHint::of(&link_config);
    }
    let mut g = GroundCore::new(config, 100);
    let mut vehicle = gate("rov-1");
    let mut link = SimLink::new(link_config, 7);
    g.register_skill("grip", skill.clone());
    let exec = g.execute(0.0, "rov-1", request()).expect("accepted");
    let mut upload_bytes = 0;
    let mut inbox = Vec::new();
    let dt = 0.01;
    for tick in 0..20_000 {
        let t = f64::from(tick) * dt;
        for m in g.step(t, std::mem::take(&mut inbox)).messages {
            if m.key.ends_with("/upload_skill") {
                upload_bytes = m.len() as u64;
            }
            link.send(t, Direction::Uplink, m);
        }
        for m in link.receive(t, Direction::Uplink) {
            let replies = match vehicle.check(&m.payload) {
                Verdict::Execute(c) => {
                    let done = Reply::new(
                        "rov-1",
                        &c.command_id,
                        t,
                        ReplyBody::Result {
                            outcome: Outcome::Succeeded,
                            final_error: None,
                            reason: None,
                        },
                    );
                    vehicle.record_reply(&done);
                    let ack = Reply::new(
                        "rov-1",
                        &c.command_id,
                        t,
                        ReplyBody::Ack { duplicate: false },
                    );
                    vec![ack, done]
                }
                Verdict::Duplicate { last_reply, .. } => last_reply.into_iter().collect(),
                Verdict::Rejected(e) => panic!("the vehicle's gate refused {}: {e:?}", m.key),
            };
            for r in replies {
                let signed = signed_message(
                    vehicle_key("rov-1"),
                    Message::new(keys::reply("rov-1"), r.to_bytes()),
                );
                link.send(t, Direction::Downlink, signed);
            }
        }
        inbox.extend(
            link.receive(t, Direction::Downlink)
                .into_iter()
                .map(Incoming::Sample),
        );
        if g.command(&exec).map(|c| c.state) == Some(CommandState::Succeeded) {
            return Run {
                uplink_messages: link.uplink.messages,
                uplink_bytes: link.uplink.bytes,
                downlink_bytes: link.downlink.bytes,
                upload_bytes,
                done_at: t,
            };
        }
    }
    panic!(
        "{}: the execute never succeeded: {:?}",
        profile.name(),
        g.command(&exec)
    );
}

#[test]
fn a_ground_that_knows_its_link_sends_no_byte_twice_on_any_profile() {
    let skill = learned_skill();
    for profile in [
        Profile::Direct,
        Profile::Leo,
        Profile::Geo,
        Profile::Acoustic,
    ] {
        let r = run(profile, &skill, true);
        let link = profile.config();
        println!(
            "{}: {} uplink messages, {} B (upload {} B), execute succeeded after {:.2} s",
            profile.name(),
            r.uplink_messages,
            r.uplink_bytes,
            r.upload_bytes,
            r.done_at
        );
        assert_eq!(
            r.uplink_messages,
            2,
            "{}: the upload and the execute, once each",
            profile.name()
        );
        // The first use costs the upload's and the execute's serialisation and one round trip
        // (the execute goes right behind the upload), and the timers never fired early to get
        // there sooner. At most: both directions' serialisation, the round trip, and on each of
        // its two crossings the jitter and one tick of this loop.
        if link.uplink.bandwidth_bps > 0.0 {
            let serialisation = r.uplink_bytes as f64 * 8.0 / link.uplink.bandwidth_bps;
            let replies = r.downlink_bytes as f64 * 8.0 / link.downlink.bandwidth_bps;
            let round_trip = (link.uplink.delay_ms + link.downlink.delay_ms) / 1e3;
            let slack = (link.uplink.jitter_ms + link.downlink.jitter_ms) / 1e3 + 2.0 * 0.01;
            assert!(
                r.done_at >= serialisation + 0.9 * round_trip
                    && r.done_at <= serialisation + replies + round_trip + slack,
                "{}: {:.2} s, serialisation {serialisation:.2} + {replies:.2} s, round trip \
                 {round_trip:.2} s",
                profile.name(),
                r.done_at
            );
        }
    }
    // The same run on the acoustic modem by a ground that does not know the link: its first
    // timeout (2 s) fires while the upload (about 3.2 s at 9.6 kbit/s) is still on the wire.
    let blind = run(Profile::Acoustic, &skill, false);
    println!(
        "acoustic, link unknown: {} uplink messages, {} B, execute succeeded after {:.2} s",
        blind.uplink_messages, blind.uplink_bytes, blind.done_at
    );
    assert!(
        blind.uplink_messages > 2 && blind.uplink_bytes > 2 * blind.upload_bytes,
        "{} uplink messages, {} B",
        blind.uplink_messages,
        blind.uplink_bytes
    );
}

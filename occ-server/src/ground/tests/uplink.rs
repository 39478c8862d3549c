//! A learned skill's first use on the links of the profiles: its upload (header and chunks) and the
//! execute behind it cross each profile's link, between the real ground core and the real vehicle
//! core on its simulation. Without loss, a ground that knows its link sends nothing twice; one
//! that does not resends on the narrow links; with the acoustic modem's loss, what is lost is
//! sent again, and only that.

use super::*;
use crate::experiment::simlink::SimLink;
use rov_agent::core::{AgentCore, CoreConfig};
use rov_agent::{SimConfig, Simulation};
use shared::learning::demo::DemonstrationSet;
use shared::learning::skill::{learn, LearnParams};
use shared::models::scene::Scene;
use shared::wire::link::Outage;
use shared::wire::link::{Direction, LinkConfig, Profile};
use shared::wire::protocol::{chunk_count, Chunk, LinkHint, CHUNK_DATA_BYTES};
use std::collections::BTreeMap;

struct Run {
    uplink_messages: u64,
    uplink_bytes: u64,
    /// Messages the link lost, uplink.
    uplink_lost: u64,
    /// The upload's header and chunk frames on the wire (key and framing counted), bytes.
    upload_wire_bytes: u64,
    /// What the run's link counts of them (payload), and of the execute.
    upload_bytes: u64,
    execute_bytes: u64,
    /// When the ground knew the execute was running, s.
    running_at: f64,
    /// Transmissions of each chunk, by index.
    chunk_sends: BTreeMap<u16, u32>,
}

/// What the server uploads: the skill learned from the bundled demonstrations, without its plot band.
fn learned_skill() -> SkillUpload {
    let demos = DemonstrationSet::bundled().expect("bundled demonstrations");
    let (skill, _) = learn(&demos, &LearnParams::default()).expect("learns");
    SkillUpload::of(&skill).expect("upload")
}

/// A first use of `skill` over `link_config`: the real ground core on one side, the real vehicle
/// core on its simulation on the other, until the ground knows the execute runs.
fn run(link_config: LinkConfig, seed: u64, skill: &SkillUpload, knows_link: bool) -> Run {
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
    let scene = Scene::default();
    let target = scene.valve();
    let mut sim = Simulation::new(SimConfig::default(), scene, seed).expect("simulation");
    let mut vehicle = AgentCore::new(CoreConfig::new("rov-1", vehicle_key("rov-1")));
    let mut g = GroundCore::new(config, 100);
    let mut link = SimLink::new(link_config.clone(), seed);
    g.register_skill("grip", skill.clone());
    // The vehicle is up and reporting before the operator acts.
    let mut inbox = Vec::new();
    while sim.time() < 3.0 {
        let t = sim.time();
        step_vehicle(&mut vehicle, &mut sim, &mut link, Vec::new());
        inbox.extend(
            link.receive(t, Direction::Downlink)
                .into_iter()
                .map(Incoming::Sample),
        );
    }
    let t0 = sim.time();
    let request = ExecuteRequest {
        target,
        ..request()
    };
    let exec = g.execute(t0, "rov-1", request).expect("accepted");
    let (mut upload_wire_bytes, mut upload_bytes, mut execute_bytes) = (0, 0, 0);
    let mut chunk_sends = BTreeMap::new();
    let before = (link.uplink.messages, link.uplink.bytes);
    while sim.time() < t0 + 120.0 {
        let t = sim.time();
        for m in g.step(t, std::mem::take(&mut inbox)).messages {
            if m.key.ends_with("/upload_skill") || m.key.ends_with("/chunk") {
                upload_wire_bytes += m.wire_bytes() as u64;
                upload_bytes += m.len() as u64;
            }
            if m.key.ends_with("/execute") {
                execute_bytes += m.len() as u64;
            }
            if m.key.ends_with("/chunk") {
                let chunk = Chunk::decode(&m.payload, &vehicle_key("rov-1"), "rov-1")
                    .expect("a chunk frame for rov-1");
                *chunk_sends.entry(chunk.index).or_insert(0) += 1;
            }
            link.send(t, Direction::Uplink, m);
        }
        let arrived = link.receive(t, Direction::Uplink);
        step_vehicle(&mut vehicle, &mut sim, &mut link, arrived);
        inbox.extend(
            link.receive(t, Direction::Downlink)
                .into_iter()
                .map(Incoming::Sample),
        );
        if g.command(&exec)
            .is_some_and(|c| c.state >= CommandState::Running)
        {
            return Run {
                uplink_messages: link.uplink.messages - before.0,
                uplink_bytes: link.uplink.bytes - before.1,
                uplink_lost: link.link().stats().uplink.drops.loss,
                upload_wire_bytes,
                upload_bytes,
                execute_bytes,
                running_at: t - t0,
                chunk_sends,
            };
        }
    }
    panic!("the execute never ran: {:?}", g.command(&exec));
}

/// One tick of the vehicle: what arrived in, its replies and status out on the downlink.
fn step_vehicle(
    vehicle: &mut AgentCore,
    sim: &mut Simulation,
    link: &mut SimLink,
    inbox: Vec<Message>,
) {
    let t = sim.time();
    for m in vehicle.step(sim, inbox).messages {
        link.send(t, Direction::Downlink, m);
    }
}

fn without_loss(profile: Profile) -> LinkConfig {
    let mut link = profile.config();
    link.uplink.loss = 0.0;
    link.downlink.loss = 0.0;
    link
}

#[test]
fn a_ground_that_knows_its_link_sends_no_byte_twice_on_any_profile() {
    let skill = learned_skill();
    let chunks = u64::from(chunk_count(skill.skill.len()));
    for profile in Profile::ALL {
        let link = without_loss(profile);
        let r = run(link.clone(), 1, &skill, true);
        println!(
            "{}: {} uplink messages, {} B (upload {} B, {} B on the wire, for a {} B skill; \
             execute {} B), running after {:.2} s",
            profile.name(),
            r.uplink_messages,
            r.uplink_bytes,
            r.upload_bytes,
            r.upload_wire_bytes,
            skill.skill.len(),
            r.execute_bytes,
            r.running_at
        );
        assert_eq!(
            r.uplink_messages,
            2 + chunks,
            "{}: the upload's header, its {chunks} chunks and the execute, once each",
            profile.name()
        );
        assert_eq!(r.uplink_bytes, r.upload_bytes + r.execute_bytes);
        // The upload costs at most 1.2 times the compact skill on the wire (its header, and each
        // chunk's header, tag and framing).
        assert!(
            r.upload_wire_bytes as f64 <= 1.2 * skill.skill.len() as f64,
            "{} B for {} B",
            r.upload_wire_bytes,
            skill.skill.len()
        );
        // Running after the skill's serialisation and two round trips, and 10 %.
        if link.uplink.bandwidth_bps > 0.0 {
            let round_trip = (link.uplink.delay_ms + link.downlink.delay_ms) / 1e3;
            let bound = 1.1
                * (skill.skill.len() as f64 * 8.0 / link.uplink.bandwidth_bps + 2.0 * round_trip);
            assert!(
                r.running_at <= bound,
                "{}: running after {:.2} s, bound {bound:.2} s",
                profile.name(),
                r.running_at
            );
        }
    }
    // The same run on the acoustic modem by a ground that does not know the link: its first
    // timeout (2 s) fires while the upload (about 2.6 s at 9.6 kbit/s) is still on the wire.
    let blind = run(without_loss(Profile::Acoustic), 1, &skill, false);
    println!(
        "acoustic, link unknown: {} uplink messages, {} B, running after {:.2} s",
        blind.uplink_messages, blind.uplink_bytes, blind.running_at
    );
    assert!(
        blind.uplink_messages > 2 + chunks,
        "{} uplink messages, {} B",
        blind.uplink_messages,
        blind.uplink_bytes
    );
}

/// The acoustic modem as it is, 1 % of its 256-byte frames lost: a first use runs on every seed,
/// and what the link lost costs what was lost (a chunk, the header or the execute), not the skill
/// again: uplink bytes at most 1.2 times the compact skill plus the execute, plus what was lost.
#[test]
fn a_first_use_over_the_lossy_acoustic_modem_resends_only_what_was_lost() {
    let skill = learned_skill();
    let mut lossy_runs = 0;
    for seed in 1..=12 {
        let r = run(Profile::Acoustic.config(), seed, &skill, true);
        println!(
            "seed {seed}: {} uplink messages ({} lost), {} B, running after {:.2} s",
            r.uplink_messages, r.uplink_lost, r.uplink_bytes, r.running_at
        );
        let budget = 1.2 * skill.skill.len() as f64 + r.execute_bytes as f64;
        // The largest message a loss makes the ground send again: a chunk frame.
        let per_loss = (CHUNK_DATA_BYTES + 100) as f64;
        assert!(
            r.uplink_bytes as f64 <= budget + r.uplink_lost as f64 * per_loss,
            "seed {seed}: {} B, {} lost",
            r.uplink_bytes,
            r.uplink_lost
        );
        lossy_runs += usize::from(r.uplink_lost > 0);
    }
    println!("{lossy_runs} of 12 runs lost something on the uplink");
}

/// The acoustic modem goes down for 30 s (both ways) while the upload crosses, after its first
/// chunk arrived and was answered: the upload resumes as soon as the vehicle is heard again. The vehicle keeps the
/// chunk it holds, so only what the outage swallowed (the second chunk, the execute, and the
/// repeats sent into the outage) goes again; with the uplink alone down, the statuses keep coming
/// and the doubled timers decide.
#[test]
fn an_upload_cut_by_an_outage_resumes_with_what_the_vehicle_lacks() {
    let skill = learned_skill();
    // The vehicle is reporting from 0 s and the execute leaves at 3 s: its header (about 0.3 s on
    // the wire at 9.6 kbit/s) and first chunk (1.25 s) are through by 4.6 s; the second is not.
    let outage = Outage {
        start_s: 4.6,
        duration_s: 30.0,
    };
    let back = outage.start_s + outage.duration_s - 3.0;
    let mut runs = Vec::new();
    for both_ways in [true, false] {
        let mut link = without_loss(Profile::Acoustic);
        link.uplink.outages = vec![outage];
        if both_ways {
            // Down to the same end, from after the vehicle's answer for the first chunk crossed
            // (the ground cannot know of a chunk whose answer was lost).
            link.downlink.outages = vec![Outage {
                start_s: 7.5,
                duration_s: outage.start_s + outage.duration_s - 7.5,
            }];
        }
        let r = run(link, 1, &skill, true);
        println!(
            "outage {:.1}-{:.1} s {}: {} uplink messages, {} B, chunk sends {:?}, running after \
             {:.2} s ({:.2} s after the link was back)",
            outage.start_s,
            outage.start_s + outage.duration_s,
            if both_ways {
                "both ways"
            } else {
                "uplink only"
            },
            r.uplink_messages,
            r.uplink_bytes,
            r.chunk_sends,
            r.running_at,
            r.running_at - back
        );
        assert_eq!(
            r.chunk_sends.get(&0),
            Some(&1),
            "the chunk the vehicle held before the outage is never sent again: {:?}",
            r.chunk_sends
        );
        assert!(
            r.chunk_sends.get(&1).is_some_and(|n| *n >= 2),
            "{:?}",
            r.chunk_sends
        );
        assert!(r.running_at > back, "running at {:.2} s", r.running_at);
        runs.push(r.running_at - back);
    }
    // Both ways down: the first status after it (1 s of propagation, up to 1.4 s behind another
    // on the wire) sends the chunk and the execute at once; they cross (1.6 s on the wire, 1 s)
    // and the answer comes back (1 s, up to 1.4 s behind a status).
    assert!(
        runs[0] < 8.0,
        "running {:.2} s after the link was back",
        runs[0]
    );
    // The uplink alone down: within the longest timeout (30 s: a doubling timer waits no longer)
    // and a crossing.
    assert!(
        runs[1] < 30.0 + 5.0,
        "running {:.2} s after the link was back",
        runs[1]
    );
}

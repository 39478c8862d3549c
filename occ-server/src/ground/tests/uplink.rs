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
use shared::wire::link::{Direction, LinkConfig, Profile};
use shared::wire::protocol::{chunk_count, LinkHint, CHUNK_DATA_BYTES};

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

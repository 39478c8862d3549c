//! A skill upload arriving in chunks at the vehicle's command handling (`AgentCore`, the code the
//! real agent runs): in any order, with its header lost and sent again, with a chunk sent twice,
//! and with a forged chunk among them. The vehicle says which chunks it holds, caches the skill
//! once the last one is in, and counts what it refused.
#![allow(clippy::unwrap_used)]

use rov_agent::core::{AgentCore, CoreConfig, Message};
use rov_agent::{SimConfig, Simulation};
use shared::learning::demo::DemonstrationSet;
use shared::learning::skill::{learn, LearnParams};
use shared::models::scene::Scene;
use shared::wire::protocol::{AuthKey, Outcome, Reply, ReplyBody, SkillUpload};

const VEHICLE: &str = "rov-1";

fn replies(messages: &[Message]) -> Vec<ReplyBody> {
    messages
        .iter()
        .filter_map(|m| serde_json::from_slice::<Reply>(&m.payload).ok())
        .filter(|r| r.command_id == "u")
        .map(|r| r.body)
        .collect()
}

fn chunks(held: &[u16], header_missing: bool) -> ReplyBody {
    ReplyBody::Chunks {
        held: held.to_vec(),
        header_missing,
    }
}

#[test]
fn an_upload_lands_from_its_chunks_in_any_order_and_its_header_late() {
    let demos = DemonstrationSet::bundled().unwrap();
    let (skill, _) = learn(&demos, &LearnParams::default()).unwrap();
    let upload = SkillUpload::of(&skill).unwrap();
    let key = AuthKey::derive(b"upload test site secret.........", VEHICLE).unwrap();
    let mut sim = Simulation::new(SimConfig::default(), Scene::default(), 1).unwrap();
    let mut core = AgentCore::new(CoreConfig::new(VEHICLE, key.clone()));
    let messages = upload.messages(&key, VEHICLE, "grip", "u", 5);
    assert_eq!(
        messages.len(),
        3,
        "the bundled skill's header and two chunks"
    );
    let (header, first, second) = (&messages[0], &messages[1], &messages[2]);

    // The header was lost: the second chunk arrives alone, then a forged one.
    let out = core.step(&mut sim, vec![second.clone()]);
    assert_eq!(replies(&out.messages), [chunks(&[1], true)]);
    let mut forged = first.clone();
    let n = forged.payload.len();
    forged.payload[n - 1] ^= 1;
    let out = core.step(&mut sim, vec![forged]);
    assert!(replies(&out.messages).is_empty(), "a forger learns nothing");
    assert_eq!(core.gate().counters().rejected_auth, 1);
    // The header, sent again, opens the upload with the chunk that came first.
    let out = core.step(&mut sim, vec![header.clone()]);
    assert_eq!(replies(&out.messages), [chunks(&[1], false)]);
    assert!(!core.has_skill("grip", &upload.sha256));
    // The same chunk again changes nothing and is not answered again.
    let out = core.step(&mut sim, vec![second.clone()]);
    assert!(replies(&out.messages).is_empty());
    // The last chunk: the skill is decoded, checked and cached.
    let out = core.step(&mut sim, vec![first.clone()]);
    assert!(
        matches!(
            &replies(&out.messages)[..],
            [ReplyBody::Result {
                outcome: Outcome::Succeeded,
                ..
            }]
        ),
        "{:?}",
        replies(&out.messages)
    );
    assert!(core.has_skill("grip", &upload.sha256));
    // A header sent again after the end is answered with the result, nothing runs twice.
    let again = upload.messages(&key, VEHICLE, "grip", "u", 9);
    let out = core.step(&mut sim, vec![again[0].clone()]);
    assert!(matches!(
        &replies(&out.messages)[..],
        [ReplyBody::Result {
            outcome: Outcome::Succeeded,
            ..
        }]
    ));
    assert_eq!(core.gate().counters().accepted, 1);
    assert_eq!(core.gate().counters().duplicates, 1);
}

#[test]
fn an_upload_whose_bytes_do_not_match_its_hash_fails_with_the_reason() {
    let demos = DemonstrationSet::bundled().unwrap();
    let (skill, _) = learn(&demos, &LearnParams::default()).unwrap();
    let mut upload = SkillUpload::of(&skill).unwrap();
    upload.sha256 = "0".repeat(64);
    let key = AuthKey::derive(b"upload test site secret.........", VEHICLE).unwrap();
    let mut sim = Simulation::new(SimConfig::default(), Scene::default(), 1).unwrap();
    let mut core = AgentCore::new(CoreConfig::new(VEHICLE, key.clone()));
    let out = core.step(&mut sim, upload.messages(&key, VEHICLE, "grip", "u", 1));
    // All in one tick: the verdict alone.
    let got = replies(&out.messages);
    assert!(
        matches!(&got[..], [ReplyBody::Result { outcome: Outcome::Failed, reason: Some(r), .. }]
            if r.contains("does not match its sha256")),
        "{got:?}"
    );
}

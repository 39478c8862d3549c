//! Supervised autonomy through the vehicle's command handling (`AgentCore`, the code the real agent
//! runs) on the simulated vehicle: a nudge moves a running skill's target without restarting it, a
//! pause holds the arm and stops the deadline, a resume goes on where it stopped; every refusal
//! says why and leaves the skill as it was.
#![allow(clippy::unwrap_used)]

use rov_agent::core::{AgentCore, CoreConfig, Message};
use rov_agent::{SimConfig, Simulation};
use shared::learning::demo::DemonstrationSet;
use shared::learning::skill::{learn, LearnParams};
use shared::models::scene::Scene;
use shared::pose::Pose;
use shared::wire::keys;
use shared::wire::protocol::{
    AuthKey, Command, FinalError, Outcome, Reply, ReplyBody, SignedCommand, SkillUpload, Tolerance,
};

const SECRET: &[u8] = b"supervision test site secret....";
const VEHICLE: &str = "rov-1";

/// One vehicle with the bundled skill uploaded, and every reply it sent (with its sim time).
struct Flight {
    core: AgentCore,
    sim: Simulation,
    key: AuthKey,
    seq: u64,
    sha256: String,
    replies: Vec<(f64, Reply)>,
}

impl Flight {
    fn new(seed: u64) -> Self {
        let demos = DemonstrationSet::bundled().unwrap();
        let (skill, _) = learn(&demos, &LearnParams::default()).unwrap();
        let upload = SkillUpload::of(&skill).unwrap();
        let sha256 = upload.sha256.clone();
        let key = AuthKey::derive(SECRET, VEHICLE).unwrap();
        let sim = Simulation::new(SimConfig::default(), Scene::default(), seed).unwrap();
        let core = AgentCore::new(CoreConfig::new(VEHICLE, key.clone()));
        let mut f = Flight {
            core,
            sim,
            key,
            seq: 1,
            sha256: sha256.clone(),
            replies: Vec::new(),
        };
        for _ in 0..100 {
            f.step();
        }
        f.seq += 1;
        let messages = upload.messages(&f.key, VEHICLE, "grip", "upload", f.seq);
        let out = f.core.step(&mut f.sim, messages);
        f.collect(&out.messages);
        assert_eq!(f.outcome("upload").map(|r| r.0), Some(Outcome::Succeeded));
        f
    }

    fn collect(&mut self, messages: &[Message]) {
        for m in messages {
            if let Ok(r) = serde_json::from_slice::<Reply>(&m.payload) {
                self.replies.push((self.sim.time(), r));
            }
        }
    }

    fn step(&mut self) {
        let out = self.core.step(&mut self.sim, Vec::new());
        self.collect(&out.messages);
    }

    fn send(&mut self, id: &str, command: Command) {
        self.seq += 1;
        let msg = Message::new(
            keys::cmd(VEHICLE, command.kind()),
            SignedCommand::sign(&self.key, VEHICLE, id, self.seq, command).to_bytes(),
        );
        let out = self.core.step(&mut self.sim, vec![msg]);
        self.collect(&out.messages);
    }

    fn execute(&mut self, id: &str, deadline_s: f64) -> f64 {
        let target = self.sim.scene().valve();
        let exec = Command::Execute {
            skill_id: "grip".into(),
            sha256: self.sha256.clone(),
            target,
            tolerance: Tolerance::default(),
            deadline_s,
            upload: None,
            avoid_panels: false,
        };
        let t0 = self.sim.time();
        self.send(id, exec);
        t0
    }

    fn run_for(&mut self, seconds: f64) {
        let until = self.sim.time() + seconds;
        while self.sim.time() < until {
            self.step();
        }
    }

    fn outcome(&self, id: &str) -> Option<(Outcome, Option<FinalError>, Option<String>, f64)> {
        self.replies.iter().find_map(|(t, r)| match &r.body {
            ReplyBody::Result {
                outcome,
                final_error,
                reason,
            } if r.command_id == id => Some((*outcome, *final_error, reason.clone(), *t)),
            _ => None,
        })
    }

    fn run_until_result(
        &mut self,
        id: &str,
        limit_s: f64,
    ) -> (Outcome, Option<FinalError>, Option<String>, f64) {
        let until = self.sim.time() + limit_s;
        while self.sim.time() < until {
            if let Some(r) = self.outcome(id) {
                return r;
            }
            self.step();
        }
        panic!("no result for {id} within {limit_s} s");
    }

    /// The refusal's words, after one command that must be refused at once.
    fn refused(&mut self, id: &str, command: Command) -> String {
        self.send(id, command);
        match self.outcome(id) {
            Some((Outcome::Failed, _, Some(reason), _)) => reason,
            other => panic!("{id}: expected a refusal, got {other:?}"),
        }
    }
}

fn moved(p: &Pose, by: [f64; 3]) -> Pose {
    let mut out = *p;
    for (a, d) in out.position.iter_mut().zip(by) {
        *a += d;
    }
    out
}

/// The valve moves 4 cm east along the panel four seconds into the skill (the operator sees it
/// on the video a link delay later). Without a correction the skill goes to where the valve was
/// and fails; one nudge by the same offset bends the running path and the jaws grip the valve
/// where it is now, inside the task tolerance, even though the nudge was retransmitted once.
#[test]
fn a_valve_moved_mid_run_is_gripped_after_one_nudge() {
    let shift = [0.0, 0.04, 0.0];
    for nudged in [false, true] {
        let mut f = Flight::new(1);
        f.execute("x", 60.0);
        f.run_for(4.0);
        let valve = f.sim.scene().valve();
        f.sim.set_valve(moved(&valve, shift)).unwrap();
        f.run_for(1.0);
        if nudged {
            f.send(
                "n",
                Command::Nudge {
                    command_id: Some("x".into()),
                    offset: shift,
                },
            );
            assert_eq!(f.outcome("n").map(|r| r.0), Some(Outcome::Succeeded));
            // Its verdict was lost, so the ground sends it again: answered again, applied once
            // (twice would put the target 8 cm east and the grip would miss).
            // (`send` signs it under the next sequence number, as a retransmission is.)
            let replies = f.replies.len();
            f.send(
                "n",
                Command::Nudge {
                    command_id: Some("x".into()),
                    offset: shift,
                },
            );
            let again: Vec<&Reply> = f.replies[replies..]
                .iter()
                .map(|(_, r)| r)
                .filter(|r| r.command_id == "n")
                .collect();
            assert_eq!(again.len(), 1, "{again:?}");
            assert!(
                matches!(
                    again[0].body,
                    ReplyBody::Result {
                        outcome: Outcome::Succeeded,
                        ..
                    }
                ),
                "the retransmission is answered with the verdict: {again:?}"
            );
            // Nothing restarted: the skill's progress goes on from where it was.
            let before: Vec<f64> = f
                .replies
                .iter()
                .filter_map(|(_, r)| match r.body {
                    ReplyBody::Progress { progress, .. } if r.command_id == "x" => Some(progress),
                    _ => None,
                })
                .collect();
            assert!(before.last().copied().unwrap_or(0.0) > 0.3, "{before:?}");
        }
        let (outcome, error, reason, _) = f.run_until_result("x", 60.0);
        let error = error.unwrap();
        println!(
            "nudged {nudged}: {outcome:?} {:.2} mm from its target ({reason:?})",
            error.position_m * 1e3
        );
        if nudged {
            assert_eq!(outcome, Outcome::Succeeded, "{reason:?}");
            assert!(error.position_m < 0.004, "{error:?}");
            let target = moved(&valve, shift);
            let ee = f.sim.ee_isometry_world().translation.vector;
            let off = (0..3)
                .map(|a| (ee[a] - target.position[a]).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(off < 0.005, "the jaws are {off} m from the moved valve");
        } else {
            assert_eq!(outcome, Outcome::Failed, "{reason:?}");
        }
    }
}

/// Paused four seconds into a skill for five seconds: the arm holds (relative to the vehicle)
/// within a millimetre, progress stands still and says paused, and the deadline does not count
/// the pause: a deadline 3 s longer than the skill needs is still met after the 5 s pause.
#[test]
fn a_paused_skill_holds_and_resumes_where_it_stopped() {
    // How long the skill takes unpaused, on the same seed.
    let mut plain = Flight::new(2);
    let t0 = plain.execute("x", 60.0);
    let (outcome, _, _, done) = plain.run_until_result("x", 60.0);
    assert_eq!(outcome, Outcome::Succeeded);
    let needed = done - t0;

    let mut f = Flight::new(2);
    let t0 = f.execute("x", needed + 3.0);
    f.run_for(4.0);
    f.send("p", Command::Pause { command_id: None });
    assert_eq!(f.outcome("p").map(|r| r.0), Some(Outcome::Succeeded));
    f.run_for(0.5);
    let held = f.sim.ee_pose_base();
    let paused_from = f.sim.time();
    f.run_for(5.0);
    let drift = (0..3)
        .map(|a| (f.sim.ee_pose_base().position[a] - held.position[a]).powi(2))
        .sum::<f64>()
        .sqrt();
    println!("held within {:.3} mm over 5 s of pause", drift * 1e3);
    assert!(drift < 1e-3, "the arm moved {drift} m while paused");
    let during: Vec<(f64, bool)> = f
        .replies
        .iter()
        .filter(|(t, r)| *t >= paused_from && r.command_id == "x")
        .filter_map(|(_, r)| match r.body {
            ReplyBody::Progress {
                progress, paused, ..
            } => Some((progress, paused)),
            _ => None,
        })
        .collect();
    assert!(during.len() >= 4, "{during:?}");
    assert!(during.iter().all(|(_, p)| *p), "{during:?}");
    assert!(
        during.iter().all(|(p, _)| *p == during[0].0),
        "progress moved while paused: {during:?}"
    );
    // A second pause changes nothing; resume goes on.
    f.send("p2", Command::Pause { command_id: None });
    assert_eq!(f.outcome("p2").map(|r| r.0), Some(Outcome::Succeeded));
    f.send(
        "r",
        Command::Resume {
            command_id: Some("x".into()),
        },
    );
    assert_eq!(f.outcome("r").map(|r| r.0), Some(Outcome::Succeeded));
    let (outcome, error, reason, done) = f.run_until_result("x", 60.0);
    println!(
        "paused 5.5 s: {outcome:?} after {:.1} s (unpaused {needed:.1} s, deadline {:.1} s)",
        done - t0,
        needed + 3.0
    );
    assert_eq!(outcome, Outcome::Succeeded, "{reason:?}");
    assert!(error.unwrap().position_m < 0.004);
    assert!(
        done - t0 > needed + 5.0,
        "the pause did not delay the skill"
    );
    assert!(
        f.replies
            .iter()
            .filter(|(t, r)| *t > paused_from + 5.5 && r.command_id == "x")
            .any(|(_, r)| matches!(r.body, ReplyBody::Progress { paused: false, .. })),
        "progress after the resume does not say running again"
    );
}

/// Supervision that cannot be done is refused with the reason, and the skill goes on unchanged.
#[test]
fn supervision_that_cannot_be_done_is_refused_and_the_skill_goes_on() {
    let mut f = Flight::new(3);
    let none = f.refused(
        "n0",
        Command::Nudge {
            command_id: None,
            offset: [0.0, 0.01, 0.0],
        },
    );
    assert_eq!(none, "no skill is running");
    f.execute("x", 60.0);
    f.run_for(2.0);
    let far = f.refused(
        "n1",
        Command::Nudge {
            command_id: None,
            offset: [0.0, 0.2, 0.0],
        },
    );
    assert!(far.contains("over the 0.1 m allowed"), "{far}");
    let other = f.refused(
        "n2",
        Command::Nudge {
            command_id: Some("y".into()),
            offset: [0.0, 0.01, 0.0],
        },
    );
    assert_eq!(other, "command y is not the running skill (that is x)");
    let not_paused = f.refused("r", Command::Resume { command_id: None });
    assert_eq!(not_paused, "the skill is not paused");
    // Out of reach: a target pushed 10 cm further forward, four times (the arm reaches about
    // 1.1 m to the valve and 1.6 m at most).
    let mut refusal = None;
    for k in 0..6 {
        let id = format!("far{k}");
        f.send(
            &id,
            Command::Nudge {
                command_id: None,
                offset: [0.1, 0.0, 0.0],
            },
        );
        if let Some((Outcome::Failed, _, reason, _)) = f.outcome(&id) {
            refusal = reason;
            break;
        }
    }
    let refusal = refusal.expect("no nudge was refused as out of reach");
    assert!(
        refusal.starts_with("the nudged target is out of reach"),
        "{refusal}"
    );
    // The skill goes on (to the last accepted target) and is not over yet.
    assert!(f.outcome("x").is_none());
}

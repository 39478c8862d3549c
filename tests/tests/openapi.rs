//! The OpenAPI document holds for someone else's client: Schemathesis (Python, property-based)
//! reads `GET /api/v1/openapi.json` from `occ-server` run as a process with its bundled vehicle,
//! sends every operation generated valid and invalid requests for two minutes, and checks every
//! answer: no 5xx, only documented status codes, bodies that match, invalid requests refused, and
//! the operator token enforced where the document says so. Its configuration is
//! `tests/schemathesis.toml`, real ids included, so requests reach the vehicle, the skill and the
//! valve rather than stopping at 404.
//!
//! `positive_data_acceptance` (a request the schema allows must be accepted) is left out: a
//! target can be valid JSON and still out of the arm's reach (422), and a mode change needs the
//! lease (409); no schema says either.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use system_tests::{
    free_port, json, learn_from_the_bundled_demonstrations, occ_server, test_flags, wait,
    wait_listed_alive, workspace_root, Started,
};

const TOKEN: &str = "schemathesis-test-token";
/// Schemathesis's own time budget; the process is killed at twice that.
const FUZZ_SECONDS: u64 = 120;
/// Fixed, so that a failure is reproducible with `st run ... --seed 1`.
const SEED: &str = "1";

#[test]
fn schemathesis_finds_every_answer_as_the_openapi_document_says() {
    let data = std::env::temp_dir().join(format!("occ-openapi-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&data);
    let port = free_port();
    let mut server = occ_server(port);
    test_flags(&mut server, &data, TOKEN, "off");
    let _server = Started::spawn(server, "[occ-server]");
    wait_listed_alive(port, "rov-1", Duration::from_secs(60));
    let skill = learn_from_the_bundled_demonstrations(port, TOKEN);
    let (_, demos) = json(port, "GET", "/api/v1/demonstrations", TOKEN, None);
    let demo = demos[0]["id"]
        .as_str()
        .expect("a demonstration")
        .to_string();

    let python = std::env::var("UDMP_PYTHON").unwrap_or_else(|_| "python3".into());
    let st = std::path::Path::new(&python).with_file_name("st");
    assert!(
        st.exists(),
        "{} is missing: run ./test.sh, which installs tests/requirements.txt",
        st.display()
    );
    let started = Instant::now();
    let mut fuzz = Command::new(&st);
    fuzz.arg("--config-file")
        .arg(workspace_root().join("tests/schemathesis.toml"))
        .arg("run")
        .arg(format!("http://127.0.0.1:{port}/api/v1/openapi.json"))
        .args([
            "--checks",
            "all",
            "--exclude-checks",
            "positive_data_acceptance",
        ])
        .args(["--max-time", &FUZZ_SECONDS.to_string(), "--seed", SEED])
        .arg("--no-color")
        .env("ST_TOKEN", TOKEN)
        .env("ST_SKILL", &skill)
        .env("ST_DEMO", &demo)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut fuzz = Started::spawn(fuzz, "[schemathesis]");
    let status = wait(
        "schemathesis to finish",
        Duration::from_secs(2 * FUZZ_SECONDS + 60),
        || fuzz.child.0.try_wait().ok().flatten(),
    );
    let report: Vec<String> = fuzz.out.try_iter().collect();
    eprintln!("schemathesis ran {:?}", started.elapsed());
    let tested = report
        .iter()
        .find(|l| l.contains("Tested:"))
        .cloned()
        .unwrap_or_default();
    assert!(
        status.success(),
        "schemathesis found failures (its report is above, prefixed [schemathesis])"
    );
    // Every operation of the document was tried, not a subset the runner happened to reach
    // (Schemathesis leaves out the document's own URL).
    let (_, doc) = json(port, "GET", "/api/v1/openapi.json", TOKEN, None);
    let operations: usize = doc["paths"]
        .as_object()
        .expect("paths")
        .iter()
        .filter(|(path, _)| path.as_str() != "/api/v1/openapi.json")
        .map(|(_, methods)| methods.as_object().map_or(0, |m| m.len()))
        .sum();
    assert_eq!(
        tested.split_whitespace().last(),
        Some(operations.to_string().as_str()),
        "{tested:?}"
    );

    // Two minutes of generated requests left the server serving and its store whole: everything
    // listed can be read. (Deletes are part of the run: Schemathesis reuses ids it saw in
    // responses, so the skill learned above may be gone, and rightly.)
    for list in ["/api/v1/skills", "/api/v1/demonstrations"] {
        let (status, listed) = json(port, "GET", list, TOKEN, None);
        assert_eq!(status, 200, "{listed}");
        for entry in listed.as_array().expect("a list") {
            let id = entry["id"].as_str().expect("an id");
            let (status, one) = json(port, "GET", &format!("{list}/{id}"), TOKEN, None);
            assert_eq!(status, 200, "{list} lists {id}, which does not read: {one}");
        }
    }
    let _ = std::fs::remove_dir_all(&data);
}

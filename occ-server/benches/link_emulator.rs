//! Link emulator throughput and timing on loopback, through real zenoh sessions.
//!
//! `cargo bench -p occ-server --bench link_emulator` prints a table: for a small-message stream
//! ground -> emulator -> vehicle at a paced rate (and flat out), the rate forwarded and how late each
//! message reached the vehicle-side subscriber compared with the link model's delivery time.
//! Goal: >= 50,000 messages/s with p99 delivery error < 1 ms.

use occ_server::link_emulator::{EmulatorConfig, LinkEmulator};
use occ_server::zenoh_net::open_peer;
use shared::wire::keys;
use shared::wire::link::{DirectionConfig, LinkConfig};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;
use zenoh::Wait;

struct Row {
    target_rate: Option<f64>,
    sent: usize,
    received: usize,
    forwarded_rate: f64,
    err_p50_ms: f64,
    err_p99_ms: f64,
    err_max_ms: f64,
    fwd_p99_ms: f64,
}

fn q(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

async fn run(target_rate: Option<f64>, n: usize) -> Row {
    let link = DirectionConfig {
        delay_ms: 5.0,
        queue_bytes: 0,
        ..DirectionConfig::direct()
    };
    let emu = LinkEmulator::start(EmulatorConfig {
        vehicle_listen: "tcp/127.0.0.1:0".into(),
        ground_listen: "tcp/127.0.0.1:0".into(),
        link: LinkConfig {
            uplink: link.clone(),
            downlink: link,
            profile: None,
        },
        seed: 1,
        record_deliveries: true,
    })
    .await
    .expect("emulator");
    let ground = open_peer(&["tcp/127.0.0.1:0"], &[emu.ground_endpoint()])
        .await
        .expect("ground");
    let vehicle = open_peer(&["tcp/127.0.0.1:0"], &[emu.vehicle_endpoint()])
        .await
        .expect("vehicle");
    let arrivals: Arc<Mutex<Vec<Instant>>> = Arc::new(Mutex::new(Vec::with_capacity(n)));
    let a = arrivals.clone();
    let key = keys::cmd("bench", "probe");
    let _sub = vehicle
        .declare_subscriber(&key)
        .callback(move |_s: Sample| {
            a.lock()
                .unwrap_or_else(|p| p.into_inner())
                .push(Instant::now())
        })
        .await
        .expect("subscriber");
    tokio::time::sleep(Duration::from_millis(700)).await;
    let start = Instant::now();
    // The sender sleeps until each message is due instead of spinning: a spinning sender would
    // take one of the machine's two cores away from the emulator it is measuring. It wakes at most
    // every 0.2 ms and sends whatever has become due, as a paced real publisher does.
    let sender = {
        let ground = ground.clone();
        let key = key.clone();
        std::thread::spawn(move || {
            let payload = vec![b'x'; 64];
            for i in 0..n {
                if let Some(rate) = target_rate {
                    let due = start + Duration::from_secs_f64(i as f64 / rate);
                    let now = Instant::now();
                    if due > now {
                        std::thread::sleep((due - now).max(Duration::from_micros(200)));
                    }
                }
                ground
                    .put(&key, payload.clone())
                    .congestion_control(CongestionControl::Block)
                    .wait()
                    .expect("put");
            }
        })
    };
    tokio::task::spawn_blocking(move || sender.join().expect("sender thread"))
        .await
        .expect("join");
    let deadline = Instant::now() + Duration::from_secs(20);
    while arrivals.lock().unwrap_or_else(|p| p.into_inner()).len() < n && Instant::now() < deadline
    {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    let got = arrivals.lock().unwrap_or_else(|p| p.into_inner()).clone();
    let log = emu.deliveries();
    let epoch = emu.epoch();
    let mut errors: Vec<f64> = log
        .iter()
        .zip(&got)
        .map(|(d, at)| at.duration_since(epoch).as_secs_f64() - d.deliver_at)
        .collect();
    let mut fwd: Vec<f64> = log.iter().map(|d| d.published_at - d.deliver_at).collect();
    errors.sort_by(f64::total_cmp);
    fwd.sort_by(f64::total_cmp);
    let span = match (got.first(), got.last()) {
        (Some(a), Some(b)) if got.len() > 1 => b.duration_since(*a).as_secs_f64(),
        _ => f64::NAN,
    };
    let row = Row {
        target_rate,
        sent: n,
        received: got.len(),
        forwarded_rate: (got.len().saturating_sub(1)) as f64 / span,
        err_p50_ms: q(&errors, 0.5) * 1e3,
        err_p99_ms: q(&errors, 0.99) * 1e3,
        err_max_ms: errors.last().copied().unwrap_or(f64::NAN) * 1e3,
        fwd_p99_ms: q(&fwd, 0.99) * 1e3,
    };
    drop(_sub);
    let _ = ground.close().await;
    let _ = vehicle.close().await;
    emu.stop().await;
    row
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    // `cargo test --benches` runs bench binaries with `--bench` absent; keep that quick.
    let quick = !std::env::args().any(|a| a == "--bench");
    let n = if quick { 2_000 } else { 200_000 };
    let mut rows = Vec::new();
    for rate in [Some(10_000.0), Some(50_000.0), Some(60_000.0), None] {
        rows.push(run(rate, if rate == Some(10_000.0) { n / 4 } else { n }).await);
    }
    println!(
        "\nlink emulator, 64-byte messages ground -> vehicle, 5 ms link delay, loopback zenoh"
    );
    println!(
        "{:>12} {:>9} {:>9} {:>14} {:>10} {:>10} {:>10} {:>12}",
        "offered/s", "sent", "received", "forwarded/s", "err p50", "err p99", "err max", "fwd p99"
    );
    for r in &rows {
        let offered = r
            .target_rate
            .map_or("flat out".to_string(), |x| format!("{x:.0}"));
        println!(
            "{:>12} {:>9} {:>9} {:>14.0} {:>8.3}ms {:>8.3}ms {:>8.3}ms {:>10.3}ms",
            offered,
            r.sent,
            r.received,
            r.forwarded_rate,
            r.err_p50_ms,
            r.err_p99_ms,
            r.err_max_ms,
            r.fwd_p99_ms
        );
    }
    println!("err = arrival at the vehicle-side subscriber minus the model's delivery time; fwd = emulator publish minus model time");
}

use super::*;

fn cfg(delay_ms: f64, bandwidth_bps: f64) -> DirectionConfig {
    DirectionConfig {
        delay_ms,
        bandwidth_bps,
        ..DirectionConfig::direct()
    }
}

fn drain(link: &mut LinkDirection, until: f64) -> Vec<Delivered> {
    let mut out = Vec::new();
    while let Some(t) = link.next_event_time() {
        if t > until {
            break;
        }
        while let Some(d) = link.poll(t) {
            out.push(d);
        }
    }
    out
}

#[test]
fn delay_and_serialisation_add_up_exactly() {
    // 1000 bytes at 80 kbit/s = 0.1 s on the wire, then 0.25 s of propagation.
    let mut link = LinkDirection::new(cfg(250.0, 80_000.0), 1);
    assert!(link
        .offer(1.0, MsgMeta::new(7, 1000, TrafficClass::Command))
        .is_accepted());
    assert_eq!(link.next_event_time(), Some(1.35));
    assert!(link.poll(1.349).is_none());
    let d = link.poll(1.35).expect("delivered at 1.35 s");
    assert_eq!(d.meta.id, 7);
    assert!((d.deliver_at - 1.35).abs() < 1e-12);
    assert!(link.poll(10.0).is_none());
    assert_eq!(link.stats().messages, 1);
    assert_eq!(link.stats().bytes, 1000);
}

#[test]
fn backlog_queues_behind_the_busy_transmitter() {
    // Ten 1000-byte messages at once on 80 kbit/s: the k-th arrives at (k+1)*0.1 s + delay.
    let mut link = LinkDirection::new(cfg(100.0, 80_000.0), 1);
    for i in 0..10 {
        assert!(link
            .offer(0.0, MsgMeta::new(i, 1000, TrafficClass::Telemetry))
            .is_accepted());
    }
    assert_eq!(
        link.stats().queue_depth,
        9,
        "one message is on the wire, nine wait"
    );
    let out = drain(&mut link, 100.0);
    assert_eq!(out.len(), 10);
    for (k, d) in out.iter().enumerate() {
        assert_eq!(d.meta.id, k as u64);
        let expected = (k as f64 + 1.0) * 0.1 + 0.1;
        assert!(
            (d.deliver_at - expected).abs() < 1e-9,
            "{k}: {} vs {expected}",
            d.deliver_at
        );
    }
    // Delays are 0.2 .. 1.1 s; the histogram's median must sit near 0.6 s (5 % buckets).
    let s = link.stats().delay_ms;
    assert!((s.max - 1100.0).abs() < 1e-6);
    assert!((s.mean - 650.0).abs() < 1e-6);
    assert!(s.p50 >= 600.0 && s.p50 <= 600.0 * 1.05 + 1e-9, "{}", s.p50);
}

#[test]
fn commands_overtake_queued_telemetry_but_not_the_message_on_the_wire() {
    let mut link = LinkDirection::new(cfg(0.0, 8_000.0), 1); // 1 byte per ms
    for i in 0..5 {
        link.offer(0.0, MsgMeta::new(i, 100, TrafficClass::Video));
    }
    link.offer(0.01, MsgMeta::new(99, 10, TrafficClass::Command));
    let out = drain(&mut link, 10.0);
    let ids: Vec<u64> = out.iter().map(|d| d.meta.id).collect();
    assert_eq!(ids, vec![0, 99, 1, 2, 3, 4]);
    assert!((out[1].deliver_at - 0.11).abs() < 1e-9);
}

#[test]
fn a_full_queue_evicts_video_first_then_drops_what_cannot_fit() {
    let mut c = cfg(0.0, 8_000.0);
    c.queue_bytes = 300;
    let mut link = LinkDirection::new(c, 1);
    link.offer(0.0, MsgMeta::new(0, 100, TrafficClass::Video)); // on the wire at once
    for i in 1..=3 {
        assert!(link
            .offer(0.0, MsgMeta::new(i, 100, TrafficClass::Video))
            .is_accepted());
    }
    // Queue holds 300 bytes of video; telemetry evicts the newest video.
    assert_eq!(
        link.offer(0.0, MsgMeta::new(10, 100, TrafficClass::Telemetry)),
        Offer::Accepted { evicted: vec![3] }
    );
    assert_eq!(
        link.offer(0.0, MsgMeta::new(11, 200, TrafficClass::Command)),
        Offer::Accepted {
            evicted: vec![2, 1]
        }
    );
    // Only telemetry and a command are queued; more video has nothing lower to evict.
    assert_eq!(
        link.offer(0.0, MsgMeta::new(4, 10, TrafficClass::Video)),
        Offer::Dropped(DropCause::QueueFull)
    );
    let st = link.stats();
    assert_eq!(st.drops.preempted, 3);
    assert_eq!(st.drops.queue_full, 1);
    let ids: Vec<u64> = drain(&mut link, 10.0).iter().map(|d| d.meta.id).collect();
    assert_eq!(ids, vec![0, 11, 10]);
}

#[test]
fn message_limit_bounds_the_queue_too() {
    let mut c = cfg(0.0, 8_000.0);
    c.queue_bytes = 0;
    c.queue_messages = 2;
    let mut link = LinkDirection::new(c, 1);
    let accepted = (0..5)
        .filter(|i| {
            link.offer(0.0, MsgMeta::new(*i, 10, TrafficClass::Telemetry))
                .is_accepted()
        })
        .count();
    assert_eq!(accepted, 3, "one on the wire plus two queued");
}

#[test]
fn jitter_stays_in_its_band_and_does_not_reorder_unless_asked() {
    let mut c = cfg(100.0, 0.0);
    c.jitter_ms = 20.0;
    let mut link = LinkDirection::new(c.clone(), 3);
    for i in 0..2000 {
        link.offer(
            i as f64 * 0.001,
            MsgMeta::new(i, 10, TrafficClass::Telemetry),
        );
    }
    let out = drain(&mut link, 100.0);
    assert_eq!(out.len(), 2000);
    let mut last = 0.0;
    for d in &out {
        assert!(d.deliver_at >= last, "FIFO link reordered");
        last = d.deliver_at;
        let delay = d.deliver_at - d.offered_at;
        // FIFO only ever stretches a delay, never below delay - jitter.
        assert!(delay >= 0.08 - 1e-12, "{delay}");
    }
    // With reordering the delays are exactly the uniform band, and some arrive out of order.
    c.reorder = true;
    let mut link = LinkDirection::new(c, 3);
    for i in 0..2000 {
        link.offer(
            i as f64 * 0.001,
            MsgMeta::new(i, 10, TrafficClass::Telemetry),
        );
    }
    let out = drain(&mut link, 100.0);
    let mut inversions = 0;
    let mut sum = 0.0;
    for w in out.windows(2) {
        if w[1].meta.id < w[0].meta.id {
            inversions += 1;
        }
    }
    for d in &out {
        let delay = d.deliver_at - d.offered_at;
        assert!((0.08 - 1e-12..=0.12 + 1e-12).contains(&delay), "{delay}");
        sum += delay;
    }
    assert!(inversions > 100, "{inversions}");
    // Mean of U(80, 120) ms over 2000 draws: sd of the mean = 40/sqrt(12)/sqrt(2000) ~ 0.26 ms.
    assert!((sum / 2000.0 - 0.1).abs() < 0.0013, "{}", sum / 2000.0);
}

#[test]
fn bernoulli_loss_matches_its_rate() {
    let mut c = cfg(10.0, 0.0);
    c.loss = 0.2;
    let mut link = LinkDirection::new(c, 42);
    let n = 20_000;
    for i in 0..n {
        link.offer(
            i as f64 * 1e-4,
            MsgMeta::new(i, 10, TrafficClass::Telemetry),
        );
    }
    let delivered = drain(&mut link, 100.0).len() as f64;
    let lost = n as f64 - delivered;
    let sd = (n as f64 * 0.2 * 0.8).sqrt();
    assert!((lost - 0.2 * n as f64).abs() < 4.0 * sd, "lost {lost}");
    assert_eq!(link.stats().drops.loss, lost as u64);
    assert_eq!(link.take_lost().len(), lost as usize);
}

#[test]
fn gilbert_elliott_has_its_stationary_rate_and_bursts() {
    // pi_bad = 0.02 / (0.02 + 0.25) = 0.074; loss only in the bad state; mean burst 4 messages.
    let ge = GilbertElliott {
        p_good_to_bad: 0.02,
        p_bad_to_good: 0.25,
        loss_good: 0.0,
        loss_bad: 1.0,
    };
    let mut c = cfg(0.0, 0.0);
    c.gilbert_elliott = Some(ge);
    let mut link = LinkDirection::new(c, 9);
    let n = 200_000u64;
    for i in 0..n {
        link.offer(
            i as f64 * 1e-5,
            MsgMeta::new(i, 10, TrafficClass::Telemetry),
        );
    }
    let got: Vec<u64> = drain(&mut link, 100.0).iter().map(|d| d.meta.id).collect();
    let rate = 1.0 - got.len() as f64 / n as f64;
    assert!(
        (rate - ge.mean_loss()).abs() < 0.01,
        "{rate} vs {}",
        ge.mean_loss()
    );
    // Mean length of a run of consecutive losses = 1 / p_bad_to_good = 4.
    let mut runs = 0u64;
    let mut lost_total = 0u64;
    let mut prev = None::<u64>;
    for id in got.iter().copied() {
        let gap = id - prev.map_or(0, |p| p + 1);
        if gap > 0 {
            runs += 1;
            lost_total += gap;
        }
        prev = Some(id);
    }
    let mean_burst = lost_total as f64 / runs as f64;
    assert!((mean_burst - 4.0).abs() < 0.3, "{mean_burst}");
}

#[test]
fn outages_lose_unreliable_messages_and_delay_reliable_ones() {
    let mut c = cfg(100.0, 0.0);
    c.outages = vec![Outage {
        start_s: 1.0,
        duration_s: 2.0,
    }];
    let mut link = LinkDirection::new(c, 1);
    link.offer(0.5, MsgMeta::new(1, 10, TrafficClass::Telemetry));
    link.offer(1.5, MsgMeta::new(2, 10, TrafficClass::Telemetry));
    link.offer(1.6, MsgMeta::new(3, 10, TrafficClass::Control).reliable());
    link.offer(3.5, MsgMeta::new(4, 10, TrafficClass::Telemetry));
    let out = drain(&mut link, 100.0);
    let ids: Vec<u64> = out.iter().map(|d| d.meta.id).collect();
    assert_eq!(ids, vec![1, 3, 4]);
    assert!(
        (out[1].deliver_at - 3.1).abs() < 1e-9,
        "{}",
        out[1].deliver_at
    );
    assert_eq!(link.stats().drops.outage, 1);
    // A link set down loses everything until it is up again.
    let mut down = cfg(0.0, 0.0);
    down.up = false;
    link.set_config(10.0, down);
    link.offer(10.0, MsgMeta::new(5, 10, TrafficClass::Command));
    assert!(drain(&mut link, 100.0).is_empty());
    link.set_config(11.0, cfg(0.0, 0.0));
    link.offer(11.0, MsgMeta::new(6, 10, TrafficClass::Command));
    assert_eq!(drain(&mut link, 100.0)[0].meta.id, 6);
}

#[test]
fn reconfiguring_changes_the_rate_of_what_is_still_queued() {
    let mut link = LinkDirection::new(cfg(0.0, 8_000.0), 1);
    for i in 0..3 {
        link.offer(0.0, MsgMeta::new(i, 1000, TrafficClass::Telemetry));
    }
    // At t = 0.5 message 0 is on the wire until 1.0; then the link becomes 10x faster.
    link.set_config(0.5, cfg(0.0, 80_000.0));
    let out = drain(&mut link, 100.0);
    let t: Vec<f64> = out.iter().map(|d| d.deliver_at).collect();
    assert!(
        (t[0] - 1.0).abs() < 1e-9 && (t[1] - 1.1).abs() < 1e-9 && (t[2] - 1.2).abs() < 1e-9,
        "{t:?}"
    );
}

#[test]
fn sustained_throughput_equals_the_bandwidth() {
    let mut c = cfg(5.0, 100_000.0);
    c.queue_bytes = 10_000;
    let mut link = LinkDirection::new(c, 1);
    // Offer twice the capacity for 10 s in 200-byte messages; the queue caps the backlog.
    let mut id = 0;
    let mut t = 0.0;
    let mut delivered = Vec::new();
    while t < 10.0 {
        link.offer(t, MsgMeta::new(id, 200, TrafficClass::Telemetry));
        id += 1;
        t += 200.0 * 8.0 / 200_000.0;
        while let Some(d) = link.poll(t) {
            delivered.push(d);
        }
    }
    let bytes: usize = delivered
        .iter()
        .filter(|d| d.deliver_at > 2.0 && d.deliver_at <= 9.0)
        .map(|d| d.meta.bytes)
        .sum();
    let rate = bytes as f64 * 8.0 / 7.0;
    assert!((rate - 100_000.0).abs() / 100_000.0 < 0.01, "{rate}");
    assert!(link.stats().drops.queue_full > 0);
    assert!((link.stats().bandwidth_in_use_bps - 100_000.0).abs() < 2_000.0);
}

#[test]
fn bad_configuration_is_named() {
    let mut c = DirectionConfig::direct();
    c.loss = 1.5;
    assert_eq!(
        c.validate(),
        Err(LinkConfigError::Probability {
            field: "loss",
            value: 1.5
        })
    );
    c.loss = 0.0;
    c.delay_ms = f64::NAN;
    assert!(c.validate().unwrap_err().to_string().contains("delay_ms"));
    c.delay_ms = 0.0;
    // A jitter band this wide has no uniform distribution; the model once panicked on it.
    c.jitter_ms = 1e308;
    assert_eq!(
        c.validate(),
        Err(LinkConfigError::TooLong {
            field: "jitter_ms",
            value: 1e308,
            max: MAX_DELAY_MS
        })
    );
    c.jitter_ms = MAX_DELAY_MS;
    c.validate().unwrap();
    let mut link = LinkDirection::new(c.clone(), 7);
    assert!(link
        .offer(0.0, MsgMeta::new(1, 100, TrafficClass::Command))
        .is_accepted());
    link.advance_to(1.0);
    let due = link.next_event_time().expect("in flight");
    assert!(due.is_finite() && due <= 2.0 * MAX_DELAY_MS * 1e-3, "{due}");
    assert!(Profile::parse("moon").is_err());
    for p in [
        Profile::Direct,
        Profile::Leo,
        Profile::Geo,
        Profile::Acoustic,
    ] {
        p.config().validate().unwrap();
        assert_eq!(Profile::parse(p.name()).unwrap(), p);
    }
    let geo = LinkConfig::default();
    assert!((250.0..=280.0).contains(&(geo.uplink.delay_ms + geo.uplink.jitter_ms)));
    // The contract's minimal JSON parses.
    let l: DirectionConfig = serde_json::from_str(
        r#"{"delay_ms": 300, "jitter_ms": 5, "bandwidth_bps": 9600, "loss": 0.01}"#,
    )
    .unwrap();
    assert_eq!(l.bandwidth_bps, 9600.0);
    let v = serde_json::to_value(&l).unwrap();
    for k in ["delay_ms", "jitter_ms", "bandwidth_bps", "loss"] {
        assert!(v.get(k).is_some(), "{k}");
    }
}

#[test]
fn a_message_is_lost_with_any_of_its_packets() {
    // 1 % per 256-byte packet: a 1,024-byte message is four packets, lost with probability
    // 1 - 0.99^4 = 3.94 %; a 100-byte one is one packet (1 %).
    let mut c = cfg(0.0, 0.0);
    c.loss = 0.01;
    c.packet_bytes = 256;
    assert_eq!(c.packets(1024), 4);
    assert_eq!(c.packets(1025), 5);
    assert_eq!(c.packets(0), 1);
    let lost_share = |bytes: usize| {
        let mut link = LinkDirection::new(c.clone(), 7);
        let n = 40_000;
        for i in 0..n {
            link.offer(i as f64, MsgMeta::new(i, bytes, TrafficClass::Telemetry));
        }
        drain(&mut link, n as f64 + 1.0);
        link.stats().drops.loss as f64 / n as f64
    };
    let big = lost_share(1024);
    let small = lost_share(100);
    let expected = 1.0 - 0.99f64.powi(4);
    // Binomial standard error at n = 40,000: about 0.1 percentage points.
    assert!((big - expected).abs() < 0.004, "{big} vs {expected}");
    assert!((small - 0.01).abs() < 0.002, "{small}");
}

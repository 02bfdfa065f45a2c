//! Byte-level fault injection (`FaultyLink`), the `--faults` spec and the `[faults]` table, and the
//! board-level fault schedule. Expected values come from the definitions (a binomial fraction, a
//! fixed delay, FIFO order), not from the implementation's own output.
#![allow(clippy::unwrap_used)] // tests may unwrap

use landing_gear_hil::faults::{
    BoardFaultAction, BoardFaultSchedule, BoardFlap, FaultConfig, FaultyLink, PortLink, PortLoss,
    ServoFault,
};

fn pattern(n: usize) -> Vec<u8> {
    (0..n).map(|i| (i * 7 + 3) as u8).collect()
}

fn through(config: &FaultConfig, seed: u64, data: &[u8]) -> (Vec<u8>, FaultyLink) {
    let mut link = FaultyLink::new(config, seed, 0);
    link.send(0, data);
    let mut out = Vec::new();
    link.take_due(u64::MAX, &mut out);
    (out, link)
}

#[test]
fn clean_link_passes_every_byte_unchanged() {
    let data = pattern(10_000);
    let (out, link) = through(&FaultConfig::default(), 1, &data);
    assert_eq!(out, data);
    assert_eq!(link.stats().delivered, 10_000);
}

/// Sends and takes interleaved so the delay line's ring wraps: what comes out is what went in,
/// in order, and a run is taken only once it is due.
#[test]
fn clean_link_keeps_order_across_partial_takes() {
    let mut link = FaultyLink::new(&FaultConfig::default(), 1, 0);
    let data = pattern(3_000);
    let mut out = Vec::new();
    let mut sent = 0;
    for (k, chunk) in data.chunks(37).enumerate() {
        let at = k as u64 * 10;
        link.send(at, chunk);
        sent += chunk.len();
        // Every third round takes what is due 20 us back: some runs stay behind.
        if k % 3 == 2 {
            link.take_due(at - 20, &mut out);
            assert!(out.len() < sent);
            assert_eq!(out, data[..out.len()]);
        }
    }
    link.take_due(u64::MAX, &mut out);
    assert_eq!(out, data);
    assert_eq!(link.pending(), 0);
    assert_eq!(link.stats().offered, 3_000);
    assert_eq!(link.stats().delivered, 3_000);
}

#[test]
fn drop_one_drops_everything() {
    let config = FaultConfig::from_spec("drop=1.0").unwrap();
    let (out, link) = through(&config, 1, &pattern(5_000));
    assert!(out.is_empty());
    assert_eq!(link.stats().dropped, 5_000);
    assert_eq!(link.next_due_us(), None);
}

#[test]
fn drop_fraction_matches_the_probability_and_survivors_keep_order() {
    let n = 200_000;
    let data: Vec<u8> = (0..n).map(|i| (i % 251) as u8).collect();
    let config = FaultConfig::from_spec("drop=0.1").unwrap();
    let (out, link) = through(&config, 7, &data);
    // Binomial(n, 0.1): sd = sqrt(n p q) ~ 134; allow 5 sd.
    let dropped = (n - out.len()) as f64;
    assert!(
        (dropped - 0.1 * n as f64).abs() < 5.0 * (n as f64 * 0.09).sqrt(),
        "dropped {dropped}"
    );
    assert_eq!(link.stats().dropped as usize, n - out.len());
    // Survivors are a subsequence of the input (nothing reordered or altered).
    let mut it = data.iter();
    assert!(out.iter().all(|b| it.any(|d| d == b)));
}

#[test]
fn corruption_changes_the_expected_fraction_and_always_changes_the_byte() {
    let n = 200_000;
    let data = pattern(n);
    let config = FaultConfig::from_spec("corrupt=0.005").unwrap();
    let (out, link) = through(&config, 42, &data);
    assert_eq!(out.len(), n, "corruption never drops");
    let changed = out.iter().zip(&data).filter(|(a, b)| a != b).count();
    assert_eq!(
        changed as u64,
        link.stats().corrupted,
        "every corrupted byte differs from the original"
    );
    // Binomial(n, 0.005): mean 1000, sd ~ 31.5; allow 5 sd.
    assert!((changed as f64 - 1000.0).abs() < 160.0, "changed {changed}");
}

#[test]
fn same_seed_same_faults_other_seed_or_stream_other_faults() {
    let config = FaultConfig::from_spec("drop=0.05,corrupt=0.05").unwrap();
    let data = pattern(20_000);
    let (a, _) = through(&config, 3, &data);
    let (b, _) = through(&config, 3, &data);
    let (c, _) = through(&config, 4, &data);
    assert_eq!(a, b);
    assert_ne!(a, c);
    let mut s1 = FaultyLink::new(&config, 3, 1);
    s1.send(0, &data);
    let mut d = Vec::new();
    s1.take_due(u64::MAX, &mut d);
    assert_ne!(a, d, "streams of one seed are independent");
}

#[test]
fn chunking_does_not_change_the_outcome() {
    // The fault decision is per byte, so how the bytes were split into reads must not matter.
    let config = FaultConfig::from_spec("drop=0.1,corrupt=0.1").unwrap();
    let data = pattern(5_000);
    let (whole, _) = through(&config, 9, &data);
    let mut link = FaultyLink::new(&config, 9, 0);
    for (i, chunk) in data.chunks(13).enumerate() {
        link.send(i as u64, chunk);
    }
    let mut pieces = Vec::new();
    link.take_due(u64::MAX, &mut pieces);
    assert_eq!(whole, pieces);
}

#[test]
fn latency_delays_by_exactly_the_setting_and_keeps_fifo_order() {
    let config = FaultConfig::from_spec("latency_us=200").unwrap();
    let mut link = FaultyLink::new(&config, 0, 0);
    link.send(1_000, b"ab");
    // Sent later but stamped earlier (e.g. a bus reply computed before): must not overtake.
    link.send(900, b"c");
    link.send(1_500, b"d");
    assert_eq!(link.next_due_us(), Some(1_200));
    let mut out = Vec::new();
    link.take_due(1_199, &mut out);
    assert!(out.is_empty());
    link.take_due(1_200, &mut out);
    assert_eq!(out, b"abc");
    link.take_due(1_699, &mut out);
    assert_eq!(out, b"abc");
    link.take_due(1_700, &mut out);
    assert_eq!(out, b"abcd");
    assert_eq!(link.pending(), 0);
}

#[test]
fn spec_parses_every_fault_and_rejects_nonsense() {
    let c = FaultConfig::from_spec(
        "drop=0.01, corrupt=0.005,latency_us=200,echo,silent=3+5@1.5s,overload=5,telemetry_loss=0.1,board_flap=2s/500ms,seed=9",
    )
    .unwrap();
    assert_eq!(
        c.silent,
        vec![
            ServoFault { id: 3, from_us: 0 },
            ServoFault {
                id: 5,
                from_us: 1_500_000
            }
        ]
    );
    assert_eq!(c.overload, vec![ServoFault { id: 5, from_us: 0 }]);
    assert_eq!(
        c.board_flap,
        Some(BoardFlap {
            up_us: 2_000_000,
            down_us: 500_000
        })
    );
    assert_eq!(c.seed, Some(9));
    assert!(c.echo && c.has_byte_faults() && !c.is_clean());
    assert!(FaultConfig::from_spec("").unwrap().is_clean());
    assert!(!FaultConfig::from_spec("echo=false").unwrap().echo);

    for (bad, needle) in [
        ("drop=1.5", "outside 0..=1"),
        ("drop=", "missing value"),
        ("corrupt=lots", "not a number"),
        ("latency_us=-3", "whole number"),
        ("silent=300", "not a servo ID"),
        ("board_flap=2s", "UP/DOWN"),
        ("board_flap=0s/1s", "positive"),
        ("jitter=1", "unknown fault"),
    ] {
        let err = FaultConfig::from_spec(bad).unwrap_err();
        assert!(err.to_string().contains(needle), "{bad}: {err}");
        assert!(
            err.to_string().contains(bad.split(',').next().unwrap()),
            "error names the item: {err}"
        );
    }
}

#[test]
fn port_loss_spec_names_a_link_and_a_simulated_time() {
    for (spec, link, at_us) in [
        ("port_loss=bus@2s", PortLink::Bus, 2_000_000),
        ("port_loss=telemetry@1.5s", PortLink::Telemetry, 1_500_000),
        ("port_loss=single@250ms", PortLink::Single, 250_000),
        ("port_loss = bus @ 200us", PortLink::Bus, 200),
        ("port_loss=telemetry", PortLink::Telemetry, 0),
    ] {
        let c = FaultConfig::from_spec(spec).unwrap();
        assert_eq!(c.port_loss, Some(PortLoss { link, at_us }), "{spec}");
        assert!(!c.is_clean() && !c.has_byte_faults(), "{spec}");
    }
    // Combined with the other faults; a later item replaces an earlier one (a scalar key).
    let c =
        FaultConfig::from_spec("drop=0.01,port_loss=bus@1s,seed=3,port_loss=single@2s").unwrap();
    assert_eq!(
        c.port_loss,
        Some(PortLoss {
            link: PortLink::Single,
            at_us: 2_000_000
        })
    );
    assert_eq!((c.drop, c.seed), (0.01, Some(3)));
    // Over a scenario table.
    let mut t: FaultConfig = toml::from_str("port_loss = \"telemetry@3s\"\n").unwrap();
    t.apply_spec("port_loss=bus@500ms").unwrap();
    assert_eq!(
        t.port_loss,
        Some(PortLoss {
            link: PortLink::Bus,
            at_us: 500_000
        })
    );

    for (bad, needle) in [
        ("port_loss=usb@2s", "not a link"),
        ("port_loss=bus@soon", "not a duration"),
        ("port_loss=bus@-1s", "non-negative"),
        ("port_loss=", "missing value"),
        ("port_loss", "missing value"),
    ] {
        let err = FaultConfig::from_spec(bad).unwrap_err();
        assert!(err.to_string().contains(needle), "{bad}: {err}");
        assert!(err.to_string().contains(bad), "error names the item: {err}");
    }
    let err = FaultConfig::from_spec("port_lost=bus@1s").unwrap_err();
    assert!(
        err.to_string().contains("port_loss"),
        "the unknown-fault message lists port_loss: {err}"
    );
}

#[test]
fn port_loss_toml_is_a_link_at_time_string() {
    let c: FaultConfig = toml::from_str("port_loss = \"bus@2s\"\n").unwrap();
    assert_eq!(
        c.port_loss,
        Some(PortLoss {
            link: PortLink::Bus,
            at_us: 2_000_000
        })
    );
    let err = toml::from_str::<FaultConfig>("\nport_loss = \"serial@2s\"\n").unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("not a link") && msg.contains("line 2"),
        "{msg}"
    );
    assert!(toml::from_str::<FaultConfig>("port_loss = 2").is_err());
    assert_eq!(
        "telemetry@1.5s".parse::<PortLoss>().unwrap().to_string(),
        "telemetry@1500000us"
    );
    assert_eq!(PortLink::Single.to_string(), "single");
}

#[test]
fn spec_applies_over_a_scenario_table() {
    let mut c: FaultConfig = toml::from_str("drop = 0.2\nsilent = [1]\n").unwrap();
    c.apply_spec("drop=0.0,silent=2").unwrap();
    assert_eq!(c.drop, 0.0);
    assert_eq!(c.silent.iter().map(|f| f.id).collect::<Vec<_>>(), [1, 2]);
}

#[test]
fn toml_table_accepts_the_documented_forms() {
    let c: FaultConfig = toml::from_str(
        r#"
drop = 0.01
corrupt = 0.001
latency_us = 300
echo = true
silent = [3, "5@2s"]
overload = ["7@250ms"]
telemetry_loss = 0.2
board_flap = "2s/1s"
seed = 11
"#,
    )
    .unwrap();
    assert_eq!(
        c.silent,
        vec![
            ServoFault { id: 3, from_us: 0 },
            ServoFault {
                id: 5,
                from_us: 2_000_000
            }
        ]
    );
    assert_eq!(
        c.overload,
        vec![ServoFault {
            id: 7,
            from_us: 250_000
        }]
    );
    assert_eq!(
        c.board_flap,
        Some(BoardFlap {
            up_us: 2_000_000,
            down_us: 1_000_000
        })
    );
    assert_eq!(
        toml::from_str::<FaultConfig>("").unwrap(),
        FaultConfig::default()
    );
}

#[test]
fn toml_errors_name_the_field_and_line() {
    let err = toml::from_str::<FaultConfig>("echo = true\ndorp = 0.1\n").unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("dorp") && msg.contains("line 2"), "{msg}");
    let err = toml::from_str::<FaultConfig>("\n\ndrop = 2.0\n").unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("outside 0..=1") && msg.contains("line 3"),
        "{msg}"
    );
    let err = toml::from_str::<FaultConfig>("silent = [\"x@1s\"]").unwrap_err();
    assert!(err.to_string().contains("not a servo ID"), "{err}");
}

#[test]
fn effective_seed_prefers_the_configured_one() {
    let c = FaultConfig::from_spec("seed=5").unwrap();
    assert_eq!(c.effective_seed(1), 5);
    let d = FaultConfig::default();
    assert_eq!(d.effective_seed(1), d.effective_seed(1));
    assert_ne!(d.effective_seed(1), d.effective_seed(2));
}

fn poll_all(s: &mut BoardFaultSchedule, times: &[u64]) -> Vec<(u64, BoardFaultAction)> {
    let mut log = Vec::new();
    let mut out = Vec::new();
    for &t in times {
        out.clear();
        s.poll(t, &mut out);
        log.extend(out.iter().map(|a| (t, *a)));
    }
    log
}

#[test]
fn schedule_reports_each_change_once_at_its_time() {
    let c = FaultConfig::from_spec("silent=3@1s,overload=5,telemetry_loss=0.25,board_flap=2s/1s")
        .unwrap();
    let mut s = BoardFaultSchedule::new(&c);
    let times: Vec<u64> = (0..=70).map(|i| i * 100_000).collect(); // 0 .. 7 s every 0.1 s
    let log = poll_all(&mut s, &times);
    use BoardFaultAction::*;
    assert_eq!(
        log,
        vec![
            (0, SetTelemetryLoss(0.25)),
            (
                0,
                SetOverload {
                    id: 5,
                    overload: true
                }
            ),
            (
                1_000_000,
                SetSilent {
                    id: 3,
                    silent: true
                }
            ),
            (2_000_000, SetBoardPresent(false)),
            (3_000_000, SetBoardPresent(true)),
            (5_000_000, SetBoardPresent(false)),
            (6_000_000, SetBoardPresent(true)),
        ]
    );
    assert!(!s.board_present_at(2_999_999) && s.board_present_at(3_000_000));
}

#[test]
fn schedule_next_change_points_at_the_next_edge() {
    let c = FaultConfig::from_spec("silent=3@1500ms,board_flap=2s/1s").unwrap();
    let s = BoardFaultSchedule::new(&c);
    assert_eq!(s.next_change_after(0), Some(1_500_000));
    assert_eq!(s.next_change_after(1_600_000), Some(2_000_000));
    assert_eq!(s.next_change_after(2_000_000), Some(3_000_000));
    assert!(BoardFaultSchedule::new(&FaultConfig::default()).is_empty());
}

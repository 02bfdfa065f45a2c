//! Recording round trip: a synthetic landing written by the `Recorder`, read back with the
//! mcap crate's own reader (not the project's scanner), checked against what was written and
//! against each channel's JSON Schema; then `info` on the same file.
#![allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap

#[path = "record_support/mod.rs"]
mod support;

use std::collections::{BTreeMap, BTreeSet};

use landing_gear::record::schema::validate;
use landing_gear::record::{
    info, messages, BusDir, BusPacket, ControllerState, Estimate, Event, EventKind, Goals,
    InfoArgs, LinkHealth, Present, RecordMessage, RecorderOptions, SimTruth, Stamp, TelemetryRaw,
};
use serde_json::Value;

#[test]
fn landing_reads_back_with_the_mcap_crate_reader() {
    let dir = support::scratch("roundtrip");
    let path = dir.join("landing.mcap");
    let exp = support::write_landing(&path, RecorderOptions::default(), true);
    let bytes = std::fs::read(&path).unwrap();

    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let specs: BTreeMap<&str, messages::ChannelSpec> = messages::channels()
        .into_iter()
        .map(|s| (s.topic, s))
        .collect();
    let mut last_log = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.as_str();
        *counts.entry(topic.to_owned()).or_default() += 1;
        assert_eq!(m.channel.message_encoding, "json");
        let schema = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema");
        let spec = &specs[topic];
        assert_eq!(schema.name, spec.schema_name);
        let file_schema: Value = serde_json::from_slice(&schema.data).unwrap();
        assert_eq!(file_schema, spec.schema, "{topic}: schema in the file");
        let payload: Value = serde_json::from_slice(&m.data).unwrap();
        validate(&spec.schema, &payload).unwrap_or_else(|e| panic!("{topic}: {e}"));
        // Both clocks: log_time is the host time in the payload; publish_time the board time.
        assert_eq!(
            payload["host_time_ns"].as_u64(),
            Some(m.log_time),
            "{topic}"
        );
        match payload["board_time_us"].as_u64() {
            Some(us) => assert_eq!(m.publish_time, us * 1000, "{topic}"),
            None => assert_eq!(m.publish_time, m.log_time, "{topic}"),
        }
        last_log = last_log.max(m.log_time);
    }
    assert_eq!(counts, exp.counts);
    let names: BTreeSet<&str> = counts.keys().map(String::as_str).collect();
    let all: BTreeSet<&str> = specs.keys().copied().collect();
    assert_eq!(names, all, "a simulator recording uses every channel");
    assert_eq!(last_log, exp.last_host_ns);

    // The summary written by finish() agrees with the data.
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("finished file has a summary");
    let stats = summary.stats.unwrap();
    assert_eq!(stats.message_count, exp.counts.values().sum::<u64>());
    // Small chunks: one per flush interval (0.5 s) at most, plus size-triggered ones.
    assert!(summary.chunk_indexes.len() >= (support::DURATION / 0.5) as usize - 1);
    let meta: BTreeSet<&str> = summary
        .metadata_indexes
        .iter()
        .map(|m| m.name.as_str())
        .collect();
    assert_eq!(meta, BTreeSet::from(["test", "config", "eeprom"]));
    let test_index = summary
        .metadata_indexes
        .iter()
        .find(|m| m.name == "test")
        .unwrap();
    let test = mcap::read::metadata(&bytes, test_index).unwrap();
    assert_eq!(test.metadata["test_name"], "Slope landing 20°");
    assert_eq!(
        test.metadata["software_version"],
        format!("landing-gear {}", env!("CARGO_PKG_VERSION"))
    );
}

#[test]
fn info_lists_channels_events_and_health() {
    let dir = support::scratch("info");
    let path = dir.join("landing.mcap");
    let exp = support::write_landing(&path, RecorderOptions::default(), false);
    let mut out = Vec::new();
    let fi = info::run_info_to(
        &InfoArgs {
            input: path.clone(),
        },
        &mut out,
    )
    .unwrap();
    let text = String::from_utf8(out).unwrap();

    assert!(fi.complete);
    assert_eq!(fi.test_field("test_name"), "Slope landing 20°");
    let counts: BTreeMap<String, u64> = fi
        .channels
        .iter()
        .map(|(k, c)| (k.clone(), c.messages))
        .collect();
    assert_eq!(counts, exp.counts);
    assert!(!fi.channels.contains_key(SimTruth::TOPIC));
    let span = (exp.last_host_ns - support::HOST_T0_NS) as f64 * 1e-9;
    assert!((fi.duration_s() - span).abs() < 1e-9, "{}", fi.duration_s());
    assert!((span - 13.98).abs() < 1e-3);
    let got: Vec<(EventKind, Option<u8>)> = fi.events.iter().map(|e| (e.kind, e.leg)).collect();
    let want: Vec<(EventKind, Option<u8>)> = exp.events.iter().map(|e| (e.0, e.1)).collect();
    assert_eq!(got, want);
    // Touchdown order of the slope test: RB, RF, LB, LF.
    assert_eq!(
        &got[..4].iter().map(|e| e.1.unwrap()).collect::<Vec<_>>(),
        &[3, 1, 2, 0]
    );
    let health = fi.last_health.unwrap();
    assert_eq!(health.cycles, 651);

    for needle in [
        "state:      complete",
        "test:       Slope landing 20°",
        "/telemetry/raw",
        "touchdown RB",
        "all legs down",
        "bus:       5859 requests, 5208 replies",
    ] {
        assert!(text.contains(needle), "missing {needle:?} in:\n{text}");
    }
}

fn keys(v: &Value) -> BTreeSet<String> {
    v.as_object().unwrap().keys().cloned().collect()
}

fn required(schema: &Value) -> BTreeSet<String> {
    schema["required"]
        .as_array()
        .unwrap()
        .iter()
        .map(|k| k.as_str().unwrap().to_owned())
        .collect()
}

/// Serialises `m`, checks it validates, that its keys are exactly the schema's required keys
/// and that removing any key or adding one is caught.
fn check<M: RecordMessage>(m: &M) {
    let v = serde_json::to_value(m).unwrap();
    let schema = M::schema();
    validate(&schema, &v).unwrap_or_else(|e| panic!("{}: {e}", M::TOPIC));
    assert_eq!(keys(&v), required(&schema), "{}", M::TOPIC);
    assert_eq!(keys(&v), keys(&schema["properties"]), "{}", M::TOPIC);
    for k in keys(&v) {
        let mut w = v.clone();
        w.as_object_mut().unwrap().remove(&k);
        assert!(
            validate(&schema, &w).is_err(),
            "{}: missing {k} accepted",
            M::TOPIC
        );
    }
    let mut w = v.clone();
    w.as_object_mut()
        .unwrap()
        .insert("bogus".into(), Value::from(1));
    assert!(validate(&schema, &w).is_err());
    assert_eq!(
        schema["$schema"],
        "https://json-schema.org/draft/2020-12/schema"
    );
}

#[test]
fn every_message_type_validates_against_its_schema() {
    let s = Stamp::new(1_700_000_000_123_456_789, 4_294_967_296 + 12);
    let h = Stamp::host(1_700_000_000_123_456_789);
    check(&TelemetryRaw {
        stamp: s,
        seq: 65535,
        accel: [i16::MIN, 0, i16::MAX],
        fsr: [4095; 4],
        range_status: 0x0F,
        flags: 0x1F,
        ..TelemetryRaw::default()
    });
    check(&Estimate {
        stamp: s,
        roll_rad: 0.01,
        pitch_rad: f64::NAN,
        fsr_filtered: [1.0; 4],
        range_filtered_mm: None,
    });
    check(&Estimate {
        stamp: h,
        range_filtered_mm: Some(512.5),
        ..Estimate::default()
    });
    check(&ControllerState {
        stamp: s,
        touched: [true, false, true, false],
        ..ControllerState::default()
    });
    check(&Goals {
        stamp: h,
        ticks: [1023, 0, 512, 819, 205, 1, 2, 3],
        rad: [0.5; 8],
    });
    check(&Present {
        stamp: h,
        read_mask: 0b1011_1111,
        hip_foot_m: [0.096; 4],
        ..Present::default()
    });
    check(&BusPacket::new(
        h,
        BusDir::Tx,
        &[0xFF, 0xFF, 0x01, 0x05, 0x03, 0x0C, 0x64, 0xAA, 0xDC],
    ));
    check(&BusPacket::new(h, BusDir::Rx, &[0x12]));
    check(&Event::touchdown(s, 3));
    check(&Event::alarm(h, 7, 0x24));
    check(&Event::new(
        h,
        EventKind::TelemetrySilent,
        "no telemetry for 200 ms",
    ));
    check(&LinkHealth {
        stamp: h,
        bus_timeouts: 3,
        board_tx_overruns: Some(2),
        ..LinkHealth::default()
    });
    check(&SimTruth {
        stamp: s,
        body_contact: true,
        ..SimTruth::default()
    });

    // Every enum value the Rust side can produce is in the schema's enum, and vice versa.
    let stage_names: Vec<Value> = ControllerState::schema()["properties"]["stage"]["enum"]
        .as_array()
        .unwrap()
        .clone();
    // The recorded stage is the controller's own type, under its own variant names.
    for (st, name) in [
        (landing_gear::controller::Stage::Flight, "flight"),
        (landing_gear::controller::Stage::Approach, "approach"),
        (landing_gear::controller::Stage::Landing1, "landing1"),
        (landing_gear::controller::Stage::Landing2, "landing2"),
        (landing_gear::controller::Stage::Locked, "locked"),
    ] {
        let state = ControllerState {
            stage: st,
            ..ControllerState::default()
        };
        let json = serde_json::to_value(state).unwrap();
        assert_eq!(json["stage"], name);
        assert!(stage_names.contains(&json["stage"]));
        let back: ControllerState = serde_json::from_value(json).unwrap();
        assert_eq!(back.stage, st);
    }
    assert_eq!(stage_names.len(), 5);
    // Recordings written before the recorder used the controller's names still read.
    for (old, st) in [
        ("armed", landing_gear::controller::Stage::Approach),
        ("touchdown", landing_gear::controller::Stage::Landing1),
        ("leveling", landing_gear::controller::Stage::Landing2),
    ] {
        let mut json = serde_json::to_value(ControllerState::default()).unwrap();
        json["stage"] = Value::from(old);
        let back: ControllerState = serde_json::from_value(json).unwrap();
        assert_eq!(back.stage, st);
    }
    let mut json = serde_json::to_value(ControllerState::default()).unwrap();
    json["stage"] = Value::from("hovering");
    assert!(serde_json::from_value::<ControllerState>(json).is_err());
    let kinds = Event::schema()["properties"]["kind"]["enum"]
        .as_array()
        .unwrap()
        .clone();
    for k in [
        EventKind::Touchdown,
        EventKind::AllDown,
        EventKind::Lock,
        EventKind::Reset,
        EventKind::Fault,
        EventKind::Alarm,
        EventKind::TelemetrySilent,
        EventKind::TelemetryBack,
        EventKind::ServoBack,
        EventKind::Hold,
        EventKind::Resume,
        EventKind::Tipped,
        EventKind::LegSaturated,
        EventKind::Overrun,
        EventKind::Stage,
    ] {
        assert!(kinds.contains(&serde_json::to_value(k).unwrap()));
    }
    assert_eq!(kinds.len(), 15);
    assert_eq!(kinds.len(), EventKind::NAMES.len());
    // And the message types read back from their JSON.
    let e = Event::alarm(h, 7, 0x24);
    assert_eq!(
        serde_json::from_value::<Event>(serde_json::to_value(&e).unwrap()).unwrap(),
        e
    );
    assert_eq!(e.text, "alarm id=7 bits=0x24 (overheating, overload)");
}

#[test]
fn the_recorder_can_move_to_a_writer_thread() {
    fn is_send<T: Send>() {}
    is_send::<landing_gear::record::Recorder>();
}

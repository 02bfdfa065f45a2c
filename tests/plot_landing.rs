//! `plot`: the four-panel figure of a synthetic landing. Checks the series and marks read from
//! the file, that each panel of the rendered bitmap is drawn (its series colours present in its
//! own rows, not just white and grid), and that the PNG and SVG files are what they claim.
#![allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap

#[path = "record_support/mod.rs"]
mod support;

use landing_gear::record::plot::{self, panel_rows, render_rgb};
use landing_gear::record::{PlotArgs, RecordError, RecorderOptions};

const BLUE: [u8; 3] = [0, 114, 189];
const ORANGE: [u8; 3] = [217, 83, 25];
const YELLOW: [u8; 3] = [237, 177, 32];
const PURPLE: [u8; 3] = [126, 47, 142];
const GREEN: [u8; 3] = [0, 128, 0];
const RED: [u8; 3] = [200, 0, 0];

fn count(buf: &[u8], width: u32, rows: std::ops::Range<u32>, colour: [u8; 3]) -> usize {
    let row_bytes = width as usize * 3;
    buf[rows.start as usize * row_bytes..rows.end as usize * row_bytes]
        .chunks_exact(3)
        .filter(|p| *p == colour)
        .count()
}

fn distinct(buf: &[u8], width: u32, rows: std::ops::Range<u32>) -> usize {
    let row_bytes = width as usize * 3;
    let mut set = std::collections::HashSet::new();
    for p in buf[rows.start as usize * row_bytes..rows.end as usize * row_bytes].chunks_exact(3) {
        set.insert([p[0], p[1], p[2]]);
    }
    set.len()
}

#[test]
fn landing_plot_has_four_drawn_panels_and_the_marks() {
    let dir = support::scratch("plot");
    let path = dir.join("landing.mcap");
    let exp = support::write_landing(&path, RecorderOptions::default(), false);
    let d = plot::load(&path).unwrap();
    assert_eq!(d.title, "Slope landing 20°");
    assert!(d.subtitle.contains("20° slope"));
    assert_eq!(d.range_mm.len(), 700);
    assert_eq!(d.roll_deg.len(), 700);
    assert!(d.fsr.iter().all(|s| s.len() == 700));
    assert!(d.hip_foot_mm.iter().all(|s| s.len() == 700));
    // The marks are the event times (events are stamped 1 µs after their cycle).
    let near = |a: Option<f64>, b: f64| (a.unwrap() - b - 1e-6).abs() < 1e-9;
    let when = |i: usize| exp.events[i].2;
    assert!(
        near(d.first_touchdown_s, when(0)),
        "{:?}",
        d.first_touchdown_s
    );
    assert!(near(d.all_down_s, when(4)), "{:?}", d.all_down_s);
    assert!(near(d.lock_s, when(5)), "{:?}", d.lock_s);
    assert!((when(0) - 8.3).abs() < 0.021 && (when(5) - support::LOCK).abs() < 0.021);
    assert_eq!((d.fsr_threshold, d.fsr_setpoint), (300.0, 400.0));
    // Hip-foot from encoders, mm: retracted 35 mm, landing pose 96 mm.
    assert!((d.hip_foot_mm[0][0].1 - 35.0).abs() < 1e-9);
    assert!((d.hip_foot_mm[0][400].1 - 96.0).abs() < 0.5);

    let (w, h) = (1200, 1500);
    let buf = render_rgb(&d, (w, h)).unwrap();
    let rows = panel_rows(w, h);
    let header = 0..rows[0].start;
    assert!(distinct(&buf, w, header) > 10, "title drawn");
    // Panel 1: distance in blue.
    assert!(count(&buf, w, rows[0].clone(), BLUE) > 1500);
    // Panel 2: roll blue, pitch orange, and the marks (dark grey) present.
    assert!(count(&buf, w, rows[1].clone(), BLUE) > 1000);
    assert!(count(&buf, w, rows[1].clone(), ORANGE) > 1000);
    assert!(count(&buf, w, rows[1].clone(), [40, 40, 40]) > 200);
    // Panel 3: all four legs, set-point (green) and threshold (red) lines.
    for c in [BLUE, ORANGE, YELLOW, PURPLE, GREEN, RED] {
        assert!(
            count(&buf, w, rows[2].clone(), c) > 300,
            "FSR panel colour {c:?}"
        );
    }
    // Panel 4: all four legs.
    for c in [BLUE, ORANGE, YELLOW, PURPLE] {
        assert!(
            count(&buf, w, rows[3].clone(), c) > 300,
            "hip-foot panel colour {c:?}"
        );
    }
    // None of the series colours leak into the wrong panel (FSR colours only in 3 and 4).
    assert_eq!(count(&buf, w, rows[0].clone(), PURPLE), 0);
    assert_eq!(count(&buf, w, rows[0].clone(), RED), 0);

    // The files: a real PNG of the requested size, and an SVG with the title.
    let png = dir.join("landing.png");
    let mut out = Vec::new();
    let args = PlotArgs {
        input: path.clone(),
        output: png.clone(),
        width: w,
        height: h,
        fsr_threshold: None,
        fsr_setpoint: None,
    };
    plot::run_plot_to(&args, &mut out).unwrap();
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(&bytes[12..16], b"IHDR");
    assert_eq!(u32::from_be_bytes(bytes[16..20].try_into().unwrap()), w);
    assert_eq!(u32::from_be_bytes(bytes[20..24].try_into().unwrap()), h);
    assert!(bytes.len() > 40_000, "{} bytes", bytes.len());

    let svg = dir.join("landing.svg");
    plot::run_plot_to(
        &PlotArgs {
            output: svg.clone(),
            ..args.clone()
        },
        &mut out,
    )
    .unwrap();
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg"));
    assert!(text.contains("Slope landing 20°"));
    assert!(text.contains("Time (s)") && text.contains("Distance (mm)"));
    assert!(text.matches("<polyline").count() >= 11, "11 series");

    let err = plot::run_plot_to(
        &PlotArgs {
            output: dir.join("x.jpg"),
            ..args
        },
        &mut out,
    )
    .unwrap_err();
    assert!(matches!(err, RecordError::BadOutput { .. }));
}

#[test]
fn an_empty_recording_has_nothing_to_plot() {
    let dir = support::scratch("plot-empty");
    let path = dir.join("empty.mcap");
    let rec = landing_gear::record::Recorder::create(
        &path,
        &landing_gear::record::TestInfo::new("empty"),
        RecorderOptions::default(),
    )
    .unwrap();
    rec.finish().unwrap();
    let err = plot::load(&path).unwrap_err();
    assert!(matches!(err, RecordError::NoData { .. }), "{err}");
    assert!(err.to_string().contains("empty.mcap"));
}

/// Lands `scenario` over the memory wire with `--record`, plots the file to SVG with
/// `landing-gear plot` and returns the SVG's text lines (plotters writes each text on a line
/// of its own, so a legend entry is a whole line).
fn land_and_plot_svg(dir: &support::Scratch, name: &str, scenario: &str) -> Vec<String> {
    const BIN: &str = env!("CARGO_BIN_EXE_landing-gear");
    let mcap = dir.join(format!("{name}.mcap"));
    let svg = dir.join(format!("{name}.svg"));
    let land = std::process::Command::new(BIN)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "land",
            "--wire",
            "memory",
            "--scenario",
            scenario,
            "--record",
        ])
        .arg(&mcap)
        .output()
        .unwrap();
    assert!(
        land.status.success(),
        "land {scenario}: {}",
        String::from_utf8_lossy(&land.stderr)
    );
    let plot = std::process::Command::new(BIN)
        .arg("plot")
        .arg(&mcap)
        .arg("-o")
        .arg(&svg)
        .output()
        .unwrap();
    assert!(
        plot.status.success(),
        "plot {scenario}: {}",
        String::from_utf8_lossy(&plot.stderr)
    );
    std::fs::read_to_string(&svg)
        .unwrap()
        .lines()
        .map(|l| l.trim().to_owned())
        .collect()
}

#[test]
fn a_two_legged_recording_plots_only_lf_and_rf() {
    let dir = support::scratch("plot-legs");
    let has = |lines: &[String], text: &str| lines.iter().any(|l| l == text);

    // The planar gear's recorded config says `legs = 2`: LF and RF in both leg panels' legends,
    // no LB or RB anywhere.
    let planar = land_and_plot_svg(&dir, "planar", "config/scenarios/planar_step11.toml");
    for text in ["FSR LF", "FSR RF", "LF", "RF"] {
        assert!(has(&planar, text), "planar SVG lacks {text:?}");
    }
    for text in ["FSR LB", "FSR RB", "LB", "RB"] {
        assert!(!has(&planar, text), "planar SVG draws absent leg {text:?}");
    }
    let d = plot::load(&dir.join("planar.mcap")).unwrap();
    assert_eq!(d.absent_legs, [false, false, true, true]);
    assert!(d.fsr[2].is_empty() && d.hip_foot_mm[3].is_empty());
    assert!(!d.fsr[0].is_empty() && !d.hip_foot_mm[1].is_empty());

    // A four-legged landing keeps all four.
    let four = land_and_plot_svg(&dir, "flat", "flat");
    for leg in ["LF", "RF", "LB", "RB"] {
        assert!(
            has(&four, &format!("FSR {leg}")),
            "flat SVG lacks FSR {leg}"
        );
        assert!(has(&four, leg), "flat SVG lacks {leg}");
    }
    assert_eq!(
        plot::load(&dir.join("flat.mcap")).unwrap().absent_legs,
        [false; 4]
    );
}

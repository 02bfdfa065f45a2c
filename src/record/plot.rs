//! `landing-gear plot FILE.mcap -o OUT.png|OUT.svg`: the thesis' four-panel landing figure.
//!
//! Four panels on one time axis (seconds since the first message), as in thesis Figures 6-7,
//! 6-8 and 6-11: the distance sensor (mm); roll and pitch (degrees) with vertical marks at the
//! first touchdown, the last touchdown (all legs down) and the lock; the four FSR readings with
//! the contact threshold and the force set-point as dashed lines; the four hip-foot
//! z-distances from the encoders (mm). Titled with the test name and scenario from the file's
//! metadata. Text uses the DejaVu fonts compiled into the binary, so no system font is needed.
//!
//! Only the legs the gear has are drawn: a recording whose `config` metadata says
//! `[controller] legs = 2` (the planar two-legged gear) shows LF and RF alone, in the colours and
//! legend entries of the four-legged figure. The recorded arrays keep four entries either way,
//! and the absent legs' slots hold whatever the unfitted sensors read, so the leg count is taken
//! from the configuration, not guessed from the data; a file without it (older recordings) is
//! drawn with four legs.

use std::io::Write;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{register_font, FontStyle};

use super::error::RecordError;
use super::messages::{
    ControllerState, Estimate, Event, EventKind, Present, RecordMessage, Stage, TelemetryRaw,
    LEG_NAMES,
};
use super::reader::{Catalog, Item, RecordScan};
use super::recorder::{METADATA_CONFIG, METADATA_TEST};

/// FSR contact threshold drawn when the file does not say (firmware, thesis App. C).
pub const DEFAULT_FSR_THRESHOLD: f64 = 300.0;
/// FSR force-controller set-point drawn when the file does not say (`PD_FS(.., 400, ..)`).
pub const DEFAULT_FSR_SETPOINT: f64 = 400.0;

/// Smallest image that fits the four panels and their legends, pixels.
pub const MIN_SIZE: (u32, u32) = (300, 400);
/// Largest width or height, pixels.
pub const MAX_SIDE: u32 = 8192;
/// Largest image, pixels (8192 x 4096: a 100 MB RGB buffer).
pub const MAX_PIXELS: u64 = 8192 * 4096;

/// Arguments of `landing-gear plot`.
#[derive(Debug, Clone, clap::Args)]
pub struct PlotArgs {
    /// The recording.
    pub input: PathBuf,
    /// The image to write; `.png` or `.svg`.
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    /// Image width in pixels (300..=8192; width x height at most 8192 x 4096 pixels).
    #[arg(long, default_value_t = 1200)]
    pub width: u32,
    /// Image height in pixels (400..=8192).
    #[arg(long, default_value_t = 1500)]
    pub height: u32,
    /// FSR contact threshold line (default: the file's `fsr_threshold` metadata, else 300).
    #[arg(long)]
    pub fsr_threshold: Option<f64>,
    /// FSR set-point line (default: the file's `fsr_setpoint` metadata, else 400).
    #[arg(long)]
    pub fsr_setpoint: Option<f64>,
}

/// A time series: (seconds, value).
pub type Series = Vec<(f64, f64)>;

/// Everything the figure shows, gathered from a recording.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlotData {
    /// Test name (title).
    pub title: String,
    /// Scenario description, and the controller when recorded (subtitle).
    pub subtitle: String,
    /// Distance sensor, mm (valid readings only).
    pub range_mm: Series,
    /// Roll, degrees.
    pub roll_deg: Series,
    /// Pitch, degrees.
    pub pitch_deg: Series,
    /// FSR readings per leg (filtered where the estimate is recorded, else raw), ADC counts.
    pub fsr: [Series; 4],
    /// Hip-foot z-distance per leg, mm.
    pub hip_foot_mm: [Series; 4],
    /// First touchdown, s.
    pub first_touchdown_s: Option<f64>,
    /// Last touchdown (all legs down), s.
    pub all_down_s: Option<f64>,
    /// Lock, s.
    pub lock_s: Option<f64>,
    /// FSR threshold line.
    pub fsr_threshold: f64,
    /// FSR set-point line.
    pub fsr_setpoint: f64,
    /// End of the time axis, s.
    pub t_end_s: f64,
    /// Legs not fitted, by leg index (LF, RF, LB, RB): LB and RB when the recorded daemon
    /// configuration has `[controller] legs = 2`, none otherwise. Their series are left empty
    /// and they get no legend entry.
    pub absent_legs: [bool; 4],
}

/// The legs a recorded daemon configuration (`config` metadata, key `toml`) says are absent.
///
/// Read as plain TOML rather than as a [`crate::config::DaemonConfig`] so that the
/// configuration of an older build, which today's schema might refuse, still plots; a missing
/// or unreadable `legs` means the four-legged gear, the only one older builds had.
fn absent_legs_of(config_toml: &str) -> [bool; 4] {
    let legs = toml::from_str::<toml::Table>(config_toml)
        .ok()
        .and_then(|t| t.get("controller")?.get("legs")?.as_integer());
    if legs == Some(2) {
        // The two-legged gear uses the LF and RF slots (`DaemonConfig::absent_servos`).
        [false, false, true, true]
    } else {
        [false; 4]
    }
}

fn json_err(path: &Path, topic: &str, source: serde_json::Error) -> RecordError {
    RecordError::Json {
        path: path.to_path_buf(),
        channel: topic.to_owned(),
        source,
    }
}

/// Reads the series of the figure from `path`.
pub fn load(path: &Path) -> Result<PlotData, RecordError> {
    let mut scan = RecordScan::open(path)?;
    let mut catalog = Catalog::default();
    let mut d = PlotData::default();
    let mut raw_fsr: [Series; 4] = Default::default();
    let mut t0: Option<u64> = None;
    let mut threshold = None;
    let mut setpoint = None;
    // Fallback marks from the controller state, for files without /events. "All down" is
    // kept both for four legs and for LF + RF alone, because the leg count may only be known
    // once the `config` metadata has been read.
    let (mut st_first, mut st_all, mut st_front, mut st_lock) = (None, None, None, None);
    for item in scan.by_ref() {
        let item = item?;
        catalog.note(&item);
        let m = match item {
            Item::Metadata(name, entries) if name == METADATA_TEST => {
                d.title = entries.get("test_name").cloned().unwrap_or_default();
                let field = |k: &str| {
                    entries
                        .get(k)
                        .map(|v| v.trim().to_owned())
                        .unwrap_or_default()
                };
                let (scenario, controller) = (field("scenario"), field("controller"));
                d.subtitle = match (scenario.is_empty(), controller.is_empty()) {
                    (_, true) => scenario,
                    (true, false) => format!("controller: {controller}"),
                    (false, false) => format!("{scenario} · controller: {controller}"),
                };
                threshold = entries
                    .get("fsr_threshold")
                    .and_then(|v| v.trim().parse().ok());
                setpoint = entries
                    .get("fsr_setpoint")
                    .and_then(|v| v.trim().parse().ok());
                continue;
            }
            Item::Metadata(name, entries) if name == METADATA_CONFIG => {
                if let Some(toml) = entries.get("toml") {
                    d.absent_legs = absent_legs_of(toml);
                }
                continue;
            }
            Item::Message(m) => m,
            _ => continue,
        };
        let t_first = *t0.get_or_insert(m.log_time);
        let t = (i128::from(m.log_time) - i128::from(t_first)) as f64 * 1e-9;
        d.t_end_s = d.t_end_s.max(t);
        let Some(channel) = catalog.channels.get(&m.channel_id) else {
            continue;
        };
        let topic = channel.topic.as_str();
        match topic {
            TelemetryRaw::TOPIC => {
                let r: TelemetryRaw =
                    serde_json::from_slice(&m.data).map_err(|e| json_err(path, topic, e))?;
                if r.range_valid() {
                    d.range_mm.push((t, f64::from(r.range_mm)));
                }
                for (s, v) in raw_fsr.iter_mut().zip(r.fsr) {
                    s.push((t, f64::from(v)));
                }
            }
            Estimate::TOPIC => {
                let e: Estimate =
                    serde_json::from_slice(&m.data).map_err(|e| json_err(path, topic, e))?;
                d.roll_deg.push((t, e.roll_rad.to_degrees()));
                d.pitch_deg.push((t, e.pitch_rad.to_degrees()));
                for (s, v) in d.fsr.iter_mut().zip(e.fsr_filtered) {
                    s.push((t, v));
                }
            }
            Present::TOPIC => {
                let p: Present =
                    serde_json::from_slice(&m.data).map_err(|e| json_err(path, topic, e))?;
                for (s, v) in d.hip_foot_mm.iter_mut().zip(p.hip_foot_m) {
                    s.push((t, v * 1000.0));
                }
            }
            Event::TOPIC => {
                let e: Event =
                    serde_json::from_slice(&m.data).map_err(|e| json_err(path, topic, e))?;
                let slot = match e.kind {
                    EventKind::Touchdown => &mut d.first_touchdown_s,
                    EventKind::AllDown => &mut d.all_down_s,
                    EventKind::Lock => &mut d.lock_s,
                    _ => continue,
                };
                slot.get_or_insert(t);
            }
            ControllerState::TOPIC => {
                let c: ControllerState =
                    serde_json::from_slice(&m.data).map_err(|e| json_err(path, topic, e))?;
                if c.touched.iter().any(|&b| b) {
                    st_first.get_or_insert(t);
                }
                if c.touched.iter().all(|&b| b) {
                    st_all.get_or_insert(t);
                }
                if c.touched.iter().take(2).all(|&b| b) {
                    st_front.get_or_insert(t);
                }
                if c.stage == Stage::Locked {
                    st_lock.get_or_insert(t);
                }
            }
            _ => {}
        }
    }
    if d.fsr.iter().all(Vec::is_empty) {
        d.fsr = raw_fsr;
    }
    // An absent leg's slot holds what an unfitted sensor reads (the simulator's no-load FSR
    // count, a retracted hip-foot height): dropped so it neither shows nor stretches an axis.
    let legs = d.fsr.iter_mut().zip(d.hip_foot_mm.iter_mut());
    for ((fsr, hip_foot), _) in legs.zip(d.absent_legs).filter(|(_, absent)| *absent) {
        fsr.clear();
        hip_foot.clear();
    }
    let two_legged = d.absent_legs == [false, false, true, true];
    d.first_touchdown_s = d.first_touchdown_s.or(st_first);
    d.all_down_s = d.all_down_s.or(if two_legged { st_front } else { st_all });
    d.lock_s = d.lock_s.or(st_lock);
    d.fsr_threshold = threshold.unwrap_or(DEFAULT_FSR_THRESHOLD);
    d.fsr_setpoint = setpoint.unwrap_or(DEFAULT_FSR_SETPOINT);
    if d.title.is_empty() {
        d.title = path
            .file_stem()
            .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    }
    let nothing = d.range_mm.is_empty()
        && d.roll_deg.is_empty()
        && d.fsr.iter().all(Vec::is_empty)
        && d.hip_foot_mm.iter().all(Vec::is_empty);
    if nothing {
        return Err(RecordError::NoData {
            path: path.to_path_buf(),
            what: "nothing to plot: no /telemetry/raw, /estimate or /present messages".to_owned(),
        });
    }
    Ok(d)
}

// Colours of MATLAB's default line order, which the thesis figures use.
const BLUE: RGBColor = RGBColor(0, 114, 189);
const ORANGE: RGBColor = RGBColor(217, 83, 25);
const YELLOW: RGBColor = RGBColor(237, 177, 32);
const PURPLE: RGBColor = RGBColor(126, 47, 142);
const LEG_COLOURS: [RGBColor; 4] = [BLUE, ORANGE, YELLOW, PURPLE];
const MARK: RGBColor = RGBColor(40, 40, 40);
const GRID_LIGHT: RGBColor = RGBColor(236, 236, 236);
const GRID_BOLD: RGBColor = RGBColor(205, 205, 205);
const SETPOINT: RGBColor = RGBColor(0, 128, 0);
const THRESHOLD: RGBColor = RGBColor(200, 0, 0);

const FONT: &str = "sans-serif";
const HEADER_PX: u32 = 90;
const LEGEND_PX: u32 = 230;

/// Text and strokes scale with the image so a large export reads like the default size.
fn scale_for(width: u32, height: u32) -> f64 {
    (f64::from(width) / 1200.0)
        .min(f64::from(height) / 1500.0)
        .max(0.5)
}

/// Pixel rows of the four panels in a `width` x `height` image (for checks on the output).
pub fn panel_rows(width: u32, height: u32) -> [Range<u32>; 4] {
    let header = (f64::from(HEADER_PX) * scale_for(width, height)) as u32;
    let each = height.saturating_sub(header) / 4;
    [0, 1, 2, 3].map(|i| header + i * each..header + (i + 1) * each)
}

/// Registers the embedded DejaVu fonts with plotters once per process.
pub(crate) fn fonts() -> Result<(), String> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        let err = |_| "cannot load the embedded DejaVu font".to_owned();
        register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).map_err(err)?;
        register_font(FONT, FontStyle::Bold, dejavu::sans::bold()).map_err(err)?;
        register_font(FONT, FontStyle::Italic, dejavu::sans::oblique()).map_err(err)?;
        Ok(())
    })
    .clone()
}

/// Reduces a series to at most about `2 * buckets` points, keeping each bucket's min and max.
fn decimate(s: &[(f64, f64)], buckets: usize) -> Series {
    if s.len() <= buckets.saturating_mul(4) || buckets == 0 {
        return s.to_vec();
    }
    let per = s.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(2 * buckets + 2);
    for chunk in s.chunks(per) {
        let (mut lo, mut hi) = (chunk[0], chunk[0]);
        let (mut ilo, mut ihi) = (0, 0);
        for (i, p) in chunk.iter().enumerate() {
            if p.1 < lo.1 {
                lo = *p;
                ilo = i;
            }
            if p.1 > hi.1 {
                hi = *p;
                ihi = i;
            }
        }
        if ilo <= ihi {
            out.push(lo);
            out.push(hi);
        } else {
            out.push(hi);
            out.push(lo);
        }
    }
    out
}

/// A y range covering `series` and `extra` values with 8 % padding and at least `min_span`.
fn y_range<'a>(
    series: impl IntoIterator<Item = &'a Series>,
    extra: &[f64],
    min_span: f64,
) -> Range<f64> {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for s in series {
        for &(_, v) in s.iter() {
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    for &v in extra {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() || !hi.is_finite() {
        return 0.0..1.0;
    }
    if hi - lo < min_span {
        let mid = 0.5 * (hi + lo);
        lo = mid - 0.5 * min_span;
        hi = mid + 0.5 * min_span;
    }
    let pad = 0.08 * (hi - lo);
    lo - pad..hi + pad
}

/// A tick label with as few decimals as the axis span needs (`2`, not `2.0`).
fn tick_label(v: f64, span: f64) -> String {
    let decimals = if span >= 20.0 {
        0
    } else if span >= 2.0 {
        1
    } else {
        2
    };
    let s = format!("{v:.decimals$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    } else {
        s
    };
    if s == "-0" {
        "0".to_owned()
    } else {
        s
    }
}

/// `r` extended upwards so the top `fraction` of the result is free of data (mark labels).
fn with_headroom(r: Range<f64>, fraction: f64) -> Range<f64> {
    let span = r.end - r.start;
    r.start..r.start + span / (1.0 - fraction)
}

/// One legend line: label, colour, dashed.
struct Key {
    label: String,
    colour: RGBColor,
    dashed: bool,
}

fn key(label: impl Into<String>, colour: RGBColor, dashed: bool) -> Key {
    Key {
        label: label.into(),
        colour,
        dashed,
    }
}

type DrawResult<T> = Result<T, String>;

fn err<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    keys: &[Key],
    font_px: u32,
) -> DrawResult<()> {
    let style = TextStyle::from((FONT, font_px).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    let line_h = (font_px as i32 * 3) / 2;
    let top = 36;
    for (i, k) in keys.iter().enumerate() {
        let y = top + i as i32 * line_h;
        let stroke = k.colour.stroke_width(3);
        if k.dashed {
            for x in [10, 24, 38] {
                area.draw(&PathElement::new(vec![(x, y), (x + 8, y)], stroke))
                    .map_err(err)?;
            }
        } else {
            area.draw(&PathElement::new(vec![(10, y), (46, y)], stroke))
                .map_err(err)?;
        }
        area.draw(&Text::new(k.label.clone(), (56, y), style.clone()))
            .map_err(err)?;
    }
    Ok(())
}

struct Panel<'a> {
    heading: &'a str,
    y_desc: &'a str,
    y: Range<f64>,
    lines: Vec<(&'a Series, RGBColor)>,
    hlines: Vec<(f64, RGBColor)>,
    keys: Vec<Key>,
    marks_labelled: bool,
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    d: &PlotData,
    p: &Panel<'_>,
    bottom: bool,
    scale: f64,
) -> DrawResult<()> {
    let px = |v: f64| (v * scale).round().max(8.0) as u32;
    let (w, _) = area.dim_in_pixel();
    let legend_w = (f64::from(LEGEND_PX) * scale) as u32;
    let (chart_area, legend_area) = area.split_horizontally(w.saturating_sub(legend_w));
    // The axis ends on a whole second (or tenth for very short tests) after the data.
    let t_end = if d.t_end_s >= 2.0 {
        d.t_end_s.ceil()
    } else if d.t_end_s > 0.0 {
        (d.t_end_s * 10.0).ceil() / 10.0
    } else {
        1.0
    };
    let mut chart = ChartBuilder::on(&chart_area)
        .caption(p.heading, (FONT, px(21.0), FontStyle::Bold).into_font())
        .margin_top(px(4.0))
        .margin_left(px(10.0))
        .margin_right(px(14.0))
        .x_label_area_size(px(if bottom { 58.0 } else { 34.0 }))
        .y_label_area_size(px(96.0))
        .build_cartesian_2d(0.0..t_end, p.y.clone())
        .map_err(err)?;
    let x_fmt = |v: &f64| tick_label(*v, t_end);
    let y_span = p.y.end - p.y.start;
    let y_fmt = |v: &f64| tick_label(*v, y_span);
    chart
        .configure_mesh()
        .x_desc(if bottom { "Time (s)" } else { "" })
        .y_desc(p.y_desc)
        .x_labels(12)
        .y_labels(6)
        .max_light_lines(1)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .label_style((FONT, px(17.0)).into_font())
        .axis_desc_style((FONT, px(19.0)).into_font())
        .light_line_style(GRID_LIGHT)
        .bold_line_style(GRID_BOLD)
        .axis_style(BLACK.stroke_width(1))
        .draw()
        .map_err(err)?;

    let buckets = chart_area.dim_in_pixel().0 as usize;
    for (series, colour) in &p.lines {
        let pts = decimate(series, buckets);
        chart
            .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
            .map_err(err)?;
    }
    for (v, colour) in &p.hlines {
        chart
            .draw_series(DashedLineSeries::new(
                vec![(0.0, *v), (t_end, *v)],
                px(10.0) as i32,
                px(6.0) as i32,
                colour.stroke_width(2),
            ))
            .map_err(err)?;
    }
    if p.lines.iter().all(|(s, _)| s.is_empty()) {
        let style = TextStyle::from((FONT, px(20.0), FontStyle::Italic).into_font())
            .color(&RGBColor(120, 120, 120))
            .pos(Pos::new(HPos::Center, VPos::Center));
        let mid = (0.5 * t_end, 0.5 * (p.y.start + p.y.end));
        chart
            .draw_series(std::iter::once(Text::new("no data recorded", mid, style)))
            .map_err(err)?;
    }

    // Vertical marks: bold and labelled in the attitude panel, faint elsewhere.
    let marks = [
        (d.first_touchdown_s, "first touchdown"),
        (d.all_down_s, "all down"),
        (d.lock_s, "lock"),
    ];
    let span = p.y.end - p.y.start;
    let style = if p.marks_labelled {
        MARK.stroke_width(2)
    } else {
        RGBColor(150, 150, 150).stroke_width(1)
    };
    for t in marks.iter().filter_map(|m| m.0) {
        chart
            .draw_series(DashedLineSeries::new(
                vec![(t, p.y.start), (t, p.y.end)],
                px(8.0) as i32,
                px(5.0) as i32,
                style,
            ))
            .map_err(err)?;
    }
    for (row, (t, label)) in marks.iter().enumerate() {
        let Some(t) = *t else { continue };
        if p.marks_labelled {
            // The attitude panel's range has headroom above the data for these three rows; a
            // white box keeps a label readable where it crosses a neighbouring mark.
            let y = p.y.end - span * (0.06 + 0.085 * row as f64);
            let text = TextStyle::from((FONT, px(16.0)).into_font())
                .color(&MARK)
                .pos(Pos::new(HPos::Left, VPos::Center));
            let label = format!("{label} {t:.2} s");
            let (tw, th) = chart
                .plotting_area()
                .estimate_text_size(&label, &text)
                .map_err(err)?;
            let (tw, th) = (tw as i32, th as i32);
            let gap = px(5.0) as i32;
            let tag = EmptyElement::at((t, y))
                + Rectangle::new(
                    [(gap - 3, -th / 2 - 4), (gap + tw + 3, th / 2 + 4)],
                    WHITE.filled(),
                )
                + Text::new(label, (gap, 0), text);
            chart.draw_series(std::iter::once(tag)).map_err(err)?;
        }
    }
    draw_legend(&legend_area, &p.keys, px(17.0))
}

/// The lines of the fitted legs' `series`, each in its leg's colour.
fn leg_lines<'a>(series: &'a [Series; 4], absent: &[bool; 4]) -> Vec<(&'a Series, RGBColor)> {
    series
        .iter()
        .zip(LEG_COLOURS)
        .zip(absent)
        .filter(|(_, &a)| !a)
        .map(|(line, _)| line)
        .collect()
}

/// Draws the figure on any plotters backend.
fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, d: &PlotData) -> DrawResult<()> {
    fonts()?;
    let (w, h) = root.dim_in_pixel();
    let scale = scale_for(w, h);
    let px = |v: f64| (v * scale).round().max(8.0) as u32;
    root.fill(&WHITE).map_err(err)?;
    let header_px = (f64::from(HEADER_PX) * scale) as u32;
    let (header, body) = root.split_vertically(header_px);
    let title = TextStyle::from((FONT, px(30.0), FontStyle::Bold).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Top));
    header
        .draw_text(&d.title, &title, (w as i32 / 2, px(12.0) as i32))
        .map_err(err)?;
    if !d.subtitle.is_empty() {
        let sub = TextStyle::from((FONT, px(20.0)).into_font())
            .color(&RGBColor(60, 60, 60))
            .pos(Pos::new(HPos::Center, VPos::Top));
        header
            .draw_text(&d.subtitle, &sub, (w as i32 / 2, px(52.0) as i32))
            .map_err(err)?;
    }
    let areas = body.split_evenly((4, 1));

    // A leg keeps its colour and name whether or not the others are drawn, so a two-legged
    // figure reads like the four-legged one (LF blue, RF orange).
    let leg_keys = |prefix: &str| -> Vec<Key> {
        LEG_NAMES
            .iter()
            .zip(LEG_COLOURS)
            .zip(&d.absent_legs)
            .filter(|(_, &absent)| !absent)
            .map(|((n, c), _)| key(format!("{prefix}{n}"), c, false))
            .collect()
    };
    let mut fsr_keys = leg_keys("FSR ");
    fsr_keys.push(key(
        format!("set-point {:.0}", d.fsr_setpoint),
        SETPOINT,
        true,
    ));
    fsr_keys.push(key(
        format!("threshold {:.0}", d.fsr_threshold),
        THRESHOLD,
        true,
    ));
    let mut att_keys = vec![key("roll", BLUE, false), key("pitch", ORANGE, false)];
    if d.first_touchdown_s.is_some() || d.all_down_s.is_some() || d.lock_s.is_some() {
        att_keys.push(key("event marks", MARK, true));
    }
    let panels = [
        Panel {
            heading: "Distance sensor",
            y_desc: "Distance (mm)",
            y: y_range([&d.range_mm], &[0.0], 100.0),
            lines: vec![(&d.range_mm, BLUE)],
            hlines: vec![],
            keys: vec![key("ToF distance", BLUE, false)],
            marks_labelled: false,
        },
        Panel {
            heading: "Attitude",
            y_desc: "Angle (deg)",
            y: with_headroom(y_range([&d.roll_deg, &d.pitch_deg], &[], 4.0), 0.3),
            lines: vec![(&d.roll_deg, BLUE), (&d.pitch_deg, ORANGE)],
            hlines: vec![],
            keys: att_keys,
            marks_labelled: true,
        },
        Panel {
            heading: "Foot pressure (FSR)",
            y_desc: "FSR reading (ADC counts)",
            y: y_range(d.fsr.iter(), &[0.0, d.fsr_threshold, d.fsr_setpoint], 100.0),
            lines: leg_lines(&d.fsr, &d.absent_legs),
            hlines: vec![(d.fsr_setpoint, SETPOINT), (d.fsr_threshold, THRESHOLD)],
            keys: fsr_keys,
            marks_labelled: false,
        },
        Panel {
            heading: "Hip-foot z-distance (encoders)",
            y_desc: "Hip-foot distance (mm)",
            y: y_range(d.hip_foot_mm.iter(), &[], 20.0),
            lines: leg_lines(&d.hip_foot_mm, &d.absent_legs),
            hlines: vec![],
            keys: leg_keys(""),
            marks_labelled: false,
        },
    ];
    for (i, (area, panel)) in areas.iter().zip(&panels).enumerate() {
        draw_panel(area, d, panel, i == 3, scale)?;
    }
    root.present().map_err(err)
}

/// Renders the figure into an RGB buffer (3 bytes per pixel, row-major).
pub fn render_rgb(d: &PlotData, (width, height): (u32, u32)) -> Result<Vec<u8>, RecordError> {
    let mut buf = vec![0u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        draw(&root, d).map_err(|message| RecordError::Plot {
            path: PathBuf::from("<buffer>"),
            message,
        })?;
    }
    Ok(buf)
}

/// Image formats `plot` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageFormat {
    /// PNG raster.
    Png,
    /// SVG vector.
    Svg,
}

/// The format implied by the output's extension.
pub fn image_format(path: &Path) -> Result<ImageFormat, RecordError> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase());
    match ext.as_deref() {
        Some("png") => Ok(ImageFormat::Png),
        Some("svg") => Ok(ImageFormat::Svg),
        _ => Err(RecordError::BadOutput {
            path: path.to_path_buf(),
            reason: "the plot output must end in .png or .svg".to_owned(),
        }),
    }
}

/// Draws `d` into `output` (format by extension).
pub fn write_image(d: &PlotData, output: &Path, size: (u32, u32)) -> Result<(), RecordError> {
    let plot_err = |message| RecordError::Plot {
        path: output.to_path_buf(),
        message,
    };
    match image_format(output)? {
        ImageFormat::Png => {
            let root = BitMapBackend::new(output, size).into_drawing_area();
            draw(&root, d).map_err(plot_err)
        }
        ImageFormat::Svg => {
            let root = SVGBackend::new(output, size).into_drawing_area();
            draw(&root, d).map_err(plot_err)
        }
    }
}

/// Runs `plot`, reporting the file written on `out`.
pub fn run_plot_to(args: &PlotArgs, out: &mut dyn Write) -> Result<PlotData, RecordError> {
    check_output(&args.output)?;
    check_size(&args.output, args.width, args.height)?;
    check_fsr_line("--fsr-threshold", args.fsr_threshold, &args.output)?;
    check_fsr_line("--fsr-setpoint", args.fsr_setpoint, &args.output)?;
    let mut d = load(&args.input)?;
    if let Some(v) = args.fsr_threshold {
        d.fsr_threshold = v;
    }
    if let Some(v) = args.fsr_setpoint {
        d.fsr_setpoint = v;
    }
    write_image(&d, &args.output, (args.width, args.height))?;
    writeln!(
        out,
        "wrote {} ({}x{}, {:.2} s)",
        args.output.display(),
        args.width,
        args.height,
        d.t_end_s
    )
    .map_err(|e| RecordError::io("<stdout>", e))?;
    Ok(d)
}

/// The output must end in `.png` or `.svg` and its directory must exist (checked before any
/// reading or landing, so a typo costs nothing).
pub fn check_output(output: &Path) -> Result<ImageFormat, RecordError> {
    let format = image_format(output)?;
    let dir = match output.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(RecordError::BadOutput {
            path: output.to_path_buf(),
            reason: format!(
                "the output directory {} does not exist (create it first)",
                dir.display()
            ),
        });
    }
    Ok(format)
}

/// Refuses an image size outside [`MIN_SIZE`], [`MAX_SIDE`] and [`MAX_PIXELS`] (the drawing
/// backend panics or allocates gigabytes beyond them).
pub fn check_size(output: &Path, width: u32, height: u32) -> Result<(), RecordError> {
    let (min_w, min_h) = MIN_SIZE;
    let reason = if width < min_w || height < min_h {
        Some(format!(
            "{width}x{height} is too small (at least {min_w}x{min_h})"
        ))
    } else if width > MAX_SIDE || height > MAX_SIDE {
        Some(format!(
            "{width}x{height} is too large (at most {MAX_SIDE} pixels a side)"
        ))
    } else if u64::from(width) * u64::from(height) > MAX_PIXELS {
        Some(format!(
            "{width}x{height} is too large (at most {MAX_PIXELS} pixels, e.g. 8192x4096)"
        ))
    } else {
        None
    };
    match reason {
        Some(reason) => Err(RecordError::BadOutput {
            path: output.to_path_buf(),
            reason,
        }),
        None => Ok(()),
    }
}

/// An FSR line must be a finite ADC count (0..=4095, the 12-bit range).
fn check_fsr_line(flag: &str, v: Option<f64>, output: &Path) -> Result<(), RecordError> {
    match v {
        Some(v) if !(v.is_finite() && (0.0..=4095.0).contains(&v)) => Err(RecordError::BadOutput {
            path: output.to_path_buf(),
            reason: format!("{flag} {v} is not an ADC count in 0..=4095"),
        }),
        _ => Ok(()),
    }
}

/// `landing-gear plot`: the file written on stdout.
pub fn run_plot(args: PlotArgs) -> Result<(), RecordError> {
    let stdout = std::io::stdout();
    let mut lock = stdout.lock();
    run_plot_to(&args, &mut lock).map(|_| ())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_extremes() {
        let s: Series = (0..10_000)
            .map(|i| (f64::from(i), if i == 5_000 { 99.0 } else { 0.0 }))
            .collect();
        let d = decimate(&s, 100);
        assert!(d.len() <= 202);
        assert!(d.iter().any(|p| p.1 == 99.0));
    }
}

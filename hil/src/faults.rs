//! Wire fault injection, configurable per run.
//!
//! Two kinds of fault live here:
//!
//! * byte-level faults of a serial link (drop, corruption, added latency), applied by the sans-IO
//!   [`FaultyLink`] delay line that the serving loop puts on every link direction;
//! * board-level faults (a servo that stops answering, a servo in overload alarm, telemetry frames
//!   lost, a board that disappears and comes back), scheduled in simulated time by
//!   [`BoardFaultSchedule`] and applied through the virtual board's hooks;
//! * the loss of a whole port ([`PortLoss`]: a USB adapter that vanishes for good), which the
//!   serving loop applies by closing that link at the given simulated time.
//!
//! The echoing adapter (the host's own bytes come back first, as on a half-duplex TTL adapter
//! without echo suppression) is a flag the serving loop honours on the bus link.
//!
//! Settings come from a scenario's `[faults]` table or from a `--faults SPEC` string, e.g.
//! `drop=0.01,corrupt=0.005,latency_us=200,echo,silent=3,overload=5@1.5s,telemetry_loss=0.1,board_flap=2s/1s,port_loss=bus@2s`.
//! Every random decision comes from a seeded ChaCha stream, so a run is reproducible.

use std::collections::VecDeque;
use std::fmt;
use std::str::FromStr;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::de::{self, Deserializer, Visitor};
use serde::Deserialize;

/// Fault injection settings (scenario `[faults]` table or `--faults SPEC`). All faults are off by default.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultConfig {
    /// Probability that a byte is lost, per byte, on every link in both directions.
    #[serde(deserialize_with = "de_probability")]
    pub drop: f64,
    /// Probability that a byte that was not dropped arrives altered (XOR with a random non-zero value).
    #[serde(deserialize_with = "de_probability")]
    pub corrupt: f64,
    /// Wall-clock delay added to every byte the board sends, in microseconds.
    pub latency_us: u64,
    /// The bus adapter echoes the host's own bytes back before the servo's reply (split arrangement).
    pub echo: bool,
    /// Servos that stop answering (TOML: `silent = [3, "5@1.5s"]`: ID, optionally from a simulated time).
    pub silent: Vec<ServoFault>,
    /// Servos forced into overload alarm (same form as `silent`).
    pub overload: Vec<ServoFault>,
    /// Probability that a telemetry frame is lost.
    #[serde(deserialize_with = "de_probability")]
    pub telemetry_loss: f64,
    /// The board disappears and comes back periodically (TOML: `board_flap = "2s/1s"`: up 2 s, gone 1 s).
    pub board_flap: Option<BoardFlap>,
    /// One link vanishes for good at a simulated time, as an unplugged USB adapter does
    /// (TOML: `port_loss = "bus@2s"`; links `bus`, `telemetry`, `single`).
    pub port_loss: Option<PortLoss>,
    /// Seed of the fault random streams; `None` derives it from the run's seed.
    pub seed: Option<u64>,
}

/// A servo-level fault: which servo and from what simulated time on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServoFault {
    /// Dynamixel ID of the servo.
    pub id: u8,
    /// Simulated time (µs) from which the fault holds; 0 = from the start.
    pub from_us: u64,
}

/// A periodic board outage: present for `up_us`, then absent for `down_us`, repeating, in simulated time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoardFlap {
    /// How long the board stays present in each period (µs).
    pub up_us: u64,
    /// How long the board stays away in each period (µs).
    pub down_us: u64,
}

/// Which served link a [`PortLoss`] takes away.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PortLink {
    /// The Dynamixel bus link of the split arrangement (spec `bus`).
    Bus,
    /// The telemetry link of the split arrangement (spec `telemetry`).
    Telemetry,
    /// The only link of the single-link arrangement (spec `single`).
    Single,
}

impl PortLink {
    /// The spec spelling: `bus`, `telemetry` or `single`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Bus => "bus",
            Self::Telemetry => "telemetry",
            Self::Single => "single",
        }
    }
}

impl fmt::Display for PortLink {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for PortLink {
    type Err = String;
    /// `bus`, `telemetry` or `single`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "bus" => Ok(Self::Bus),
            "telemetry" => Ok(Self::Telemetry),
            "single" => Ok(Self::Single),
            other => Err(format!(
                "`{other}` is not a link (expected bus, telemetry or single)"
            )),
        }
    }
}

/// A port that vanishes for good: from simulated time `at_us` on, the serving loop closes `link`
/// (a pty's master is closed, so the client's open slave reads end of file and its writes fail; an
/// in-memory link is shut, so the host end reads end of file and its writes fail). The other link,
/// if any, keeps working.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PortLoss {
    /// The link that is lost.
    pub link: PortLink,
    /// Simulated time (µs) at which it is lost; 0 = at the first pass of the serving loop.
    pub at_us: u64,
}

impl fmt::Display for PortLoss {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}@{}us", self.link, self.at_us)
    }
}

/// A `--faults SPEC` string or a `[faults]` value that could not be understood.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("fault spec item `{item}`: {reason}")]
pub struct FaultSpecError {
    /// The offending `key=value` item.
    pub item: String,
    /// What is wrong with it.
    pub reason: String,
}

impl FaultSpecError {
    fn new(item: &str, reason: impl Into<String>) -> Self {
        Self {
            item: item.to_owned(),
            reason: reason.into(),
        }
    }
}

impl FaultConfig {
    /// True when no fault at all is configured (the serving loop then takes its fast path).
    pub fn is_clean(&self) -> bool {
        Self {
            seed: None,
            ..self.clone()
        } == Self::default()
    }

    /// True when a byte-level fault (drop, corruption, latency) is configured.
    pub fn has_byte_faults(&self) -> bool {
        self.drop > 0.0 || self.corrupt > 0.0 || self.latency_us > 0
    }

    /// Parses a `--faults` spec into a fresh configuration.
    pub fn from_spec(spec: &str) -> Result<Self, FaultSpecError> {
        let mut config = Self::default();
        config.apply_spec(spec)?;
        Ok(config)
    }

    /// Applies a `--faults` spec on top of this configuration (e.g. a scenario's `[faults]`):
    /// scalar keys given in the spec replace the current values, `silent`/`overload` add servos.
    ///
    /// Items are comma-separated `key=value` (or a bare `echo`). Keys: `drop`, `corrupt`,
    /// `telemetry_loss` (probabilities 0..=1), `latency_us` (integer µs), `echo[=true|false]`,
    /// `silent`, `overload` (`ID[@TIME]`, several joined with `+`: `silent=3+5@2s`),
    /// `board_flap` (`UP/DOWN`, durations like `2s`, `500ms`, `200us` or bare seconds),
    /// `port_loss` (`LINK[@TIME]` with `LINK` one of `bus`, `telemetry` (split arrangement) or
    /// `single` (single link), e.g. `port_loss=bus@2s`; without a time the link is lost at once),
    /// `seed` (integer).
    pub fn apply_spec<'a>(&mut self, spec: &'a str) -> Result<(), FaultSpecError> {
        for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (key, value) = match item.split_once('=') {
                Some((k, v)) => (k.trim(), Some(v.trim())),
                None => (item, None),
            };
            let need = |v: Option<&'a str>| need_value(item, v);
            match key {
                "drop" => {
                    self.drop =
                        parse_probability(need(value)?).map_err(|r| FaultSpecError::new(item, r))?
                }
                "corrupt" => {
                    self.corrupt =
                        parse_probability(need(value)?).map_err(|r| FaultSpecError::new(item, r))?
                }
                "telemetry_loss" => {
                    self.telemetry_loss =
                        parse_probability(need(value)?).map_err(|r| FaultSpecError::new(item, r))?
                }
                "latency_us" => {
                    self.latency_us = need(value)?.parse().map_err(|_| {
                        FaultSpecError::new(item, "expected a whole number of microseconds")
                    })?
                }
                "echo" => {
                    self.echo = match value {
                        None | Some("true") | Some("1") | Some("on") => true,
                        Some("false") | Some("0") | Some("off") => false,
                        Some(_) => return Err(FaultSpecError::new(item, "expected true or false")),
                    }
                }
                "silent" | "overload" => {
                    let list = if key == "silent" {
                        &mut self.silent
                    } else {
                        &mut self.overload
                    };
                    for one in need(value)?.split('+') {
                        list.push(
                            one.trim()
                                .parse()
                                .map_err(|r| FaultSpecError::new(item, r))?,
                        );
                    }
                }
                "board_flap" => {
                    self.board_flap = Some(
                        need(value)?
                            .parse()
                            .map_err(|r| FaultSpecError::new(item, r))?,
                    )
                }
                "port_loss" => {
                    self.port_loss = Some(
                        need(value)?
                            .parse()
                            .map_err(|r| FaultSpecError::new(item, r))?,
                    )
                }
                "seed" => {
                    self.seed =
                        Some(need(value)?.parse().map_err(|_| {
                            FaultSpecError::new(item, "expected an unsigned integer")
                        })?)
                }
                _ => return Err(FaultSpecError::new(
                    item,
                    "unknown fault (expected drop, corrupt, latency_us, echo, silent, overload, \
                         telemetry_loss, board_flap, port_loss or seed)",
                )),
            }
        }
        Ok(())
    }

    /// The seed of the fault random streams: the configured one, else derived from the run seed.
    pub fn effective_seed(&self, run_seed: u64) -> u64 {
        // A fixed odd constant decorrelates the fault streams from the plant's own use of the run seed.
        self.seed.unwrap_or(run_seed ^ 0x9E37_79B9_7F4A_7C15)
    }
}

impl FromStr for FaultConfig {
    type Err = FaultSpecError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::from_spec(s)
    }
}

fn need_value<'a>(item: &str, value: Option<&'a str>) -> Result<&'a str, FaultSpecError> {
    value
        .filter(|s| !s.is_empty())
        .ok_or_else(|| FaultSpecError::new(item, "missing value"))
}

fn parse_probability(s: &str) -> Result<f64, String> {
    let p: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if (0.0..=1.0).contains(&p) {
        Ok(p)
    } else {
        Err(format!("probability {p} is outside 0..=1"))
    }
}

/// Parses a duration: `2s`, `1.5s`, `500ms`, `200us`, or a bare number of seconds. Returns µs.
pub fn parse_duration_us(s: &str) -> Result<u64, String> {
    let s = s.trim();
    let (number, scale) = if let Some(n) = s.strip_suffix("us") {
        (n, 1.0)
    } else if let Some(n) = s.strip_suffix("ms") {
        (n, 1e3)
    } else if let Some(n) = s.strip_suffix('s') {
        (n, 1e6)
    } else {
        (s, 1e6)
    };
    let value: f64 = number
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a duration (e.g. 2s, 500ms, 200us)"))?;
    if !value.is_finite() || value < 0.0 {
        return Err(format!("`{s}` is not a non-negative duration"));
    }
    Ok((value * scale).round() as u64)
}

impl FromStr for ServoFault {
    type Err = String;
    /// `ID` or `ID@TIME`, e.g. `3` or `5@1.5s`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (id, at) = match s.split_once('@') {
            Some((id, at)) => (id, Some(at)),
            None => (s, None),
        };
        let id: u8 = id
            .trim()
            .parse()
            .map_err(|_| format!("`{id}` is not a servo ID"))?;
        if id > landing_gear_protocol::dxl::MAX_ID {
            return Err(format!(
                "servo ID {id} is above {}",
                landing_gear_protocol::dxl::MAX_ID
            ));
        }
        let from_us = at.map(parse_duration_us).transpose()?.unwrap_or(0);
        Ok(Self { id, from_us })
    }
}

impl FromStr for BoardFlap {
    type Err = String;
    /// `UP/DOWN`, e.g. `2s/1s`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (up, down) = s
            .split_once('/')
            .ok_or_else(|| format!("`{s}` is not UP/DOWN (e.g. 2s/1s)"))?;
        let flap = Self {
            up_us: parse_duration_us(up)?,
            down_us: parse_duration_us(down)?,
        };
        if flap.up_us == 0 || flap.down_us == 0 {
            return Err("both the up and the down time must be positive".to_owned());
        }
        Ok(flap)
    }
}

impl FromStr for PortLoss {
    type Err = String;
    /// `LINK[@TIME]`, e.g. `bus@2s`, `telemetry@1.5s`, `single@500ms`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (link, at) = match s.split_once('@') {
            Some((link, at)) => (link, Some(at)),
            None => (s, None),
        };
        Ok(Self {
            link: link.parse()?,
            at_us: at.map(parse_duration_us).transpose()?.unwrap_or(0),
        })
    }
}

fn de_probability<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    let p = f64::deserialize(d)?;
    if (0.0..=1.0).contains(&p) {
        Ok(p)
    } else {
        Err(de::Error::custom(format!(
            "probability {p} is outside 0..=1"
        )))
    }
}

impl<'de> Deserialize<'de> for ServoFault {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = ServoFault;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a servo ID or a string \"ID@TIME\" such as \"5@1.5s\"")
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<ServoFault, E> {
                u8::try_from(v)
                    .map_err(|_| E::custom(format!("{v} is not a servo ID")))
                    .and_then(|id| format!("{id}").parse().map_err(E::custom))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<ServoFault, E> {
                self.visit_i64(i64::try_from(v).unwrap_or(i64::MAX))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<ServoFault, E> {
                v.parse().map_err(E::custom)
            }
        }
        d.deserialize_any(V)
    }
}

impl<'de> Deserialize<'de> for BoardFlap {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(de::Error::custom)
    }
}

impl<'de> Deserialize<'de> for PortLoss {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(de::Error::custom)
    }
}

/// Counters of what a [`FaultyLink`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkFaultStats {
    /// Bytes offered to the link.
    pub offered: u64,
    /// Bytes dropped.
    pub dropped: u64,
    /// Bytes altered.
    pub corrupted: u64,
    /// Bytes handed out (dropped bytes never are).
    pub delivered: u64,
}

/// One direction of a serial link with byte faults: a sans-IO FIFO delay line.
///
/// Bytes go in with [`FaultyLink::send`] stamped with the (wall-clock, µs) time they are on the
/// wire; each may be dropped or corrupted; the survivors come out of [`FaultyLink::take_due`] once
/// `latency_us` has passed. Order is always preserved, as on a UART.
#[derive(Debug, Clone)]
pub struct FaultyLink {
    drop: f64,
    corrupt: f64,
    latency_us: u64,
    rng: ChaCha8Rng,
    bytes: VecDeque<u8>,
    /// (due time µs, byte count) runs over `bytes`, due times non-decreasing.
    runs: VecDeque<(u64, usize)>,
    stats: LinkFaultStats,
}

impl FaultyLink {
    /// A link with the byte faults of `config`; `stream` separates the random streams of links sharing a seed.
    pub fn new(config: &FaultConfig, seed: u64, stream: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        Self {
            drop: config.drop,
            corrupt: config.corrupt,
            latency_us: config.latency_us,
            rng,
            bytes: VecDeque::new(),
            runs: VecDeque::new(),
            stats: LinkFaultStats::default(),
        }
    }

    /// A fault-free link (bytes pass unchanged; only explicit delays apply).
    pub fn clean() -> Self {
        Self::new(&FaultConfig::default(), 0, 0)
    }

    /// Puts `data` on the link at time `at_us` (the moment the bytes are complete on the wire).
    /// They become due at `at_us + latency_us`, never before bytes sent earlier.
    pub fn send(&mut self, at_us: u64, data: &[u8]) {
        let before = self.bytes.len();
        self.stats.offered += data.len() as u64;
        if self.drop > 0.0 || self.corrupt > 0.0 {
            for &b in data {
                if self.drop > 0.0 && self.rng.gen_bool(self.drop) {
                    self.stats.dropped += 1;
                    continue;
                }
                if self.corrupt > 0.0 && self.rng.gen_bool(self.corrupt) {
                    self.stats.corrupted += 1;
                    let flip: u8 = self.rng.gen_range(1..=255);
                    self.bytes.push_back(b ^ flip);
                } else {
                    self.bytes.push_back(b);
                }
            }
        } else {
            // A clean link draws nothing from the RNG: the bytes go in as one copy.
            self.bytes.extend(data);
        }
        let added = self.bytes.len() - before;
        if added == 0 {
            return;
        }
        let mut due = at_us.saturating_add(self.latency_us);
        if let Some(last) = self.runs.back_mut() {
            // FIFO: a later send can never overtake an earlier one.
            due = due.max(last.0);
            if last.0 == due {
                last.1 += added;
                return;
            }
        }
        self.runs.push_back((due, added));
    }

    /// When the oldest pending byte becomes due, if any is pending.
    pub fn next_due_us(&self) -> Option<u64> {
        self.runs.front().map(|r| r.0)
    }

    /// Moves every byte due at `now_us` or earlier to `out`.
    pub fn take_due(&mut self, now_us: u64, out: &mut Vec<u8>) {
        while let Some(&(due, len)) = self.runs.front() {
            if due > now_us {
                break;
            }
            self.runs.pop_front();
            // Whole slices rather than byte by byte: the runs never cover more than `bytes`.
            let len = len.min(self.bytes.len());
            let (front, back) = self.bytes.as_slices();
            let split = len.min(front.len());
            out.extend_from_slice(front.get(..split).unwrap_or_default());
            out.extend_from_slice(back.get(..len - split).unwrap_or_default());
            self.bytes.drain(..len);
            self.stats.delivered += len as u64;
        }
    }

    /// Bytes waiting in the delay line.
    pub fn pending(&self) -> usize {
        self.bytes.len()
    }

    /// Discards everything pending (e.g. the board just disappeared).
    pub fn clear(&mut self) {
        self.bytes.clear();
        self.runs.clear();
    }

    /// What the link has done so far.
    pub fn stats(&self) -> LinkFaultStats {
        self.stats
    }
}

/// A board-level fault change, to be applied through the virtual board's hooks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BoardFaultAction {
    /// Servo `id` stops (true) or resumes (false) answering.
    SetSilent {
        /// Dynamixel ID.
        id: u8,
        /// Silent from now on.
        silent: bool,
    },
    /// Servo `id` is forced into (true) or released from (false) overload alarm.
    SetOverload {
        /// Dynamixel ID.
        id: u8,
        /// Overloaded from now on.
        overload: bool,
    },
    /// The board is connected (true) or gone (false).
    SetBoardPresent(bool),
    /// Telemetry frames are lost with this probability from now on.
    SetTelemetryLoss(f64),
}

/// Schedules the board-level faults of a [`FaultConfig`] in simulated time.
///
/// Sans-IO: call [`BoardFaultSchedule::poll`] with the board's current time; it reports each change
/// of fault state once, at the first poll at or after the time it falls due.
#[derive(Debug, Clone)]
pub struct BoardFaultSchedule {
    silent: Vec<(ServoFault, bool)>,
    overload: Vec<(ServoFault, bool)>,
    telemetry_loss: Option<f64>,
    flap: Option<BoardFlap>,
    board_present: bool,
}

impl BoardFaultSchedule {
    /// The schedule of `config`'s board-level faults.
    pub fn new(config: &FaultConfig) -> Self {
        Self {
            silent: config.silent.iter().map(|f| (*f, false)).collect(),
            overload: config.overload.iter().map(|f| (*f, false)).collect(),
            telemetry_loss: (config.telemetry_loss > 0.0).then_some(config.telemetry_loss),
            flap: config.board_flap,
            board_present: true,
        }
    }

    /// True when nothing is scheduled.
    pub fn is_empty(&self) -> bool {
        self.silent.is_empty()
            && self.overload.is_empty()
            && self.telemetry_loss.is_none()
            && self.flap.is_none()
    }

    /// Whether the board is present at `t_us` under the flap schedule (always, without one).
    pub fn board_present_at(&self, t_us: u64) -> bool {
        match self.flap {
            Some(f) => t_us % (f.up_us + f.down_us) < f.up_us,
            None => true,
        }
    }

    /// Reports into `out` every fault change due at `now_us` that has not been reported yet.
    pub fn poll(&mut self, now_us: u64, out: &mut Vec<BoardFaultAction>) {
        if let Some(p) = self.telemetry_loss.take() {
            out.push(BoardFaultAction::SetTelemetryLoss(p));
        }
        for (fault, applied) in &mut self.silent {
            if !*applied && now_us >= fault.from_us {
                *applied = true;
                out.push(BoardFaultAction::SetSilent {
                    id: fault.id,
                    silent: true,
                });
            }
        }
        for (fault, applied) in &mut self.overload {
            if !*applied && now_us >= fault.from_us {
                *applied = true;
                out.push(BoardFaultAction::SetOverload {
                    id: fault.id,
                    overload: true,
                });
            }
        }
        let present = self.board_present_at(now_us);
        if present != self.board_present {
            self.board_present = present;
            out.push(BoardFaultAction::SetBoardPresent(present));
        }
    }

    /// The earliest simulated time after `now_us` at which [`Self::poll`] would report something.
    pub fn next_change_after(&self, now_us: u64) -> Option<u64> {
        let servo = self
            .silent
            .iter()
            .chain(&self.overload)
            .filter(|(f, applied)| !applied && f.from_us > now_us)
            .map(|(f, _)| f.from_us)
            .min();
        let flap = self.flap.map(|f| {
            let period = f.up_us + f.down_us;
            let phase = now_us % period;
            let base = now_us - phase;
            if phase < f.up_us {
                base + f.up_us
            } else {
                base + period
            }
        });
        match (servo, flap) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    #[test]
    fn spec_round_trip_of_the_documented_example() {
        let c = FaultConfig::from_spec(
            "drop=0.01,corrupt=0.005,latency_us=200,echo,silent=3,overload=5,telemetry_loss=0.1,board_flap=2s/1s",
        )
        .unwrap();
        assert_eq!(c.drop, 0.01);
        assert_eq!(c.corrupt, 0.005);
        assert_eq!(c.latency_us, 200);
        assert!(c.echo);
        assert_eq!(c.silent, vec![ServoFault { id: 3, from_us: 0 }]);
        assert_eq!(c.overload, vec![ServoFault { id: 5, from_us: 0 }]);
        assert_eq!(c.telemetry_loss, 0.1);
        assert_eq!(
            c.board_flap,
            Some(BoardFlap {
                up_us: 2_000_000,
                down_us: 1_000_000
            })
        );
    }

    #[test]
    fn durations() {
        assert_eq!(parse_duration_us("2s"), Ok(2_000_000));
        assert_eq!(parse_duration_us("1.5"), Ok(1_500_000));
        assert_eq!(parse_duration_us("500ms"), Ok(500_000));
        assert_eq!(parse_duration_us("200us"), Ok(200));
        assert!(parse_duration_us("-1s").is_err());
        assert!(parse_duration_us("soon").is_err());
    }
}

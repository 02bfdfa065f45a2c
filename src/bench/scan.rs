//! `scan`: which servos answer, at which baud rates.
//!
//! Protocol 1.0 has no broadcast PING, so every ID is pinged in turn, each with a deadline
//! derived from the baud rate (wire time of PING and its reply, the longest Return Delay Time,
//! the adapter padding). An absent ID costs one deadline per attempt; to keep a 254-ID scan
//! quick on a clean bus, the first pass makes one attempt per ID, and the servos found are
//! identified (a READ, with the full `--retries`).
//!
//! Silence cannot tell an absent servo from one whose PING or reply lost a byte (a servo drops
//! a packet with a bad checksum without a word, and a lost request byte leaves no trace on the
//! host at all). So when the first pass or the identification saw any sign of a lossy bus (a
//! checksum failure, stray or late bytes, a reply from the wrong ID, a corrupt reply, a retried
//! READ), after a pause that lets the servos' parsers resync, the loss of one PING exchange is
//! measured on the servos found ([`PROBE_PINGS`] PINGs
//! each), and every silent ID is pinged again, pass after pass, until the chance that a present
//! servo stayed silent through all its attempts is below [`MISS_TARGET`] (each pass after
//! [`PARSER_RESYNC_GAP`] of silence; at most
//! [`MAX_PASSES`] passes; at least `--retries`). IDs that answered with a corrupt reply are
//! retried in any case: someone is there.
//!
//! An echoing adapter (echo cancelling off) is stopped at the first ID with
//! [`BusError::Echo`]: its "replies" are our own PINGs, never 254 servos.
//!
//! Exit status: the IDs the user expects (`--ids` given, or the eight of `--config`) must all
//! answer, else [`BenchError::Check`] (exit 1); without expectations, finding no servo is the
//! only "no".

use std::collections::BTreeSet;
use std::io::Write;

use landing_gear_protocol::dxl::InstructionPacket;

use super::format::{joint_name, model_label};
use super::{report_health, BenchError, Bus, IdList, ScanArgs};
use crate::bus::{BusError, ServoInfo};
use crate::config::DaemonConfig;
use crate::daemon::PARSER_RESYNC_GAP;
use crate::health::HealthSnapshot;

/// PINGs per found servo to measure a lossy bus's PING loss.
const PROBE_PINGS: u32 = 6;

/// Accepted chance that a present servo is missed on a lossy bus.
const MISS_TARGET: f64 = 1e-4;

/// Most passes over the silent IDs on a lossy bus (a bus losing 60 % of PING exchanges needs
/// 19 for [`MISS_TARGET`]; past that the bus is beyond use and the report says how lossy).
const MAX_PASSES: u32 = 30;

/// A servo found by a scan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Found {
    id: u8,
    baud: u32,
    info: Option<ServoInfo>,
}

/// Sum of the counters that betray noise or late replies on the bus.
fn noise(h: &HealthSnapshot) -> u64 {
    h.bus.checksum_failures + h.bus.dropped_bytes + h.bus.wrong_id + h.bus.retries
}

/// What to scan and what must be found.
struct Plan {
    ids: IdList,
    /// IDs that must answer (at some baud rate); empty = no expectation.
    expected: Vec<u8>,
}

fn plan(args: &ScanArgs) -> Result<Plan, BenchError> {
    let config_ids = match &args.config {
        Some(path) => Some(DaemonConfig::load(path)?.servos.ids),
        None => None,
    };
    Ok(match (&args.ids, config_ids) {
        (Some(ids), Some(cfg)) => Plan {
            ids: ids.clone(),
            expected: cfg.to_vec(),
        },
        (Some(ids), None) => Plan {
            ids: ids.clone(),
            expected: ids.ids().to_vec(),
        },
        (None, Some(cfg)) => Plan {
            ids: IdList::from_ids(&cfg),
            expected: cfg.to_vec(),
        },
        (None, None) => Plan {
            ids: IdList::range(0, landing_gear_protocol::dxl::MAX_ID),
            expected: Vec::new(),
        },
    })
}

pub(super) async fn run(args: &ScanArgs, out: &mut (dyn Write + Send)) -> Result<(), BenchError> {
    let rates = args.baud.rates();
    let Some(&first) = rates.first() else {
        return Err(BenchError::Usage("--baud: no baud rate given".to_owned()));
    };
    let plan = plan(args)?;
    let mut bus = Bus::open(&args.bus, first)?;
    let mut found: Vec<Found> = Vec::new();
    for &baud in rates {
        bus.set_baud(baud)?;
        let here = scan_at(&mut bus, &plan.ids, baud, out).await?;
        found.extend(here);
    }
    let ids: BTreeSet<u8> = found.iter().map(|f| f.id).collect();
    match found.len() {
        0 => writeln!(out, "no servo answered")?,
        n => writeln!(
            out,
            "found {n} servo{} (IDs {})",
            if n == 1 { "" } else { "s" },
            ids.iter().map(u8::to_string).collect::<Vec<_>>().join(", ")
        )?,
    }
    report_health(out, &bus, true)?;
    let rates_text = rates
        .iter()
        .map(u32::to_string)
        .collect::<Vec<_>>()
        .join(", ");
    if found.is_empty() {
        return Err(BenchError::Check(format!(
            "no servo answered on {} at {rates_text} bps (IDs {}): check the power, the wiring \
             and the baud rate (--baud all tries every AX rate)",
            args.bus.port.display(),
            plan.ids
        )));
    }
    let missing: Vec<u8> = plan
        .expected
        .iter()
        .copied()
        .filter(|id| !ids.contains(id))
        .collect();
    if !missing.is_empty() {
        return Err(BenchError::Check(format!(
            "expected servo{} {} did not answer at {rates_text} bps",
            if missing.len() == 1 { "" } else { "s" },
            IdList::from_ids(&missing)
        )));
    }
    Ok(())
}

/// Passes over the silent IDs so that a servo whose PING exchange is lost with probability
/// `loss` stays unseen with probability below [`MISS_TARGET`]: `loss^(1 + passes) <= target`.
fn passes_for(loss: f64, retries: u8) -> u32 {
    let at_least = u32::from(retries);
    if loss.is_nan() || loss <= 0.0 {
        return at_least;
    }
    if loss >= 1.0 {
        return MAX_PASSES;
    }
    let attempts = (MISS_TARGET.ln() / loss.ln()).ceil();
    let passes = if attempts.is_finite() {
        (attempts as u32).saturating_sub(1)
    } else {
        MAX_PASSES
    };
    passes.clamp(at_least, MAX_PASSES)
}

/// One baud rate: the fast pass, identification, and on a lossy bus the loss-driven passes.
async fn scan_at(
    bus: &mut Bus,
    ids: &IdList,
    baud: u32,
    out: &mut (dyn Write + Send),
) -> Result<Vec<Found>, BenchError> {
    let per_id = InstructionPacket::ping(0)
        .ok()
        .and_then(|p| bus.master.reply_timeout(&p))
        .unwrap_or_default();
    writeln!(
        out,
        "scanning IDs {ids} at {baud} bps (per-ID timeout {:.1} ms)",
        per_id.as_secs_f64() * 1e3
    )?;
    let retries = bus.retries;
    let before = noise(&bus.health());

    bus.set_retries(0);
    let mut present: BTreeSet<u8> = BTreeSet::new();
    let mut silent: Vec<u8> = Vec::new();
    let mut answering: BTreeSet<u8> = BTreeSet::new();
    for &id in ids.ids() {
        classify(bus, id, &mut present, &mut silent, &mut answering).await?;
    }
    let mut found = Vec::new();
    let mut header = false;
    identify(bus, baud, retries, &present, &mut found, &mut header, out).await?;
    let lossy = noise(&bus.health()) > before || !answering.is_empty();

    let passes = if lossy {
        tokio::time::sleep(PARSER_RESYNC_GAP).await;
        let loss = measure_loss(bus, &present).await?;
        let passes = passes_for(loss.unwrap_or(1.0), retries);
        writeln!(
            out,
            "  lossy bus: {}; {passes} more pass{} over the silent IDs",
            match loss {
                Some(l) => format!("{:.0} % of PING exchanges lost", l * 100.0),
                None => "PING loss unknown (no servo answered)".to_owned(),
            },
            if passes == 1 { "" } else { "es" }
        )?;
        passes
    } else {
        // A clean bus: only IDs that answered unusably are worth another look.
        u32::from(retries)
    };
    for pass in 0..passes {
        let mut todo: Vec<u8> = answering.iter().copied().collect();
        if lossy {
            todo.extend(silent.iter().copied());
        }
        todo.retain(|id| !present.contains(id));
        todo.sort_unstable();
        todo.dedup();
        if todo.is_empty() {
            break;
        }
        tracing::debug!(baud, pass = pass + 1, ids = todo.len(), "scan retry pass");
        // A servo's parser that took a mangled LEN byte swallows every packet until 100 ms of
        // silence: without the gap one lost byte can eat a whole pass.
        tokio::time::sleep(PARSER_RESYNC_GAP).await;
        silent.clear();
        answering.clear();
        let mut new = BTreeSet::new();
        for id in todo {
            classify(bus, id, &mut new, &mut silent, &mut answering).await?;
        }
        identify(bus, baud, retries, &new, &mut found, &mut header, out).await?;
        present.extend(new);
    }
    bus.set_retries(retries);
    found.sort_by_key(|f| f.id);
    Ok(found)
}

/// The share of PING exchanges lost, measured on servos known to be there; `None` without any.
async fn measure_loss(bus: &mut Bus, present: &BTreeSet<u8>) -> Result<Option<f64>, BenchError> {
    if present.is_empty() {
        return Ok(None);
    }
    let (mut sent, mut lost) = (0u32, 0u32);
    for &id in present {
        for _ in 0..PROBE_PINGS {
            sent += 1;
            match bus.master.ping(id).await {
                Ok(_) => {}
                Err(e) if e.is_retryable() => lost += 1,
                Err(e) => return Err(bus.err(e)),
            }
        }
    }
    Ok(Some(f64::from(lost) / f64::from(sent)))
}

/// Reads model and firmware of `ids` (with the full retries: they are known to be there) and
/// writes their rows.
async fn identify(
    bus: &mut Bus,
    baud: u32,
    retries: u8,
    ids: &BTreeSet<u8>,
    found: &mut Vec<Found>,
    header: &mut bool,
    out: &mut (dyn Write + Send),
) -> Result<(), BenchError> {
    bus.set_retries(retries);
    for &id in ids {
        if !*header {
            writeln!(out, "  ID  model     number  firmware  baud     joint")?;
            *header = true;
        }
        let info = match bus.master.identify(id).await {
            Ok(r) => Some(r.value),
            // Status Return Level 0 answers PING only; still a servo.
            Err(BusError::Timeout { .. }) => None,
            Err(e) if e.is_retryable() || e.is_device_error() => None,
            Err(e) => return Err(bus.err(e)),
        };
        let f = Found { id, baud, info };
        write_row(out, &f)?;
        found.push(f);
    }
    bus.set_retries(0);
    Ok(())
}

/// One PING of `id`: present, silent, or answering but unusable (corrupt, rejected).
async fn classify(
    bus: &mut Bus,
    id: u8,
    present: &mut BTreeSet<u8>,
    silent: &mut Vec<u8>,
    answering: &mut BTreeSet<u8>,
) -> Result<(), BenchError> {
    match bus.master.ping(id).await {
        Ok(_) => {
            present.insert(id);
        }
        Err(BusError::Timeout { .. }) => silent.push(id),
        Err(BusError::WrongId { actual, .. }) => {
            // A late reply from an earlier ID (or a corrupted one): look at both again.
            silent.push(id);
            if !present.contains(&actual) {
                answering.insert(actual);
            }
        }
        Err(e @ (BusError::Corrupt { .. } | BusError::Rejected { .. })) => {
            tracing::debug!(id, error = %e, "scan: servo answered unusably");
            answering.insert(id);
        }
        Err(e) => return Err(bus.err(e)),
    }
    Ok(())
}

fn write_row(out: &mut (dyn Write + Send), f: &Found) -> Result<(), BenchError> {
    let joint = joint_name(f.id).unwrap_or("");
    match f.info {
        Some(i) => writeln!(
            out,
            "{:>4}  {:<8}  {:>6}  {:>8}  {:<7}  {}",
            f.id,
            model_label(i.model_number),
            i.model_number,
            i.firmware,
            f.baud,
            joint
        )?,
        None => writeln!(
            out,
            "{:>4}  {:<8}  {:>6}  {:>8}  {:<7}  model not read (answers PING only?)",
            f.id, "?", "-", "-", f.baud
        )?,
    }
    Ok(())
}

/// The per-ID deadline of a scan at `baud` with `padding`, for the docs and tests: PING (6
/// bytes) and its reply (6 bytes) on the wire, the longest return delay, the padding.
#[cfg(test)]
fn per_id_deadline(baud: u32, padding: std::time::Duration) -> std::time::Duration {
    landing_gear_protocol::dxl::timing::reply_timeout(
        6,
        6,
        baud,
        super::MAX_RETURN_DELAY_US,
        padding,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn passes_follow_the_measured_loss() {
        // Clean: the user's retries only.
        assert_eq!(passes_for(0.0, 3), 3);
        // 46 % of PING exchanges lost (5 % of 12 bytes each): 0.46^12 < 1e-4 <= 0.46^11.
        assert_eq!(passes_for(0.46, 3), 11);
        assert!(0.46f64.powi(12) < MISS_TARGET && 0.46f64.powi(11) >= MISS_TARGET);
        assert_eq!(passes_for(0.99, 3), MAX_PASSES);
        assert_eq!(passes_for(1.0, 0), MAX_PASSES);
        assert_eq!(passes_for(f64::NAN, 2), 2);
    }

    #[test]
    fn the_per_id_deadline_shrinks_with_the_baud_rate() {
        let fast = per_id_deadline(1_000_000, Duration::ZERO);
        let slow = per_id_deadline(9_600, Duration::ZERO);
        // 12 bytes * 10 bits at 1 Mbps = 120 us, plus 508 us of return delay.
        assert!(fast >= Duration::from_micros(628), "{fast:?}");
        assert!(fast < Duration::from_millis(1), "{fast:?}");
        // 120 bits at 9600 bps = 12.5 ms.
        assert!(slow >= Duration::from_micros(12_500 + 508), "{slow:?}");
    }
}

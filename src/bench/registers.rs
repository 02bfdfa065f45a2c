//! `ping`, `read`, `write` and `torque`: one servo's registers by name.

use std::io::Write;
use std::time::Instant;

use landing_gear_protocol::ax18::{reg, Area, Register, TABLE, TABLE_LEN};
use landing_gear_protocol::dxl::timing::StatusReturnLevel;
use landing_gear_protocol::dxl::ErrorBits;

use super::format::{model_label, raw_and_units};
use super::parse::{self, IdList};
use super::{report_health, BenchError, Bus, OnOff, PingArgs, ReadArgs, TorqueArgs, WriteArgs};
use crate::bus::{Ack, BusError};

/// Writes an alarm line when the servo reported hardware alarms with its answer.
fn report_alarms(
    out: &mut (dyn Write + Send),
    id: u8,
    alarms: ErrorBits,
) -> Result<(), BenchError> {
    if !alarms.is_empty() {
        writeln!(out, "servo {id} reports alarm: {alarms}")?;
    }
    Ok(())
}

/// `ping ID`: PING, then the model and firmware when the servo answers READ.
pub(super) async fn ping(args: &PingArgs, out: &mut (dyn Write + Send)) -> Result<(), BenchError> {
    let mut bus = Bus::open(&args.bus, args.baud)?;
    let id = args.id;
    let start = Instant::now();
    let r = bus.master.ping(id).await.map_err(|e| bus.err(e))?;
    let rtt = start.elapsed();
    write!(
        out,
        "servo {id} answered PING at {} bps in {:.1} ms",
        args.baud,
        rtt.as_secs_f64() * 1e3
    )?;
    match bus.master.identify(id).await {
        Ok(info) => writeln!(
            out,
            ": {} (model {}), firmware {}",
            model_label(info.value.model_number),
            info.value.model_number,
            info.value.firmware
        )?,
        Err(BusError::Timeout { .. }) => {
            writeln!(out, " but not READ (status return level 0?): model unknown")?
        }
        Err(e) => return Err(bus.err(e)),
    }
    report_alarms(out, id, r.alarms)?;
    report_health(out, &bus, false)
}

/// `read ID REGISTER`: one register, or `all` of them.
pub(super) async fn read(args: &ReadArgs, out: &mut (dyn Write + Send)) -> Result<(), BenchError> {
    let id = args.id;
    let all = args.register.trim().eq_ignore_ascii_case("all");
    let register = if all {
        None
    } else {
        Some(parse::register(&args.register)?)
    };
    let mut bus = Bus::open(&args.bus, args.baud)?;
    let result = match register {
        Some(r) => read_one(&mut bus, id, r, out).await,
        None => read_all(&mut bus, id, out).await,
    };
    match result {
        Err(BenchError::Timeout { .. }) => {
            // Tell a silent servo from one that only answers PING.
            if bus.master.ping(id).await.is_ok() {
                return Err(BenchError::Check(format!(
                    "servo {id} answers PING but not READ: its status return level is 0"
                )));
            }
            result
        }
        other => {
            other?;
            report_health(out, &bus, false)
        }
    }
}

async fn read_one(
    bus: &mut Bus,
    id: u8,
    r: &'static Register,
    out: &mut (dyn Write + Send),
) -> Result<(), BenchError> {
    let v = bus.read_reg(id, r).await?;
    writeln!(
        out,
        "servo {id}: {} = {}",
        r.name,
        raw_and_units(r, v.value)
    )?;
    report_alarms(out, id, v.alarms)
}

async fn read_all(bus: &mut Bus, id: u8, out: &mut (dyn Write + Send)) -> Result<(), BenchError> {
    // The whole table in one READ (50 bytes), as Dynamixel Wizard shows it.
    let len = u8::try_from(TABLE_LEN).unwrap_or(u8::MAX);
    let data = bus.master.read(id, 0, len).await.map_err(|e| bus.err(e))?;
    let bytes = data.value.as_slice();
    writeln!(out, "servo {id} control table:")?;
    writeln!(out, "addr  name                     area    access  value")?;
    for r in TABLE {
        let lo = usize::from(r.address);
        let raw = if r.width == 2 {
            u16::from_le_bytes([bytes[lo], bytes[lo + 1]])
        } else {
            u16::from(bytes[lo])
        };
        writeln!(
            out,
            "{:>4}  {:<24} {:<7} {:<7} {}",
            r.address,
            r.name,
            match r.area {
                Area::Eeprom => "EEPROM",
                Area::Ram => "RAM",
            },
            if r.is_writable() { "RW" } else { "R" },
            raw_and_units(r, raw)
        )?;
    }
    report_alarms(out, id, data.alarms)
}

/// `write ID REGISTER VALUE`: checked against the table first (before the port is even
/// opened), then against the servo's current settings (angle limits, lock, ID in use) read
/// from it, then written and read back.
pub(super) async fn write(
    args: &WriteArgs,
    out: &mut (dyn Write + Send),
) -> Result<(), BenchError> {
    let id = args.id;
    let r = parse::register(&args.register)?;
    let typed = parse::value(r, &args.value)?;
    let value = parse::check_table(r, typed)?;
    if let Some(path) = &args.config {
        check_against_config(path, id, r, typed)?;
    }

    let mut bus = Bus::open(&args.bus, args.baud)?;
    let level = bus.probe_level(id).await?;
    if level == StatusReturnLevel::PingOnly {
        return Err(BenchError::Check(format!(
            "servo {id} answers PING only (status return level 0): a write could not be \
             checked or confirmed; nothing was sent"
        )));
    }
    check_against_servo(&mut bus, id, r, typed).await?;
    let before = bus.read_reg(id, r).await?.value;
    bus.set_level(level);
    let ack = bus.write_reg(id, r, value).await?;
    if let Ack::Replied { alarms } = ack {
        report_alarms(out, id, alarms)?;
    }
    if r.address == reg::ID.address || r.address == reg::BAUD_RATE.address {
        writeln!(
            out,
            "servo {id}: {} = {} (was {}); it now answers {}",
            r.name,
            raw_and_units(r, value),
            raw_and_units(r, before),
            if r.address == reg::ID.address {
                format!("as ID {value}")
            } else {
                format!(
                    "at {}",
                    super::format::physical(r, value).unwrap_or_default()
                )
            }
        )?;
        return report_health(out, &bus, false);
    }
    let after = bus.read_reg(id, r).await?.value;
    writeln!(
        out,
        "servo {id}: {} = {} (was {})",
        r.name,
        raw_and_units(r, after),
        raw_and_units(r, before)
    )?;
    if after != value {
        return Err(BenchError::Check(format!(
            "servo {id}: wrote {} = {value} but it reads back {after}",
            r.name
        )));
    }
    report_health(out, &bus, false)
}

/// With `--config`: a goal or an angle limit must stay inside the configuration's joint limits
/// for the servo with this ID (the daemon clamps every goal to them; a looser EEPROM limit
/// would let the bench, or a fault, drive the joint where the daemon never goes).
fn check_against_config(
    path: &std::path::Path,
    id: u8,
    r: &'static Register,
    value: i64,
) -> Result<(), BenchError> {
    let cfg = crate::config::DaemonConfig::load(path)?;
    let Some(i) = cfg.servos.ids.iter().position(|&c| c == id) else {
        return Err(BenchError::Usage(format!(
            "servo {id} is not one of {}'s servos (servos.ids = {:?})",
            path.display(),
            cfg.servos.ids
        )));
    };
    let (cw, ccw) = (cfg.servos.cw_limit[i], cfg.servos.ccw_limit[i]);
    let why = |what: &str| format!("{}'s joint limits for servo {id} ({what})", path.display());
    if r.address == reg::GOAL_POSITION.address {
        parse::check_range(
            r,
            value,
            cw,
            ccw,
            why(&format!("servos.cw_limit[{i}]..servos.ccw_limit[{i}]")),
        )?;
    } else if r.address == reg::CW_ANGLE_LIMIT.address {
        // Tighter is fine; looser is refused.
        parse::check_range(
            r,
            value,
            cw,
            1023,
            why(&format!("servos.cw_limit[{i}] = {cw}")),
        )?;
    } else if r.address == reg::CCW_ANGLE_LIMIT.address {
        parse::check_range(
            r,
            value,
            0,
            ccw,
            why(&format!("servos.ccw_limit[{i}] = {ccw}")),
        )?;
    }
    Ok(())
}

/// An angle-limit write that would leave CW above CCW (the other limit read from the servo):
/// the servo would refuse every goal. Both 0 (wheel mode) is not inverted.
fn check_not_inverted(
    id: u8,
    r: &'static Register,
    value: i64,
    other: u16,
) -> Result<(), BenchError> {
    let (cw, ccw, other_name) = if r.address == reg::CW_ANGLE_LIMIT.address {
        (value, i64::from(other), reg::CCW_ANGLE_LIMIT.name)
    } else {
        (i64::from(other), value, reg::CW_ANGLE_LIMIT.name)
    };
    if cw > ccw {
        return Err(BenchError::Refused(format!(
            "{} = {value} would invert servo {id}'s angle limits: its {other_name} is {other} \
             and CW must not exceed CCW (write the other limit first); nothing was sent",
            r.name
        )));
    }
    Ok(())
}

/// The checks that need the servo's own state; all of them only read.
async fn check_against_servo(
    bus: &mut Bus,
    id: u8,
    r: &'static Register,
    value: i64,
) -> Result<(), BenchError> {
    if r.area == Area::Eeprom {
        let lock = bus.read_reg(id, &reg::LOCK).await?.value;
        if lock != 0 {
            return Err(BenchError::Refused(format!(
                "servo {id}'s EEPROM is locked (lock = 1) until it is power-cycled; \
                 nothing was sent"
            )));
        }
    }
    if r.address == reg::GOAL_POSITION.address || r.address == reg::MOVING_SPEED.address {
        let (cw, ccw) = bus.read_angle_limits(id).await?;
        let wheel = cw == 0 && ccw == 0;
        if r.address == reg::GOAL_POSITION.address && !wheel {
            // Outside CW..CCW the servo would refuse with the angle-limit bit and not move.
            parse::check_range(
                r,
                value,
                cw,
                ccw,
                format!("servo {id}'s angle limits (cw_angle_limit..ccw_angle_limit)"),
            )?;
        }
        if r.address == reg::MOVING_SPEED.address && !wheel {
            // Bit 10 is a direction only in wheel mode.
            parse::check_range(r, value, 0, 1023, format!("servo {id} in joint mode"))?;
        }
    }
    if r.address == reg::CW_ANGLE_LIMIT.address {
        let (_, ccw) = bus.read_angle_limits(id).await?;
        check_not_inverted(id, r, value, ccw)?;
    }
    if r.address == reg::CCW_ANGLE_LIMIT.address {
        let (cw, _) = bus.read_angle_limits(id).await?;
        check_not_inverted(id, r, value, cw)?;
    }
    if r.address == reg::ID.address && value != i64::from(id) {
        let new = u8::try_from(value).unwrap_or(u8::MAX);
        if bus.master.ping(new).await.is_ok() {
            return Err(BenchError::Refused(format!(
                "ID {new} is already taken by another servo on this bus; nothing was sent"
            )));
        }
    }
    Ok(())
}

/// `torque on|off IDS`: writes Torque Enable to each servo and reads it back; carries on past
/// a failing servo and reports every one.
pub(super) async fn torque(
    args: &TorqueArgs,
    out: &mut (dyn Write + Send),
) -> Result<(), BenchError> {
    let value = u16::from(args.state == OnOff::On);
    let mut bus = Bus::open(&args.bus, args.baud)?;
    let mut failures: Vec<(u8, BenchError)> = Vec::new();
    for &id in args.ids.ids() {
        match torque_one(&mut bus, id, value).await {
            Ok(now) => writeln!(
                out,
                "servo {id}: torque_enable = {}",
                raw_and_units(&reg::TORQUE_ENABLE, now)
            )?,
            Err(e) => {
                // Every error names the servo it concerns.
                writeln!(out, "{e}")?;
                failures.push((id, e));
            }
        }
    }
    report_health(out, &bus, false)?;
    summarize_failures(failures, &args.ids, "torque")
}

async fn torque_one(bus: &mut Bus, id: u8, value: u16) -> Result<u16, BenchError> {
    let level = bus.probe_level(id).await?;
    bus.set_level(level);
    bus.write_reg(id, &reg::TORQUE_ENABLE, value).await?;
    if level == StatusReturnLevel::PingOnly {
        // Nothing can be read back; the write went out unconfirmed.
        return Ok(value);
    }
    bus.set_level(StatusReturnLevel::All);
    let now = bus.read_reg(id, &reg::TORQUE_ENABLE).await?.value;
    if now != value {
        return Err(BenchError::Check(format!(
            "servo {id}: torque_enable reads back {now} after writing {value}"
        )));
    }
    Ok(now)
}

/// One failing servo: its own error (a [`BenchError::Timeout`] names it); several: a summary.
pub(super) fn summarize_failures(
    mut failures: Vec<(u8, BenchError)>,
    all: &IdList,
    what: &str,
) -> Result<(), BenchError> {
    match failures.len() {
        0 => Ok(()),
        1 => Err(failures.remove(0).1),
        n => Err(BenchError::Check(format!(
            "{what}: {n} of {} servos failed (IDs {})",
            all.ids().len(),
            failures
                .iter()
                .map(|(id, _)| id.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use landing_gear_protocol::ax18;

    #[test]
    fn named_registers_are_where_the_e_manual_puts_them() {
        for (r, addr) in [
            (&reg::ID, 3),
            (&reg::BAUD_RATE, 4),
            (&reg::CW_ANGLE_LIMIT, 6),
            (&reg::CCW_ANGLE_LIMIT, 8),
            (&reg::STATUS_RETURN_LEVEL, 16),
            (&reg::TORQUE_ENABLE, 24),
            (&reg::GOAL_POSITION, 30),
            (&reg::MOVING_SPEED, 32),
            (&reg::LOCK, 47),
        ] {
            assert_eq!(r.address, addr, "{}", r.name);
            assert_eq!(ax18::by_address(addr), Some(r));
        }
    }
}

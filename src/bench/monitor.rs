//! `monitor`: a live table of the servos' present values.
//!
//! Each refresh reads addresses 24..=46 of every servo in one READ (torque enable, goal, present
//! position, speed, load, voltage, temperature, moving), so a table of eight servos costs eight
//! round trips. On a terminal the table is redrawn in place (cursor home, clear to end of line);
//! otherwise successive tables are printed, one per refresh, which is what a log or a test reads.

use std::io::{IsTerminal, Write};
use std::time::Duration;

use landing_gear_protocol::ax18::{reg, units, Register};
use landing_gear_protocol::dxl::ErrorBits;

use super::format::joint_name;
use super::{health_line, BenchError, Bus, MonitorArgs};
use crate::bus::BusError;

/// First address of the block read per servo (Torque Enable).
const BLOCK_START: u8 = reg::TORQUE_ENABLE.address;
/// One past the last address read (Moving is 46).
const BLOCK_END: u8 = reg::MOVING.address + 1;

/// ANSI: cursor to the top-left corner.
const CURSOR_HOME: &str = "\x1b[H";
/// ANSI: clear the whole screen.
const CLEAR_SCREEN: &str = "\x1b[2J";
/// ANSI: clear from the cursor to the end of the line.
const CLEAR_LINE: &str = "\x1b[K";
/// ANSI: clear from the cursor to the end of the screen.
const CLEAR_BELOW: &str = "\x1b[J";

/// One servo's row: its values, or why there are none.
enum Row {
    Values { block: Vec<u8>, alarms: ErrorBits },
    Rejected(ErrorBits),
    Failed(String),
}

fn field(block: &[u8], r: &Register) -> u16 {
    let i = usize::from(r.address - BLOCK_START);
    if r.width == 2 {
        u16::from_le_bytes([block[i], block[i + 1]])
    } else {
        u16::from(block[i])
    }
}

pub(super) async fn run(
    args: &MonitorArgs,
    out: &mut (dyn Write + Send),
) -> Result<(), BenchError> {
    let mut bus = Bus::open(&args.bus, args.baud)?;
    let ansi = !args.plain && std::io::stdout().is_terminal();
    let mut tick = tokio::time::interval(Duration::from_millis(args.interval_ms.max(1)));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    if ansi {
        write!(out, "{CLEAR_SCREEN}")?;
    }
    let mut n: u64 = 0;
    let mut lines = Vec::new();
    // One listener (SIGINT and SIGTERM) for the whole run: once first polled it keeps a signal
    // that arrives during the bus reads, which a listener made anew each loop would lose.
    let stop = crate::signals::wait_for_stop();
    tokio::pin!(stop);
    loop {
        if args.count.is_some_and(|c| n >= c) {
            break;
        }
        if args.count.is_some() {
            tick.tick().await;
        } else {
            tokio::select! {
                _ = tick.tick() => {}
                () = &mut stop => break,
            }
        }
        n += 1;
        lines.clear();
        lines.push(format!(
            "monitor {} at {} bps, refresh {n}",
            args.bus.port.display(),
            args.baud
        ));
        lines.push(format!(
            "{:>3}  {:<8} {:>6} {:>5} {:>16} {:>9} {:>8} {:>6} {:>5} {:>6}  errors",
            "ID", "joint", "torque", "goal", "position", "speed", "load", "volt", "temp", "moving"
        ));
        for &id in args.ids.ids() {
            let row = read_row(&mut bus, id).await?;
            lines.push(format_row(id, &row));
        }
        lines.push(health_line(&bus.health()));
        if ansi {
            write!(out, "{CURSOR_HOME}")?;
            for l in &lines {
                write!(out, "{l}{CLEAR_LINE}\r\n")?;
            }
            write!(out, "{CLEAR_BELOW}")?;
        } else {
            for l in &lines {
                writeln!(out, "{l}")?;
            }
            writeln!(out)?;
        }
        out.flush()?;
    }
    Ok(())
}

async fn read_row(bus: &mut Bus, id: u8) -> Result<Row, BenchError> {
    match bus
        .master
        .read(id, BLOCK_START, BLOCK_END - BLOCK_START)
        .await
    {
        Ok(r) => Ok(Row::Values {
            block: r.value.as_slice().to_vec(),
            alarms: r.alarms,
        }),
        Err(BusError::Rejected { bits, .. }) => Ok(Row::Rejected(bits)),
        // The link itself is gone: no point in more tables.
        Err(e @ (BusError::Closed | BusError::Io(_) | BusError::WriteStalled { .. })) => {
            Err(bus.err(e))
        }
        Err(e) => Ok(Row::Failed(bus.err(e).to_string())),
    }
}

fn format_row(id: u8, row: &Row) -> String {
    let joint = joint_name(id).unwrap_or("");
    match row {
        Row::Values { block, alarms } => {
            let pos = field(block, &reg::PRESENT_POSITION);
            format!(
                "{id:>3}  {joint:<8} {:>6} {:>5} {:>16} {:>9} {:>8} {:>6} {:>5} {:>6}  {alarms}",
                if field(block, &reg::TORQUE_ENABLE) != 0 {
                    "on"
                } else {
                    "off"
                },
                field(block, &reg::GOAL_POSITION),
                format!("{pos} ({:+.1} deg)", units::ticks_to_deg(pos)),
                format!(
                    "{:+.1} rpm",
                    units::present_speed_to_rpm(field(block, &reg::PRESENT_SPEED))
                ),
                format!(
                    "{:+.1} %",
                    units::load_to_fraction(field(block, &reg::PRESENT_LOAD)) * 100.0
                ),
                format!(
                    "{:.1} V",
                    f64::from(field(block, &reg::PRESENT_VOLTAGE)) / 10.0
                ),
                format!("{} C", field(block, &reg::PRESENT_TEMPERATURE)),
                if field(block, &reg::MOVING) != 0 {
                    "yes"
                } else {
                    "no"
                },
            )
        }
        Row::Rejected(bits) => format!("{id:>3}  {joint:<8} refused the read: {bits}"),
        Row::Failed(why) => format!("{id:>3}  {joint:<8} {why}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_shows_units() {
        let mut block = vec![0u8; usize::from(BLOCK_END - BLOCK_START)];
        let mut put = |r: &Register, v: u16| {
            let i = usize::from(r.address - BLOCK_START);
            block[i] = v.to_le_bytes()[0];
            if r.width == 2 {
                block[i + 1] = v.to_le_bytes()[1];
            }
        };
        put(&reg::TORQUE_ENABLE, 1);
        put(&reg::GOAL_POSITION, 819);
        put(&reg::PRESENT_POSITION, 819);
        put(&reg::PRESENT_SPEED, 1024 + 10);
        put(&reg::PRESENT_LOAD, 100);
        put(&reg::PRESENT_VOLTAGE, 120);
        put(&reg::PRESENT_TEMPERATURE, 32);
        let row = format_row(
            1,
            &Row::Values {
                block,
                alarms: ErrorBits(ErrorBits::OVERLOAD),
            },
        );
        for part in [
            "LF hip",
            " on ",
            "819 (+89.9 deg)",
            "-1.1 rpm",
            "+9.8 %",
            "12.0 V",
            "32 C",
            "overload",
        ] {
            assert!(row.contains(part), "{part:?} in {row:?}");
        }
    }
}

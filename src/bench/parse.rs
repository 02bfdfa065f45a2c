//! Parsing of the bench command line's small languages: ID lists, baud lists, register names
//! and register values.

use std::fmt;
use std::str::FromStr;

use landing_gear_protocol::ax18::{self, units, Register, Unit, TABLE};
use landing_gear_protocol::dxl::MAX_ID;

use super::error::BenchError;

/// The baud rates an AX-series servo can be set to (e-manual Baud Rate table, register 4 values
/// 1, 3, 4, 7, 9, 16, 34, 103, 207), fastest first. 117647 is what value 16 really gives (the
/// table's "115200" target is 2.1 % off); 57600, 19200 and 9600 are the targets of values 34,
/// 103 and 207, within the 3 % a UART tolerates.
pub const AX_BAUD_RATES: [u32; 9] = [
    1_000_000, 500_000, 400_000, 250_000, 200_000, 117_647, 57_600, 19_200, 9_600,
];

/// A set of servo IDs in ascending order, written `1-8`, `1,3,5`, `0-253`, `1-3,7` or `all`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IdList(Vec<u8>);

impl IdList {
    /// The IDs, ascending, without duplicates.
    pub fn ids(&self) -> &[u8] {
        &self.0
    }

    /// The given IDs, sorted and deduplicated.
    pub fn from_ids(ids: &[u8]) -> Self {
        let mut v = ids.to_vec();
        v.sort_unstable();
        v.dedup();
        Self(v)
    }

    /// IDs `lo..=hi`.
    pub fn range(lo: u8, hi: u8) -> Self {
        Self((lo..=hi).collect())
    }
}

impl fmt::Display for IdList {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Collapse runs back into ranges for messages.
        let mut i = 0;
        let ids = &self.0;
        let mut first = true;
        while i < ids.len() {
            let mut j = i;
            while j + 1 < ids.len() && ids[j + 1] == ids[j] + 1 {
                j += 1;
            }
            if !first {
                f.write_str(",")?;
            }
            first = false;
            if j > i {
                write!(f, "{}-{}", ids[i], ids[j])?;
            } else {
                write!(f, "{}", ids[i])?;
            }
            i = j + 1;
        }
        Ok(())
    }
}

/// Longest `--ids` argument accepted, characters: `0-253` in single IDs with commas is 913.
const MAX_ID_LIST_CHARS: usize = 1024;

impl FromStr for IdList {
    type Err = String;

    /// Every ID in 0..=253, each listed once (a repeat is a typo worth pointing at), and at
    /// most [`MAX_ID_LIST_CHARS`] characters.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let s = s.trim();
        if s.len() > MAX_ID_LIST_CHARS {
            return Err(format!(
                "the ID list is {} characters long (at most {MAX_ID_LIST_CHARS}; use ranges \
                 such as 0-253)",
                s.len()
            ));
        }
        if s.eq_ignore_ascii_case("all") {
            return Ok(Self::range(0, MAX_ID));
        }
        let mut ids = Vec::new();
        for part in s.split(',').map(str::trim) {
            if part.is_empty() {
                return Err(format!("`{s}`: empty item in the ID list"));
            }
            let (lo, hi) = match part.split_once('-') {
                Some((a, b)) => (parse_id(a)?, parse_id(b)?),
                None => {
                    let id = parse_id(part)?;
                    (id, id)
                }
            };
            if lo > hi {
                return Err(format!("`{part}`: range runs backwards"));
            }
            for id in lo..=hi {
                if ids.contains(&id) {
                    return Err(format!("`{s}`: ID {id} is listed twice"));
                }
                ids.push(id);
            }
        }
        ids.sort_unstable();
        Ok(Self(ids))
    }
}

fn parse_id(s: &str) -> Result<u8, String> {
    let s = s.trim();
    match s.parse::<u16>() {
        Ok(v) if v <= u16::from(MAX_ID) => Ok(v as u8),
        Ok(_) => Err(format!(
            "ID {s} is out of range: servo IDs are 0..={MAX_ID} (254 is broadcast)"
        )),
        Err(_) => Err(format!("`{s}` is not a servo ID (expected 0..={MAX_ID})")),
    }
}

/// One servo ID, 0..=253 (a clap value parser).
pub fn servo_id(s: &str) -> Result<u8, String> {
    parse_id(s)
}

/// The baud rates to scan: `all` (every AX rate) or a comma-separated list.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BaudList(Vec<u32>);

impl BaudList {
    /// The rates in scan order.
    pub fn rates(&self) -> &[u32] {
        &self.0
    }
}

impl Default for BaudList {
    /// 1 Mbps only: the AX-18A factory rate and the prototype's.
    fn default() -> Self {
        Self(vec![1_000_000])
    }
}

impl FromStr for BaudList {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let s = s.trim();
        if s.eq_ignore_ascii_case("all") {
            return Ok(Self(AX_BAUD_RATES.to_vec()));
        }
        let mut rates = Vec::new();
        for part in s.split(',').map(str::trim) {
            let rate = parse_baud(part)?;
            if !rates.contains(&rate) {
                rates.push(rate);
            }
        }
        Ok(Self(rates))
    }
}

/// A bus baud rate, `1000000` or `1M`/`500k` style; must be a rate of the AX-18A's Baud Rate
/// table (e-manual; `units::AX18_BAUD_TABLE`), or the rate its value really gives (117647).
pub fn parse_baud(s: &str) -> Result<u32, String> {
    let t = s.trim();
    let (digits, scale) = match t.char_indices().last() {
        Some((i, 'M' | 'm')) => (&t[..i], 1_000_000.0),
        Some((i, 'k' | 'K')) => (&t[..i], 1_000.0),
        _ => (t, 1.0),
    };
    let rate = digits
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite() && *v > 0.0)
        .map(|v| (v * scale).round())
        .filter(|v| *v <= f64::from(u32::MAX))
        .ok_or_else(|| format!("`{s}` is not a baud rate (e.g. 1000000, 1M, 57600 or all)"))?
        as u32;
    if units::ax18_baud_code(rate).is_none() {
        return Err(format!(
            "{rate} baud is not in the AX-18A's Baud Rate table; accepted rates: {}",
            units::ax18_baud_list()
        ));
    }
    Ok(rate)
}

/// Looks a register up by snake_case name (`present_position`, also accepting `-` and any
/// case) or by the address of its low byte (`36`, `0x24`).
pub fn register(given: &str) -> Result<&'static Register, BenchError> {
    let key = given.trim().to_ascii_lowercase().replace(['-', ' '], "_");
    if let Some(address) = parse_int(&key).and_then(|v| u8::try_from(v).ok()) {
        if let Some(r) = ax18::by_address(address) {
            return Ok(r);
        }
        let hint = match ax18::containing(address) {
            Some(r) => format!(
                ": address {address} is the high byte of {} (use {} or {})",
                r.name, r.address, r.name
            ),
            None => format!(": the AX-18A control table ends at {}", ax18::TABLE_LEN - 1),
        };
        return Err(BenchError::UnknownRegister {
            given: given.to_owned(),
            hint,
        });
    }
    if let Some(r) = ax18::by_name(&key) {
        return Ok(r);
    }
    let close: Vec<&str> = TABLE
        .iter()
        .map(|r| r.name)
        .filter(|n| key.split('_').any(|w| w.len() > 2 && n.contains(w)))
        .collect();
    let hint = if close.is_empty() {
        format!(
            "; registers: {}",
            TABLE.iter().map(|r| r.name).collect::<Vec<_>>().join(", ")
        )
    } else {
        format!(", did you mean {}?", close.join(" or "))
    };
    Err(BenchError::UnknownRegister {
        given: given.to_owned(),
        hint,
    })
}

/// A decimal or `0x` hexadecimal integer, possibly negative.
fn parse_int(s: &str) -> Option<i64> {
    let s = s.trim();
    if let Some(hex) = s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        return i64::from_str_radix(hex, 16).ok();
    }
    s.parse().ok()
}

/// A value for `reg` as typed on the command line: a raw integer (decimal or `0x` hex), `on`/
/// `off` for switches, or degrees (`90deg`, `-45.5deg`) for positions. Returns the raw value,
/// not yet range-checked (see [`check_range`]), as `i64` so a negative or huge input can be
/// reported as typed.
pub fn value(reg: &Register, given: &str) -> Result<i64, BenchError> {
    let t = given.trim().to_ascii_lowercase();
    if let Some(v) = parse_int(&t) {
        return Ok(v);
    }
    if reg.unit == Unit::Bool {
        match t.as_str() {
            "on" | "true" | "yes" => return Ok(1),
            "off" | "false" | "no" => return Ok(0),
            _ => {}
        }
    }
    if reg.unit == Unit::Position {
        if let Some(deg) = t
            .strip_suffix("deg")
            .and_then(|d| d.trim().parse::<f64>().ok())
        {
            if deg.is_finite() {
                // Inverse of eq. 4.7, rounded; not clamped, so the range check sees it.
                return Ok(
                    (deg / units::DEG_PER_TICK + f64::from(units::TICKS_CENTER)).round() as i64,
                );
            }
        }
    }
    let forms = match reg.unit {
        Unit::Bool => "0, 1, on or off",
        Unit::Position => "raw ticks (e.g. 512) or degrees (e.g. 90deg)",
        _ => "a whole number (decimal or 0x hex)",
    };
    Err(BenchError::Usage(format!(
        "`{given}` is not a value for {}: expected {forms}",
        reg.name
    )))
}

/// Checks `value` against the control table's range for `reg` (and its access), before
/// anything is sent.
pub fn check_table(reg: &'static Register, value: i64) -> Result<u16, BenchError> {
    if !reg.is_writable() {
        return Err(BenchError::ReadOnly { register: reg.name });
    }
    check_range(reg, value, reg.min, reg.max, "the control table".to_owned())
}

/// Checks `value` against `min..=max`, naming where the bounds come from in the error.
pub fn check_range(
    reg: &'static Register,
    value: i64,
    min: u16,
    max: u16,
    why: String,
) -> Result<u16, BenchError> {
    if value < i64::from(min) || value > i64::from(max) {
        return Err(BenchError::OutOfRange {
            register: reg.name,
            value,
            min,
            max,
            why,
        });
    }
    // In range of a u16 range, so the cast is exact.
    Ok(value as u16)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use landing_gear_protocol::ax18::reg;

    #[test]
    fn id_lists() {
        assert_eq!("1-8".parse::<IdList>().unwrap(), IdList::range(1, 8));
        assert_eq!("1,3,5".parse::<IdList>().unwrap().ids(), &[1, 3, 5]);
        assert_eq!("7,1-3".parse::<IdList>().unwrap().ids(), &[1, 2, 3, 7]);
        let e = "7,1-3,2".parse::<IdList>().unwrap_err();
        assert!(e.contains("ID 2 is listed twice"), "{e}");
        assert!(
            "1,".repeat(600).parse::<IdList>().is_err(),
            "bounded length"
        );
        assert_eq!("all".parse::<IdList>().unwrap().ids().len(), 254);
        assert!("0-254".parse::<IdList>().is_err(), "254 is broadcast");
        assert!("5-1".parse::<IdList>().is_err());
        assert!("1,,2".parse::<IdList>().is_err());
        assert_eq!(
            "1-3,7,9-10".parse::<IdList>().unwrap().to_string(),
            "1-3,7,9-10"
        );
    }

    #[test]
    fn baud_lists_follow_the_ax_table() {
        // e-manual: value 16 gives 2 Mbps / 17 = 117647 (target 115200, -2.124 %).
        assert_eq!(units::bps_to_baud_code(117_647), Some(16));
        assert_eq!(units::bps_to_baud_code(115_200), Some(16));
        for (rate, code) in AX_BAUD_RATES
            .iter()
            .zip([1u8, 3, 4, 7, 9, 16, 34, 103, 207])
        {
            assert_eq!(units::bps_to_baud_code(*rate), Some(code), "{rate}");
        }
        assert_eq!("all".parse::<BaudList>().unwrap().rates(), &AX_BAUD_RATES);
        assert_eq!(
            "1M,57600,57600".parse::<BaudList>().unwrap().rates(),
            &[1_000_000, 57_600]
        );
        assert_eq!(BaudList::default().rates(), &[1_000_000]);
        assert!(
            "300000".parse::<BaudList>().is_err(),
            "no servo runs at 300 kbps"
        );
        assert!("fast".parse::<BaudList>().is_err());
        // 2 Mbps / 3 is a rate other Dynamixels run, but not in the AX-18A table.
        let e = "666667".parse::<BaudList>().unwrap_err();
        assert!(e.contains("accepted rates: 1000000, 500000"), "{e}");
        assert!("115200".parse::<BaudList>().is_ok());
        assert!("12345".parse::<BaudList>().is_err());
    }

    #[test]
    fn registers_by_name_or_address() {
        assert_eq!(register("present_position").unwrap().address, 36);
        assert_eq!(register("Goal-Position").unwrap().address, 30);
        assert_eq!(register("36").unwrap().name, "present_position");
        assert_eq!(register("0x18").unwrap().name, "torque_enable");
        let e = register("31").unwrap_err().to_string();
        assert!(e.contains("high byte of goal_position"), "{e}");
        let e = register("position").unwrap_err().to_string();
        assert!(
            e.contains("did you mean") && e.contains("goal_position"),
            "{e}"
        );
        assert!(register("x")
            .unwrap_err()
            .to_string()
            .contains("registers:"));
    }

    #[test]
    fn values_and_ranges() {
        let g = &reg::GOAL_POSITION;
        assert_eq!(value(g, "819").unwrap(), 819);
        assert_eq!(value(g, "0x200").unwrap(), 512);
        // Eq. 4.7: +90 deg is 512 + 90 * 512 / 150 = 819.2 -> 819.
        assert_eq!(value(g, "90deg").unwrap(), 819);
        assert_eq!(value(g, "-150deg").unwrap(), 0);
        assert_eq!(value(&reg::TORQUE_ENABLE, "on").unwrap(), 1);
        assert!(value(g, "on").is_err());
        assert_eq!(check_table(g, 1023).unwrap(), 1023);
        let e = check_table(g, 1024).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("0..=1023"), "{e}");
        let e = check_table(&reg::PRESENT_POSITION, 1).unwrap_err();
        assert!(matches!(e, BenchError::ReadOnly { .. }));
        assert!(check_table(g, -1).is_err());
    }
}

//! A servo's control-table image and the rules a WRITE must pass.

use super::{reg, units, Access, Area, Register, TABLE, TABLE_LEN};
use crate::dxl::ErrorBits;

/// Why a READ or WRITE of the control table is refused. A servo reports every variant with
/// the range error bit except [`AccessError::AngleLimit`], which has its own bit
/// (see [`AccessError::error_bits`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum AccessError {
    /// No bytes to read or write.
    #[error("empty access at address {address}")]
    Empty {
        /// Start address.
        address: u8,
    },
    /// The access runs past the end of the table (address 49).
    #[error("{len} bytes at address {address} run past the control table")]
    OutsideTable {
        /// Start address.
        address: u8,
        /// Bytes requested.
        len: usize,
    },
    /// A read-only register (or reserved byte) would be written.
    #[error("{register} is read-only")]
    ReadOnly {
        /// Register name.
        register: &'static str,
    },
    /// EEPROM (or clearing Lock) while Lock (47) is set.
    #[error("{register} is locked until power cycle")]
    Locked {
        /// Register name.
        register: &'static str,
    },
    /// The value a write would leave in a register is outside its valid range.
    #[error("{register} = {value} outside {min}..={max}")]
    OutOfRange {
        /// Register name.
        register: &'static str,
        /// Value after the write.
        value: u16,
        /// Lowest valid value.
        min: u16,
        /// Highest valid value.
        max: u16,
    },
    /// Goal Position outside CW..CCW Angle Limit in joint mode.
    #[error("goal position {goal} outside angle limits {cw}..={ccw}")]
    AngleLimit {
        /// Goal the write asked for.
        goal: u16,
        /// CW Angle Limit in force.
        cw: u16,
        /// CCW Angle Limit in force.
        ccw: u16,
    },
}

/// The errors a WRITE can meet (the same type as every control-table access error).
pub type WriteRejection = AccessError;

impl AccessError {
    /// The status error bit a servo answers this with: angle limit for
    /// [`AccessError::AngleLimit`], range for everything else.
    pub fn error_bits(&self) -> ErrorBits {
        match self {
            Self::AngleLimit { .. } => ErrorBits(ErrorBits::ANGLE_LIMIT),
            _ => ErrorBits(ErrorBits::RANGE),
        }
    }
}

/// The 50-byte control table of one servo. Plain bytes: `set`/`write_raw` change them without
/// checks (the emulator's own updates of present values); [`check_write`](Self::check_write)
/// applies the rules a WRITE from the bus must pass.
#[derive(Clone, PartialEq, Eq)]
pub struct ControlMemory {
    bytes: [u8; TABLE_LEN],
}

impl core::fmt::Debug for ControlMemory {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "ControlMemory({:02X?})", self.bytes)
    }
}

impl Default for ControlMemory {
    fn default() -> Self {
        Self::factory()
    }
}

impl ControlMemory {
    /// The AX-18A power-on image with the given ID: every register with an initial value set to
    /// it, the others (firmware version, calibration, present values, goal position) 0. The
    /// emulator fills those in; a real servo powers up with Goal Position = Present Position.
    pub fn ax18a(id: u8) -> Self {
        let mut m = Self {
            bytes: [0; TABLE_LEN],
        };
        for r in TABLE {
            if let Some(v) = r.initial {
                m.set(r, v);
            }
        }
        m.set_u8(&reg::ID, id);
        m
    }

    /// The factory image (ID 1), what RESET restores.
    pub fn factory() -> Self {
        Self::ax18a(1)
    }

    /// An image from raw bytes.
    pub fn from_bytes(bytes: [u8; TABLE_LEN]) -> Self {
        Self { bytes }
    }

    /// The raw bytes, address 0 first.
    pub fn as_bytes(&self) -> &[u8; TABLE_LEN] {
        &self.bytes
    }

    /// `len` bytes from `address` (what a READ returns).
    pub fn read(&self, address: u8, len: u8) -> Result<&[u8], AccessError> {
        let len = usize::from(len);
        if len == 0 {
            return Err(AccessError::Empty { address });
        }
        let start = usize::from(address);
        self.bytes
            .get(start..start + len)
            .ok_or(AccessError::OutsideTable { address, len })
    }

    /// A register's value (1 or 2 bytes, little-endian).
    #[inline]
    pub fn get(&self, r: &Register) -> u16 {
        let a = usize::from(r.address);
        let lo = self.bytes.get(a).copied().unwrap_or(0);
        if r.width < 2 {
            return u16::from(lo);
        }
        let hi = self.bytes.get(a + 1).copied().unwrap_or(0);
        u16::from_le_bytes([lo, hi])
    }

    /// A register's low byte (the whole value of a one-byte register).
    #[inline]
    pub fn get_u8(&self, r: &Register) -> u8 {
        self.get(r).to_le_bytes()[0]
    }

    /// A register's value; same as [`get`](Self::get).
    pub fn get_u16(&self, r: &Register) -> u16 {
        self.get(r)
    }

    /// Sets a register without checks (one-byte registers keep the low byte).
    #[inline]
    pub fn set(&mut self, r: &Register, value: u16) {
        let [lo, hi] = value.to_le_bytes();
        let a = usize::from(r.address);
        if let Some(b) = self.bytes.get_mut(a) {
            *b = lo;
        }
        if r.width >= 2 {
            if let Some(b) = self.bytes.get_mut(a + 1) {
                *b = hi;
            }
        }
    }

    /// Sets a register's low byte without checks.
    #[inline]
    pub fn set_u8(&mut self, r: &Register, value: u8) {
        if let Some(b) = self.bytes.get_mut(usize::from(r.address)) {
            *b = value;
        }
    }

    /// Sets a register without checks; same as [`set`](Self::set).
    pub fn set_u16(&mut self, r: &Register, value: u16) {
        self.set(r, value);
    }

    /// True when Lock (47) is set.
    pub fn is_locked(&self) -> bool {
        self.get_u8(&reg::LOCK) != 0
    }

    /// Copies `data` to `address` without any rule but the table bounds.
    pub fn write_raw(&mut self, address: u8, data: &[u8]) -> Result<(), AccessError> {
        let start = usize::from(address);
        let dst =
            self.bytes
                .get_mut(start..start + data.len())
                .ok_or(AccessError::OutsideTable {
                    address,
                    len: data.len(),
                })?;
        dst.copy_from_slice(data);
        Ok(())
    }

    /// Checks a WRITE of `data` at `address` as the servo firmware would, without changing
    /// anything. All or nothing: a write touching several registers, or only the high or low
    /// byte of a two-byte one, is judged on the values every touched register would hold
    /// afterwards. In order:
    /// 1. empty or past the table -> [`AccessError::Empty`] / [`AccessError::OutsideTable`];
    /// 2. any touched read-only register or reserved byte -> [`AccessError::ReadOnly`];
    /// 3. `locked` (Lock, 47, was set): any EEPROM register, or Lock back to 0 ->
    ///    [`AccessError::Locked`];
    /// 4. a resulting value outside the register's `min..=max` -> [`AccessError::OutOfRange`];
    /// 5. Goal Position touched and outside CW..=CCW Angle Limit in joint mode (limits not both
    ///    0) -> [`AccessError::AngleLimit`].
    pub fn check_write(&self, address: u8, data: &[u8], locked: bool) -> Result<(), AccessError> {
        if data.is_empty() {
            return Err(AccessError::Empty { address });
        }
        let mut after = self.clone();
        after.write_raw(address, data)?;
        let start = usize::from(address);
        let end = start + data.len();
        let touched = || {
            TABLE
                .iter()
                .filter(move |r| usize::from(r.address) < end && usize::from(r.end()) > start)
        };
        for r in touched() {
            if r.access == Access::R {
                return Err(AccessError::ReadOnly { register: r.name });
            }
        }
        if locked {
            for r in touched() {
                let relocks = r.address == reg::LOCK.address && after.get(r) == 0;
                if r.area == Area::Eeprom || relocks {
                    return Err(AccessError::Locked { register: r.name });
                }
            }
        }
        for r in touched() {
            let value = after.get(r);
            if value < r.min || value > r.max {
                return Err(AccessError::OutOfRange {
                    register: r.name,
                    value,
                    min: r.min,
                    max: r.max,
                });
            }
        }
        if touched().any(|r| r.address == reg::GOAL_POSITION.address) {
            let goal = after.get(&reg::GOAL_POSITION);
            let cw = after.get(&reg::CW_ANGLE_LIMIT);
            let ccw = after.get(&reg::CCW_ANGLE_LIMIT);
            let wheel_mode = cw == 0 && ccw == 0;
            if !wheel_mode && !(cw..=ccw).contains(&goal) {
                return Err(AccessError::AngleLimit { goal, cw, ccw });
            }
        }
        Ok(())
    }

    /// [`check_write`](Self::check_write), then the write itself if it passed.
    pub fn write_checked(
        &mut self,
        address: u8,
        data: &[u8],
        locked: bool,
    ) -> Result<(), AccessError> {
        self.check_write(address, data, locked)?;
        self.write_raw(address, data)
    }

    /// Goal Position in radians (eq. 4.7).
    pub fn goal_position_rad(&self) -> f64 {
        units::ticks_to_rad(self.get(&reg::GOAL_POSITION))
    }

    /// Present Position in radians (eq. 4.7).
    pub fn present_position_rad(&self) -> f64 {
        units::ticks_to_rad(self.get(&reg::PRESENT_POSITION))
    }
}

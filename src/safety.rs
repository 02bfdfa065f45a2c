//! Joint limits and the final clamp applied to every goal position right before it is encoded
//! for the wire (thesis Table 4-3 / App. C `servosLimits`; docs/CONVENTIONS.md).
//!
//! The writer takes a [`ClampedGoals`], which only [`JointLimits::clamp`] can build, so no code
//! path can send unclamped goals.

use serde::{Deserialize, Serialize};

/// Largest Goal Position register value of an AX-18A.
pub const MAX_TICKS: u16 = 1023;

/// Errors of the safety layer.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SafetyError {
    /// A limit pair is inverted or beyond the register range.
    #[error("servo id {id}: invalid angle limits cw {cw} .. ccw {ccw} (need cw <= ccw <= 1023)")]
    InvalidLimits {
        /// Servo ID (1..=8).
        id: u8,
        /// CW (lower) limit, ticks.
        cw: u16,
        /// CCW (upper) limit, ticks.
        ccw: u16,
    },
}

/// CW (lower) and CCW (upper) goal limits per servo, ticks; index = servo id - 1.
///
/// Defaults are the firmware's `servosLimits()` (docs/CONVENTIONS.md): left hips (IDs 1, 5)
/// 611..963, left knees (2, 6) 51..512, right hips (3, 7) 61..413, right knees (4, 8)
/// 512..973. Table 4-3 prints slightly different figures (e.g. left knee 106..512, right
/// knee 512..918); the firmware's are the ones the servos ran with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JointLimits {
    /// Lower limits (CW Angle Limit register), ticks.
    pub cw: [u16; 8],
    /// Upper limits (CCW Angle Limit register), ticks.
    pub ccw: [u16; 8],
}

impl Default for JointLimits {
    fn default() -> Self {
        Self {
            cw: [611, 51, 61, 512, 611, 51, 61, 512],
            ccw: [963, 512, 413, 973, 963, 512, 413, 973],
        }
    }
}

impl JointLimits {
    /// Validated limits: every pair must satisfy `cw <= ccw <= 1023`.
    pub fn new(cw: [u16; 8], ccw: [u16; 8]) -> Result<Self, SafetyError> {
        let limits = Self { cw, ccw };
        limits.validate()?;
        Ok(limits)
    }

    /// Checks every pair `cw <= ccw <= 1023` (for limits built from public fields or config).
    pub fn validate(&self) -> Result<(), SafetyError> {
        for i in 0..8 {
            if self.cw[i] > self.ccw[i] || self.ccw[i] > MAX_TICKS {
                return Err(SafetyError::InvalidLimits {
                    id: i as u8 + 1,
                    cw: self.cw[i],
                    ccw: self.ccw[i],
                });
            }
        }
        Ok(())
    }

    /// Clamps one servo's goal (index = servo id - 1) into its limits and the register range.
    ///
    /// Never panics: for an inverted pair (rejected by [`validate`](Self::validate)) the result
    /// is the lower of the two limits' admissible values, `min(ccw, 1023)`.
    pub fn clamp_one(&self, index: usize, goal: u16) -> u16 {
        let i = index.min(7);
        goal.max(self.cw[i]).min(self.ccw[i]).min(MAX_TICKS)
    }

    /// The final clamp: every goal into its servo's limits. The only way to build
    /// [`ClampedGoals`].
    pub fn clamp(&self, goals: &[u16; 8]) -> ClampedGoals {
        let mut out = [0u16; 8];
        for (i, (o, g)) in out.iter_mut().zip(goals).enumerate() {
            *o = self.clamp_one(i, *g);
        }
        ClampedGoals(out)
    }

    /// True when servo `index`'s goal is within its limits.
    pub fn contains(&self, index: usize, goal: u16) -> bool {
        index < 8 && (self.cw[index]..=self.ccw[index]).contains(&goal)
    }

    /// True when all eight goals are within their limits.
    pub fn contains_all(&self, goals: &[u16; 8]) -> bool {
        goals.iter().enumerate().all(|(i, g)| self.contains(i, *g))
    }
}

/// Goal positions that have passed [`JointLimits::clamp`]; the bus writer requires this type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClampedGoals([u16; 8]);

impl ClampedGoals {
    /// The clamped goals, ticks; index = servo id - 1.
    pub fn ticks(&self) -> &[u16; 8] {
        &self.0
    }

    /// The goal of servo `id` (1..=8), `None` for other IDs.
    pub fn get(&self, id: u8) -> Option<u16> {
        self.0.get(usize::from(id).checked_sub(1)?).copied()
    }
}

impl AsRef<[u16; 8]> for ClampedGoals {
    fn as_ref(&self) -> &[u16; 8] {
        &self.0
    }
}

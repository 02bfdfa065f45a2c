//! How the host is wired to the gear and who moves time: the two settings the host daemon
//! (`src/`) and the simulator (`hil/`) must agree on, defined once here.
//!
//! Plain data: no I/O, no clock reads. The serde and [`FromStr`] spellings are lowercase
//! (`arrangement = "split"` in the daemon's TOML, `--arrangement single` on the command line,
//! `pacing = "lockstep"` in a recording's metadata).

use core::fmt;
use core::str::FromStr;

use serde::{Deserialize, Serialize};

/// How the host reaches the servo bus and the sensor board (`TELEMETRY.md` section 5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Arrangement {
    /// Two links: a U2D2 (or USB2Dynamixel) for the Dynamixel bus, the board's USB port for
    /// telemetry only.
    #[default]
    Split,
    /// One link to the board, which passes the Dynamixel bytes through in `ToBus` / `FromBus`
    /// telemetry frames.
    Single,
}

impl Arrangement {
    /// Both arrangements, in declaration order.
    pub const ALL: [Arrangement; 2] = [Arrangement::Split, Arrangement::Single];

    /// The lowercase name (`"split"`, `"single"`), as serde and [`FromStr`] spell it.
    pub const fn as_str(self) -> &'static str {
        match self {
            Arrangement::Split => "split",
            Arrangement::Single => "single",
        }
    }
}

/// Who moves time in a session.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Pacing {
    /// Wall-clock time: the daemon cycles at its period, the simulator (if any) follows the wall
    /// clock, heartbeats are watchdog kicks.
    #[default]
    Realtime,
    /// Virtual time: each host heartbeat advances the simulator to its `until_us`
    /// (`TELEMETRY.md` section 5, "Lockstep"); deterministic for a seed.
    Lockstep,
}

impl Pacing {
    /// Both pacings, in declaration order.
    pub const ALL: [Pacing; 2] = [Pacing::Realtime, Pacing::Lockstep];

    /// The lowercase name (`"realtime"`, `"lockstep"`), as serde and [`FromStr`] spell it.
    pub const fn as_str(self) -> &'static str {
        match self {
            Pacing::Realtime => "realtime",
            Pacing::Lockstep => "lockstep",
        }
    }
}

/// A name that is not one of the values of [`Arrangement`] or [`Pacing`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} `{name}` (expected {expected})")]
pub struct ParseLinkError {
    /// Which setting was parsed (`"arrangement"`, `"pacing"`).
    pub what: &'static str,
    /// The rejected text.
    pub name: String,
    /// The accepted names, for the message.
    pub expected: &'static str,
}

impl FromStr for Arrangement {
    type Err = ParseLinkError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|a| a.as_str() == s)
            .ok_or_else(|| ParseLinkError {
                what: "arrangement",
                name: s.to_owned(),
                expected: "`split` or `single`",
            })
    }
}

impl FromStr for Pacing {
    type Err = ParseLinkError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|p| p.as_str() == s)
            .ok_or_else(|| ParseLinkError {
                what: "pacing",
                name: s.to_owned(),
                expected: "`realtime` or `lockstep`",
            })
    }
}

impl fmt::Display for Arrangement {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl fmt::Display for Pacing {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for a in Arrangement::ALL {
            assert_eq!(a.as_str().parse::<Arrangement>(), Ok(a));
            assert_eq!(a.to_string(), a.as_str());
        }
        for p in Pacing::ALL {
            assert_eq!(p.as_str().parse::<Pacing>(), Ok(p));
            assert_eq!(p.to_string(), p.as_str());
        }
        assert!("Split".parse::<Arrangement>().is_err());
        assert!("single-link".parse::<Arrangement>().is_err());
        assert!("real-time".parse::<Pacing>().is_err());
    }
}

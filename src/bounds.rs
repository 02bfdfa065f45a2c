//! Bounded parsers for the numbers `sim`, `land` and `run` take on the command line: a value out
//! of range is a clap usage error (exit 2) that names the flag's range.

use landing_gear_hil::serve::{MAX_TIME_SCALE, MIN_TIME_SCALE};

/// Longest `sim --duration`, simulated seconds (a day; 0 still means "until interrupted").
pub const MAX_DURATION_S: f64 = 86_400.0;

/// A seed: a whole number 0..=2^64-1 (negative numbers are refused by name, not as a flag).
pub fn parse_seed(s: &str) -> Result<u64, String> {
    s.trim().parse::<u64>().map_err(|_| {
        format!(
            "`{s}` is not a seed: a seed is a whole number 0..={}",
            u64::MAX
        )
    })
}

/// Simulated seconds per wall-clock second, [`MIN_TIME_SCALE`]..=[`MAX_TIME_SCALE`] (beyond
/// that the plant cannot keep up and the serving loop would only fall behind).
pub fn parse_time_scale(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number"))?;
    if v.is_finite() && (MIN_TIME_SCALE..=MAX_TIME_SCALE).contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "{s} is outside {MIN_TIME_SCALE}..={MAX_TIME_SCALE} (simulated seconds per second)"
        ))
    }
}

/// Simulated seconds, 0..=[`MAX_DURATION_S`] (0: until interrupted).
pub fn parse_duration_s(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number of seconds"))?;
    if v.is_finite() && (0.0..=MAX_DURATION_S).contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "{s} is outside 0..={MAX_DURATION_S} seconds (0: until interrupted)"
        ))
    }
}

/// `land --after-lock`: seconds, 0..=[`crate::land::MAX_AFTER_LOCK`].
pub fn parse_after_lock(s: &str) -> Result<std::time::Duration, String> {
    let max = crate::land::MAX_AFTER_LOCK.as_secs_f64();
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number of seconds"))?;
    if v.is_finite() && (0.0..=max).contains(&v) {
        Ok(std::time::Duration::from_secs_f64(v))
    } else {
        Err(format!("{s} is outside 0..={max} seconds"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_are_inclusive_and_refuse_the_rest() {
        assert_eq!(parse_seed("0"), Ok(0));
        assert!(parse_seed("-1").is_err_and(|e| e.contains("whole number")));
        assert_eq!(parse_time_scale("100"), Ok(MAX_TIME_SCALE));
        assert!(parse_time_scale("1e8").is_err());
        assert!(parse_time_scale("NaN").is_err());
        assert!(parse_time_scale("0").is_err());
        assert_eq!(parse_duration_s("0"), Ok(0.0));
        assert!(parse_duration_s("-1").is_err());
        assert!(parse_duration_s("inf").is_err());
        assert_eq!(parse_after_lock("5"), Ok(std::time::Duration::from_secs(5)));
        assert!(parse_after_lock("60.5").is_err());
        assert!(parse_after_lock("-1").is_err());
        assert!(parse_after_lock("NaN").is_err());
    }
}

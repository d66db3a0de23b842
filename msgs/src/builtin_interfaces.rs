//! `builtin_interfaces`: [`Time`] and [`Duration`].

use serde::{Deserialize, Serialize};

use crate::ros_message;

/// A point in time: seconds and nanoseconds since the epoch (or since sim start on sim time).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize,
)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds within the second, `< 1_000_000_000`.
    pub nanosec: u32,
}
ros_message!(Time, "defs", "builtin_interfaces", "Time", []);

/// A span of time in seconds and nanoseconds.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize,
)]
pub struct Duration {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds within the second, `< 1_000_000_000`.
    pub nanosec: u32,
}
ros_message!(Duration, "defs", "builtin_interfaces", "Duration", []);

const NS_PER_S: i64 = 1_000_000_000;

impl Time {
    /// The time `ns` nanoseconds after zero; saturates at the range of `sec`.
    pub fn from_nanos(ns: i64) -> Time {
        let sec = ns.div_euclid(NS_PER_S);
        let nanosec = ns.rem_euclid(NS_PER_S) as u32;
        match i32::try_from(sec) {
            Ok(sec) => Time { sec, nanosec },
            Err(_) if sec < 0 => Time { sec: i32::MIN, nanosec: 0 },
            Err(_) => Time { sec: i32::MAX, nanosec: (NS_PER_S - 1) as u32 },
        }
    }

    /// Nanoseconds after zero.
    pub fn as_nanos(&self) -> i64 {
        i64::from(self.sec) * NS_PER_S + i64::from(self.nanosec)
    }

    /// The time `s` seconds after zero, rounded to the nearest nanosecond.
    pub fn from_secs_f64(s: f64) -> Time {
        Time::from_nanos((s * 1e9).round() as i64)
    }

    /// Seconds after zero.
    pub fn as_secs_f64(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

impl Duration {
    /// A duration of `ns` nanoseconds.
    pub fn from_nanos(ns: i64) -> Duration {
        let t = Time::from_nanos(ns);
        Duration { sec: t.sec, nanosec: t.nanosec }
    }

    /// Length in nanoseconds.
    pub fn as_nanos(&self) -> i64 {
        i64::from(self.sec) * NS_PER_S + i64::from(self.nanosec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nanos_round_trip_including_negative() {
        for ns in [0i64, 1, 999_999_999, 1_000_000_000, 1_234_567_890_123, -1, -1_500_000_000] {
            let t = Time::from_nanos(ns);
            assert!(t.nanosec < 1_000_000_000);
            assert_eq!(t.as_nanos(), ns);
        }
        assert_eq!(Time::from_nanos(-1), Time { sec: -1, nanosec: 999_999_999 });
    }

    #[test]
    fn out_of_range_saturates() {
        assert_eq!(Time::from_nanos(i64::MAX).sec, i32::MAX);
        assert_eq!(Time::from_nanos(i64::MIN), Time { sec: i32::MIN, nanosec: 0 });
    }

    #[test]
    fn seconds_conversion() {
        assert_eq!(Time::from_secs_f64(1.25), Time { sec: 1, nanosec: 250_000_000 });
        assert!((Time { sec: 2, nanosec: 500_000_000 }.as_secs_f64() - 2.5).abs() < 1e-12);
    }
}

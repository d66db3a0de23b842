//! The heartbeat every node publishes on `/rpl/health` (rpl_msgs/NodeHealth), about once per
//! period, so a supervisor or a user can see that the node's main loop runs and what it counted.

use std::time::Duration;

use rpl_msgs::{builtin_interfaces::Time, rpl_msgs::NodeHealth, std_msgs::Header};

/// Topic of the heartbeats.
pub const HEALTH_TOPIC: &str = "/rpl/health";

/// Builds heartbeats on a period; the caller publishes them (so this stays pure and testable).
#[derive(Debug)]
pub struct Heartbeat {
    period: Duration,
    started: Duration,
    next_due: Duration,
    beats: u64,
    msg: NodeHealth,
}

impl Heartbeat {
    /// A heartbeat for `node` every `period`, the first due at `now` (times are monotonic, from
    /// any fixed origin: wall time since the node started, or a bus's virtual time).
    pub fn new(node: &str, period: Duration, now: Duration) -> Heartbeat {
        Heartbeat {
            period,
            started: now,
            next_due: now,
            beats: 0,
            msg: NodeHealth { node: node.to_string(), ..NodeHealth::default() },
        }
    }

    /// Time until the next heartbeat is due (zero if overdue).
    pub fn until_due(&self, now: Duration) -> Duration {
        self.next_due.saturating_sub(now)
    }

    /// The heartbeat to publish, if one is due at `now`. `counters` are copied in, names are
    /// only re-allocated when they change.
    pub fn poll(
        &mut self,
        now: Duration,
        stamp: Time,
        level: u8,
        message: &str,
        counters: &[(&str, u64)],
    ) -> Option<&NodeHealth> {
        if now < self.next_due {
            return None;
        }
        // Skip missed periods rather than bursting.
        while self.next_due <= now {
            self.next_due += self.period;
        }
        Some(self.build(now, stamp, level, message, counters))
    }

    /// The heartbeat to publish now, due or not (the last one of a stopping node, so its final
    /// counters are seen).
    pub fn force(
        &mut self,
        now: Duration,
        stamp: Time,
        level: u8,
        message: &str,
        counters: &[(&str, u64)],
    ) -> &NodeHealth {
        self.build(now, stamp, level, message, counters)
    }

    fn build(
        &mut self,
        now: Duration,
        stamp: Time,
        level: u8,
        message: &str,
        counters: &[(&str, u64)],
    ) -> &NodeHealth {
        let m = &mut self.msg;
        m.header = Header { stamp, frame_id: String::new() };
        m.level = level;
        if m.message != message {
            m.message = message.to_string();
        }
        m.uptime = now.saturating_sub(self.started).as_secs_f64();
        let names_same = m.counter_names.len() == counters.len()
            && m.counter_names.iter().zip(counters).all(|(a, (b, _))| a == b);
        if !names_same {
            m.counter_names = counters.iter().map(|(n, _)| n.to_string()).collect();
        }
        m.counter_values.clear();
        m.counter_values.extend(counters.iter().map(|(_, v)| *v));
        m.seq = self.beats;
        self.beats += 1;
        &self.msg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn beats_once_per_period_with_counters() {
        let t0 = Duration::from_secs(7);
        let mut h = Heartbeat::new("/rpl/bridge", Duration::from_secs(1), t0);
        let m = h.poll(t0, Time::default(), 0, "ok", &[("rx", 1)]).expect("first is due").clone();
        assert_eq!(
            (m.seq, m.node.as_str(), m.counter_values.as_slice()),
            (0, "/rpl/bridge", &[1u64][..])
        );
        assert!(h.poll(t0 + Duration::from_millis(500), Time::default(), 0, "ok", &[]).is_none());
        assert_eq!(h.until_due(t0 + Duration::from_millis(500)), Duration::from_millis(500));
        let m = h
            .poll(
                t0 + Duration::from_millis(3500),
                Time::default(),
                1,
                "slow",
                &[("rx", 9), ("drop", 2)],
            )
            .expect("due")
            .clone();
        assert_eq!(m.seq, 1);
        assert_eq!(m.level, 1);
        assert_eq!(m.message, "slow");
        assert_eq!(m.counter_names, ["rx", "drop"]);
        assert_eq!(m.counter_values, [9, 2]);
        assert!((m.uptime - 3.5).abs() < 1e-9);
        // Missed periods are skipped: the next is due at 4 s, not at 2 s.
        assert!(h.poll(t0 + Duration::from_millis(3600), Time::default(), 0, "", &[]).is_none());
        assert!(h.poll(t0 + Duration::from_millis(4000), Time::default(), 0, "", &[]).is_some());
        // A forced beat goes out at once and does not move the schedule.
        let m =
            h.force(t0 + Duration::from_millis(4100), Time::default(), 0, "stopped", &[("rx", 10)]);
        assert_eq!((m.seq, m.message.as_str(), m.counter_values[0]), (3, "stopped", 10));
        assert!(h.poll(t0 + Duration::from_millis(4200), Time::default(), 0, "", &[]).is_none());
    }
}

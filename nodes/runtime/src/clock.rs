//! Time for nodes: the wall clock, or ROS `/clock` sim time. Pure cores take `now` as an
//! argument; this is where a node's main loop gets it.

use std::{
    sync::{
        Arc,
        atomic::{AtomicBool, AtomicI64, Ordering},
    },
    time::{SystemTime, UNIX_EPOCH},
};

use rpl_msgs::builtin_interfaces::Time;

/// A clock shared by a node's threads. Cloning shares the same time source.
#[derive(Debug, Clone)]
pub struct Clock {
    inner: Arc<Inner>,
}

#[derive(Debug)]
enum Inner {
    Wall,
    Sim {
        ns: AtomicI64,
        valid: AtomicBool,
    },
    /// Wall time that a driver sets (the in-memory bus's virtual time): not sim time.
    Manual {
        ns: AtomicI64,
    },
}

impl Clock {
    /// The system wall clock (nanoseconds since the UNIX epoch, as ROS 2 uses).
    pub fn wall() -> Clock {
        Clock { inner: Arc::new(Inner::Wall) }
    }

    /// A sim clock at zero, not yet valid: it advances only through [`Clock::set_sim_time`]
    /// (the runtime feeds it from `/clock`).
    pub fn sim() -> Clock {
        Clock {
            inner: Arc::new(Inner::Sim { ns: AtomicI64::new(0), valid: AtomicBool::new(false) }),
        }
    }

    /// A wall clock that only [`Clock::set_manual`] moves (the in-memory bus's virtual time, for
    /// nodes that do not use sim time), at zero.
    pub fn manual() -> Clock {
        Clock { inner: Arc::new(Inner::Manual { ns: AtomicI64::new(0) }) }
    }

    /// Sets a manual clock. No effect on the other kinds.
    pub fn set_manual(&self, t: Time) {
        if let Inner::Manual { ns } = &*self.inner {
            ns.store(t.as_nanos(), Ordering::Release);
        }
    }

    /// Whether this is sim time.
    pub fn is_sim(&self) -> bool {
        matches!(*self.inner, Inner::Sim { .. })
    }

    /// Whether the clock has a time: always for the wall clock; for sim time once a `/clock`
    /// message arrived.
    pub fn is_valid(&self) -> bool {
        match &*self.inner {
            Inner::Wall | Inner::Manual { .. } => true,
            Inner::Sim { valid, .. } => valid.load(Ordering::Acquire),
        }
    }

    /// Now, in nanoseconds.
    pub fn now_ns(&self) -> i64 {
        match &*self.inner {
            Inner::Wall => SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map(|d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
                .unwrap_or(0),
            Inner::Sim { ns, .. } | Inner::Manual { ns } => ns.load(Ordering::Acquire),
        }
    }

    /// Now, as a ROS time stamp.
    pub fn now(&self) -> Time {
        Time::from_nanos(self.now_ns())
    }

    /// Sets sim time. Time never goes backwards except on a reset to an earlier time, which is
    /// taken as a new sim episode and logged. No effect on a wall clock.
    pub fn set_sim_time(&self, t: Time) {
        if let Inner::Sim { ns, valid } = &*self.inner {
            let new = t.as_nanos();
            let old = ns.swap(new, Ordering::AcqRel);
            if valid.swap(true, Ordering::AcqRel) && new < old {
                tracing::info!(from_ns = old, to_ns = new, "sim time jumped back (sim reset)");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_clock_follows_set_time_and_is_shared() {
        let c = Clock::sim();
        assert!(c.is_sim() && !c.is_valid());
        assert_eq!(c.now_ns(), 0);
        let other = c.clone();
        c.set_sim_time(Time { sec: 3, nanosec: 5 });
        assert!(other.is_valid());
        assert_eq!(other.now(), Time { sec: 3, nanosec: 5 });
    }

    #[test]
    fn wall_clock_is_epoch_time_and_ignores_sim_updates() {
        let c = Clock::wall();
        assert!(!c.is_sim() && c.is_valid());
        c.set_sim_time(Time { sec: 1, nanosec: 0 });
        // After 2020-01-01.
        assert!(c.now().sec > 1_577_836_800);
    }
}

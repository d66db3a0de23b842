//! The bridge's pure core: the state machine and every safety rule, driven by its inputs and an
//! injected time (nanoseconds of the node's clock).
//!
//! zero-torque (start) -> ramp (from the measured pose to the default pose) -> hold -> active
//! (policy targets) -> damping (kp = 0) on request, e-stop or fault. Damping is left only by an
//! explicit request. Every transition is logged with its reason.

use rpl_msgs::{
    convert::robot_state,
    rpl_msgs::{BridgeRequest, BridgeStatus, JointTargets, RobotState, WirelessRemote},
    std_msgs::Header,
    unitree_hg::{LowCmd, LowState, MotorCmd, NUM_MOTORS},
};

use crate::config::{BridgeConfig, Limits, MOTORS};

/// The bridge's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// All motors at zero torque (start).
    ZeroTorque,
    /// Moving from the measured pose to the default pose.
    Ramp,
    /// Holding the default pose.
    Hold,
    /// Following policy targets.
    Active,
    /// kp = 0, kd from config.
    Damping,
}

impl Mode {
    /// The `BridgeStatus.state` value.
    pub fn code(self) -> u8 {
        match self {
            Mode::ZeroTorque => BridgeStatus::STATE_ZERO_TORQUE,
            Mode::Ramp => BridgeStatus::STATE_RAMP,
            Mode::Hold => BridgeStatus::STATE_HOLD,
            Mode::Active => BridgeStatus::STATE_ACTIVE,
            Mode::Damping => BridgeStatus::STATE_DAMPING,
        }
    }
}

/// Why an input was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Reject {
    /// LowState CRC mismatch.
    #[error("LowState CRC mismatch")]
    Crc,
    /// A non-finite value.
    #[error("non-finite value: {0}")]
    NonFinite(String),
    /// A malformed target message.
    #[error("malformed targets: {0}")]
    Malformed(String),
}

/// Counters the bridge reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    /// LowState frames accepted.
    pub lowstate_received: u64,
    /// LowState frames with a bad CRC.
    pub lowstate_rejected_crc: u64,
    /// LowState frames with a non-finite value.
    pub lowstate_rejected_non_finite: u64,
    /// Target messages accepted.
    pub targets_received: u64,
    /// Target messages refused.
    pub targets_rejected: u64,
    /// LowCmd frames built.
    pub lowcmd_built: u64,
    /// Target values changed by a safety rule (limits, rate, torque).
    pub targets_limited: u64,
}

#[derive(Debug, Clone, Copy)]
struct Slot {
    q: f64,
    kp: f64,
    kd: f64,
}

/// One transition, for logs and tests.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    /// From.
    pub from: Mode,
    /// To.
    pub to: Mode,
    /// Why.
    pub reason: String,
    /// When (ns).
    pub at: i64,
}

/// The bridge core.
pub struct Bridge {
    cfg: BridgeConfig,
    limits: Limits,
    mode: Mode,
    entered: i64,
    reason: String,
    faults: u32,
    state: Option<LowState>,
    state_at: Option<i64>,
    slots: [Option<Slot>; MOTORS],
    targets_at: Option<i64>,
    /// Per target topic, the state tick of its latest message.
    topic_ticks: Vec<Option<u32>>,
    ramp_from: [f64; MOTORS],
    last_q: [f64; MOTORS],
    activate_requested: bool,
    buttons: u16,
    lowcmd: LowCmd,
    counts: Counts,
    transitions: Vec<Transition>,
}

const NS: f64 = 1e-9;

impl Bridge {
    /// A bridge in zero-torque, with `limits` from the URDF.
    pub fn new(cfg: BridgeConfig, limits: Limits, now: i64) -> Bridge {
        let topics = cfg.topics.targets.len();
        Bridge {
            cfg,
            limits,
            mode: Mode::ZeroTorque,
            entered: now,
            reason: "start".into(),
            faults: 0,
            state: None,
            state_at: None,
            slots: [None; MOTORS],
            targets_at: None,
            topic_ticks: vec![None; topics],
            ramp_from: [0.0; MOTORS],
            last_q: [0.0; MOTORS],
            activate_requested: false,
            buttons: 0,
            lowcmd: LowCmd::default(),
            counts: Counts::default(),
            transitions: Vec::new(),
        }
    }

    /// The current state.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Active faults (`BridgeStatus::FAULT_*` bits).
    pub fn faults(&self) -> u32 {
        self.faults
    }

    /// Counters.
    pub fn counts(&self) -> Counts {
        self.counts
    }

    /// Every transition so far.
    pub fn transitions(&self) -> &[Transition] {
        &self.transitions
    }

    /// The configuration.
    pub fn config(&self) -> &BridgeConfig {
        &self.cfg
    }

    fn enter(&mut self, to: Mode, reason: &str, now: i64) {
        if to == self.mode {
            return;
        }
        tracing::info!(from = ?self.mode, to = ?to, reason, "bridge transition");
        self.transitions.push(Transition { from: self.mode, to, reason: reason.into(), at: now });
        self.mode = to;
        self.entered = now;
        self.reason = reason.into();
        if let Some(s) = &self.state {
            for (i, m) in s.motor_state.iter().take(MOTORS).enumerate() {
                self.ramp_from[i] = f64::from(m.q);
                if matches!(to, Mode::Ramp | Mode::ZeroTorque | Mode::Damping) {
                    self.last_q[i] = f64::from(m.q);
                }
            }
        }
        if to != Mode::Hold {
            self.activate_requested = false;
        }
    }

    fn fault(&mut self, bit: u32, reason: &str, now: i64) {
        self.faults |= bit;
        self.enter(Mode::Damping, reason, now);
    }

    fn state_fresh(&self, now: i64) -> bool {
        self.state_at.is_some_and(|t| (now - t) as f64 * NS <= self.cfg.watchdog.state_timeout)
    }

    fn target_age(&self, now: i64) -> Option<f64> {
        self.targets_at.map(|t| (now - t) as f64 * NS)
    }

    /// A LowState arrived. A frame whose CRC fails or that holds a non-finite value is refused
    /// (and counted) and changes nothing.
    pub fn on_lowstate(&mut self, ls: &LowState, now: i64) -> Result<(), Reject> {
        if !ls.crc_ok() {
            self.counts.lowstate_rejected_crc += 1;
            return Err(Reject::Crc);
        }
        if let Err(e) = ls.check_finite(MOTORS) {
            self.counts.lowstate_rejected_non_finite += 1;
            return Err(Reject::NonFinite(e.to_string()));
        }
        self.counts.lowstate_received += 1;
        self.state = Some(*ls);
        self.state_at = Some(now);
        if self.cfg.remote {
            let r = WirelessRemote::from_raw(&ls.wireless_remote);
            let pressed = r.buttons & !self.buttons;
            self.buttons = r.buttons;
            if pressed != 0 {
                self.on_buttons(pressed, r.buttons, now);
            }
        }
        let q = ls.imu_state.quaternion.map(f64::from);
        let tilt = 2.0 * (q[1] * q[1] + q[2] * q[2]).sqrt().min(1.0).asin();
        if matches!(self.mode, Mode::Ramp | Mode::Hold | Mode::Active) && tilt > self.cfg.tilt_limit
        {
            self.fault(
                BridgeStatus::FAULT_TILT,
                &format!("pelvis tilt {tilt:.2} rad beyond {:.2}", self.cfg.tilt_limit),
                now,
            );
        }
        Ok(())
    }

    fn on_buttons(&mut self, pressed: u16, held: u16, now: i64) {
        let l2b = WirelessRemote::BUTTON_L2 | WirelessRemote::BUTTON_B;
        if held & l2b == l2b && pressed & l2b != 0 {
            self.on_request(BridgeRequest::REQUEST_ESTOP, "remote L2+B", now);
        } else if pressed & WirelessRemote::BUTTON_SELECT != 0 {
            self.on_request(BridgeRequest::REQUEST_DAMP, "remote select", now);
        } else if pressed & WirelessRemote::BUTTON_START != 0 {
            self.on_request(BridgeRequest::REQUEST_START, "remote start", now);
        } else if pressed & WirelessRemote::BUTTON_A != 0 {
            self.on_request(BridgeRequest::REQUEST_ACTIVATE, "remote A", now);
        }
    }

    /// The robot state for the policies, from the latest good LowState.
    pub fn robot_state(&self, header: Header) -> Option<RobotState> {
        self.state.as_ref().map(|s| robot_state(s, header))
    }

    /// Targets arrived on target topic `topic` (an index into `topics.targets`). Refused (and
    /// counted) if malformed or non-finite; a refused message changes nothing.
    pub fn on_targets(&mut self, topic: usize, t: &JointTargets, now: i64) -> Result<(), Reject> {
        let n = t.joint_indices.len();
        let bad = |m: String| Err(Reject::Malformed(m));
        let check = || -> Result<(), Reject> {
            if t.q.len() != n {
                return bad(format!("{} indices but {} targets", n, t.q.len()));
            }
            for (name, g) in [("kp", &t.kp), ("kd", &t.kd)] {
                if !g.is_empty() && g.len() != n {
                    return bad(format!("{} indices but {} {name}", n, g.len()));
                }
                if let Some(i) = g.iter().position(|x| !x.is_finite()) {
                    return Err(Reject::NonFinite(format!("{name}[{i}]")));
                }
                if let Some(i) = g.iter().position(|x| *x < 0.0) {
                    return bad(format!("{name}[{i}] is negative"));
                }
            }
            if let Some(i) = t.joint_indices.iter().position(|&j| usize::from(j) >= MOTORS) {
                return bad(format!("joint index {} is not a motor", t.joint_indices[i]));
            }
            if let Some(i) = t.q.iter().position(|x| !x.is_finite()) {
                return Err(Reject::NonFinite(format!("q[{i}]")));
            }
            Ok(())
        };
        if let Err(e) = check() {
            self.counts.targets_rejected += 1;
            return Err(e);
        }
        for k in 0..n {
            let m = usize::from(t.joint_indices[k]);
            let kp = t.kp.get(k).map_or(self.cfg.hold_kp[m], |v| f64::from(*v));
            let kd = t.kd.get(k).map_or(self.cfg.hold_kd[m], |v| f64::from(*v));
            self.slots[m] = Some(Slot { q: f64::from(t.q[k]), kp, kd });
        }
        if let Some(slot) = self.topic_ticks.get_mut(topic) {
            *slot = Some(t.state_tick);
        }
        self.counts.targets_received += 1;
        self.targets_at = Some(now);
        Ok(())
    }

    /// A state change was requested (topic or remote).
    pub fn on_request(&mut self, request: u8, reason: &str, now: i64) {
        match request {
            BridgeRequest::REQUEST_ESTOP => {
                self.fault(BridgeStatus::FAULT_ESTOP, &format!("e-stop: {reason}"), now)
            }
            BridgeRequest::REQUEST_DAMP => {
                self.enter(Mode::Damping, &format!("damp requested: {reason}"), now)
            }
            BridgeRequest::REQUEST_ZERO_TORQUE => {
                self.faults = 0;
                self.enter(Mode::ZeroTorque, &format!("zero torque requested: {reason}"), now);
            }
            BridgeRequest::REQUEST_START => {
                if !matches!(self.mode, Mode::ZeroTorque | Mode::Damping) {
                    tracing::info!(mode = ?self.mode, "start request ignored: already started");
                } else if !self.state_fresh(now) {
                    tracing::warn!("start request ignored: no fresh robot state");
                } else {
                    self.faults = 0;
                    self.enter(Mode::Ramp, &format!("start requested: {reason}"), now);
                }
            }
            BridgeRequest::REQUEST_ACTIVATE => {
                if self.mode == Mode::Hold {
                    self.activate_requested = true;
                } else {
                    tracing::info!(mode = ?self.mode, "activate request ignored: only from hold");
                }
            }
            other => tracing::warn!(request = other, "unknown bridge request ignored"),
        }
    }

    fn targets_fresh(&self, now: i64) -> bool {
        self.target_age(now).is_some_and(|a| a <= self.cfg.watchdog.target_timeout)
    }

    /// Advances the state machine by time alone (ramp done, activation, watchdogs).
    pub fn update(&mut self, now: i64) {
        for _ in 0..5 {
            let before = self.mode;
            if !matches!(self.mode, Mode::ZeroTorque | Mode::Damping) && !self.state_fresh(now) {
                self.fault(BridgeStatus::FAULT_STATE_STALE, "robot state stale", now);
            }
            match self.mode {
                Mode::ZeroTorque if self.cfg.auto_start && self.state_fresh(now) => {
                    self.enter(Mode::Ramp, "auto start", now)
                }
                Mode::Ramp if (now - self.entered) as f64 * NS >= self.cfg.ramp_time => {
                    self.enter(Mode::Hold, "ramp complete", now)
                }
                Mode::Hold
                    if (self.cfg.auto_activate || self.activate_requested)
                        && self.targets_fresh(now) =>
                {
                    self.enter(
                        Mode::Active,
                        if self.activate_requested {
                            "activate requested"
                        } else {
                            "auto activate"
                        },
                        now,
                    )
                }
                Mode::Active => {
                    let stale = self.target_age(now).is_none_or(|a| {
                        a > self.cfg.watchdog.target_timeout + self.cfg.watchdog.hold_time
                    });
                    if stale {
                        self.fault(BridgeStatus::FAULT_TARGETS_STALE, "policy targets stale", now);
                    } else if !self.targets_fresh(now) {
                        self.faults |= BridgeStatus::FAULT_TARGETS_STALE;
                    } else {
                        self.faults &= !BridgeStatus::FAULT_TARGETS_STALE;
                    }
                }
                _ => {}
            }
            if self.mode == before {
                break;
            }
        }
    }

    /// Whether the LowCmd for a state with `tick` may go out: in lockstep, a control tick waits
    /// until every awaited target topic delivered that tick's targets.
    pub fn ready_for(&self, tick: u32) -> bool {
        let l = &self.cfg.lockstep;
        if !l.enabled || tick < l.first_tick || !(tick - l.first_tick).is_multiple_of(l.decimation)
        {
            return true;
        }
        l.wait_for.iter().all(|topic| {
            self.cfg
                .topics
                .targets
                .iter()
                .position(|t| t == topic)
                .is_some_and(|i| self.topic_ticks[i] == Some(tick))
        })
    }

    /// The LowCmd for the latest state at `now`: the state machine is advanced first, then the
    /// mode's targets pass the safety rules (joint limits, rate, torque).
    pub fn command(&mut self, now: i64) -> &LowCmd {
        self.update(now);
        let measured: [f64; MOTORS] = match &self.state {
            Some(s) => std::array::from_fn(|i| f64::from(s.motor_state[i].q)),
            None => [0.0; MOTORS],
        };
        let cfg = &self.cfg;
        let alpha = if cfg.ramp_time > 0.0 {
            ((now - self.entered) as f64 * NS / cfg.ramp_time).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let mut limited = 0;
        for (i, &meas) in measured.iter().enumerate() {
            let (q, kp, kd) = match self.mode {
                Mode::ZeroTorque => (meas, 0.0, 0.0),
                Mode::Damping => (meas, 0.0, cfg.damping_kd[i]),
                Mode::Ramp => {
                    let q = self.ramp_from[i] + (cfg.default_pose[i] - self.ramp_from[i]) * alpha;
                    (q, cfg.hold_kp[i], cfg.hold_kd[i])
                }
                Mode::Hold => (cfg.default_pose[i], cfg.hold_kp[i], cfg.hold_kd[i]),
                Mode::Active => match self.slots[i] {
                    Some(s) => (s.q, s.kp, s.kd),
                    None => (cfg.default_pose[i], cfg.hold_kp[i], cfg.hold_kd[i]),
                },
            };
            let mut target = q;
            if matches!(self.mode, Mode::Ramp | Mode::Hold | Mode::Active) {
                // A ramp that starts outside the limits (the robot was put down there) moves in
                // from where it is instead of jumping to the limit.
                let (mut lo, mut hi) = (self.limits.lower[i], self.limits.upper[i]);
                if self.mode == Mode::Ramp {
                    lo = lo.min(self.ramp_from[i]);
                    hi = hi.max(self.ramp_from[i]);
                }
                target = target.clamp(lo, hi);
                let step = cfg.max_target_step;
                target = target.clamp(self.last_q[i] - step, self.last_q[i] + step);
                if kp > 0.0 {
                    let band = cfg.torque_error_margin * self.limits.torque[i] / kp;
                    target = target.clamp(meas - band, meas + band);
                }
                if target != q {
                    limited += 1;
                }
            }
            self.last_q[i] = target;
            self.lowcmd.motor_cmd[i] = MotorCmd {
                mode: 1,
                q: target as f32,
                dq: 0.0,
                tau: 0.0,
                kp: kp as f32,
                kd: kd as f32,
                reserve: 0,
            };
        }
        for m in &mut self.lowcmd.motor_cmd[MOTORS..NUM_MOTORS] {
            *m = MotorCmd::default();
        }
        self.lowcmd.mode_pr = cfg.mode_pr;
        self.lowcmd.mode_machine = self.state.as_ref().map_or(0, |s| s.mode_machine);
        self.lowcmd.stamp_crc();
        self.counts.lowcmd_built += 1;
        self.counts.targets_limited += limited;
        &self.lowcmd
    }

    /// The status at `now`.
    pub fn status(&self, now: i64, stamp: rpl_msgs::builtin_interfaces::Time) -> BridgeStatus {
        let c = self.counts;
        BridgeStatus {
            header: Header::new(stamp, ""),
            state: self.mode.code(),
            reason: self.reason.clone(),
            time_in_state: (now - self.entered) as f64 * NS,
            faults: self.faults,
            lowstate_received: c.lowstate_received,
            lowstate_rejected: c.lowstate_rejected_crc + c.lowstate_rejected_non_finite,
            targets_received: c.targets_received,
            targets_rejected: c.targets_rejected,
            lowcmd_sent: c.lowcmd_built,
            target_age: self.target_age(now).unwrap_or(-1.0),
        }
    }
}

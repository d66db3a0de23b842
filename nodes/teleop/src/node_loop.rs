//! [`TeleopLoop`]: the teleop node's loop over any [`Io`] (its process over DDS, or a graph on
//! the in-memory bus), around the pure [`Relay`].
//!
//! Every `1 / rate_hz` of state time the relay ticks and its locomotion (and upper-body) command
//! goes out stamped with that time; an e-stop from any source goes to the bridge as a request on
//! every tick while it lasts. State time comes from `/rpl/state`; between states (and when they
//! stop) it goes on from the last one on [`Io::mono`], so headset frames get state-time stamps
//! and a lost state stream still eases the command to a stop. State time going back (a restart)
//! starts the relay over, every source disabled. The operator's devices (keys, a gamepad, the
//! Vision Pro client) are [`Inputs`] the binary opens; a graph may have none.

use std::{
    path::{Path, PathBuf},
    sync::mpsc::{Receiver, TryRecvError},
    time::{Duration, Instant},
};

use rpl_msgs::{
    builtin_interfaces::Time,
    rpl_msgs::{BridgeRequest, LocomotionCommand, RobotState, UpperBodyCommand},
    std_msgs::Header,
};
use rpl_runtime::{Io, LoopError, Next, NodeLoop, Publisher, Qos, Subscription};

use crate::{client::AvpClient, file::TeleopFile, gamepad::PadMsg, relay::Relay};

/// The operator's devices, read without blocking on each step.
#[derive(Default)]
pub struct Inputs {
    /// Keys (from a reader thread on stdin); disconnected when stdin closes.
    pub keys: Option<Receiver<char>>,
    /// Gamepad events (from the evdev reader thread).
    pub pad: Option<Receiver<PadMsg>>,
    /// The Vision Pro's hand stream.
    pub avp: Option<AvpClient>,
}

/// The teleop node's loop.
pub struct TeleopLoop {
    file: TeleopFile,
    base: Option<PathBuf>,
    relay: Relay,
    inputs: Inputs,
    state: Subscription<RobotState>,
    out: Publisher<LocomotionCommand>,
    upper: Publisher<UpperBodyCommand>,
    requests: Publisher<BridgeRequest>,
    period: f64,
    next: Option<f64>,
    /// The last state's time and when it came (mono, and the wall instant for headset frames).
    last_state: Option<(f64, Duration, Instant)>,
    early: u64,
    estopping: bool,
    estops_sent: u64,
}

impl TeleopLoop {
    /// Opens the node's topics on `io`; `base` is the config's folder (for the arms' URDF).
    pub fn new(
        file: TeleopFile,
        base: Option<&Path>,
        inputs: Inputs,
        io: &mut impl Io,
    ) -> Result<TeleopLoop, LoopError> {
        let relay = file.relay(base)?;
        let n = &file.node;
        let state = io.subscription(&n.state_topic, Qos::Control)?;
        let out = io.publisher(&n.command_topic, Qos::Command)?;
        let upper = io.publisher(&n.upper_body_topic, Qos::Command)?;
        let requests = io.publisher(&n.request_topic, Qos::Command)?;
        tracing::info!(sources = ?n.sources, "teleop running");
        Ok(TeleopLoop {
            period: 1.0 / n.rate_hz,
            base: base.map(Path::to_path_buf),
            relay,
            inputs,
            state,
            out,
            upper,
            requests,
            next: None,
            last_state: None,
            early: 0,
            estopping: false,
            estops_sent: 0,
            file,
        })
    }

    /// Commands sent.
    pub fn sent(&self) -> u64 {
        self.out.sent()
    }

    /// E-stop requests sent.
    pub fn estops_sent(&self) -> u64 {
        self.estops_sent
    }

    /// The relay.
    pub fn relay(&self) -> &Relay {
        &self.relay
    }

    fn counters(&self, now: Duration) -> [(&'static str, u64); 15] {
        let (h, a) = (self.relay.headset(), self.relay.arms());
        let hc = h.map(|h| h.counts()).unwrap_or_default();
        let pc = self.relay.gamepad().map(|g| g.counts()).unwrap_or_default();
        let now_t = self.last_state.map(|(t0, at, _)| t0 + now.saturating_sub(at).as_secs_f64());
        let age_ms = match (h.and_then(|h| h.last_frame()), now_t) {
            (Some(f), Some(n)) => ((n - f).max(0.0) * 1e3) as u64,
            _ => u64::MAX,
        };
        let cs = self.inputs.avp.as_ref().map(|c| c.stats());
        let load = |f: fn(&crate::client::ClientStats) -> u64| cs.map_or(0, f);
        use std::sync::atomic::Ordering::Relaxed;
        [
            ("sent", self.out.sent()),
            ("upper_sent", self.upper.sent()),
            ("source", self.relay.current() as u64),
            ("avp_connected", load(|s| u64::from(s.connected.load(Relaxed)))),
            ("avp_connects", load(|s| s.connects.load(Relaxed))),
            ("avp_dropped", load(|s| s.dropped.load(Relaxed))),
            ("avp_frames", hc.frames),
            ("avp_refused", hc.refused),
            ("avp_rate_hz", h.map_or(0, |h| h.rate().round() as u64)),
            ("avp_age_ms", age_ms),
            ("avp_early", self.early),
            ("estops", hc.estops + pc.estops),
            ("pad_events", pc.events),
            ("pad_dropped", pc.dropped),
            ("ik_unreached", a.map_or(0, |a| a.counts().unreached)),
        ]
    }

    fn take_devices(&mut self) {
        if let Some(rx) = &self.inputs.keys {
            loop {
                match rx.try_recv() {
                    Ok(c) => self.relay.on_key(c),
                    Err(TryRecvError::Empty) => break,
                    Err(TryRecvError::Disconnected) => {
                        self.relay.keyboard_closed();
                        break;
                    }
                }
            }
        }
        if let Some(rx) = &self.inputs.pad {
            while let Ok(m) = rx.try_recv() {
                if m == PadMsg::Connected {
                    tracing::info!("gamepad connected");
                }
                self.relay.on_pad(&m);
            }
        }
    }

    fn send(&mut self, t: f64) {
        let o = self.relay.tick(t);
        let stamp = Time::from_secs_f64(t);
        if let Some(src) = o.estop {
            if !self.estopping {
                tracing::warn!(source = ?src, "e-stop requested (sent for 0.5 s)");
            }
            let req = BridgeRequest {
                header: Header::new(stamp, ""),
                request: BridgeRequest::REQUEST_ESTOP,
                reason: format!("teleop: e-stop from {src:?}"),
            };
            match self.requests.publish(req) {
                Ok(()) => self.estops_sent += 1,
                Err(e) => tracing::error!(error = %e, "e-stop request not sent"),
            }
        }
        self.estopping = o.estop.is_some();
        let mut cmd = o.locomotion;
        cmd.header.stamp = stamp;
        if let Err(e) = self.out.publish(cmd) {
            tracing::warn!(error = %e, "command not sent");
        }
        if let Some(mut u) = o.upper_body {
            u.header.stamp = stamp;
            if let Err(e) = self.upper.publish(u) {
                tracing::warn!(error = %e, "upper-body command not sent");
            }
        }
    }
}

impl<I: Io> NodeLoop<I> for TeleopLoop {
    fn step(&mut self, io: &mut I) -> Result<Next, LoopError> {
        let now = io.mono();
        io.heartbeat(0, "ok", &self.counters(now));
        let wake = Next::At(now + Duration::from_secs_f64(self.period));
        self.take_devices();
        let mut latest = None;
        while let Some((s, _)) = self.state.take() {
            let t = s.header.stamp.as_secs_f64();
            // State time went back (the sim or the robot restarted): start over, all sources
            // disabled, so no stale time keeps an old input fresh.
            if self.last_state.is_some_and(|(t0, _, _)| t + 0.5 < t0) {
                tracing::warn!(t, "robot state time went back: teleop starts over, disabled");
                self.relay = self.file.relay(self.base.as_deref())?;
                self.next = None;
                self.last_state = None;
            }
            self.relay.on_state(&s.remote, &s.q, t);
            latest = Some(t);
        }
        if let Some(t) = latest {
            if self.last_state.is_none() {
                tracing::info!(t, "first robot state: commands follow state time");
            }
            self.last_state = Some((t, now, Instant::now()));
        }
        if let Some(c) = self.inputs.avp.as_mut() {
            while let Some((u, arrived)) = c.try_recv() {
                // Stamped in state time: the last state's time plus the wall time since.
                let Some((t0, _, at)) = self.last_state else {
                    self.early += 1;
                    continue;
                };
                let t = t0 + arrived.saturating_duration_since(at).as_secs_f64();
                if let Err(e) = self.relay.on_headset(&u, t) {
                    tracing::debug!(error = %e, "headset update refused");
                }
            }
        }
        let Some((t0, at, _)) = self.last_state else { return Ok(wake) };
        let t = latest.unwrap_or_else(|| t0 + now.saturating_sub(at).as_secs_f64());
        if self.next.is_none_or(|n| t + 1e-9 >= n) {
            self.send(t);
            self.next = Some(self.next.map_or(t, |n| n.max(t - self.period)) + self.period);
        }
        Ok(wake)
    }

    fn finish(&mut self, io: &mut I) -> Result<(), LoopError> {
        io.final_heartbeat(
            "stopped",
            &[("sent", self.out.sent()), ("upper_sent", self.upper.sent())],
        );
        Ok(())
    }
}

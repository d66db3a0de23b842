//! A gamepad as a source, read from the Linux input layer (`/dev/input/event*`, the evdev
//! `input_event` records) without libudev or SDL: [`parse_events`] splits the byte stream into
//! events, [`Gamepad`] (pure) keeps the axes and buttons and gives a [`WirelessRemote`]-shaped
//! reading for the same [`crate::Teleop`] core as the robot's remote, and an e-stop button.
//! The node reads the device in a thread ([`spawn_reader`]), reopening it when it disappears
//! (unplugged, out of radio range): meanwhile the input is stale and the robot eases to a stop.
//!
//! Axis codes and ranges are configured (`evtest` shows a controller's); the defaults in
//! `config/teleop/gamepad.yaml` are an Xbox-layout controller on Linux's xpad/hid drivers.

use std::collections::BTreeMap;
use std::io::Read;
use std::sync::mpsc::{Receiver, SyncSender};
use std::time::Duration;

use serde::Deserialize;

use rpl_msgs::rpl_msgs::WirelessRemote;
use rpl_runtime::config::{KeyError, Validate};

/// evdev event types.
const EV_SYN: u16 = 0;
const EV_KEY: u16 = 1;
const EV_ABS: u16 = 3;
/// `SYN_REPORT`: the end of one report.
const SYN_REPORT: u16 = 0;
/// `SYN_DROPPED`: the kernel's buffer overran; the state must be re-read.
const SYN_DROPPED: u16 = 3;
/// Bytes of one `struct input_event` on 64-bit Linux (timeval 16, type 2, code 2, value 4).
pub const EVENT_SIZE: usize = 24;

/// One input event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputEvent {
    /// `EV_*`.
    pub kind: u16,
    /// Axis or key code.
    pub code: u16,
    /// Value (axis position, 1/0 for a key press/release).
    pub value: i32,
}

/// Splits whole 24-byte records off the front of `buf` (native endian, as the kernel writes
/// them); returns the events and how many bytes were used (a partial record stays).
pub fn parse_events(buf: &[u8], out: &mut Vec<InputEvent>) -> usize {
    let n = buf.len() / EVENT_SIZE;
    for r in buf.chunks_exact(EVENT_SIZE) {
        let u16_at = |i: usize| u16::from_ne_bytes([r[i], r[i + 1]]);
        out.push(InputEvent {
            kind: u16_at(16),
            code: u16_at(18),
            value: i32::from_ne_bytes([r[20], r[21], r[22], r[23]]),
        });
    }
    n * EVENT_SIZE
}

/// Encodes an event as the kernel does (for tests and replay).
pub fn encode_event(e: &InputEvent) -> [u8; EVENT_SIZE] {
    let mut r = [0u8; EVENT_SIZE];
    r[16..18].copy_from_slice(&e.kind.to_ne_bytes());
    r[18..20].copy_from_slice(&e.code.to_ne_bytes());
    r[20..24].copy_from_slice(&e.value.to_ne_bytes());
    r
}

/// One axis: its evdev code and raw range; `invert` flips it (evdev's stick y grows downward).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Axis {
    /// `ABS_*` code.
    pub code: u16,
    /// Raw value at full negative deflection.
    pub min: i32,
    /// Raw value at full positive deflection.
    pub max: i32,
    /// Negate after scaling.
    #[serde(default)]
    pub invert: bool,
}

impl Axis {
    fn scale(&self, raw: i32) -> f32 {
        let (lo, hi) = (f64::from(self.min), f64::from(self.max));
        let v = (2.0 * (f64::from(raw) - lo) / (hi - lo) - 1.0).clamp(-1.0, 1.0) as f32;
        if self.invert { -v } else { v }
    }
}

/// The `gamepad:` config.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GamepadConfig {
    /// The evdev device, e.g. `/dev/input/by-id/usb-...-event-joystick`.
    pub device: String,
    /// Seconds between attempts to (re)open the device.
    pub reopen: f64,
    /// Left stick x (right positive) and y (up positive after `invert`), right stick x.
    pub axes: BTreeMap<String, Axis>,
    /// `BTN_*` codes of the remote's buttons the teleop core uses (names as in the `teleop:`
    /// section's `buttons`) and of `estop`.
    pub buttons: BTreeMap<String, u16>,
    /// A `BTN_*` code that must be held for the sticks to count (a dead-man switch), or none.
    /// Use one with wireless pads whose receiver stays plugged in when the pad drops out.
    #[serde(default)]
    pub deadman: Option<u16>,
}

const AXES: [&str; 3] = ["lx", "ly", "rx"];

impl Validate for GamepadConfig {
    fn validate(&self) -> Result<(), KeyError> {
        if self.device.is_empty() {
            return Err(KeyError::new("device", "must name the evdev device"));
        }
        if !(self.reopen.is_finite() && self.reopen > 0.0) {
            return Err(KeyError::new("reopen", "must be > 0 s"));
        }
        for a in AXES {
            let Some(ax) = self.axes.get(a) else {
                return Err(KeyError::new(format!("axes.{a}"), "missing"));
            };
            if ax.min >= ax.max {
                return Err(KeyError::new(format!("axes.{a}"), "needs min < max"));
            }
        }
        if let Some(k) = self.axes.keys().find(|k| !AXES.contains(&k.as_str())) {
            return Err(KeyError::new(format!("axes.{k}"), "unknown axis (lx, ly, rx)"));
        }
        for k in self.buttons.keys() {
            if k != "estop" && crate::button(k).is_none() {
                return Err(KeyError::new(
                    format!("buttons.{k}"),
                    "not a remote button name or `estop`",
                ));
            }
        }
        if !self.buttons.contains_key("estop") {
            return Err(KeyError::new("buttons.estop", "a gamepad needs an e-stop button"));
        }
        Ok(())
    }
}

impl GamepadConfig {
    /// Checks that the teleop core's enable and walk buttons are on the pad (else it could never
    /// walk); the key named is `gamepad.buttons`.
    pub fn check_buttons(&self, teleop: &crate::Buttons) -> Result<(), KeyError> {
        for name in [&teleop.enable, &teleop.walk] {
            if !self.buttons.contains_key(name) {
                return Err(KeyError::new(
                    "gamepad.buttons",
                    format!("maps no pad button to `{name}` (teleop.buttons uses it)"),
                ));
            }
        }
        Ok(())
    }
}

/// Counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GamepadCounts {
    /// Events applied.
    pub events: u64,
    /// Kernel buffer overruns (`SYN_DROPPED`): sticks centred, buttons released.
    pub dropped: u64,
    /// E-stops pressed.
    pub estops: u64,
}

/// The pad's state.
pub struct Gamepad {
    axes: [(Axis, f32); 3],
    /// (code, remote bit) for each mapped button.
    keys: Vec<(u16, u16)>,
    estop_code: u16,
    deadman: Option<(u16, bool)>,
    /// After a kernel overrun: events are ignored up to the next `SYN_REPORT`.
    resync: bool,
    held: u16,
    estop: bool,
    counts: GamepadCounts,
}

impl Gamepad {
    /// A pad for `cfg` (checked here too: a config error names the key).
    pub fn new(cfg: &GamepadConfig) -> Result<Gamepad, KeyError> {
        // The checks guarantee every axis and the e-stop button are there.
        cfg.validate()?;
        let axes = AXES.map(|a| (cfg.axes[a], 0.0));
        let estop_code = cfg.buttons["estop"];
        let keys = cfg
            .buttons
            .iter()
            .filter_map(|(name, code)| crate::button(name).map(|bit| (*code, bit)))
            .collect();
        Ok(Gamepad {
            axes,
            keys,
            estop_code,
            deadman: cfg.deadman.map(|c| (c, false)),
            resync: false,
            held: 0,
            estop: false,
            counts: GamepadCounts::default(),
        })
    }

    /// Counters.
    pub fn counts(&self) -> GamepadCounts {
        self.counts
    }

    /// Applies one event.
    pub fn on_event(&mut self, e: &InputEvent) {
        if e.kind == EV_SYN && e.code == SYN_DROPPED {
            // Lost events: a release or a stick's return may be among them. Let go of
            // everything and ignore the rest of this report; the pad's next changes rebuild
            // the state (a stick must move, a button be pressed again).
            self.release();
            self.resync = true;
            self.counts.dropped += 1;
            return;
        }
        if self.resync {
            if e.kind == EV_SYN && e.code == SYN_REPORT {
                self.resync = false;
            }
            return;
        }
        match e.kind {
            EV_ABS => {
                for (ax, v) in &mut self.axes {
                    if ax.code == e.code {
                        *v = ax.scale(e.value);
                    }
                }
            }
            EV_KEY => {
                if let Some((code, held)) = &mut self.deadman
                    && *code == e.code
                {
                    *held = e.value != 0;
                }
                if e.code == self.estop_code && e.value == 1 {
                    self.estop = true;
                    self.counts.estops += 1;
                }
                for (code, bit) in &self.keys {
                    if *code == e.code {
                        if e.value == 0 { self.held &= !bit } else { self.held |= bit }
                    }
                }
            }
            _ => return,
        }
        self.counts.events += 1;
    }

    /// Sticks centred, buttons and the dead-man released.
    fn release(&mut self) {
        for (_, v) in &mut self.axes {
            *v = 0.0;
        }
        self.held = 0;
        if let Some((_, held)) = &mut self.deadman {
            *held = false;
        }
    }

    /// The reading as the robot's remote would give it (sticks centred while a configured
    /// dead-man button is not held).
    pub fn remote(&self) -> WirelessRemote {
        let [(_, lx), (_, ly), (_, rx)] = self.axes;
        if self.deadman.is_some_and(|(_, held)| !held) {
            return WirelessRemote { buttons: self.held, ..WirelessRemote::default() };
        }
        WirelessRemote { buttons: self.held, lx, ly, rx, ry: 0.0 }
    }

    /// Takes an e-stop press (true once per press).
    pub fn take_estop(&mut self) -> bool {
        std::mem::take(&mut self.estop)
    }

    /// The device went away: sticks centred, buttons released.
    pub fn disconnected(&mut self) {
        self.release();
        self.resync = false;
    }
}

/// What the reader thread sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PadMsg {
    /// An event.
    Event(InputEvent),
    /// The device is open.
    Connected,
    /// The device closed or failed.
    Disconnected,
}

/// Reads `device` in a thread: events as they come, reopened every `reopen` s while missing.
/// The thread ends when the receiver is dropped.
pub fn spawn_reader(device: String, reopen: f64) -> std::io::Result<Receiver<PadMsg>> {
    let (tx, rx) = std::sync::mpsc::sync_channel(1024);
    std::thread::Builder::new().name("gamepad".into()).spawn(move || {
        loop {
            if read_device(&device, &tx).is_err() {
                return; // the node is gone
            }
            std::thread::sleep(Duration::from_secs_f64(reopen));
        }
    })?;
    Ok(rx)
}

/// Reads one opening of the device to its end; `Err` when the node dropped the receiver.
/// Sends block when the node lags (nothing is dropped here; the kernel's own buffer then
/// overruns, which the pad handles as `SYN_DROPPED`).
fn read_device(device: &str, tx: &SyncSender<PadMsg>) -> Result<(), ()> {
    let send = |m: PadMsg| tx.send(m).map_err(|_| ());
    let Ok(mut f) = std::fs::File::open(device) else {
        return send(PadMsg::Disconnected);
    };
    send(PadMsg::Connected)?;
    let mut buf = [0u8; EVENT_SIZE * 64];
    let mut fill = 0;
    let mut events = Vec::with_capacity(64);
    loop {
        match f.read(&mut buf[fill..]) {
            Ok(0) | Err(_) => return send(PadMsg::Disconnected),
            Ok(n) => {
                fill += n;
                events.clear();
                let used = parse_events(&buf[..fill], &mut events);
                buf.copy_within(used..fill, 0);
                fill -= used;
                for e in &events {
                    send(PadMsg::Event(*e))?;
                }
            }
        }
    }
}

//! The relay: every configured source (headset, remote, keyboard, gamepad), each with its own [`Teleop`]
//! core, behind one [`Mux`]; the headset's arms through [`Arms`]; e-stop requests from any
//! source. Pure, with time injected: the node feeds it states, headset updates and ticks.

use serde::Deserialize;

use crate::arms::{ARM_MOTORS, Arms};
use crate::avp::{AvpError, Headset, pb};
use crate::gamepad::{Gamepad, PadMsg};
use crate::ik::ARM_DOF;
use crate::{Keyboard, Mux, Teleop, TeleopConfig};
use rpl_msgs::rpl_msgs::{LocomotionCommand, UpperBodyCommand, WirelessRemote};

/// An input source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// The Apple Vision Pro (needs an `avp:` section).
    Avp,
    /// The G1's wireless remote, from the robot state.
    Remote,
    /// Keys on the node's stdin, paced by the robot state (for the sim).
    Keyboard,
    /// A gamepad on Linux's evdev (needs a `gamepad:` section), paced by the robot state.
    Gamepad,
}

/// What a tick produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Output {
    /// The locomotion command.
    pub locomotion: LocomotionCommand,
    /// Upper-body targets (the 14 arm joints), once the headset has been enabled.
    pub upper_body: Option<UpperBodyCommand>,
    /// An e-stop asked for by this source within the last [`ESTOP_REPEAT`] s: the node sends
    /// the bridge's e-stop request on every such tick (repeats are harmless, a lost one is not).
    pub estop: Option<Source>,
}

/// Seconds an e-stop request keeps being sent after it was asked for.
pub const ESTOP_REPEAT: f64 = 0.5;

/// A relay that cannot be built.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum RelayError {
    /// No sources, too many, or one twice.
    #[error("node.sources: needs 1 to {max} different sources, got {got:?}", max = crate::MAX_SOURCES)]
    Sources {
        /// The sources given.
        got: Vec<Source>,
    },
}

/// Checks a source list: 1 to [`crate::MAX_SOURCES`] sources, none twice.
pub fn check_sources(sources: &[Source]) -> Result<(), String> {
    if sources.is_empty() || sources.len() > crate::MAX_SOURCES {
        return Err(format!("needs 1 to {} sources", crate::MAX_SOURCES));
    }
    match sources.iter().enumerate().find(|(i, s)| sources[..*i].contains(s)) {
        Some((_, s)) => Err(format!("{s:?} is listed twice")),
        None => Ok(()),
    }
}

/// The relay core.
pub struct Relay {
    sources: Vec<Source>,
    mux: Mux,
    headset: Option<Headset>,
    arms: Option<Arms>,
    keyboard: Keyboard,
    keyboard_open: bool,
    gamepad: Option<Gamepad>,
    pad_connected: bool,
    /// The arms are ours once the headset was first enabled.
    arms_engaged: bool,
    /// The newest frame's wrists and time, solved at the next tick (IK once per output, not per
    /// frame: the stream may be faster than the command rate).
    wrists: Option<([Option<nalgebra::Isometry3<f64>>; 2], f64)>,
    /// An e-stop asked for but not yet seen by a tick.
    estop: Option<Source>,
    /// The e-stop being sent, and until when.
    estop_until: Option<(Source, f64)>,
    input_timeout: f64,
    joint_indices: Vec<u8>,
}

impl Relay {
    /// A relay over `sources` in priority order (a headset source needs `headset`; `arms`
    /// only follow a headset).
    pub fn new(
        sources: &[Source],
        teleop: &TeleopConfig,
        headset: Option<Headset>,
        arms: Option<Arms>,
    ) -> Result<Relay, RelayError> {
        Relay::with_gamepad(sources, teleop, headset, arms, None)
    }

    /// [`Relay::new`] with a gamepad for the gamepad source.
    pub fn with_gamepad(
        sources: &[Source],
        teleop: &TeleopConfig,
        headset: Option<Headset>,
        arms: Option<Arms>,
        gamepad: Option<Gamepad>,
    ) -> Result<Relay, RelayError> {
        if check_sources(sources).is_err() {
            return Err(RelayError::Sources { got: sources.to_vec() });
        }
        let cores = sources.iter().map(|_| Teleop::new(teleop.clone())).collect();
        let joint_indices = ARM_MOTORS
            .iter()
            .flat_map(|first| (0..ARM_DOF as u8).map(move |k| first + k))
            .collect();
        Ok(Relay {
            sources: sources.to_vec(),
            mux: Mux::new(cores),
            headset,
            arms,
            keyboard: Keyboard::new(teleop),
            keyboard_open: true,
            gamepad,
            pad_connected: false,
            arms_engaged: false,
            wrists: None,
            estop: None,
            estop_until: None,
            input_timeout: teleop.input_timeout,
            joint_indices,
        })
    }

    fn index(&self, s: Source) -> Option<usize> {
        self.sources.iter().position(|x| *x == s)
    }

    /// The source in control of the locomotion now.
    pub fn current(&self) -> Source {
        self.sources[self.mux.current()]
    }

    /// The headset's state, if configured.
    pub fn headset(&self) -> Option<&Headset> {
        self.headset.as_ref()
    }

    /// The gamepad's state, if configured.
    pub fn gamepad(&self) -> Option<&Gamepad> {
        self.gamepad.as_ref()
    }

    /// A message from the gamepad reader.
    pub fn on_pad(&mut self, m: &PadMsg) {
        let Some(pad) = self.gamepad.as_mut() else { return };
        match m {
            PadMsg::Connected => self.pad_connected = true,
            PadMsg::Disconnected => {
                self.pad_connected = false;
                pad.disconnected();
            }
            PadMsg::Event(e) => pad.on_event(e),
        }
        if pad.take_estop() && self.sources.contains(&Source::Gamepad) {
            self.estop = Some(Source::Gamepad);
        }
    }

    /// The arms' state, if configured.
    pub fn arms(&self) -> Option<&Arms> {
        self.arms.as_ref()
    }

    /// Source `s`'s core.
    pub fn core(&mut self, s: Source) -> Option<&mut Teleop> {
        let i = self.index(s)?;
        Some(self.mux.core(i))
    }

    /// A key typed on the keyboard source.
    pub fn on_key(&mut self, c: char) {
        self.keyboard.key(c);
        if self.keyboard.take_estop() && self.index(Source::Keyboard).is_some() {
            self.estop = Some(Source::Keyboard);
        }
    }

    /// The keyboard's input ended (stdin closed): its core goes stale.
    pub fn keyboard_closed(&mut self) {
        self.keyboard_open = false;
    }

    /// A robot state at `t` (s): the remote reading, the measured joints `q` (motor order; until
    /// the headset is first enabled the arm targets start from where the arms are, so the first
    /// upper-body command does not jump), and the keyboard's and pad's pace.
    pub fn on_state(&mut self, remote: &WirelessRemote, q: &[f32], t: f64) {
        if let Some(a) = self.arms.as_mut()
            && !self.arms_engaged
        {
            a.seed(q);
        }
        if let Some(i) = self.index(Source::Remote) {
            self.mux.core(i).on_remote(remote, t);
        }
        if let Some(i) = self.index(Source::Keyboard)
            && self.keyboard_open
        {
            let r = self.keyboard.remote();
            self.mux.core(i).on_remote(&r, t);
        }
        // The pad reports changes only: its state counts as fresh while the device is open.
        if let (Some(i), Some(pad)) = (self.index(Source::Gamepad), self.gamepad.as_ref())
            && self.pad_connected
        {
            let r = pad.remote();
            self.mux.core(i).on_remote(&r, t);
        }
    }

    /// A headset update received at `t` (s). Malformed updates are refused (returned) and change
    /// nothing.
    pub fn on_headset(&mut self, u: &pb::HandUpdate, t: f64) -> Result<(), AvpError> {
        let i = self.index(Source::Avp);
        let (Some(h), Some(i)) = (self.headset.as_mut(), i) else {
            return Ok(());
        };
        if !h.on_update(u, t)? {
            return Ok(()); // a control message
        }
        if h.take_estop() {
            self.estop = Some(Source::Avp);
        }
        let intent = *h.intent();
        self.mux.core(i).on_levels(intent.sticks, intent.enabled, intent.walking, t);
        self.arms_engaged |= intent.enabled;
        self.wrists = Some((intent.wrists, t));
        Ok(())
    }

    /// The outputs at `t` (s). After an e-stop from any source every source is disabled (the
    /// headset too): once the bridge is back, nothing walks until an operator enables again. A
    /// headset silent for `input_timeout` is disabled the same way.
    pub fn tick(&mut self, t: f64) -> Output {
        if let Some(src) = self.estop.take() {
            for i in 0..self.sources.len() {
                self.mux.core(i).disable();
            }
            if let Some(h) = self.headset.as_mut() {
                h.disable();
            }
            self.estop_until = Some((src, t + ESTOP_REPEAT));
        }
        if let Some(h) = self.headset.as_mut()
            && h.enabled()
            && h.last_frame().is_none_or(|f| t - f > self.input_timeout)
        {
            h.disable();
        }
        let estop = match self.estop_until {
            Some((src, until)) if t <= until => Some(src),
            _ => {
                self.estop_until = None;
                None
            }
        };
        let locomotion = self.mux.command(t);
        let upper_body = match self.arms.as_mut() {
            Some(a) if self.arms_engaged => {
                if let Some((w, at)) = self.wrists.take() {
                    a.on_wrists(&w, at);
                }
                let q = a.targets(t);
                Some(UpperBodyCommand {
                    joint_indices: self.joint_indices.clone(),
                    q: q.iter().map(|v| *v as f32).collect(),
                    ..UpperBodyCommand::default()
                })
            }
            _ => None,
        };
        Output { locomotion, upper_body, estop }
    }
}

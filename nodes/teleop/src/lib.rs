//! `rpl-teleop`: turns an operator's input into the locomotion command the policies consume,
//! safely. The core ([`Teleop`]) is pure, with time injected:
//!
//! - sticks -> velocity: dead zone (rescaled so motion starts at zero), scaling to the policy's
//!   command ranges, acceleration limits per axis;
//! - buttons (edges, not levels): enable / disable, walk / stance, base height up / down in
//!   steps within limits;
//! - safety: nothing but stance at zero velocity unless enabled; an input older than
//!   `input_timeout` disables the source (it must be enabled again when its input returns) and a
//!   non-finite stick is refused (counted); the command eases to zero velocity under the same
//!   acceleration limits, then stance.
//!
//! Sources: the G1's own wireless remote (decoded in `rpl_msgs::RobotState.remote` from
//! `rt/lowstate`), so a user with only the robot can walk it; a keyboard ([`Keyboard`]) for the
//! sim; the Apple Vision Pro ([`avp`]: gestures drive the locomotion, the wrists the arms through
//! [`arms`] and [`ik`]; [`client`] is the gRPC connection). Each source has its own core;
//! [`Mux`] picks the highest-priority enabled one, switching only when the command is at rest.
//! A gamepad ([`gamepad`], read from Linux's evdev) drives the same core as the remote.
//! E-stop: the headset's gesture, the gamepad's e-stop button and the keyboard's `!` ask the PD
//! bridge for damping; the remote's own e-stop (L2+B) and damping (select) stay with the bridge,
//! which reads the remote itself.

pub mod arms;
pub mod avp;
pub mod client;
pub mod file;
pub mod gamepad;
pub mod ik;
pub mod node_loop;
pub mod relay;
pub mod terminal;

use rpl_msgs::rpl_msgs::{LocomotionCommand, WirelessRemote};
use rpl_runtime::config::{KeyError, Validate};
use serde::Deserialize;

/// Which remote button does what (names: `a`, `b`, `x`, `y`, `up`, `down`, `left`, `right`,
/// `l1`, `l2`, `r1`, `r2`, `start`, `select`, `f1`, `f2`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Buttons {
    /// Toggles teleop on and off.
    pub enable: String,
    /// Toggles walk and stance.
    pub walk: String,
    /// Raises the base height one step.
    pub height_up: String,
    /// Lowers it one step.
    pub height_down: String,
}

/// The teleop's `teleop:` config.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeleopConfig {
    /// Stick dead zone (fraction of full deflection).
    pub dead_zone: f32,
    /// Forward speed at full stick (m/s).
    pub vx_forward: f32,
    /// Backward speed at full stick (m/s, positive).
    pub vx_backward: f32,
    /// Lateral speed at full stick (m/s).
    pub vy_max: f32,
    /// Yaw rate at full stick (rad/s).
    pub yaw_rate_max: f32,
    /// Acceleration limits: vx, vy (m/s^2), yaw rate (rad/s^2).
    pub accel: [f32; 3],
    /// Base height: initial, step, lowest, highest (m).
    pub base_height: [f32; 4],
    /// Seconds after which an input is stale.
    pub input_timeout: f64,
    /// Button mapping.
    pub buttons: Buttons,
}

impl Buttons {
    /// The bits of enable, walk, height up, height down (0 for an unknown name, which
    /// [`TeleopConfig::validate`] refuses).
    pub fn bits(&self) -> [u16; 4] {
        [&self.enable, &self.walk, &self.height_up, &self.height_down]
            .map(|n| button(n).unwrap_or(0))
    }
}

/// The bit of a button name.
pub fn button(name: &str) -> Option<u16> {
    type R = WirelessRemote;
    Some(match name {
        "r1" => R::BUTTON_R1,
        "l1" => R::BUTTON_L1,
        "start" => R::BUTTON_START,
        "select" => R::BUTTON_SELECT,
        "r2" => R::BUTTON_R2,
        "l2" => R::BUTTON_L2,
        "f1" => R::BUTTON_F1,
        "f2" => R::BUTTON_F2,
        "a" => R::BUTTON_A,
        "b" => R::BUTTON_B,
        "x" => R::BUTTON_X,
        "y" => R::BUTTON_Y,
        "up" => R::BUTTON_UP,
        "right" => R::BUTTON_RIGHT,
        "down" => R::BUTTON_DOWN,
        "left" => R::BUTTON_LEFT,
        _ => return None,
    })
}

impl Validate for TeleopConfig {
    fn validate(&self) -> Result<(), KeyError> {
        if !(0.0..0.9).contains(&self.dead_zone) {
            return Err(KeyError::new("dead_zone", "must be in [0, 0.9)"));
        }
        for (key, v) in [
            ("vx_forward", self.vx_forward),
            ("vx_backward", self.vx_backward),
            ("vy_max", self.vy_max),
            ("yaw_rate_max", self.yaw_rate_max),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(KeyError::new(key, "must be >= 0"));
            }
        }
        if self.accel.iter().any(|a| !(a.is_finite() && *a > 0.0)) {
            return Err(KeyError::new("accel", "must be > 0"));
        }
        let [h0, step, lo, hi] = self.base_height;
        if !(lo <= h0 && h0 <= hi && step > 0.0 && [h0, step, lo, hi].iter().all(|v| v.is_finite()))
        {
            return Err(KeyError::new(
                "base_height",
                "needs lowest <= initial <= highest and step > 0",
            ));
        }
        if !(self.input_timeout.is_finite() && self.input_timeout > 0.0) {
            return Err(KeyError::new("input_timeout", "must be > 0 s"));
        }
        let b = &self.buttons;
        let mut seen = Vec::new();
        for (key, name) in [
            ("enable", &b.enable),
            ("walk", &b.walk),
            ("height_up", &b.height_up),
            ("height_down", &b.height_down),
        ] {
            let Some(bit) = button(name) else {
                return Err(KeyError::new(
                    format!("buttons.{key}"),
                    format!("unknown button `{name}`"),
                ));
            };
            if seen.contains(&bit) {
                return Err(KeyError::new(
                    format!("buttons.{key}"),
                    format!("`{name}` is used twice"),
                ));
            }
            seen.push(bit);
        }
        Ok(())
    }
}

/// Counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    /// Inputs taken.
    pub inputs: u64,
    /// Inputs refused (non-finite sticks).
    pub refused: u64,
    /// Commands produced while the input was stale.
    pub stale: u64,
}

/// The core.
pub struct Teleop {
    cfg: TeleopConfig,
    bits: [u16; 4],
    enabled: bool,
    walking: bool,
    height: f32,
    held: u16,
    /// Latest accepted input and when.
    sticks: Option<(f64, [f32; 3])>,
    /// Commanded velocity after the acceleration limits.
    v: [f32; 3],
    last_t: Option<f64>,
    counts: Counts,
}

impl Teleop {
    /// A core for a validated `cfg`, disabled, in stance.
    pub fn new(cfg: TeleopConfig) -> Teleop {
        let bits = cfg.buttons.bits();
        Teleop {
            height: cfg.base_height[0],
            cfg,
            bits,
            enabled: false,
            walking: false,
            held: 0,
            sticks: None,
            v: [0.0; 3],
            last_t: None,
            counts: Counts::default(),
        }
    }

    /// Counters.
    pub fn counts(&self) -> Counts {
        self.counts
    }

    /// Whether teleop is enabled.
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    fn shape(&self, x: f32) -> f32 {
        let d = self.cfg.dead_zone;
        let a = x.abs().min(1.0);
        if a <= d { 0.0 } else { x.signum() * (a - d) / (1.0 - d) }
    }

    /// Forward, left, turn-left deflections in [-1, 1] at `t`: shaped and scaled to velocities.
    fn set_sticks(&mut self, sticks: [f32; 3], t: f64) {
        let [fx, fy, fw] = sticks.map(|v| self.shape(v));
        let vx = if fx >= 0.0 { fx * self.cfg.vx_forward } else { fx * self.cfg.vx_backward };
        self.sticks = Some((t, [vx, fy * self.cfg.vy_max, fw * self.cfg.yaw_rate_max]));
    }

    /// A remote reading at time `t` (s).
    pub fn on_remote(&mut self, r: &WirelessRemote, t: f64) {
        if ![r.lx, r.ly, r.rx].iter().all(|v| v.is_finite()) {
            self.counts.refused += 1;
            return;
        }
        self.counts.inputs += 1;
        let pressed = r.buttons & !self.held;
        self.held = r.buttons;
        let [enable, walk, up, down] = self.bits;
        if pressed & enable != 0 {
            self.enabled = !self.enabled;
            self.walking = false;
        }
        if self.enabled && pressed & walk != 0 {
            self.walking = !self.walking;
        }
        let [_, step, lo, hi] = self.cfg.base_height;
        if self.enabled && pressed & up != 0 {
            self.height = (self.height + step).min(hi);
        }
        if self.enabled && pressed & down != 0 {
            self.height = (self.height - step).max(lo);
        }
        // Stick up is forward, left is +y and +yaw.
        self.set_sticks([r.ly, -r.lx, -r.rx], t);
    }

    /// A level-based reading at time `t` (s), as the headset gives it: `sticks` (forward, left,
    /// turn left) in [-1, 1] through the same dead zone and scaling as the remote's, and whether
    /// the operator has teleop enabled and is walking now.
    pub fn on_levels(&mut self, sticks: [f32; 3], enabled: bool, walking: bool, t: f64) {
        if !sticks.iter().all(|v| v.is_finite()) {
            self.counts.refused += 1;
            return;
        }
        self.counts.inputs += 1;
        self.enabled = enabled;
        self.walking = enabled && walking;
        self.set_sticks(sticks, t);
    }

    /// Disables (as the enable button would): the command eases to a stop, then stance, until
    /// enabled again.
    pub fn disable(&mut self) {
        self.enabled = false;
        self.walking = false;
    }

    /// Whether this source is enabled and its input fresh at `t` (s): it may take control.
    pub fn active(&self, t: f64) -> bool {
        self.enabled && self.sticks.is_some_and(|(at, _)| t - at <= self.cfg.input_timeout)
    }

    /// Whether the commanded velocity is zero (a source can hand over without a jump).
    pub fn at_rest(&self) -> bool {
        self.v.iter().all(|v| *v == 0.0)
    }

    /// Taking control: the commanded velocity starts from zero (where the previous source left
    /// it) and ramps to this source's input under the acceleration limits.
    pub fn take_over(&mut self) {
        self.v = [0.0; 3];
    }

    /// The command at time `t` (s): the target velocity through the acceleration limits.
    pub fn command(&mut self, t: f64) -> LocomotionCommand {
        let dt = self.last_t.map_or(0.0, |l| (t - l).max(0.0)) as f32;
        self.last_t = Some(t);
        let fresh = self.sticks.filter(|(at, _)| t - at <= self.cfg.input_timeout);
        if self.sticks.is_some() && fresh.is_none() {
            self.counts.stale += 1;
            // A stalled source is disabled: when its input returns, nothing walks until the
            // operator enables again (for the headset the relay disables its gestures too).
            self.disable();
        }
        let target = match fresh {
            Some((_, v)) if self.enabled && self.walking => v,
            _ => [0.0; 3],
        };
        for (i, (v, want)) in self.v.iter_mut().zip(target).enumerate() {
            let step = self.cfg.accel[i] * dt;
            *v += (want - *v).clamp(-step, step);
        }
        // Stance once stopped when not walking (or stale): never a walk command at zero input
        // the operator did not ask for.
        let moving = self.v.iter().any(|v| *v != 0.0);
        let walk = self.enabled && fresh.is_some() && self.walking || moving;
        LocomotionCommand {
            mode: if walk { LocomotionCommand::MODE_WALK } else { LocomotionCommand::MODE_STANCE },
            vx: self.v[0],
            vy: self.v[1],
            yaw_rate: self.v[2],
            base_height: self.height,
            ..LocomotionCommand::default()
        }
    }
}

/// A keyboard (or any text stream) as a remote, for the sim: `w`/`s` push the left stick up or
/// down a quarter, `a`/`d` left or right, `q`/`e` the right stick left or right (turn), space
/// centres both sticks; `x` presses the enable button, `y` the walk button, `+`/`-` the
/// base-height buttons (each a press on the next reading); `!` asks for an emergency stop
/// ([`Keyboard::take_estop`]). Other characters are ignored.
#[derive(Debug, Clone)]
pub struct Keyboard {
    sticks: [f32; 3],
    pending: u16,
    bits: [u16; 4],
    estop: bool,
}

impl Keyboard {
    /// A keyboard pressing the buttons of `cfg`.
    pub fn new(cfg: &TeleopConfig) -> Keyboard {
        let bits = cfg.buttons.bits();
        Keyboard { sticks: [0.0; 3], pending: 0, bits, estop: false }
    }

    /// Takes an e-stop request (true once per `!`).
    pub fn take_estop(&mut self) -> bool {
        std::mem::take(&mut self.estop)
    }

    /// A key.
    pub fn key(&mut self, c: char) {
        let nudge = |v: &mut f32, d: f32| *v = (*v + d).clamp(-1.0, 1.0);
        let [lx, ly, rx] = &mut self.sticks;
        match c.to_ascii_lowercase() {
            'w' => nudge(ly, 0.25),
            's' => nudge(ly, -0.25),
            'a' => nudge(lx, -0.25),
            'd' => nudge(lx, 0.25),
            'q' => nudge(rx, -0.25),
            'e' => nudge(rx, 0.25),
            ' ' => self.sticks = [0.0; 3],
            'x' => self.pending |= self.bits[0],
            'y' => self.pending |= self.bits[1],
            '+' => self.pending |= self.bits[2],
            '-' => self.pending |= self.bits[3],
            '!' => self.estop = true,
            _ => {}
        }
    }

    /// The remote reading now: the sticks, and the buttons pressed since the last reading
    /// (released at the next one, so each key is one press).
    pub fn remote(&mut self) -> WirelessRemote {
        let [lx, ly, rx] = self.sticks;
        let buttons = std::mem::take(&mut self.pending);
        WirelessRemote { buttons, lx, ly, rx, ry: 0.0 }
    }
}

/// Sources at most in one relay.
pub const MAX_SOURCES: usize = 4;

/// Several sources, each with its own [`Teleop`] core, in priority order: the command comes
/// from the first active source (enabled, input fresh); control moves to another source only while the current one's
/// command is at rest (zero velocity), and the new source's command ramps up from rest, so a
/// hand-over never jumps the velocity.
pub struct Mux {
    cores: Vec<Teleop>,
    current: usize,
    out: [LocomotionCommand; MAX_SOURCES],
}

impl Mux {
    /// Sources in priority order (at least one, at most [`MAX_SOURCES`]; more are ignored).
    pub fn new(mut cores: Vec<Teleop>) -> Mux {
        cores.truncate(MAX_SOURCES);
        Mux { cores, current: 0, out: Default::default() }
    }

    /// Source `i`'s core.
    pub fn core(&mut self, i: usize) -> &mut Teleop {
        &mut self.cores[i]
    }

    /// The source in control.
    pub fn current(&self) -> usize {
        self.current
    }

    /// The command at `t` (s): every core advances (their limits run on), the one in control
    /// speaks.
    pub fn command(&mut self, t: f64) -> LocomotionCommand {
        for (core, out) in self.cores.iter_mut().zip(&mut self.out) {
            *out = core.command(t);
        }
        let wanted = self.cores.iter().position(|c| c.active(t));
        if let Some(w) = wanted
            && w != self.current
            && self.cores[self.current].at_rest()
        {
            // The incoming source may have been ramping on its own: it starts from rest.
            self.current = w;
            self.cores[w].take_over();
            self.out[w] = self.cores[w].command(t);
        }
        self.out[self.current].clone()
    }
}

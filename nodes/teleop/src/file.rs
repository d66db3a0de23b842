//! The teleop node's config file (`runtime:`, `teleop:`, optional `avp:`, `arms:`, `gamepad:`,
//! and `node:`), its checks, and the [`Relay`] it describes: shared by `rpl-teleop` and
//! `rpl-teleop-bench`.

use std::path::Path;

use serde::Deserialize;

use crate::TeleopConfig;
use crate::arms::{Arms, ArmsConfig, ArmsError};
use crate::avp::{AvpConfig, Headset};
use crate::gamepad::{Gamepad, GamepadConfig};
use crate::relay::{Relay, RelayError, Source, check_sources};
use rpl_runtime::config::{KeyError, Validate};

/// The `node:` section: sources, topics, rate.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeSection {
    /// Sources in priority order.
    #[serde(default = "sources")]
    pub sources: Vec<Source>,
    /// Robot states in.
    #[serde(default = "state_topic")]
    pub state_topic: String,
    /// Locomotion commands out.
    #[serde(default = "command_topic")]
    pub command_topic: String,
    /// Upper-body targets out (from the headset's arms).
    #[serde(default = "upper_body_topic")]
    pub upper_body_topic: String,
    /// The bridge's requests (e-stop).
    #[serde(default = "request_topic")]
    pub request_topic: String,
    /// Commands per second of state time.
    #[serde(default = "rate")]
    pub rate_hz: f64,
}

fn sources() -> Vec<Source> {
    vec![Source::Remote]
}

fn state_topic() -> String {
    "/rpl/state".into()
}

fn command_topic() -> String {
    "/rpl/cmd/locomotion".into()
}

fn upper_body_topic() -> String {
    "/rpl/cmd/upper_body".into()
}

fn request_topic() -> String {
    "/rpl/bridge/request".into()
}

fn rate() -> f64 {
    50.0
}

impl Validate for NodeSection {
    fn validate(&self) -> Result<(), KeyError> {
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0) {
            return Err(KeyError::new("rate_hz", "must be > 0"));
        }
        check_sources(&self.sources).map_err(|m| KeyError::new("sources", m))
    }
}

rpl_runtime::node_file! {
    /// The whole file.
    #[derive(Debug, Clone)]
    pub struct TeleopFile {
        /// The shaping every source goes through.
        pub teleop: TeleopConfig,
        /// The Apple Vision Pro source.
        #[serde(default)]
        pub avp: Option<AvpConfig>,
        /// The headset's arm retargeting.
        #[serde(default)]
        pub arms: Option<ArmsConfig>,
        /// The gamepad source.
        #[serde(default)]
        pub gamepad: Option<GamepadConfig>,
        /// Sources, topics, rate.
        pub node: NodeSection,
    }
    check = TeleopFile::check_sections;
}

impl TeleopFile {
    /// Rules across sections: the pad's buttons exist in `teleop.buttons`, every source in
    /// `node.sources` has its section, the arms need the headset.
    fn check_sections(&self) -> Result<(), KeyError> {
        if let Some(g) = &self.gamepad {
            g.check_buttons(&self.teleop.buttons)?;
        }
        let n = &self.node;
        let avp = n.sources.contains(&Source::Avp);
        if avp && self.avp.is_none() {
            return Err(KeyError::new("avp", "the avp source needs an avp: section"));
        }
        if n.sources.contains(&Source::Gamepad) && self.gamepad.is_none() {
            return Err(KeyError::new("gamepad", "the gamepad source needs a gamepad: section"));
        }
        if self.arms.is_some() && !avp {
            return Err(KeyError::new(
                "arms",
                "the arms follow the headset: add avp to node.sources",
            ));
        }
        Ok(())
    }
}

/// Why the relay of a file could not be made.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// The arms' URDF or chains.
    #[error("arms: {0}")]
    Arms(#[from] ArmsError),
    /// The gamepad section.
    #[error("gamepad.{key}: {message}")]
    Gamepad {
        /// The key.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// The sources.
    #[error(transparent)]
    Relay(#[from] RelayError),
}

impl TeleopFile {
    /// The relay this file describes (the arms' URDF relative to `base`, the config's folder).
    pub fn relay(&self, base: Option<&Path>) -> Result<Relay, BuildError> {
        let arms = match self.arms.clone() {
            Some(a) => Some(Arms::load(a, base)?),
            None => None,
        };
        let headset = self.avp.clone().map(Headset::new);
        let pad = match &self.gamepad {
            Some(g) => Some(
                Gamepad::new(g)
                    .map_err(|e| BuildError::Gamepad { key: e.key, message: e.message })?,
            ),
            None => None,
        };
        Ok(Relay::with_gamepad(&self.node.sources, &self.teleop, headset, arms, pad)?)
    }
}

//! A diagnostic record of what the model was fed: every policy step's input tensors, the raw
//! action and whether the targets were published, written to an `.npz` when the node stops
//! (`node.dump_inputs`). It lets an independent implementation check the inputs bit for bit.
//!
//! Arrays (one row per policy step, in step order): `tick` (uint32, the LowState tick),
//! `state_stamp_ns` (int64), `published` (uint8: 1 if the targets went out), `action` (float32
//! `[n, actions]`, the raw model output) and one float32 `[n, numel]` array per model input,
//! named as the input. Buffers are reserved for `max_steps` steps when the node starts; later
//! steps are counted, not recorded.

use std::{fs::File, io::BufWriter, path::Path};

use rpl_runtime::config::{KeyError, Validate};
use serde::Deserialize;

use crate::{Policy, PolicyError};

/// `node.dump_inputs`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DumpConfig {
    /// Where the `.npz` goes (relative paths are relative to the working directory).
    pub path: String,
    /// Steps recorded at most (memory is reserved for them at start).
    #[serde(default = "default_max_steps")]
    pub max_steps: usize,
}

fn default_max_steps() -> usize {
    3000
}

impl Validate for DumpConfig {
    fn validate(&self) -> Result<(), KeyError> {
        if self.path.is_empty() {
            return Err(KeyError::new("path", "must not be empty"));
        }
        if self.max_steps == 0 {
            return Err(KeyError::new("max_steps", "must be >= 1"));
        }
        Ok(())
    }
}

/// The recorded steps.
pub struct InputDump {
    max_steps: usize,
    names: Vec<String>,
    lens: Vec<usize>,
    inputs: Vec<Vec<f32>>,
    action_len: usize,
    action: Vec<f32>,
    ticks: Vec<u32>,
    stamps: Vec<i64>,
    published: Vec<u8>,
    dropped: u64,
}

impl InputDump {
    /// Reserves room for `max_steps` steps of `policy`'s inputs.
    pub fn new(policy: &Policy, max_steps: usize) -> InputDump {
        let spec = policy.spec();
        let names: Vec<String> = spec.inputs.iter().map(|i| i.name().to_string()).collect();
        let lens: Vec<usize> = spec.inputs.iter().map(|i| i.shape().iter().product()).collect();
        let action_len = policy.raw_action().len();
        InputDump {
            max_steps,
            inputs: lens.iter().map(|n| Vec::with_capacity(n * max_steps)).collect(),
            names,
            lens,
            action_len,
            action: Vec::with_capacity(action_len * max_steps),
            ticks: Vec::with_capacity(max_steps),
            stamps: Vec::with_capacity(max_steps),
            published: Vec::with_capacity(max_steps),
            dropped: 0,
        }
    }

    /// Steps recorded.
    pub fn len(&self) -> usize {
        self.ticks.len()
    }

    /// Whether no step was recorded.
    pub fn is_empty(&self) -> bool {
        self.ticks.is_empty()
    }

    /// Steps beyond `max_steps`, not recorded.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Records the step `policy` just took on the state of `tick` (stamped `stamp_ns`).
    pub fn record(&mut self, policy: &Policy, tick: u32, stamp_ns: i64, published: bool) {
        if self.ticks.len() >= self.max_steps {
            self.dropped += 1;
            return;
        }
        for (k, buf) in self.inputs.iter_mut().enumerate() {
            match policy.last_input(k) {
                Some(t) if t.len() == self.lens[k] => buf.extend_from_slice(t),
                _ => buf.extend(std::iter::repeat_n(f32::NAN, self.lens[k])),
            }
        }
        let a = policy.raw_action();
        self.action
            .extend(a.iter().copied().chain(std::iter::repeat(f32::NAN)).take(self.action_len));
        self.ticks.push(tick);
        self.stamps.push(stamp_ns);
        self.published.push(u8::from(published));
    }

    /// Writes the `.npz`.
    pub fn write(&self, path: &Path) -> Result<(), PolicyError> {
        use npyz::WriterBuilder;
        let io = |e: std::io::Error| PolicyError::Dump(format!("{}: {e}", path.display()));
        let file = File::create(path).map_err(io)?;
        let mut npz = npyz::npz::NpzWriter::new(BufWriter::new(file));
        let opts = || npyz::zip::write::FileOptions::default();
        let n = self.ticks.len() as u64;
        macro_rules! array {
            ($t:ty, $name:expr, $shape:expr, $values:expr) => {{
                let mut x = npz
                    .array::<$t>($name, opts())
                    .map_err(io)?
                    .default_dtype()
                    .shape($shape)
                    .begin_nd()
                    .map_err(io)?;
                x.extend($values).map_err(io)?;
                x.finish().map_err(io)?;
            }};
        }
        array!(u32, "tick", &[n], self.ticks.iter().copied());
        array!(i64, "state_stamp_ns", &[n], self.stamps.iter().copied());
        array!(u8, "published", &[n], self.published.iter().copied());
        array!(f32, "action", &[n, self.action_len as u64], self.action.iter().copied());
        for (k, name) in self.names.iter().enumerate() {
            array!(f32, name, &[n, self.lens[k] as u64], self.inputs[k].iter().copied());
        }
        npz.zip_writer()
            .finish()
            .map_err(|e| PolicyError::Dump(format!("{}: {e}", path.display())))?;
        Ok(())
    }
}

//! `rpl-teleop`: the operator's sources (`node.sources`, priority order: `avp` the Apple Vision
//! Pro over gRPC, `remote` the G1's wireless remote from `/rpl/state`, `keyboard` keys on stdin,
//! `gamepad` an evdev gamepad) shaped into `/rpl/cmd/locomotion`, with the headset's hands retargeted to
//! `/rpl/cmd/upper_body`, at `rate_hz` of state time; e-stop gestures and keys go to the PD
//! bridge as damping requests. `--keyboard` replaces `remote` with `keyboard` (the sim's
//! terminal). Config: `runtime:`, `teleop:` (see `rpl_teleop::TeleopConfig`), optional `avp:`
//! (`rpl_teleop::avp::AvpConfig`), `arms:` (`rpl_teleop::arms::ArmsConfig`) and `gamepad:`
//! (`rpl_teleop::gamepad::GamepadConfig`), and `node:`.

use anyhow::bail;
use clap::Parser;
use rpl_runtime::{CommonArgs, RplNode, config::Validate, run_dds};
use rpl_teleop::{
    client::AvpClient,
    file::TeleopFile,
    node_loop::{Inputs, TeleopLoop},
    relay::Source,
};

#[derive(Parser)]
#[command(name = "rpl-teleop", version, about = "operator input -> locomotion and arm commands")]
struct Args {
    /// Read keys from stdin instead of the robot's remote (for the sim).
    #[arg(long)]
    keyboard: bool,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let Some(config_path) = args.common.config.clone() else {
        bail!("--config FILE is required (e.g. config/teleop/g1_remote.yaml)");
    };
    let mut file: TeleopFile = args.common.load_config(None)?;
    if args.keyboard {
        // The keyboard stands in for the remote (once, at the remote's priority).
        let sources = &mut file.node.sources;
        match sources.iter().position(|s| *s == Source::Remote) {
            Some(i) if !sources.contains(&Source::Keyboard) => sources[i] = Source::Keyboard,
            Some(i) => drop(sources.remove(i)),
            None if !sources.contains(&Source::Keyboard) => sources.push(Source::Keyboard),
            None => {}
        }
        file.validate()
            .map_err(|e| anyhow::anyhow!("with --keyboard: {}: {}", e.key, e.message))?;
    }
    let base = config_path.parent().map(std::path::Path::to_path_buf);
    let pad_rx = match &file.gamepad {
        Some(g) if file.node.sources.contains(&Source::Gamepad) => {
            Some(rpl_teleop::gamepad::spawn_reader(g.device.clone(), g.reopen)?)
        }
        _ => None,
    };

    // Keys arrive from a reader thread (stdin blocks); disconnected when stdin is closed. On a
    // terminal, each key as it is pressed (the terminal is restored when main returns).
    let keyboard = file.node.sources.contains(&Source::Keyboard);
    let _key_mode = keyboard.then(rpl_teleop::terminal::KeyMode::enable).flatten();
    let keys = keyboard.then(|| {
        let (tx, rx) = std::sync::mpsc::channel::<char>();
        std::thread::spawn(move || {
            use std::io::Read;
            for b in std::io::stdin().lock().bytes() {
                // Ctrl-D (EOT) ends the input on a key-at-a-time terminal, as EOF does.
                let Ok(b) = b else { break };
                if b == 0x04 || tx.send(char::from(b)).is_err() {
                    break;
                }
            }
        });
        rx
    });
    let mut node = RplNode::start("/rpl", "teleop", &file.runtime, &args.common)?;
    let avp = match &file.avp {
        Some(a) if file.node.sources.contains(&Source::Avp) => {
            // A stream silent for 4 input timeouts (at least 1 s) is reconnected.
            let stall = (4.0 * file.teleop.input_timeout).max(1.0);
            Some(AvpClient::spawn(a.address.clone(), a.reconnect, stall)?)
        }
        _ => None,
    };
    run_dds(&mut node, |io| {
        let mut inputs = Inputs { keys, pad: pad_rx, avp };
        if let Some(c) = inputs.avp.as_mut() {
            io.register_source(c.wake_source())?;
        }
        TeleopLoop::new(file, base.as_deref(), inputs, io)
    })
    .map_err(|e| anyhow::anyhow!(e))?;
    Ok(())
}

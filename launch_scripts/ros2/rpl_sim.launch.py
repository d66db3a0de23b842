"""ROS 2 launch file for the sim graph (the same nodes and configs as config/launch/falcon_sim.yaml),
for users who have ROS 2: `ros2 launch launch_scripts/ros2/rpl_sim.launch.py`.

Arguments: bin_dir (the built binaries, default $CARGO_TARGET_DIR/release), scenario (a file in
config/scenarios, default falcon_walk_fwd), realtime (true|false, default false = lockstep),
network (default loopback). The domain is ROS_DOMAIN_ID, which every rpl-rs node reads.
Unlike rpl-launch this writes no run folder and waits for no heartbeat between nodes (the sim
waits for a controller, the bridge for targets); `ros2 topic echo /rpl/bridge/status` shows
the bridge's state.
"""

import os
from pathlib import Path

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
# launch_scripts/setup.sh's default target dir.
TARGET = Path(os.environ.get("CARGO_TARGET_DIR", Path.home() / ".cache/rpl-rs/target"))


def _nodes(context):
    arg = lambda name: context.launch_configurations[name]
    bin_dir = Path(arg("bin_dir"))
    realtime = arg("realtime").lower() in ("1", "true", "yes")
    scenario = Path(arg("scenario"))
    if not scenario.is_file():
        scenario = CONFIG / "scenarios" / f"{arg('scenario')}.yaml"
    common = ["--network", arg("network")]

    def node(name, binary, config, *sets, sim_time=True):
        # Every node runs on the sim's /clock except the sim, which publishes it.
        cmd = [str(bin_dir / binary), "--config", str(config), *common, *(["--use-sim-time"] if sim_time else [])]
        for s in sets:
            cmd += ["--set", s]
        return ExecuteProcess(cmd=cmd, name=name, output="screen")

    lockstep = not realtime
    return [
        node("scenario", "rpl-scenario", scenario),
        node("policy", "rpl-policy", CONFIG / "policies/falcon_g1_29dof.yaml", "node.command_timing=stamped",
             *(["node.lockstep.wait_for_commands=true"] if lockstep else [])),
        node("bridge", "rpl-bridge", CONFIG / "bridge/g1_29dof_sim.yaml",
             *([] if lockstep else ["bridge.lockstep.enabled=false"])),
        node("sim", "rpl-sim", CONFIG / "sim/falcon_g1_29dof.yaml", *([] if lockstep else ["sim.mode=realtime"]),
             sim_time=False),
    ]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("bin_dir", default_value=str(TARGET / "release")),
        DeclareLaunchArgument("scenario", default_value="falcon_walk_fwd"),
        DeclareLaunchArgument("realtime", default_value="false"),
        DeclareLaunchArgument("network", default_value="loopback"),
        OpaqueFunction(function=_nodes),
    ])

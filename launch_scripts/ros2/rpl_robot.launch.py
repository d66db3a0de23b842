"""ROS 2 launch file for the robot graph (config/launch/falcon_robot.yaml): the FALCON 29-DoF
policy and the PD bridge on the real G1. `ros2 launch launch_scripts/ros2/rpl_robot.launch.py
network:=eth0`; the domain is ROS_DOMAIN_ID (the G1 uses 0). Read README "On the robot" first.
The bridge starts in zero torque and moves only on the wireless remote or /rpl/bridge/request.
Unlike rpl-launch, stopping this launch does not request damping first: request it
(`select` on the remote) before you stop.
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
    common = ["--network", arg("network")]
    return [
        ExecuteProcess(cmd=[str(bin_dir / "rpl-policy"), "--config", str(CONFIG / "policies/falcon_g1_29dof.yaml"),
                            *common], name="policy", output="screen"),
        ExecuteProcess(cmd=[str(bin_dir / "rpl-bridge"), "--config", str(CONFIG / "bridge/g1_29dof.yaml"), *common],
                       name="bridge", output="screen"),
    ]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("bin_dir", default_value=str(TARGET / "release")),
        DeclareLaunchArgument("network", description="the interface facing the G1, e.g. eth0"),
        OpaqueFunction(function=_nodes),
    ])

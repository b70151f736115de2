"""Launch plant_node and controller_node for one impact (full ROS 2 Jazzy install: `ros2 launch`).

    ros2 launch absorber_ros absorber.launch.py scenario:=default strategy:=assumed_kinematics timing:=lockstep

The plant starts the impact as soon as the controller is subscribed (`auto_start`) and the
launch ends when the plant exits after the run (`exit_when_done`). For a recorder, pass
`wait_for_subscribers:=1` and start it alongside. Outside ROS, `absorber run` does the same.
"""

from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

ARGS = (
    ("scenario", "default", "scenario name or YAML path"),
    ("strategy", "assumed_kinematics", "controller name (see absorber_ros.control)"),
    ("timing", "lockstep", "lockstep or realtime"),
    ("real_time_factor", "1.0", "realtime mode: simulated seconds per wall second"),
    ("out_dir", "", "directory for summary.json and trace.csv ('' = none)"),
    ("wait_for_subscribers", "0", "extra subscribers (recorders) per data topic before the impact"),
    ("prefix", "", "command prefix of both nodes, e.g. 'chrt -f 50' for SCHED_FIFO (absorber run --sched-fifo)"),
)


def generate_launch_description() -> LaunchDescription:
    args = [DeclareLaunchArgument(name, default_value=default, description=doc) for name, default, doc in ARGS]
    cfg = {name: LaunchConfiguration(name) for name, _, _ in ARGS}
    controller = Node(
        package="absorber_ros", executable="controller_node", namespace="absorber", output="screen",
        prefix=cfg["prefix"], parameters=[{"scenario": cfg["scenario"], "strategy": cfg["strategy"], "use_sim_time": True}],
    )
    plant = Node(
        package="absorber_ros", executable="plant_node", namespace="absorber", output="screen",
        prefix=cfg["prefix"], parameters=[{
            "scenario": cfg["scenario"], "timing": cfg["timing"], "real_time_factor": cfg["real_time_factor"],
            "out_dir": cfg["out_dir"], "wait_for_subscribers": cfg["wait_for_subscribers"],
            "controller_label": cfg["strategy"], "auto_start": True, "exit_when_done": True,
        }],  # the plant is the clock: it publishes /clock, its stamps are the simulated time
    )
    done = RegisterEventHandler(OnProcessExit(target_action=plant, on_exit=[EmitEvent(event=Shutdown())]))
    return LaunchDescription([*args, controller, plant, done])

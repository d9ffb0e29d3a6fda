"""Launch the delay_comp_ros stack on a ROS 2 Jazzy install: logger, predictor, simulator.

    ros2 launch delay_comp_ros delay_comp.launch.py [params_file:=FILE] [mode:=lockstep|realtime]
        [namespace:=NS] [use_logger:=true|false]

All three nodes read the same parameter file (default: the installed paper_scenario.yaml).
The launch ends when the simulator exits at the end of its episode (T > 0). Without a ROS
install (the PyPI route) use `delay-comp run`, which does the same with plain processes.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, Shutdown
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = "delay_comp_ros"


def generate_launch_description() -> LaunchDescription:
    params_file = LaunchConfiguration("params_file")
    mode = LaunchConfiguration("mode")
    namespace = LaunchConfiguration("namespace")
    use_logger = LaunchConfiguration("use_logger")
    default_params = PathJoinSubstitution(
        [FindPackageShare(PACKAGE), "config", "paper_scenario.yaml"]
    )
    # The simulator waits for the predictor (and the logger, when it runs) before step 0.
    subscribers = PythonExpression(["2 if '", use_logger, "'.lower() == 'true' else 1"])
    common = {"package": PACKAGE, "namespace": namespace, "output": "screen"}
    return LaunchDescription(
        [
            DeclareLaunchArgument("params_file", default_value=default_params,
                                  description="parameter file for the three nodes"),
            DeclareLaunchArgument("mode", default_value="lockstep",
                                  description="simulator mode: lockstep or realtime"),
            DeclareLaunchArgument("namespace", default_value="",
                                  description="namespace of the three nodes"),
            DeclareLaunchArgument("use_logger", default_value="true",
                                  description="record the run into a bag"),
            Node(executable="logger_node", name="logger_node", parameters=[params_file],
                 condition=IfCondition(use_logger), **common),
            Node(executable="predictor_node", name="predictor_node", parameters=[params_file],
                 **common),
            Node(
                executable="simulator_node",
                name="simulator_node",
                parameters=[
                    params_file,
                    {
                        "mode": mode,
                        "wait_for_subscribers": ParameterValue(subscribers, value_type=int),
                    },
                ],
                on_exit=Shutdown(reason="episode finished"),
                **common,
            ),
        ]
    )  # fmt: skip

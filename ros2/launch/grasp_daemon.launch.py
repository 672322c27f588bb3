"""ROS 2 launch file: grasp-daemon on rmw_zenoh, and optionally the RealSense driver.

    ros2 launch grasp_daemon.launch.py config:=/etc/grasp-daemon/cell.yaml [camera:=true]

Runs ``grasp-daemon run --config <config>`` (the config has ``input: ros2`` and joins the
rmw_zenoh router, docs/ros2.md) with ``RMW_IMPLEMENTATION=rmw_zenoh_cpp`` set for every process
it starts.  ``camera:=true`` also includes realsense2_camera's ``rs_launch.py`` with
``align_depth.enable:=true`` (the registered depth the daemon needs).  The router
(``ros2 run rmw_zenoh_cpp rmw_zenohd``) is started separately, once per machine.
"""

DAEMON_EXECUTABLE = "grasp-daemon"


def daemon_command(executable, config):
    """The daemon's command line (its console script's ``run`` command)."""
    return [executable, "run", "--config", config]


def generate_launch_description():
    # Imported here so that the file can be read and checked without a ROS 2 installation.
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, ExecuteProcess, IncludeLaunchDescription, SetEnvironmentVariable
    from launch.conditions import IfCondition
    from launch.launch_description_sources import PythonLaunchDescriptionSource
    from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
    from launch_ros.substitutions import FindPackageShare

    camera_launch = PathJoinSubstitution([FindPackageShare("realsense2_camera"), "launch", "rs_launch.py"])
    return LaunchDescription([
        DeclareLaunchArgument("config", description="the daemon's config file (input: ros2, zenoh.connect: the router)"),
        DeclareLaunchArgument("camera", default_value="false",
                              description="also start realsense2_camera with align_depth.enable:=true"),
        DeclareLaunchArgument("executable", default_value=DAEMON_EXECUTABLE,
                              description="the grasp-daemon console script (e.g. the one in its virtualenv)"),
        SetEnvironmentVariable("RMW_IMPLEMENTATION", "rmw_zenoh_cpp"),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(camera_launch),
                                 launch_arguments={"align_depth.enable": "true"}.items(),
                                 condition=IfCondition(LaunchConfiguration("camera"))),
        ExecuteProcess(cmd=daemon_command(LaunchConfiguration("executable"), LaunchConfiguration("config")),
                       name="grasp_daemon", output="screen"),
    ])

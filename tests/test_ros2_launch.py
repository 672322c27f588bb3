"""The ROS 2 launch file: shipped, valid Python, and the command it starts is the daemon's real CLI.

No ROS 2 here: the file is checked by its syntax tree and by loading it (it imports the launch
packages only inside generate_launch_description)."""

from __future__ import annotations

import ast
import importlib.util
import tomllib
from pathlib import Path

from grasp_daemon.cli import main
from grasp_daemon.install.resources import ros2_launch_file

REPO = Path(__file__).resolve().parents[1]


def load_launch_module():
    spec = importlib.util.spec_from_file_location("grasp_daemon_launch", ros2_launch_file())
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_launch_file_is_shipped_and_parses():
    path = ros2_launch_file()
    assert path.is_file() and path.name == "grasp_daemon.launch.py"
    tree = ast.parse(path.read_text(), filename=str(path))
    functions = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
    assert {"generate_launch_description", "daemon_command"} <= functions
    # Only the standard launch API (launch, launch_ros) is used, and RMW_IMPLEMENTATION is set to rmw_zenoh.
    imported = {node.module.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    assert imported == {"launch", "launch_ros"}
    calls = [node for node in ast.walk(tree) if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "SetEnvironmentVariable"]
    assert [[arg.value for arg in call.args] for call in calls] == [["RMW_IMPLEMENTATION", "rmw_zenoh_cpp"]]
    assert '"align_depth.enable": "true"' in path.read_text()


def test_the_launched_command_is_the_daemon_cli():
    launch = load_launch_module()
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts[launch.DAEMON_EXECUTABLE] == "grasp_daemon.cli:main"
    command = launch.daemon_command(launch.DAEMON_EXECUTABLE, "/etc/grasp-daemon/cell.yaml")
    # click parses it as the `run` command with its config, exactly as the console script would.
    group_context = main.make_context(command[0], command[1:])
    name, run, rest = main.resolve_command(group_context, command[1:])
    assert name == "run" and run.make_context(name, rest).params == {"config_path": "/etc/grasp-daemon/cell.yaml"}

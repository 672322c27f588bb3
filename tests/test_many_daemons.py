"""Two daemons (one per camera) share one Zenoh router: {name} keeps their keys apart, `status` lists both."""

from __future__ import annotations

import json
import threading

import pytest
import zenoh
from click.testing import CliRunner

from grasp_daemon.cli import main
from grasp_daemon.config import ZenohSettings, load_and_resolve
from grasp_daemon.daemon import Daemon
from grasp_daemon.plugins import make_plugin_manager, registered_stages
from grasp_daemon.transport import declare_frame_publisher, open_session, wait_for_subscriber
from conftest import Collector, free_port, write_config
from synthetic import SMALL_BOX, TALL_BOX, render
from test_daemon import payload_of

PER_CAMERA_KEYS = {"frames": "{name}/rgbd", "grasps": "grasp_daemon/{name}/grasps",
                   "executions": "grasp_daemon/{name}/executions", "status": "grasp_daemon/{name}/status",
                   "errors": "grasp_daemon/{name}/errors", "alive": "grasp_daemon/{name}/alive"}


@pytest.fixture
def router():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = zenoh.Config()
    config.insert_json5("mode", '"router"')
    config.insert_json5("listen/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(config)
    yield endpoint
    session.close()


@pytest.fixture
def start_named_daemon(tmp_path, router):
    started = []

    def start(name: str) -> Daemon:
        path = write_config(tmp_path / f"{name}.yaml", router, name=name, keys=PER_CAMERA_KEYS, status_period_s=0.2,
                            zenoh={"mode": "peer", "listen": [], "connect": [router], "multicast_scouting": False})
        manager = make_plugin_manager()
        daemon = Daemon(load_and_resolve(path, registered_stages(manager)), path, manager)
        thread = threading.Thread(target=daemon.run, kwargs={"install_signal_handlers": False}, daemon=True)
        thread.start()
        assert daemon.wait_ready(30)
        started.append((daemon, thread))
        return daemon

    yield start
    for daemon, thread in started:
        daemon.stop()
        thread.join(timeout=10)


def test_two_daemons_on_one_router_each_answer_only_their_camera_and_status_lists_both(router, start_named_daemon):
    daemons = {name: start_named_daemon(name) for name in ("cam_left", "cam_right")}
    assert daemons["cam_left"].keys.frames == "cam_left/rgbd"
    assert daemons["cam_right"].keys.grasps == "grasp_daemon/cam_right/grasps"
    session = open_session(ZenohSettings(mode="client", connect=[router]))
    try:
        grasps = {name: Collector(session, f"grasp_daemon/{name}/grasps") for name in daemons}
        cameras = {name: declare_frame_publisher(session, f"{name}/rgbd") for name in daemons}
        for camera in cameras.values():
            assert wait_for_subscriber(camera, 10, threading.Event())
        # Each camera sends its own frame ids: the left camera 10, 11; the right one 20, 21.
        for name, first_id in (("cam_left", 10), ("cam_right", 20)):
            cameras[name].put(payload_of(render(frame_id=first_id, background=True)))
        assert grasps["cam_left"].next(where=lambda m: m["frame_id"] == 10)["poses"] == []
        assert grasps["cam_right"].next(where=lambda m: m["frame_id"] == 20)["poses"] == []
        cameras["cam_left"].put(payload_of(render([SMALL_BOX], frame_id=11)))
        cameras["cam_right"].put(payload_of(render([SMALL_BOX, TALL_BOX], frame_id=21)))
        assert len(grasps["cam_left"].next(where=lambda m: m["frame_id"] == 11)["poses"]) == 1
        assert len(grasps["cam_right"].next(where=lambda m: m["frame_id"] == 21)["poses"]) == 2
        assert [m["frame_id"] for m in grasps["cam_left"].drain()] == []
        assert [m["frame_id"] for m in grasps["cam_right"].drain()] == []
    finally:
        session.close()

    result = CliRunner().invoke(main, ["status", "--connect", router, "--json"])
    assert result.exit_code == 0, result.output
    listed = [json.loads(line) for line in result.output.splitlines()]
    assert [(d["name"], d["status_key"]) for d in listed] == [
        ("cam_left", "grasp_daemon/cam_left/status"), ("cam_right", "grasp_daemon/cam_right/status")]
    assert [(d["status"]["state"], d["status"]["frames_processed"]) for d in listed] == [("ok", 2), ("ok", 2)]
    table = CliRunner().invoke(main, ["status", "--connect", router]).output.splitlines()
    assert table[0].split()[:3] == ["name", "state", "detector"]
    assert [line.split()[:4] for line in table[1:]] == [["cam_left", "ok", "pca", "2"], ["cam_right", "ok", "pca", "2"]]


def test_status_says_so_when_no_daemon_runs(router):
    result = CliRunner().invoke(main, ["status", "--connect", router, "--wait", "0.5"])
    assert (result.exit_code, result.output) == (0, "no daemon found\n")


@pytest.mark.parametrize("name, problem", [
    ("cam-left", "name: Value error, 'cam-left' is not a valid name: letters, digits and _, not starting with a digit"),
    ("1cam", "name: Value error, '1cam' is not a valid name"),
])
def test_a_name_that_cannot_be_a_ros_node_or_key_chunk_is_refused(tmp_path, name, problem):
    from grasp_daemon.config import ConfigError, load_config

    path = write_config(tmp_path / "bad.yaml", "tcp/127.0.0.1:7447", name=name, keys=PER_CAMERA_KEYS)
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    assert str(caught.value).startswith(f"{path}: {problem}")


def test_configs_without_name_keep_their_keys(tmp_path):
    from grasp_daemon.config import load_config

    config = load_config(write_config(tmp_path / "plain.yaml", "tcp/127.0.0.1:7447"))
    assert (config.name, config.keys.frames, config.keys.status, config.ros2.grasps_topic) == (
        "grasp_daemon", "camera/rgbd", "grasp_daemon/status", "/grasp_daemon/grasps")

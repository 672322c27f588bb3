"""The Foxglove live view of a running daemon: a real WebSocket client and a real MCAP file.

The client speaks the Foxglove WebSocket protocol as the Foxglove app does: it reads the
advertised channels, subscribes, and decodes the binary messages with the protobuf schema
the server advertised (no generated code of ours in between).
"""

from __future__ import annotations

import base64
import json
import struct
import threading
import time

import numpy as np
import pytest

foxglove = pytest.importorskip("foxglove", reason="the Foxglove live view needs foxglove-sdk (grasp-daemon[foxglove])")
websockets_sync = pytest.importorskip("websockets.sync.client", reason="the test client needs websockets (grasp-daemon[test])")
pytest.importorskip("google.protobuf", reason="decoding the advertised schemas needs protobuf (grasp-daemon[test])")

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # noqa: E402
from mcap.reader import make_reader  # noqa: E402

from conftest import RunningDaemon, free_port, write_config  # noqa: E402
from grasp_daemon.config import load_and_resolve  # noqa: E402
from grasp_daemon.daemon import Daemon  # noqa: E402
from grasp_daemon.hookspecs import hookimpl  # noqa: E402
from grasp_daemon.stages import Executor, StageParams, StageSpec  # noqa: E402
from grasp_daemon.types import ExecutionResult  # noqa: E402
from grasp_daemon.plugins import make_plugin_manager, registered_stages  # noqa: E402
from grasp_daemon.protocol import encode_frame  # noqa: E402
from grasp_daemon_plugins.foxglove.channels import (  # noqa: E402
    ANNOTATIONS_TOPIC, EXECUTIONS_TOPIC, GRASPS_TOPIC, SCHEMAS, TRANSFORM_TOPIC,
)
from synthetic import SMALL_BOX, TALL_BOX, render  # noqa: E402

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01  # server binary opcode: uint32 subscription id, uint64 log time, payload


def payload_of(frame) -> bytes:
    return encode_frame(frame.header, frame.color, np.round(frame.depth * 1000).astype("<u2"))


def protobuf_class(channel: dict):
    """The message class of an advertised protobuf channel, built from its FileDescriptorSet."""
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


def test_live_view_advertises_its_channels_and_streams_the_frames_grasps(start_daemon):
    port = free_port()
    running = start_daemon(foxglove={"enabled": True, "host": "127.0.0.1", "port": port})
    with websockets_sync.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, open_timeout=10) as client:
        channels: dict[str, dict] = {}
        while set(channels) != set(SCHEMAS):
            message = json.loads(client.recv(timeout=10))
            if message["op"] == "advertise":
                channels.update({channel["topic"]: channel for channel in message["channels"]})
        assert {topic: channel["schemaName"] for topic, channel in channels.items()} == SCHEMAS
        assert channels[TRANSFORM_TOPIC]["encoding"] == "protobuf" and channels[GRASPS_TOPIC]["encoding"] == "json"

        wanted = {1: TRANSFORM_TOPIC, 2: ANNOTATIONS_TOPIC, 3: GRASPS_TOPIC}
        client.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": sub, "channelId": channels[topic]["id"]} for sub, topic in wanted.items()]}))
        running.send(payload_of(render(frame_id=0, background=True)))
        running.grasps.next(where=lambda m: m["frame_id"] == 0)
        scene = render([SMALL_BOX, TALL_BOX], frame_id=1)
        decoders = {TRANSFORM_TOPIC: protobuf_class(channels[TRANSFORM_TOPIC]).FromString,
                    ANNOTATIONS_TOPIC: protobuf_class(channels[ANNOTATIONS_TOPIC]).FromString, GRASPS_TOPIC: json.loads}

        def stamp_of(topic, message) -> int:
            if topic == GRASPS_TOPIC:
                return message["stamp_ns"]
            return message.timestamp.seconds * 1_000_000_000 + message.timestamp.nanos

        received: dict = {}
        deadline = time.monotonic() + 20
        # The subscription reaches the server asynchronously: resend the frame until its messages arrive.
        while set(received) != set(wanted.values()):
            assert time.monotonic() < deadline, f"only {sorted(received)} arrived"
            running.send(payload_of(scene))
            try:
                while set(received) != set(wanted.values()):
                    data = client.recv(timeout=1.0)
                    if isinstance(data, bytes) and data[0] == MESSAGE_DATA:
                        topic = wanted[struct.unpack_from("<I", data, 1)[0]]
                        message = decoders[topic](data[13:])
                        if stamp_of(topic, message) == scene.header.stamp_ns:  # the object frame's, not the background's
                            received[topic] = message
            except TimeoutError:
                continue

    grasps = received[GRASPS_TOPIC]
    assert grasps["frame_id"] == 1 and len(grasps["poses"]) == 2  # as on the Zenoh grasps key

    transform = received[TRANSFORM_TOPIC]
    assert (transform.parent_frame_id, transform.child_frame_id) == ("base_link", "camera")
    expected = scene.camera_to_base[:3, 3]
    assert [transform.translation.x, transform.translation.y, transform.translation.z] == pytest.approx(expected, abs=1e-9)

    annotations = received[ANNOTATIONS_TOPIC]
    assert [text.text.split()[0] for text in annotations.texts] == ["#1", "#2"]  # one label per grasp, best first
    footprints = [p for p in annotations.points if len(p.points) == 4 and p.type == 2]  # LINE_LOOP of 4 corners
    assert len(footprints) >= 2
    for pose, text in zip(grasps["poses"], annotations.texts):
        assert f"{pose['score']:.2f}" in text.text


def advertised_topics(port: int) -> set[str]:
    with websockets_sync.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, open_timeout=10) as client:
        topics: set[str] = set()
        while topics != set(SCHEMAS):
            message = json.loads(client.recv(timeout=10))
            topics |= {channel["topic"] for channel in message.get("channels", [])}
        return topics


def test_a_stopped_daemon_frees_its_port_for_the_next_one(tmp_path):
    port = free_port()
    for attempt in range(2):  # a restarted daemon (systemd) must get its port back
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        config_path = write_config(tmp_path / f"daemon{attempt}.yaml", endpoint, foxglove={"enabled": True, "port": port})
        manager = make_plugin_manager()
        daemon = Daemon(load_and_resolve(config_path, registered_stages(manager)), config_path, manager)
        thread = threading.Thread(target=daemon.run, kwargs={"install_signal_handlers": False}, daemon=True)
        thread.start()
        try:
            assert daemon.wait_ready(30), "daemon not ready"
            assert advertised_topics(port) == set(SCHEMAS)
        finally:
            daemon.stop()
            thread.join(timeout=10)


class BestPoseExecutor(Executor):
    """Reports the best pose as lifted without moving anything: a gripper that always succeeds."""

    def __init__(self, params):
        self.params = params

    def execute(self, inputs):
        return [ExecutionResult(pose=pose, success=True, reason="lifted", object_name="box", world="segments",
                                sim_time_s=0.0, wall_time_s=0.0, executor="best") for pose in inputs.poses[:1]]


class BestPoseExecutorPlugin:
    @hookimpl
    def grasp_daemon_register_stages(self):
        return [StageSpec("executor", "best", StageParams, BestPoseExecutor, "reports the best pose lifted")]


def test_mcap_file_holds_every_channel_one_message_per_frame(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    mcap_path = tmp_path / "live.mcap"
    config_path = write_config(tmp_path / "daemon.yaml", endpoint, executor="best",
                               foxglove={"enabled": True, "serve": False, "mcap": str(mcap_path)})
    manager = make_plugin_manager((BestPoseExecutorPlugin(),))
    daemon = Daemon(load_and_resolve(config_path, registered_stages(manager)), config_path, manager)
    thread = threading.Thread(target=daemon.run, kwargs={"install_signal_handlers": False}, daemon=True)
    thread.start()
    assert daemon.wait_ready(30)
    running = RunningDaemon(daemon, endpoint, config_path)
    try:
        answers = []
        for frame in (render(frame_id=0, background=True), render([SMALL_BOX, TALL_BOX], frame_id=1),
                      render([SMALL_BOX], frame_id=2)):
            running.send(payload_of(frame))
            answers.append(running.grasps.next(where=lambda m, f=frame: m["frame_id"] == f.frame_id))
            if answers[-1]["poses"]:
                running.executions.next(where=lambda m, f=frame: m["pose"]["frame_id"] == f.frame_id)
    finally:
        running.close()
        daemon.stop()
        thread.join(timeout=10)
    assert not thread.is_alive()

    with open(mcap_path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        schemas = {channel.topic: summary.schemas[channel.schema_id].name for channel in summary.channels.values()}
        counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
        grasps = [json.loads(message.data) for _, _, message in reader.iter_messages(topics=[GRASPS_TOPIC])]
        executions = [json.loads(message.data) for _, _, message in reader.iter_messages(topics=[EXECUTIONS_TOPIC])]
    assert schemas == SCHEMAS
    # one message per frame on every channel; an execution for each of the two frames with poses,
    # and the log has a line per frame and per execution
    assert counts == {**{topic: 3 for topic in SCHEMAS}, EXECUTIONS_TOPIC: 2, "/grasp_daemon/log": 5}
    assert [len(m["poses"]) for m in grasps] == [len(a["poses"]) for a in answers] == [0, 2, 1]
    assert [e["pose"] for e in executions] == [grasps[1]["poses"][0], grasps[2]["poses"][0]]

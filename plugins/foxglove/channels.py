"""The Foxglove channels of the live view: one topic per kind of thing shown, each with its schema.

Foxglove's well-known schemas (protobuf, named ``foxglove.*``) let its Image, 3D and Log
panels show the data without configuration; the daemon's own messages go on JSON channels
whose JSON schema is the pydantic model's.
"""

from __future__ import annotations

from dataclasses import dataclass

import foxglove
from foxglove.channels import (
    FrameTransformChannel,
    ImageAnnotationsChannel,
    LogChannel,
    PointCloudChannel,
    RawImageChannel,
    SceneUpdateChannel,
)

from grasp_daemon.types import ExecutionResult, GraspMessage

TOPIC_PREFIX = "/grasp_daemon"
IMAGE_TOPIC = f"{TOPIC_PREFIX}/image"  # foxglove.RawImage, rgb8, in the camera frame
ANNOTATIONS_TOPIC = f"{TOPIC_PREFIX}/annotations"  # foxglove.ImageAnnotations: grasp footprints, segment outlines
CLOUD_TOPIC = f"{TOPIC_PREFIX}/cloud"  # foxglove.PointCloud in the base frame, segments coloured
GRIPPERS_TOPIC = f"{TOPIC_PREFIX}/grippers"  # foxglove.SceneUpdate: one gripper per pose
TRANSFORM_TOPIC = "/tf"  # foxglove.FrameTransform: base -> camera
GRASPS_TOPIC = f"{TOPIC_PREFIX}/grasps"  # JSON GraspMessage, as on the Zenoh grasps key
EXECUTIONS_TOPIC = f"{TOPIC_PREFIX}/executions"  # JSON ExecutionResult, one per execution
LOG_TOPIC = f"{TOPIC_PREFIX}/log"  # foxglove.Log: one line per frame and per execution

# topic -> schema name, as a client sees them advertised (docs/foxglove.md lists the same)
SCHEMAS: dict[str, str] = {
    IMAGE_TOPIC: "foxglove.RawImage",
    ANNOTATIONS_TOPIC: "foxglove.ImageAnnotations",
    CLOUD_TOPIC: "foxglove.PointCloud",
    GRIPPERS_TOPIC: "foxglove.SceneUpdate",
    TRANSFORM_TOPIC: "foxglove.FrameTransform",
    GRASPS_TOPIC: "GraspMessage",
    EXECUTIONS_TOPIC: "ExecutionResult",
    LOG_TOPIC: "foxglove.Log",
}


def _json_schema(model) -> dict:
    return {**model.model_json_schema(), "title": model.__name__}


@dataclass
class LiveChannels:
    """The open channels of one context."""

    image: RawImageChannel
    annotations: ImageAnnotationsChannel
    cloud: PointCloudChannel
    grippers: SceneUpdateChannel
    transform: FrameTransformChannel
    grasps: foxglove.Channel
    executions: foxglove.Channel
    log: LogChannel

    @classmethod
    def open(cls, context: foxglove.Context) -> "LiveChannels":
        return cls(
            image=RawImageChannel(IMAGE_TOPIC, context=context),
            annotations=ImageAnnotationsChannel(ANNOTATIONS_TOPIC, context=context),
            cloud=PointCloudChannel(CLOUD_TOPIC, context=context),
            grippers=SceneUpdateChannel(GRIPPERS_TOPIC, context=context),
            transform=FrameTransformChannel(TRANSFORM_TOPIC, context=context),
            grasps=foxglove.Channel(GRASPS_TOPIC, schema=_json_schema(GraspMessage), context=context),
            executions=foxglove.Channel(EXECUTIONS_TOPIC, schema=_json_schema(ExecutionResult), context=context),
            log=LogChannel(LOG_TOPIC, context=context),
        )

    def all(self) -> tuple:
        return (self.image, self.annotations, self.cloud, self.grippers, self.transform, self.grasps, self.executions,
                self.log)

    def close(self) -> None:
        for channel in self.all():
            channel.close()

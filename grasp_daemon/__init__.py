"""grasp-daemon: RGB-D frames in over Zenoh, pluggy stages, grasp poses out."""

__version__ = "0.1.0"

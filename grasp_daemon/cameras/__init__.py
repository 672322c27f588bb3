"""Frame sources that read a camera directly (``input: realsense``), instead of frames over Zenoh."""

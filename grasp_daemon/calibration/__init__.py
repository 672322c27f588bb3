"""Hand-eye calibration of the camera: ChArUco board poses + robot poses -> camera_to_base (docs/calibration.md)."""

"""Perception helpers the stages share: depth smoothing, the depth filter chain run before the stages,
the pinhole camera, the organized cloud, the table plane, image regions and segments."""

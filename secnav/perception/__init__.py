"""Perception, runtime only (no MuJoCo): stereo images in, landmark detections, ranges and position fixes out."""

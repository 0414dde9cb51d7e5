"""Mapping: point-cloud maps built from the robot's own scans."""

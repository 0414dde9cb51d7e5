"""Sensors: what the robot measures, from the true state, with realistic noise."""

"""Scoring: metrics as pure functions of ground truth, with names and units."""

"""The AgileX Scout 2.0: its dimensions, model files and skid-steer drive."""

"""Perception: what the nav stack extracts from raw sensor messages."""

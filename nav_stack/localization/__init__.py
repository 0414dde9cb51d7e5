"""Localizers: sensor messages in, a pose estimate out."""

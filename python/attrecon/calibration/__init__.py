"""Sensor calibration from flight data, before the filter runs (docs/models/mag-calibration.md)."""

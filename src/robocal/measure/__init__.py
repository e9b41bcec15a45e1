"""robocal.measure: measurement models (instrument frame position, draw-wire distance, base-frame position)."""

from .models import (MEASUREMENTS, BasePositionMeasurement, DistanceMeasurement, Measurement,
                     PositionMeasurement, get_measurement, tool_positions_batch)

__all__ = [
    "Measurement",
    "PositionMeasurement",
    "DistanceMeasurement",
    "BasePositionMeasurement",
    "MEASUREMENTS",
    "get_measurement",
    "tool_positions_batch",
]

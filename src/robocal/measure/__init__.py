"""robocal.measure: measurement models (instrument frame position, full pose, several markers, draw-wire distance, base-frame position)."""

from .models import (MEASUREMENTS, BasePositionMeasurement, DistanceMeasurement, MarkersMeasurement, Measurement,
                     PlaneMeasurement, PoseMeasurement, PositionMeasurement,
                     get_measurement, tool_positions_batch)

__all__ = [
    "Measurement",
    "PositionMeasurement",
    "DistanceMeasurement",
    "BasePositionMeasurement",
    "PoseMeasurement",
    "MarkersMeasurement",
    "PlaneMeasurement",
    "MEASUREMENTS",
    "get_measurement",
    "tool_positions_batch",
]

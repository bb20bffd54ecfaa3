"""The glue between the packages: detections become tracker measurements, the camera a view."""

from __future__ import annotations

import numpy as np

from opal.calibration import StereoCalibration
from opal.classify import Detection
from tracking.models import Measurement
from tracking.tracker import SensorView


def measurement_of(detection: Detection) -> Measurement:
    """A detection as the tracker's measurement (rover frame, stereo covariance)."""
    return Measurement(
        position_m=detection.position_rover_m,
        covariance_m2=detection.covariance_rover_m2,
        box_px=detection.box_px,
        height_m=detection.height_m,
        width_m=detection.width_m,
    )


def sensor_view(calibration: StereoCalibration) -> SensorView:
    """The left camera's place on the rover and its horizontal field of view."""
    m = calibration.mount
    w = calibration.image_size[0]
    f = float(calibration.K_left[0, 0])
    return SensorView(camera_rover_m=(m.x_m, m.y_m, m.height_m), hfov_rad=float(2 * np.arctan(w / (2 * f))))

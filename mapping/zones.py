"""Zones of the path ahead from forward distance and lateral offset (thesis 4.2.1; DESIGN.md)."""

from __future__ import annotations

import enum

from mapping.config import ZonesConfig


class Zone(enum.Enum):
    """Zones, least to most severe; ``UNKNOWN`` when the path cannot be vouched for."""

    CLEAR = "clear"
    STOP = "stop"
    DANGER = "danger"
    BLIND = "blind"
    UNKNOWN = "unknown"


def zone_of_distance(distance_m: float, zones: ZonesConfig) -> Zone:
    """Return the zone of an obstacle in the corridor at forward distance ``distance_m``.

    A distance at or below a line counts for that line (<= blind is blind, and so on); a
    negative distance (the rock is already beside or under the camera) is blind.
    """
    if distance_m <= zones.blind_m:
        return Zone.BLIND
    if distance_m <= zones.danger_m:
        return Zone.DANGER
    if distance_m <= zones.stop_m:
        return Zone.STOP
    return Zone.CLEAR


def in_corridor(lateral_m: float, half_width_m: float, zones: ZonesConfig) -> bool:
    """Whether a rock reaches within the walking corridor: |lateral| - half width <= half corridor."""
    return abs(lateral_m) - half_width_m <= zones.corridor_half_width_m

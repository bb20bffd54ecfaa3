"""Zones of the path ahead from forward distance and lateral offset (thesis 4.2.1; DESIGN.md)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mapping.config import ZonesConfig
from tracking.models import doubt_grown
from vocab.zones import Zone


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


@dataclass(frozen=True, slots=True, kw_only=True)
class Closest:
    """The closest believed rock in the corridor, in the current rover frame."""

    track_id: int
    distance_m: float  # forward, from the camera to the rock's front face
    distance_sigma_m: float
    lateral_m: float
    height_m: float
    width_m: float
    in_view: bool


def closest_in_corridor(rocks, pose, *, camera_x_m: float, zones: ZonesConfig) -> Closest | None:
    """The rock in the corridor whose near edge of uncertainty (distance - margin sigma) is least.

    The rock's distance sigma combines its own covariance with the pose's doubt grown since it
    was last measured (rover frame, forward): the position's growth, and the heading's through
    the lever arm (a rock ahead swings sideways, a rock aside along the track), so the margins
    widen as the pose gets less sure and never narrow with it. It is in the corridor when its
    inner edge, less the margin times its lateral sigma, is. A rock counts until it is surely
    behind the camera (a rock under the rover is blind).
    """
    best, best_edge = None, np.inf
    R = pose.T_world_rover[:3, :3]
    grown = doubt_grown([rock.doubt for rock in rocks], pose, np.array([rock.position_m for rock in rocks]))
    for rock, pose_doubt in zip(rocks, grown):
        p = pose.to_rover(rock.position_m[None])[0]
        forward = float(p[0]) - camera_x_m
        # the measured point is the rock's front face; how far it reaches back is not seen, so it
        # counts until the face is behind the camera by more than its likely length
        reach_back = zones.unseen_length_factor * max(rock.width_m, rock.height_m)
        if forward < -reach_back:
            continue  # passed
        cov = R.T @ (rock.covariance_m2 + pose_doubt) @ R
        sigma = float(np.sqrt(max(cov[0, 0], 0.0)))
        # beside the path only if it is so by the margin of its lateral doubt as well: the inner
        # edge is judged where it may be, as the distance is (a rock's limb is seen at a grazing
        # angle and measured short)
        lateral_sigma = float(np.sqrt(max(cov[1, 1], 0.0)))
        if not in_corridor(float(p[1]), rock.width_m / 2 + zones.sigma_margin * lateral_sigma, zones):
            continue
        edge = forward - zones.sigma_margin * sigma
        if edge < best_edge:
            best_edge = edge
            best = Closest(
                track_id=rock.id,
                distance_m=forward,
                distance_sigma_m=sigma,
                lateral_m=float(p[1]),
                height_m=rock.height_m,
                width_m=rock.width_m,
                in_view=rock.in_view,
            )
    return best


def zone_of(closest: Closest | None, zones: ZonesConfig) -> Zone:
    """The zone of the path: that of the closest rock's near edge (distance - margin sigma)."""
    if closest is None:
        return Zone.CLEAR
    return zone_of_distance(closest.distance_m - zones.sigma_margin * closest.distance_sigma_m, zones)

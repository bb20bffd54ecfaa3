"""The persistent local rock map: the believed tracks' rocks, bounded in space and count."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mapping.config import MapConfig
from tracking.models import PoseDoubt
from tracking.tracker import Tracker
from vocab.pose import Pose


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class MapRock:
    """A rock the rover remembers (world frame; its measured point is the rock's front face).

    covariance_m2 is the track's own; ``doubt`` the pose's when it was last measured (the
    odometry's doubt grown since is added where the rock is judged: mapping.zones).
    """

    id: int
    state: str
    position_m: np.ndarray
    covariance_m2: np.ndarray
    width_m: float
    height_m: float
    first_seen_t_s: float
    last_seen_t_s: float
    hits: int
    misses: int
    in_view: bool
    doubt: PoseDoubt


class RockMap:
    """The believed rocks, refreshed from the tracker every frame and bounded.

    Rocks farther than ``behind_radius_m`` behind the rover are forgotten, and beyond
    ``capacity`` the farthest go first; the tracker forgets them too, so neither the map nor
    the tracker grows with the length of a walk.
    """

    def __init__(self, config: MapConfig) -> None:
        self.config = config
        self.rocks: tuple[MapRock, ...] = ()

    def update(self, tracker: Tracker, pose: Pose) -> tuple[int, ...]:
        """Refresh from the tracker at ``pose``; return the ids forgotten this frame."""
        tracks = tracker.tracks
        if not tracks:
            self.rocks = ()
            return ()
        positions = np.array([t.position_m for t in tracks])
        rover = pose.to_rover(positions)
        distance = np.hypot(rover[:, 0], rover[:, 1])
        forget = (rover[:, 0] < 0) & (distance > self.config.behind_radius_m)
        order = np.argsort(distance)
        kept = [i for i in order if not forget[i]]
        forget_ids = [tracks[i].id for i in range(len(tracks)) if forget[i]]
        forget_ids += [tracks[i].id for i in kept[self.config.capacity :]]
        if forget_ids:
            tracker.forget(set(forget_ids))
        self.rocks = tuple(
            MapRock(
                id=t.id,
                state=t.state.value,
                position_m=t.position_m,
                covariance_m2=t.covariance_m2,
                width_m=t.width_m,
                height_m=t.height_m,
                first_seen_t_s=t.stats.born_t_s,
                last_seen_t_s=t.stats.last_hit_t_s,
                hits=t.stats.hits,
                misses=t.misses,
                in_view=t.in_view,
                doubt=t.doubt,
            )
            for t in tracker.tracks
            if t.believed
        )
        return tuple(forget_ids)

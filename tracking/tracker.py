"""The rock tracker: static landmarks in the world, gated GNN association, a cautious lifecycle.

tentative -> confirmed after ``confirm_hits`` detections within ``confirm_window`` frames of
birth (else deleted) -> lost after ``lost_after_misses`` expected-but-missed frames in a row ->
deleted after ``delete_after_misses``. A miss counts only when the rock should have been seen:
in the field of view, in the range where the detector sees a rock of its height, not behind a
nearer rock, in a frame the detector could use. A rock that leaves the view stays confirmed (the
rover must remember the rock under its nose); unlike SORT-style trackers, time alone never
deletes a track, and nothing is reported before it is confirmed.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from tracking.association import assign, implausible, mahalanobis_sq
from tracking.config import TrackerConfig
from tracking.models import (
    LandmarkFilter,
    Measurement,
    PoseDoubt,
    doubt_grown,
    random_walk_noise,
    rock_footprint,
    world_measurements,
)
from tracking.quality import TrackStats
from vocab.chi2 import chi2_quantile
from vocab.pose import Pose


class TrackState(enum.StrEnum):
    """A track's lifecycle: tentative until confirmed, lost when missed where it should be seen."""

    TENTATIVE = "tentative"
    CONFIRMED = "confirmed"
    LOST = "lost"


@dataclass(frozen=True, slots=True, kw_only=True)
class SensorView:
    """Where the camera is on the rover and how wide it sees (for "should it have been seen")."""

    camera_rover_m: tuple[float, float, float] = (0.0, 0.0, 0.10)
    hfov_rad: float = np.radians(65.0)


@dataclass(slots=True, eq=False)
class Track:
    """One rock. ``kf`` holds its world position; size and box are the latest measured.

    ``doubt`` is the pose's doubt when it was last measured: the odometry's doubt grown since
    (position, and heading through the lever arm) is the rock's process noise, so a rock
    remembered long is as uncertain, relative to the rover, as the pose it was measured from.
    """

    id: int
    kf: object
    state: TrackState
    stats: TrackStats
    born_frame: int
    window: list[bool] = field(default_factory=list)  # tentative: hit per frame since birth
    misses: int = 0  # expected-but-missed frames in a row
    height_m: float = 0.0
    width_m: float = 0.0
    box_px: tuple[int, int, int, int] | None = None
    in_view: bool = True
    pending_s: float = 0.0  # time since the filter was last predicted
    view_xy: tuple[float, float] = (1.0, 0.0)  # world direction it was last seen in (unit)
    process_noise: float = 0.0  # m / sqrt(s), the tracker's
    doubt: PoseDoubt = field(default_factory=PoseDoubt)  # the pose's at the last measurement

    @property
    def position_m(self) -> np.ndarray:
        """(3,) world position, metres (a copy)."""
        return self.kf.x[:, 0].copy()

    @property
    def covariance_m2(self) -> np.ndarray:
        """The position covariance now, the pending random walk included.

        The position covariance now (the pending random walk included; the pose's doubt grown
        since the last measurement is added where it is judged: :func:`tracking.models.doubt_grown`).
        """
        return self.kf.P + random_walk_noise(self.pending_s, self.process_noise)

    @property
    def believed(self) -> bool:
        """Confirmed or lost: a rock the rover must keep avoiding."""
        return self.state is not TrackState.TENTATIVE


@dataclass(frozen=True, slots=True)
class StepResult:
    """A frame's outcome for the tracks.

    A frame's outcome: the track id each measurement went to (None: rejected or new-tentative
    ids included), why rejected measurements were, and the tracks deleted this frame.
    """

    track_ids: tuple[int | None, ...]
    rejected: tuple[tuple[int, str], ...]
    deleted: tuple[int, ...]


class Tracker:
    """Tracks of static rocks from per-frame measurements and the rover's pose.

    Example:
        tracker = Tracker(TrackerConfig(), SensorView())
        result = tracker.step(frame, t_s, pose, measurements)
        believed = [t for t in tracker.tracks if t.believed]
    """

    def __init__(self, config: TrackerConfig, sensor: SensorView) -> None:
        self.config = config
        self.sensor = sensor
        self.tracks: list[Track] = []
        self.next_id = 1  # the id the next new track gets
        self.last_t_s: float | None = None  # the last frame's time (None before the first)
        self._gate = chi2_quantile(config.gate_probability, 3)
        self._merge_gate = chi2_quantile(config.merge_probability, 3)

    def step(
        self, frame: int, t_s: float, pose: Pose, measurements: list[Measurement], *, frame_usable: bool = True
    ) -> StepResult:
        """Predict every track to ``t_s``, associate, update, and run the lifecycle.

        Args:
            measurements: The frame's detections (rover frame).
            frame_usable: False when the detector could not judge the frame (bad frame, no
                ground): tracks coast, and nobody's miss counts.
        """
        dt = 0.0 if self.last_t_s is None else t_s - self.last_t_s
        self.last_t_s = t_s
        # prediction is deferred: a static rock's predict only adds Q, so a track is predicted
        # (over the whole elapsed time) when it is updated; gating adds the pending Q
        for track in self.tracks:
            track.pending_s += max(dt, 0.0)
        # the odometry's doubt grown since each track was last measured: its pending process noise
        grown = doubt_grown([t.doubt for t in self.tracks], pose, np.array([t.kf.x[:, 0] for t in self.tracks]))
        visible = self._expected_visible(pose)
        for track, seen in zip(self.tracks, visible):
            track.in_view = bool(seen)
        if not frame_usable:
            for track in self.tracks:
                track.stats.unseen_frames += 1
            return StepResult(track_ids=tuple(None for _ in measurements), rejected=(), deleted=())

        ids: list[int | None] = [None] * len(measurements)
        rejected = []
        usable = []
        for j, m in enumerate(measurements):
            reason = implausible(m, self.config)
            if reason:
                rejected.append((j, reason))
            else:
                usable.append(j)
        z, R = world_measurements([measurements[j] for j in usable], pose)

        hit = np.zeros(len(self.tracks), dtype=bool)
        free = list(range(len(usable)))
        # believed rocks first, so a young duplicate never steals a confirmed rock's detection
        for believed in (True, False):
            rows = [i for i, t in enumerate(self.tracks) if t.believed == believed]
            if not rows or not free:
                continue
            x = np.array([self.tracks[i].kf.x[:, 0] for i in rows])
            pending = np.array([self.tracks[i].pending_s for i in rows])
            P = (
                np.array([self.tracks[i].kf.P for i in rows])
                + grown[rows]
                + (self.config.process_noise_m_per_sqrt_s**2 * pending)[:, None, None] * np.eye(3)
            )
            costs = mahalanobis_sq(x, P, z[free], R[free])
            result = assign(costs, self._gate)
            for r, c in result.pairs:
                track, j = self.tracks[rows[r]], free[c]
                self._update(track, measurements[usable[j]], z[j], R[j], t_s, grown[rows[r]], pose)
                track.view_xy = _direction(z[j][:2] - pose.T_world_rover[:2, 3])
                hit[rows[r]] = True
                ids[usable[j]] = track.id
            taken = {free[c] for _, c in result.pairs}
            free = [j for j in free if j not in taken]

        touched = {t.id for t, was_hit in zip(self.tracks, hit) if was_hit}
        for track, was_hit in zip(self.tracks, hit):
            track.in_view = track.in_view or bool(was_hit)  # detected now counts as in view
        deleted = self._lifecycle(hit, visible)
        for j in free:
            track = self._new_track(frame, measurements[usable[j]], z[j], R[j], t_s, pose)
            track.view_xy = _direction(z[j][:2] - pose.T_world_rover[:2, 3])
            ids[usable[j]] = track.id
            touched.add(track.id)
        deleted += self._merge_duplicates(touched, pose)
        return StepResult(track_ids=tuple(ids), rejected=tuple(rejected), deleted=tuple(deleted))

    def forget(self, ids: set[int]) -> None:
        """Drop these tracks (the map bounds its memory)."""
        self.tracks = [t for t in self.tracks if t.id not in ids]

    def _update(
        self, track: Track, m: Measurement, z: np.ndarray, R: np.ndarray, t_s: float, grown: np.ndarray, pose: Pose
    ) -> None:
        track.kf.predict(Q=random_walk_noise(track.pending_s, self.config.process_noise_m_per_sqrt_s) + grown)
        track.pending_s = 0.0
        track.doubt = PoseDoubt.of(pose)
        track.kf.update(z.reshape(3, 1), R=R)
        track.stats.nis.append(float(track.kf.mahalanobis) ** 2)  # y^T S^-1 y of this update
        track.stats.hits += 1
        track.stats.last_hit_t_s = t_s
        track.misses = 0
        n = track.stats.hits
        track.height_m += (m.height_m - track.height_m) / n
        track.width_m += (m.width_m - track.width_m) / n
        track.box_px = m.box_px
        if track.state is TrackState.LOST:
            track.state = TrackState.CONFIRMED

    def _new_track(self, frame: int, m: Measurement, z: np.ndarray, R: np.ndarray, t_s: float, pose: Pose) -> Track:
        track = Track(
            id=self.next_id,
            kf=LandmarkFilter(z, R),
            state=TrackState.TENTATIVE,
            stats=TrackStats(born_t_s=t_s, last_hit_t_s=t_s),
            born_frame=frame,
            window=[True],
            height_m=m.height_m,
            width_m=m.width_m,
            box_px=m.box_px,
            process_noise=self.config.process_noise_m_per_sqrt_s,
            doubt=PoseDoubt.of(pose),
        )
        self.next_id += 1
        if self.config.confirm_hits <= 1:
            track.state = TrackState.CONFIRMED
        self.tracks.append(track)
        return track

    def _lifecycle(self, hit: np.ndarray, visible: np.ndarray) -> list[int]:
        c = self.config
        keep, deleted = [], []
        for track, was_hit, seen in zip(self.tracks, hit, visible):
            if track.state is TrackState.TENTATIVE:
                track.window.append(bool(was_hit))
                if sum(track.window) >= c.confirm_hits:
                    track.state = TrackState.CONFIRMED
                elif len(track.window) >= c.confirm_window:
                    deleted.append(track.id)  # could not earn it: a transient
                    continue
            elif not was_hit:
                if seen:
                    track.misses += 1
                    track.stats.expected_misses += 1
                    if track.misses >= c.delete_after_misses:
                        deleted.append(track.id)
                        continue
                    if track.misses >= c.lost_after_misses:
                        track.state = TrackState.LOST
                else:
                    track.stats.unseen_frames += 1
            keep.append(track)
        self.tracks = keep
        return deleted

    def _expected_visible(self, pose: Pose) -> np.ndarray:
        """(T,) whether each track's rock should be detected in this frame's view."""
        if not self.tracks:
            return np.zeros(0, dtype=bool)
        c, cam = self.config, np.asarray(self.sensor.camera_rover_m)
        rover = pose.to_rover(np.array([t.kf.x[:, 0] for t in self.tracks])) - cam
        forward, lateral = rover[:, 0], rover[:, 1]
        heights = np.array([t.height_m for t in self.tracks])
        widths = np.array([t.width_m for t in self.tracks])
        reach = np.minimum(c.max_range_m, c.miss_range_per_height * heights)
        bearing = np.arctan2(lateral, forward)
        in_view = (
            (forward >= c.min_range_m)
            & (forward <= reach)
            & (np.abs(bearing) <= self.sensor.hfov_rad / 2 - c.fov_margin_rad)
        )
        # hidden: a nearer believed rock covers its bearing and stands as high in the view
        distance = np.hypot(forward, lateral)
        half_angle = np.arctan2(widths / 2, np.maximum(distance, 1e-3))
        top = np.arctan2(heights - cam[2], np.maximum(forward, 1e-3))
        believed = np.array([t.believed for t in self.tracks])
        candidates = np.flatnonzero(in_view)
        if candidates.size:
            # [candidate, other]: the other is a nearer believed rock covering its bearing, as high
            nearer = (
                believed[None, :] & (distance[None, :] < distance[candidates, None] - 1e-3) & (forward[None, :] > 0)
            )
            covers = (
                np.abs(bearing[None, :] - bearing[candidates, None])
                < half_angle[None, :] + half_angle[candidates, None]
            )
            as_high = top[None, :] >= top[candidates, None]
            in_view[candidates[np.any(nearer & covers & as_high, axis=1)]] = False
        return in_view

    def _merge_duplicates(self, touched: set[int], pose: Pose) -> list[int]:
        """Merge tracks on one rock.

        Merge tracks on one rock: their footprints (``rock_footprint``) overlap (two rocks
        cannot), or they are statistically one and closer than half a rock's width.

        Only a track updated or born this frame can have converged onto another, so only those
        are compared with the rest. The older (lower id) survives with the hits of both, so ids
        stay stable.
        """
        moved = [i for i, t in enumerate(self.tracks) if t.id in touched]
        if not moved or len(self.tracks) < 2:
            return []
        x = np.array([t.kf.x[:, 0] for t in self.tracks])
        widths = np.array([max(t.width_m, 0.02) for t in self.tracks])
        discs = [rock_footprint(t.kf.x[:2, 0], t.view_xy, t.width_m, t.height_m) for t in self.tracks]
        centres = np.array([c for c, _ in discs])
        radii = np.array([r for _, r in discs])
        gap = np.linalg.norm(x[moved, None, :2] - x[None, :, :2], axis=2)
        # one rock: the footprints overlap by a fifth (the seen face moves over a rock as the
        # rover passes it), or the tracks are statistically one and closer than half its width
        between = np.linalg.norm(centres[moved, None, :] - centres[None, :, :], axis=2)
        overlap = between < 0.8 * (radii[moved, None] + radii[None, :])
        close = overlap | (gap < 0.5 * np.maximum(widths[moved, None], widths[None, :]))
        gone: set[int] = set()
        deleted = []
        for r, j in zip(*np.nonzero(close)):
            a, b = sorted((self.tracks[moved[r]], self.tracks[j]), key=lambda t: t.id)
            if a is b or a.id in gone or b.id in gone:
                continue
            d = a.kf.x[:, 0] - b.kf.x[:, 0]
            if not overlap[r, j]:
                grown = doubt_grown([a.doubt, b.doubt], pose, np.array([a.kf.x[:, 0], b.kf.x[:, 0]]))
                S = a.covariance_m2 + b.covariance_m2 + grown[0] + grown[1]
                if float(d @ np.linalg.solve(S, d)) >= self._merge_gate:
                    continue
            a.stats.hits += b.stats.hits
            a.stats.nis.extend(b.stats.nis)
            if b.believed and not a.believed:
                a.state = b.state
            gone.add(b.id)
            deleted.append(b.id)
        if gone:
            self.tracks = [t for t in self.tracks if t.id not in gone]
        return deleted


def _direction(v: np.ndarray) -> tuple[float, float]:
    n = float(np.hypot(v[0], v[1]))
    return (1.0, 0.0) if n < 1e-9 else (float(v[0] / n), float(v[1] / n))

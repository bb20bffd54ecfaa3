"""Status codes of a frame's report (stable; DESIGN.md, documented in the README)."""

from __future__ import annotations

import enum


class StatusCode(enum.IntEnum):
    """Why a frame's report is what it is. Values are stable: the master program keys on them."""

    OK = 0
    NO_GROUND = 10  # no plausible ground plane: the frame's detections are dropped
    LOW_TEXTURE = 11  # too little texture to match
    ODOMETRY_STALE = 12  # odometry missing or stale: the pose is predicted
    POSE_UNCERTAIN = 13  # the heading's sigma over odometry.max_heading_sigma_rad: margins widened
    PATH_UNSEEN = 14  # the corridor short of the stop line was not seen (could hide a rock): not clear
    BAD_FRAME = 20  # unreadable or malformed frame
    BAD_CALIBRATION = 21  # calibration unusable
    INTERNAL_ERROR = 30  # an internal error was caught


class Status(enum.StrEnum):
    """A report's status word: ``ok``; ``degraded`` (reported from memory); ``error``."""

    OK = "ok"
    DEGRADED = "degraded"
    ERROR = "error"

    @staticmethod
    def of(code: StatusCode) -> Status:
        """The status word of a status code."""
        if code is StatusCode.OK:
            return Status.OK
        return Status.DEGRADED if code in _DEGRADED else Status.ERROR


_DEGRADED = frozenset(
    {
        StatusCode.NO_GROUND,
        StatusCode.LOW_TEXTURE,
        StatusCode.ODOMETRY_STALE,
        StatusCode.POSE_UNCERTAIN,
        StatusCode.PATH_UNSEEN,
    }
)


class InputError(ValueError):
    """A user-given input is unusable; ``str()`` is one line naming the file and the problem."""

    def __init__(self, path: object, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class FrameError(InputError):
    """One frame cannot be used; carries the status code its report gets."""

    def __init__(self, path: object, problem: str, code: StatusCode = StatusCode.BAD_FRAME):
        self.code = code
        super().__init__(path, problem)

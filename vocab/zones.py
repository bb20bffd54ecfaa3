"""The zones of the path ahead (thesis 4.2.1; DESIGN.md): the names the report and the truth use."""

from __future__ import annotations

import enum


class Zone(enum.StrEnum):
    """Zones, least to most severe; ``UNKNOWN`` when the path cannot be vouched for.

    A ``StrEnum``: a zone is its name in JSON and compares equal to it.
    """

    CLEAR = "clear"
    STOP = "stop"
    DANGER = "danger"
    BLIND = "blind"
    UNKNOWN = "unknown"

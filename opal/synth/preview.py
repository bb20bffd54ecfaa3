"""Contact sheets of rendered frames with their truth boxes, for a person to look at."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from opal.clip import Truth, TruthFrame

OBSTACLE_BGR = (60, 220, 60)
PEBBLE_BGR = (160, 160, 160)
FAULT_BGR = (40, 40, 230)


@dataclass(frozen=True, slots=True)
class Tile:
    """One picture of the sheet: a title line and a (H, W) or (H, W, 3) uint8 image."""

    title: str
    image: np.ndarray


def draw_truth(image: np.ndarray, frame: TruthFrame, heights_m: dict[int, float], *,
               obstacle_height_m: float) -> np.ndarray:
    """Return a BGR copy of ``image`` with the truth boxes, zone and faults drawn on it."""
    canvas = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    for rock in frame.rocks:
        if rock.box_px is None:
            continue
        x0, y0, x1, y1 = rock.box_px
        obstacle = heights_m.get(rock.id, 0.0) > obstacle_height_m
        color = OBSTACLE_BGR if obstacle else PEBBLE_BGR
        cv2.rectangle(canvas, (x0, y0), (x1 - 1, y1 - 1), color, 2)
        if obstacle:
            text = f"{rock.id}" if rock.distance_m is None else f"{rock.id}: {rock.distance_m:.2f} m"
            cv2.putText(canvas, text, (x0, max(y0 - 4, 10)),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.45, color, 1, cv2.LINE_AA)
    banner = f"frame {frame.frame}  zone {frame.zone}"
    if frame.closest is not None:
        banner += f"  closest #{frame.closest.id} {frame.closest.distance_m:.2f} m"
    cv2.putText(canvas, banner, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
    if frame.faults:
        cv2.putText(canvas, "fault: " + ", ".join(frame.faults), (8, 42), cv2.FONT_HERSHEY_SIMPLEX,
                    0.55, FAULT_BGR, 2, cv2.LINE_AA)
    return canvas


def truth_heights(truth: Truth) -> dict[int, float]:
    """Above-ground height of every rock of the truth, by id."""
    return {rock.id: rock.size_m[2] for rock in truth.rocks}


def make_contact_sheet(tiles: Sequence[Tile], *, columns: int, tile_width_px: int = 320,
                       title: str = "") -> np.ndarray:
    """Arrange tiles in a grid, each scaled to ``tile_width_px`` with its title above.

    Returns:
        (H, W, 3) uint8 BGR sheet.
    """
    if not tiles:
        raise ValueError("tiles must not be empty")
    if columns < 1:
        raise ValueError(f"columns must be >= 1, got {columns}")
    scaled = []
    for tile in tiles:
        image = tile.image if tile.image.ndim == 3 else cv2.cvtColor(tile.image, cv2.COLOR_GRAY2BGR)
        h, w = image.shape[:2]
        image = cv2.resize(image, (tile_width_px, int(round(h * tile_width_px / w))), interpolation=cv2.INTER_AREA)
        label = np.full((22, tile_width_px, 3), 30, np.uint8)
        cv2.putText(label, tile.title, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (235, 235, 235), 1, cv2.LINE_AA)
        scaled.append(np.vstack([label, image]))
    tile_h = max(t.shape[0] for t in scaled)
    rows = -(-len(scaled) // columns)
    sheet = np.full((rows * (tile_h + 4) + 4, columns * (tile_width_px + 4) + 4, 3), 60, np.uint8)
    for i, tile in enumerate(scaled):
        r, c = divmod(i, columns)
        y, x = 4 + r * (tile_h + 4), 4 + c * (tile_width_px + 4)
        sheet[y:y + tile.shape[0], x:x + tile_width_px] = tile
    if title:
        head = np.full((34, sheet.shape[1], 3), 20, np.uint8)
        cv2.putText(head, title, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 1, cv2.LINE_AA)
        sheet = np.vstack([head, sheet])
    return sheet

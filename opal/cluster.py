"""Clustering obstacle points in the top view (thesis 6.7), split/merge and box suppression (6.8).

The top view's axes are lateral metres and disparity: depth noise grows as z^2 but disparity
noise is the same at every range, so one cell size serves near and far rocks alike. Both ways
of labelling the occupied cells are here, each with bounded memory: ``grid`` labels connected
cells (``cv2.connectedComponents``, numbered as ``scipy.ndimage.label`` numbers them: scipy is
kept off the rover's path, issue 27); ``dbscan`` runs scikit-learn's DBSCAN on the occupied
cells weighted by their point counts (not on every point: DBSCAN keeps every neighbourhood).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from opal.config import ClassifyConfig, ClusterConfig


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class TopViewLabels:
    """Cluster labels of a top-view grid.

    grid: (NX, ND) int32, 0 empty, k > 0 cluster k. The cell of a point at (lateral, d) is
    ((lateral - x0_m) // cell_lateral_m, d // cell_disparity_px).
    """

    grid: np.ndarray
    x0_m: float
    cell_lateral_m: float
    cell_disparity_px: float

    def cells(self, lateral_m: np.ndarray, disparity_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Grid indices of points, unclipped (a point outside the grid has an index outside it)."""
        ix = np.floor((lateral_m - self.x0_m) / self.cell_lateral_m).astype(np.int64)
        idd = np.floor(disparity_px / self.cell_disparity_px).astype(np.int64)
        return ix, idd

    def label_of(self, lateral_m: np.ndarray, disparity_px: np.ndarray, *, grow_cells: int = 0) -> np.ndarray:
        """(N,) label of each point's cell.

        (N,) label of each point's cell (0: none, and outside the grid); ``grow_cells`` widens
        every cluster first.
        """
        grid = self.grid
        if grow_cells > 0:
            side = 2 * grow_cells + 1  # labels are small integers: exact in float32, which cv2.dilate takes
            grid = cv2.dilate(grid.astype(np.float32), np.ones((side, side), np.uint8)).astype(grid.dtype)
        ix, idd = self.cells(lateral_m, disparity_px)
        # outside the grid is no cluster's: clipping it to the border would hand every point
        # beyond a cluster at the grid's edge to that cluster (boxes stretched along the rows)
        inside = (ix >= 0) & (ix < grid.shape[0]) & (idd >= 0) & (idd < grid.shape[1])
        labels = np.zeros(ix.shape, dtype=grid.dtype)
        labels[inside] = grid[ix[inside], idd[inside]]
        return labels


def cluster_top_view(lateral_m: np.ndarray, disparity_px: np.ndarray, *, config: ClusterConfig) -> TopViewLabels:
    """Label the obstacle points' occupied top-view cells into clusters.

    Args:
        lateral_m: (N,) lateral position of each point (rover y), metres.
        disparity_px: (N,) disparity of each point, pixels (> 0).

    Returns:
        The labelled grid; empty (all zero) when there are no points.
    """
    lateral_m = np.asarray(lateral_m, dtype=np.float64)
    disparity_px = np.asarray(disparity_px, dtype=np.float64)
    if lateral_m.shape != disparity_px.shape or lateral_m.ndim != 1:
        raise ValueError(f"lateral_m and disparity_px must be (N,) alike, got {lateral_m.shape}, {disparity_px.shape}")
    if lateral_m.size == 0:
        return TopViewLabels(
            grid=np.zeros((1, 1), np.int32),
            x0_m=0.0,
            cell_lateral_m=config.cell_lateral_m,
            cell_disparity_px=config.cell_disparity_px,
        )
    x0 = float(lateral_m.min()) - config.cell_lateral_m
    nx = int((lateral_m.max() - x0) / config.cell_lateral_m) + 2
    nd = int(disparity_px.max() / config.cell_disparity_px) + 2
    labels = TopViewLabels(
        grid=np.zeros((nx, nd), np.int32),
        x0_m=x0,
        cell_lateral_m=config.cell_lateral_m,
        cell_disparity_px=config.cell_disparity_px,
    )
    ix, idd = labels.cells(lateral_m, disparity_px)
    if config.method == "grid":
        occupied = np.zeros((nx, nd), dtype=bool)
        occupied[ix, idd] = True
        grid = _label_8_connected(occupied)
    else:
        from sklearn.cluster import DBSCAN

        flat = ix * nd + idd
        cells, counts = np.unique(flat, return_counts=True)
        coords = np.stack([cells // nd, cells % nd], axis=1).astype(np.float64)
        # eps 1.5 cells joins the 8 neighbours, like the grid's connectivity
        found = DBSCAN(eps=1.5, min_samples=1).fit(coords, sample_weight=counts).labels_
        grid = np.zeros((nx, nd), np.int32)
        grid[cells // nd, cells % nd] = found + 1
    return TopViewLabels(
        grid=grid.astype(np.int32),
        x0_m=x0,
        cell_lateral_m=config.cell_lateral_m,
        cell_disparity_px=config.cell_disparity_px,
    )


def _intersections(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairwise intersection areas (N, M) and the areas (N,), (M,) of boxes [x0, y0, x1, y1]."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    width = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    height = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    inter = np.clip(width, 0, None) * np.clip(height, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return inter, area_a, area_b


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection over union of (N, 4) and (M, 4) boxes [x0, y0, x1, y1] -> (N, M)."""
    inter, area_a, area_b = _intersections(a, b)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def box_containment(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Share of each box of ``a`` (N, 4) that lies inside each box of ``b`` (M, 4) -> (N, M)."""
    inter, area_a, _ = _intersections(a, b)
    return np.where(area_a[:, None] > 0, inter / np.maximum(area_a[:, None], 1e-12), 0.0)


def depth_gaps(disparity_px: np.ndarray, *, bin_px: float, valley_fraction: float) -> list[tuple[float, float]]:
    """The disparity intervals where a cluster thins out between two depths: two rocks in line.

    A near rock seen in front of a far one touches it in the top view: the near rock's rim
    takes disparities between the two (the matcher's blocks straddle both), and those few
    points bridge two full faces. In the cluster's disparity histogram (smoothed over three
    bins) that bridge is a valley between two peaks; one rock's face, however deep, thins out
    from its front without rising again behind it.

    Args:
        disparity_px: (N,) the cluster's obstacle points.
        bin_px: histogram bin (the top view's disparity cell).
        valley_fraction: a valley this low against the lower of the peaks on its sides splits.

    Returns:
        [(lo, hi), ...] disparity intervals of the valleys (their points are the bridge).
    """
    if disparity_px.size == 0 or valley_fraction <= 0:
        return []
    low = float(disparity_px.min())
    counts = np.bincount(np.floor((disparity_px - low) / bin_px).astype(np.int64)).astype(np.float64)
    smooth = np.convolve(counts, np.ones(3) / 3, mode="same")
    gaps: list[tuple[float, float]] = []

    def split(a: int, b: int) -> None:  # bins [a, b)
        if b - a < 3:
            return
        part = smooth[a:b]
        left = np.maximum.accumulate(part)
        right = np.maximum.accumulate(part[::-1])[::-1]
        depth = part / np.maximum(np.minimum(left, right), 1e-12)
        depth[0] = depth[-1] = np.inf
        i = int(np.argmin(depth))
        if depth[i] > valley_fraction:
            return
        threshold = valley_fraction * min(left[i], right[i])
        lo = hi = i
        while lo > 0 and part[lo - 1] <= threshold:
            lo -= 1
        while hi < part.size - 1 and part[hi + 1] <= threshold:
            hi += 1
        gaps.append((low + (a + lo) * bin_px, low + (a + hi + 1) * bin_px))
        split(a, a + lo)
        split(a + hi + 1, b)

    split(0, counts.size)
    return sorted(gaps)


def image_silhouette(u_px: np.ndarray, v_px: np.ndarray, *, min_share: float) -> np.ndarray:
    """Which of a cluster's pixels make its silhouette in the image: the connected pieces.

    The top view joins points by lateral position and disparity only, so a few mismatched
    pixels far off in the image (specks of the skyline behind a far rock) can fall into a
    rock's cells and stretch its box over the ground beside it. A rock is one
    piece in the image: pixels one apart are joined (the texture mask leaves such holes),
    and the pieces holding at least ``min_share`` of the pixels are kept, the largest always.

    Args:
        u_px, v_px: (N,) int pixel columns and rows of the cluster.

    Returns:
        (N,) bool, the pixels kept.
    """
    if u_px.size == 0:
        return np.zeros(0, bool)
    x0, y0 = int(u_px.min()), int(v_px.min())
    cols, rows = u_px.astype(np.int64) - x0 + 1, v_px.astype(np.int64) - y0 + 1
    image = np.zeros((int(rows.max()) + 2, int(cols.max()) + 2), np.uint8)
    image[rows, cols] = 1
    image = cv2.dilate(image, np.ones((3, 3), np.uint8))
    _, labels = cv2.connectedComponents(image, connectivity=8)
    piece = labels[rows, cols]
    sizes = np.bincount(piece)
    keep = sizes >= min_share * u_px.size
    keep[int(np.argmax(sizes))] = True
    return keep[piece]


def merge_split_clusters(boxes: np.ndarray, disparity_ranges: np.ndarray, *, config: ClusterConfig) -> np.ndarray:
    """Group clusters that are parts of one rock: a box mostly inside another at a shared depth.

    DBSCAN or the grid splits a rock when its rim's disparities leave a gap (thesis 6.8).

    Args:
        boxes: (N, 4) image boxes of the clusters.
        disparity_ranges: (N, 2) [min, max] disparity of each cluster.

    Returns:
        (N,) int group of each cluster (0..G-1).
    """
    n = boxes.shape[0]
    group = np.arange(n)
    if n < 2:
        return group
    inside = box_containment(boxes, boxes)
    lo, hi = disparity_ranges[:, 0], disparity_ranges[:, 1]
    overlap_d = (lo[:, None] <= hi[None, :] + 0.5) & (lo[None, :] <= hi[:, None] + 0.5)

    def root(i: int) -> int:
        while group[i] != i:
            group[i] = group[group[i]]
            i = group[i]
        return i

    for i in range(n):
        for j in range(n):
            if i != j and inside[i, j] >= config.merge_containment and overlap_d[i, j]:
                group[root(i)] = root(j)
    roots = np.array([root(i) for i in range(n)])
    return np.unique(roots, return_inverse=True)[1]


def suppress_boxes(
    boxes: np.ndarray, scores: np.ndarray, *, iou: float, disparity_ranges: np.ndarray | None = None
) -> np.ndarray:
    """Non-maximum suppression (``cv2.dnn.NMSBoxes``): indices of the boxes kept, best first.

    With ``disparity_ranges`` ((N, 2) [min, max]), a box only competes with boxes at a shared
    depth: a far rock seen over a near one (two rocks in line) overlaps it in the image but is
    no duplicate of it.
    """
    n = boxes.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    groups = np.zeros(n, dtype=np.int64) if disparity_ranges is None else depth_groups(disparity_ranges)
    kept = []
    for g in np.unique(groups):
        members = np.flatnonzero(groups == g)
        xywh = [[float(b[0]), float(b[1]), float(b[2] - b[0]), float(b[3] - b[1])] for b in boxes[members]]
        chosen = cv2.dnn.NMSBoxes(xywh, [float(s) for s in scores[members]], 0.0, iou)
        kept.extend(members[np.asarray(chosen, dtype=np.int64).reshape(-1)].tolist())
    return np.array(sorted(kept, key=lambda i: -scores[i]), dtype=np.int64)


def depth_groups(disparity_ranges: np.ndarray) -> np.ndarray:
    """(N,) group of each cluster's disparity range ((N, 2) [min, max]): chains at a shared depth.

    Ranges 0.5 px apart or less share one (0.25 px each side: the matcher's error).
    """
    return _overlapping_intervals(disparity_ranges[:, 0] - 0.25, disparity_ranges[:, 1] + 0.25)


def faces_meeting(grown: np.ndarray, own: np.ndarray, disparity_ranges: np.ndarray) -> np.ndarray:
    """Group boxes whose growth over their rock's face met another box at its depth.

    :func:`opal.boxes.box_over_face` carries a box over the columns of its rock's face, at its
    depth and above the ground, and stops at another cluster's points. When a box at a shared depth
    (:func:`depth_groups`) grows into another (the two overlap in more columns than they did
    before the growth), one face at one depth runs from one to the other: one rock seen in parts.
    The named turn_on_spot's dark rock, backlit, is two clusters, its left part and its lit right
    limb, with its unmatched face between.

    Args:
        grown, own: (N, 4) the boxes after and before the growth over the face.
        disparity_ranges: (N, 2) [min, max] disparity of each.

    Returns:
        (N,) int group of each box, numbered by its first member.
    """

    def overlap(boxes: np.ndarray, lo: int, hi: int) -> np.ndarray:
        return np.minimum(boxes[:, None, hi], boxes[None, :, hi]) - np.maximum(boxes[:, None, lo], boxes[None, :, lo])

    groups = depth_groups(disparity_ranges)
    meet = (overlap(grown, 0, 2) > np.maximum(overlap(own, 0, 2), 0)) & (overlap(grown, 1, 3) > 0)
    part_of = np.arange(grown.shape[0])
    for a, b in zip(*np.nonzero(np.triu(meet & (groups[:, None] == groups[None, :]), 1)), strict=True):
        part_of[part_of == part_of[b]] = part_of[a]
    return part_of


def _label_8_connected(occupied: np.ndarray) -> np.ndarray:
    """Connected cells (8 neighbours) numbered 1.. in the raster order of their first cell."""
    count, raw = cv2.connectedComponents(occupied.astype(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    _, first = np.unique(raw.ravel(), return_index=True)
    rank = np.zeros(count, np.int32)
    rank[1 + np.argsort(first[1:])] = np.arange(1, count, dtype=np.int32)
    return rank[raw]


def _overlapping_intervals(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N,) group of each interval [lo, hi]: chains of overlapping ones share one.

    Groups are numbered by their first member's index. Sorted by start, a chain goes on while
    the next interval starts before the farthest end so far.
    """
    order = np.argsort(lo, kind="stable")
    reach = np.maximum.accumulate(hi[order])
    groups = np.empty(lo.size, dtype=np.int64)
    groups[order] = np.concatenate([[0], np.cumsum(lo[order][1:] > reach[:-1])])
    _, first = np.unique(groups, return_index=True)
    rank = np.empty(first.size, dtype=np.int64)
    rank[np.argsort(first)] = np.arange(first.size)
    return rank[groups]


def pixel_box(u_px: np.ndarray, v_px: np.ndarray) -> tuple[int, int, int, int]:
    """[x0, y0, x1, y1] of pixels, x1 and y1 exclusive."""
    return int(u_px.min()), int(v_px.min()), int(u_px.max()) + 1, int(v_px.max()) + 1


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Cluster:
    """One rock's points among the frame's obstacle points: (N,) bool masks over them.

    members: every point of the cluster (its measures are of these); silhouette: its
    connected pieces in the image (its box is of these).
    """

    members: np.ndarray
    silhouette: np.ndarray


def dome_face_m2(height_m: float, line_m: float) -> float:
    """The face above ``line_m`` of a dome ``height_m`` tall (a half sphere, as wide as twice its height).

    A round rock's face: a circle of radius r cut by a chord at b, r^2 acos(b / r) - b sqrt(r^2 - b^2);
    0 under the line. A 3 cm dome shows 5.5 cm2 above the 1.5 cm base line, a 3.5 cm one 9.1.
    """
    if height_m <= line_m:
        return 0.0
    return height_m**2 * float(np.arccos(line_m / height_m)) - line_m * float(np.sqrt(height_m**2 - line_m**2))


def cluster_obstacles(
    points, *, baseline_m: float, config: ClusterConfig, near: tuple[float, ClassifyConfig] | None = None
) -> tuple[Cluster, ...]:
    """Cluster a frame's obstacle points into rocks: top view, depth split, silhouette, area, merge.

    The points above the obstacle line are labelled in the top view; the base points join the
    cluster of a neighbouring cell. A cluster thinning out between two depths is two rocks in
    line, bridged by the near one's rim (:func:`depth_gaps`). Each part is cut to its
    silhouette (:func:`image_silhouette`); a face of area A at disparity d covers A (d / b)^2
    pixels, so a part needs ``min_area_m2`` of silhouette and ``min_obstacle_area_m2`` above the
    obstacle line (a small rock's cap is all there is above it; a few noisy points there do not
    make a pebble a rock). ``near`` (a disparity and the classification's lines): a part at least
    that near needs no more than a dome of its own height shows (:func:`dome_face_m2`), so a rock
    just over the obstacle line is found where a clear frame vouches for the ground, while a sliver
    of a tall rock still needs the full floor. Parts of one rock split by the grid are merged last.

    Args:
        points: The frame's :class:`opal.classify.ClusterPoints` (``obstacle``: above the line).
        baseline_m: The stereo baseline.
    """
    u, v, d, obstacle = points.u_px, points.v_px, points.disparity_px, points.obstacle
    lateral = points.points_rover_m[:, 1]
    labels_grid = cluster_top_view(lateral[obstacle], d[obstacle], config=config)
    labels = labels_grid.label_of(lateral, d, grow_cells=1)
    labels[obstacle] = labels_grid.label_of(lateral[obstacle], d[obstacle])
    ids = np.flatnonzero(np.bincount(labels[obstacle], minlength=labels_grid.grid.max() + 1)[1:]) + 1
    parts = []
    for k in ids:
        members = labels == k
        gaps = depth_gaps(
            d[members & obstacle], bin_px=config.cell_disparity_px, valley_fraction=config.split_valley_fraction
        )
        if not gaps:
            parts.append(members)
            continue
        edges = [-np.inf, *(edge for gap in gaps for edge in gap), np.inf]
        parts += [members & (d >= lo) & (d < hi) for lo, hi in zip(edges[::2], edges[1::2])]
    clusters = []
    for members in parts:
        in_part = np.flatnonzero(members)
        kept = np.zeros_like(members)
        kept[in_part[image_silhouette(u[in_part], v[in_part], min_share=config.silhouette_min_share)]] = True
        above_line = kept & obstacle
        if not above_line.any():
            continue
        face_d = float(np.median(d[above_line]))
        pixels_per_m2 = (face_d / baseline_m) ** 2
        face, cap = config.min_area_m2, config.min_obstacle_area_m2
        if near is not None and face_d >= near[0]:
            classify = near[1]
            height = float(np.percentile(points.height_m[kept], classify.height_percentile))
            face = min(face, dome_face_m2(height, classify.base_height_m))
            cap = min(cap, dome_face_m2(height, classify.obstacle_height_m))
        if kept.sum() < face * pixels_per_m2 or above_line.sum() < cap * pixels_per_m2:
            continue
        clusters.append((members, kept))
    if clusters:
        boxes = np.array([pixel_box(u[k], v[k]) for _, k in clusters], float)
        ranges = np.array([[d[k].min(), d[k].max()] for _, k in clusters])
        groups = merge_split_clusters(boxes, ranges, config=config)
        clusters = [
            tuple(np.logical_or.reduce([clusters[i][j] for i in np.flatnonzero(groups == g)]) for j in (0, 1))
            for g in range(groups.max() + 1)
        ]
    return tuple(Cluster(members=members, silhouette=kept) for members, kept in clusters)

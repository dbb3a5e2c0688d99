"""The stages of :mod:`crossdomain.pipelines.depthcam.cluster` as functions on arrays.

Outlier removal of organised clouds (pixel-window neighbours), the voxel grid (a hash), the
normalised density, seed scores and seed selection, and the CRF smoothing of segment ids over a
colouring of the segments; the module docstring of ``depthcam`` says what each computes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from crossdomain.core.errors import ValidationError


# stage 1: statistical outlier removal ----------------------------------------------------------
def _image_shape(rows: np.ndarray, cols: np.ndarray, image_shape: tuple[int, int] | None) -> tuple[int, int] | None:
    """(H, W) of an organised cloud, or None when pixels are missing, outside or shared."""
    if rows.size == 0 or rows.min() < 0 or cols.min() < 0:
        return None
    h, w = (int(rows.max()) + 1, int(cols.max()) + 1) if image_shape is None else image_shape
    if rows.max() >= h or cols.max() >= w:
        return None
    if np.bincount(rows.astype(np.int64) * w + cols, minlength=h * w).max() > 1:
        return None
    return h, w


def _window_mean_distance(xyz: np.ndarray, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int], k: int,
                          window_px: int) -> np.ndarray:
    """(N,) mean distance to the k nearest points in the pixel window (NaN with fewer there)."""
    from crossdomain.pipelines.depthcam import _kernels as K

    h, w = shape
    pad = window_px
    image = np.zeros((h + 2 * pad, w + 2 * pad, 3), np.float32)
    local = xyz - xyz.mean(axis=0)           # float32 keeps micrometres near the origin
    local[:, 2] = xyz[:, 2]                  # z stays positive: 0 marks an empty pixel
    image[rows + pad, cols + pad] = local
    off = window_offsets(window_px)
    flat = (off[:, 0] * (w + 2 * pad) + off[:, 1]).astype(np.int64)
    out = np.full((h, w), np.nan)
    K.window_knn_mean(image, flat, pad, k, out)
    return out[rows, cols]


def window_offsets(window_px: int) -> np.ndarray:
    """(M, 2) int64 pixel offsets (dr, dc) of the window without (0, 0), nearest first.

    Examples
    --------
    >>> window_offsets(1)[:4].tolist()
    [[-1, 0], [0, -1], [0, 1], [1, 0]]
    """
    r = np.arange(-window_px, window_px + 1)
    dr, dc = np.meshgrid(r, r, indexing="ij")
    off = np.stack([dr.ravel(), dc.ravel()], axis=1)
    off = off[(off != 0).any(axis=1)]
    order = np.lexsort((off[:, 1], off[:, 0], (off ** 2).sum(axis=1)))
    return np.ascontiguousarray(off[order])


def _statistical_rule(mean_dist: np.ndarray, std_ratio: float) -> np.ndarray:
    ok = np.isfinite(mean_dist)
    if ok.sum() < 2:
        return ok
    m = mean_dist[ok]
    limit = m.mean() + std_ratio * m.std(ddof=1)
    out = np.zeros(mean_dist.shape, bool)
    out[ok] = m < limit
    return out


def organized_statistical_inliers(xyz: np.ndarray, rows: np.ndarray, cols: np.ndarray, *, k: int = 16,
                                  std_ratio: float = 2.0, window_px: int = 3,
                                  image_shape: tuple[int, int] | None = None) -> np.ndarray:
    """Statistical outlier removal of an organised cloud, neighbours from a pixel window.

    Parameters
    ----------
    xyz : (N, 3) float64 points, one per pixel.
    rows, cols : (N,) int pixel of each point.
    k : neighbourhood size, the point itself included (Open3D's ``nb_neighbors``): the mean is
        over the ``k - 1`` nearest other points among the ``(2 window_px + 1)^2 - 1`` pixels
        around the point's own.
    std_ratio : a point is kept when its mean is below ``mean + std_ratio * std`` (sample std)
        of the means; points with fewer than ``k - 1`` valid pixels in the window are dropped.
    window_px : window half-width w.
    image_shape : (H, W); from the largest row / col when None.

    Returns
    -------
    (N,) bool inliers.

    Examples
    --------
    >>> rows, cols = np.divmod(np.arange(25), 5)
    >>> xyz = np.c_[cols * 0.01, rows * 0.01, np.ones(25)]
    >>> xyz[12, 2] = 3.0   # a flying pixel in the middle
    >>> np.flatnonzero(~organized_statistical_inliers(xyz, rows, cols, k=5, window_px=2)).tolist()
    [12]
    """
    rows, cols = np.asarray(rows), np.asarray(cols)
    xyz = np.asarray(xyz, dtype=np.float64)
    shape = _image_shape(rows, cols, image_shape)
    if shape is None:
        raise ValidationError("rows, cols: expected one point per pixel (an organised cloud)")
    if (xyz[:, 2] <= 0).any():
        raise ValidationError("xyz: an organised cloud is in its camera's frame, expected z > 0")
    return _statistical_rule(_window_mean_distance(xyz, rows, cols, shape, int(k) - 1, window_px), std_ratio)


# stage 2: voxel grid ---------------------------------------------------------------------------
def voxelize(xyz: np.ndarray, voxel_size_m: float) -> tuple[np.ndarray, int]:
    """Voxel id (N,) int64 of every point and the number of voxels V.

    Voxel i is the cube ``floor((p - min) / voxel_size_m)`` of the cloud's bounding-box corner
    (at most 2^21 voxels along an axis); ids 0..V-1 are numbered in order of first appearance
    in ``xyz`` (a hash, O(N)).

    Examples
    --------
    >>> ids, n = voxelize(np.array([[0.01, 0, 0], [0.5, 0, 0], [0.02, 0.01, 0]]), 0.1)
    >>> ids.tolist(), n
    ([0, 1, 0], 2)
    """
    from crossdomain.pipelines.depthcam import _kernels as K

    if len(xyz) == 0:
        return np.zeros(0, np.int64), 0
    xyz = np.ascontiguousarray(xyz, dtype=np.float64)
    ids = np.empty(len(xyz), np.int64)
    n = K.voxel_ids(xyz, float(voxel_size_m), ids)
    if n < 0:
        extent = xyz.max(axis=0) - xyz.min(axis=0)
        raise ValidationError(f"voxel_size_m: {voxel_size_m} m is too small for a cloud of extent "
                              f"{extent.round(3).tolist()} m (at most 2^21 voxels per axis)")
    return ids, int(n)


def normalised_density(counts: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Range-corrected voxel density ``n z^2 / median(n z^2)`` (the module docstring's rho).

    Examples
    --------
    >>> normalised_density(np.array([40, 10, 20]), np.array([1.0, 2.0, 1.0])).tolist()
    [1.0, 1.0, 0.5]
    """
    corrected = counts * np.square(depth)
    med = float(np.median(corrected)) if corrected.size else 1.0
    return corrected / (med if med > 0 else 1.0)


def seed_scores(surface_variation: np.ndarray, contrast: np.ndarray, density: np.ndarray) -> np.ndarray:
    """``(1 - 3 sv) (1 - contrast) min(rho, 1)`` per voxel; 0 where the curvature is undefined.

    Examples
    --------
    >>> seed_scores(np.array([0.0, 1 / 6, np.nan]), np.array([0.0, 0.5, 0.0]), np.array([2.0, 0.5, 1.0])).tolist()
    [1.0, 0.125, 0.0]
    """
    flat = np.clip(1.0 - 3.0 * np.nan_to_num(surface_variation, nan=1.0 / 3.0), 0.0, 1.0)
    return flat * np.clip(1.0 - contrast, 0.0, 1.0) * np.clip(density, 0.0, 1.0)


def select_seeds(centroids: np.ndarray, scores: np.ndarray, eligible: np.ndarray, spacing_m: float) -> np.ndarray:
    """The best-scoring eligible voxel of every cube of side ``spacing_m`` (voxel ids, (S,) int64).

    Examples
    --------
    >>> c = np.array([[0.1, 0, 0], [0.2, 0, 0], [1.2, 0, 0], [1.3, 0, 0]])
    >>> select_seeds(c, np.array([0.5, 0.9, 0.4, 0.3]), np.array([True, True, True, False]), 1.0).tolist()
    [1, 2]
    """
    idx = np.flatnonzero(eligible & (scores > 0))
    if idx.size == 0:
        return np.zeros(0, np.int64)
    cell = np.floor((centroids[idx] - centroids.min(axis=0)) / spacing_m).astype(np.int64)
    dims = cell.max(axis=0) + 1
    key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    order = np.lexsort((idx, -scores[idx], key))
    first = np.ones(order.size, bool)
    first[1:] = key[order][1:] != key[order][:-1]
    return np.sort(idx[order[first]]).astype(np.int64)


# stage 7: CRF over a colouring of the segments ---------------------------------------------------
def colour_segments(segments: np.ndarray, graph: Any) -> np.ndarray:
    """(S,) int64 colour per segment id such that adjacent segments differ (greedy, largest first).

    Examples
    --------
    >>> from crossdomain.refine.neighbors import knn_graph
    >>> xyz = np.arange(6.0)[:, None] * np.array([[1.0, 0, 0]])
    >>> colour_segments(np.array([0, 0, 1, 1, 2, 2]), knn_graph(xyz, k=2)).tolist()
    [0, 1, 0]
    """
    from crossdomain.refine.merge import segment_adjacency

    n_seg = int(segments.max()) + 1 if segments.size else 0
    pairs = segment_adjacency(segments, graph)
    adjacency: list[list[int]] = [[] for _ in range(n_seg)]
    for a, b in pairs.tolist():
        adjacency[a].append(b)
        adjacency[b].append(a)
    size = np.bincount(segments[segments >= 0], minlength=n_seg)
    colours = np.full(n_seg, -1, np.int64)
    for s in np.lexsort((np.arange(n_seg), -size)):
        used = {colours[t] for t in adjacency[s]}
        c = 0
        while c in used:
            c += 1
        colours[s] = c
    return colours


def _band(segments: np.ndarray, graph: Any, rings: int) -> np.ndarray:
    """(V,) bool: voxels with a graph neighbour in another segment, grown by ``rings`` rings."""
    rows = graph.rows()
    n = segments.size
    band = np.bincount(rows, weights=segments[rows] != segments[graph.indices], minlength=n) > 0
    for _ in range(rings):
        band = np.bincount(rows, weights=band[graph.indices], minlength=n) > 0
    return band


def crf_smooth_segments(segments: np.ndarray, graph: Any, *, pairwise_weight: float, iterations: int,
                        unary_smoothing: float, voxel_colors: np.ndarray | None = None,
                        color_sigma: float = 0.15) -> np.ndarray:
    """Potts CRF smoothing of segment ids (V,) over the graph (module docstring, step 7).

    The unary evidence of voxel v for segment S (its own or a graph neighbour's) is 1 for its
    own segment without colours, else ``exp(-|c_v - c_S|^2 / (2 color_sigma^2))`` with c_S
    the segment's mean colour, so a voxel leaves its segment for a neighbouring one whose
    colour it matches better when its neighbours agree. Voxels farther than ``iterations``
    graph steps from a segment boundary cannot change in that many mean-field updates; the CRF
    runs on the others only (the boundary band and its rings).

    Examples
    --------
    >>> from crossdomain.refine.neighbors import knn_graph
    >>> xyz = np.arange(7.0)[:, None] * np.array([[1.0, 0, 0]])
    >>> crf_smooth_segments(np.array([0, 0, 0, 1, 0, 0, 0]), knn_graph(xyz, k=3), pairwise_weight=4.0,
    ...                     iterations=3, unary_smoothing=0.5).tolist()
    [0, 0, 0, 0, 0, 0, 0]
    """
    from crossdomain.refine.crf import crf_smooth

    if iterations == 0 or pairwise_weight == 0 or segments.size == 0:
        return segments.astype(np.int32)
    colours = colour_segments(segments, graph)
    n_colours = int(colours.max()) + 1
    if n_colours < 2:
        return segments.astype(np.int32)
    band = np.flatnonzero(_band(segments, graph, iterations))
    sub = graph.subgraph(np.isin(np.arange(segments.size), band, assume_unique=True))
    own = colours[segments[band]]
    votes = np.zeros((band.size, n_colours), np.float32)
    counts = graph.degrees()[band]
    rows_local = np.repeat(np.arange(band.size), counts)
    within = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    nbr = graph.indices[np.repeat(graph.indptr[band], counts) + within]   # rows start with the voxel itself
    if voxel_colors is None:
        votes[np.arange(band.size), own] = 1.0
    else:
        n_seg = int(segments.max()) + 1
        size = np.bincount(segments, minlength=n_seg).astype(np.float64)
        seg_color = np.stack([np.bincount(segments, voxel_colors[:, a], n_seg) for a in range(voxel_colors.shape[1])],
                             axis=1) / np.maximum(size, 1)[:, None]
        cand = segments[nbr]
        d2 = np.square(voxel_colors[band[rows_local]] - seg_color[cand]).sum(axis=1)
        affinity = np.exp(-d2 / (2.0 * color_sigma * color_sigma)).astype(np.float32)
        np.maximum.at(votes, (rows_local, colours[cand]), affinity)
    new, _ = crf_smooth(votes, sub, pairwise_weight=pairwise_weight, iterations=iterations,
                        unary_smoothing=unary_smoothing)
    out = segments.astype(np.int64).copy()
    changed = (new >= 0) & (new != own)
    if changed.any():
        # the neighbouring segment of the new colour that most neighbours belong to (ties: lower id)
        nbr_seg = segments[nbr]
        match = changed[rows_local] & (colours[nbr_seg] == new[rows_local])
        r, sg = rows_local[match], nbr_seg[match]
        if r.size:
            n_seg = int(segments.max()) + 1
            uniq, count = np.unique(r * n_seg + sg, return_counts=True)
            v, sg = np.divmod(uniq, n_seg)
            best = np.lexsort((sg, -count, v))
            first = np.ones(best.size, bool)
            first[1:] = v[best][1:] != v[best][:-1]
            out[band[v[best][first]]] = sg[best][first]
    return out.astype(np.int32)


def _compact(ids: np.ndarray) -> np.ndarray:
    out = np.full(ids.shape, -1, np.int32)
    ok = ids >= 0
    if ok.any():
        _, inv = np.unique(ids[ok], return_inverse=True)
        out[ok] = inv.reshape(-1)
    return out


# stage 0: occlusion completion of the depth image ----------------------------------------------
def complete_depth(depth: np.ndarray, color: np.ndarray | None = None, *, max_hole_px: int = 400,
                   max_depth_step_m: float = 0.1) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Fill the gaps of a depth image (the depth-camera paper's occlusion completion, made concrete).

    A gap is a 4-connected region of invalid pixels (depth 0) of at most ``max_hole_px`` pixels
    that does not touch the image border (larger regions and the border are the unseen world,
    not gaps). Its ring (the valid pixels touching it) says what it is:

    - ring depths within ``max_depth_step_m`` of each other: a dropout inside one surface
      (specular spot, dark texture, IR interference); the depth is inpainted across it from the
      ring (OpenCV Telea), so the surface is whole again;
    - a larger spread: the gap lies at an occlusion edge (the sensor's shadow between a near
      object and what is behind it). It is completed with the *farther* surface, as the
      background continuing behind the occluder: each pixel takes the depth of the nearest ring
      pixel that is more than ``max_depth_step_m`` behind the ring's nearest one. No surface is
      ever drawn across the depth jump, so completion never joins the two objects.

    Colours of filled pixels are inpainted (Telea) from the valid ones.

    Parameters
    ----------
    depth : (H, W) float metres, 0 where invalid.
    color : optional (H, W, 3) uint8 image registered to ``depth``.
    max_hole_px : largest gap filled (pixels); 0 fills nothing.
    max_depth_step_m : largest depth spread of a gap's ring within one surface.

    Returns
    -------
    depth (H, W) float32 completed, color (H, W, 3) uint8 or None, filled (H, W) bool.

    Examples
    --------
    >>> d = np.full((12, 12), 2.0, np.float32); d[4:7, 4:7] = 0        # a dropout in a wall
    >>> out, _, filled = complete_depth(d)
    >>> int(filled.sum()), float(np.abs(out - 2.0).max())
    (9, 0.0)
    >>> d[:, 6:] = 3.0; d[4:7, 5:8] = 0                                 # a shadow at a depth jump
    >>> out, _, filled = complete_depth(d)
    >>> sorted(set(out[filled].round(3).tolist()))
    [3.0]
    """
    import cv2
    from scipy import ndimage

    d = np.asarray(depth, dtype=np.float32)
    if d.ndim != 2:
        raise ValidationError(f"depth: expected an (H, W) image, got shape {d.shape}")
    if color is not None and np.shape(color) != d.shape + (3,):
        raise ValidationError(f"color: expected shape {d.shape + (3,)}, got {np.shape(color)}")
    if max_hole_px < 0 or not max_depth_step_m > 0:
        raise ValidationError(f"max_hole_px: expected >= 0, max_depth_step_m: > 0; got {max_hole_px}, {max_depth_step_m}")
    valid = d > 0
    out = d.copy()
    filled = np.zeros(d.shape, bool)
    if max_hole_px == 0 or valid.all() or not valid.any():
        return out, None if color is None else np.asarray(color).copy(), filled
    n, comp, stats, _ = cv2.connectedComponentsWithStats((~valid).astype(np.uint8), connectivity=4)
    h, w = d.shape
    smooth = np.zeros(d.shape, bool)
    far_seed = np.zeros(d.shape, bool)
    shadow = np.zeros(d.shape, bool)
    cross = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], bool)
    for i in range(1, n):
        x, y, bw, bh, area = stats[i]
        if area > max_hole_px or x == 0 or y == 0 or x + bw == w or y + bh == h:
            continue
        y0, y1, x0, x1 = y - 1, y + bh + 1, x - 1, x + bw + 1
        hole = comp[y0:y1, x0:x1] == i
        ring = ndimage.binary_dilation(hole, structure=cross) & valid[y0:y1, x0:x1]
        rd = d[y0:y1, x0:x1][ring]
        if rd.max() - rd.min() <= max_depth_step_m:
            smooth[y0:y1, x0:x1] |= hole
        else:
            far = ring & (d[y0:y1, x0:x1] > rd.min() + max_depth_step_m)
            far_seed[y0:y1, x0:x1] |= far
            shadow[y0:y1, x0:x1] |= hole
    if smooth.any():
        # Telea reads only unmasked pixels: the other holes are masked too, but only these are kept
        painted = cv2.inpaint(d, (~valid).astype(np.uint8), 3, cv2.INPAINT_TELEA)
        out[smooth] = painted[smooth]
    if shadow.any():
        _, (ri, ci) = ndimage.distance_transform_edt(~far_seed, return_indices=True)
        out[shadow] = d[ri[shadow], ci[shadow]]
    filled = (smooth | shadow) & (out > 0)
    col = None
    if color is not None:
        col = np.asarray(color, dtype=np.uint8).copy()
        if filled.any():
            col = cv2.inpaint(col, filled.astype(np.uint8), 3, cv2.INPAINT_TELEA)
    return out, col, filled

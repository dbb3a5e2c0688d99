"""Depth-camera clustering: unsupervised segments of an RGB-D cloud, scored by majority vote.

The method of "Three-dimensional point cloud segmentation algorithm based on depth camera for
large size model point cloud unsupervised class segmentation", made concrete:

1. **Statistical outlier removal** (PCL / Open3D's rule: a point goes when its mean distance to
   its ``sor_k - 1`` nearest neighbours exceeds ``mean + sor_std_ratio * std`` of that mean over
   the cloud). Neighbours of an organised cloud (``row`` / ``col`` fields, one point per pixel)
   are searched in a ``(2 w + 1)^2`` pixel window, as PCL's ``OrganizedNeighbor`` does; other
   clouds use the grid kNN graph of :mod:`crossdomain.refine.neighbors`.
2. **Voxel grid** of ``voxel_size_m``: per voxel the centroid, mean colour, mean depth (camera
   z) and point count.
3. **Normalised distance and density.** Distances are measured in voxel widths,
   ``D(p, q) = |c_p - c_q| / voxel_size_m``, so no threshold depends on the cloud's extent.
   Density is the point count of a voxel corrected for the depth camera's fall-off (a surface at
   depth z receives points in proportion to 1 / z^2) and divided by its median:
   ``rho(v) = n_v z_v^2 / median(n z^2)``; 1 is a typical voxel, whatever its range.
4. **Seeds** by curvature, density and colour contrast: a voxel's seed score is
   ``(1 - 3 sv) (1 - contrast) min(rho, 1)`` with ``sv = l3 / (l1 + l2 + l3)`` the surface
   variation of its neighbourhood (0 on a plane, 1/3 at most) and ``contrast`` the mean colour
   distance to its graph neighbours (RGB in [0, 1], divided by sqrt 3); voxels with ``rho <
   min_seed_density`` are no seeds. One seed per cube of ``seed_spacing_m``: its best voxel.
5. **Growth and cut.** Every voxel goes to the nearest seed, nearness measured along the voxel
   kNN graph with the edge cost ``D(p, q) (1 + density_weight |ln rho_p - ln rho_q| +
   color_weight |colour_p - colour_q| + normal_weight (1 - |n_p . n_q|))`` (GrowCut's attack
   strength; n the voxel normals), and a seed s may take a voxel p only while
   ``|depth(p) - depth(s)| < depth_threshold_m`` (the paper's T): there the segment is cut. The
   same cut applies to colour (``|colour(p) - colour(s)| < color_threshold``, RGB in [0, 1]),
   so that a small object of its own colour on a larger one gets its own segment even without
   a seed of its own at first. The paper's sweeps "until no point changes its segment" converge to the
   fixed point that one multi-source Dijkstra pass computes directly; voxels that no seed may
   take receive new seeds (best score first) and grow, until every voxel has a segment.
6. **Merge small segments** into their largest neighbour
   (:func:`crossdomain.refine.merge.merge_small_segments`).
7. **CRF smoothing** (:func:`crossdomain.refine.crf.crf_smooth`, Potts on the voxel graph).
   Only adjacent segments compete, so the segments are first coloured so that no two adjacent
   ones share a colour (greedy, largest first); the CRF runs on those few colours and a voxel
   whose colour changes joins the neighbouring segment of its new colour.
8. **Labels back** to every input point through its voxel; outliers take the segment of the
   nearest voxel (``label_outliers``) or -1.
9. **Evaluation** (:func:`evaluate_clusters`, ground truth used here only): the class of a
   cluster is the majority true class of its points; OA, MCA and mIoU of that labelling, and
   the permutation-free clustering scores.

The paper's N x N distance matrix is never built: every neighbourhood comes from the pixel
window, the grid kNN graph (a spatial hash) or a KD-tree query, so memory and time stay linear
in the number of points.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.core.rigid import Rigid3

NEIGHBOR_MODES = ("auto", "organized", "knn")


@dataclass(frozen=True)
class DepthCamConfig:
    """Settings of the depth-camera clustering (serialisable to YAML/JSON).

    The paper tunes its thresholds on a validation set and prints none; these defaults are
    ours, chosen on the synthetic room (:mod:`crossdomain.synthetic.room`).

    Attributes
    ----------
    sor_k : neighbours of the statistical outlier removal, the point itself included (Open3D's
        ``nb_neighbors``).
    sor_std_ratio : Open3D's ``std_ratio``.
    sor_window_px : half-width w of the pixel window searched in organised clouds.
    neighbors : ``"organized"`` (pixel window; needs ``row`` / ``col``), ``"knn"`` (grid kNN
        graph) or ``"auto"`` (organised when the cloud has one point per pixel).
    voxel_size_m : voxel grid side.
    graph_k : neighbours per voxel in the voxel kNN graph (the voxel itself included).
    max_step_m : graph pairs longer than this are never crossed by the growth.
    seed_spacing_m : side of the cubes that get one seed each.
    min_seed_density : ``tau_rho``: voxels of lower normalised density are no seeds.
    depth_threshold_m : ``T``: a seed takes no voxel whose depth differs from its own by T or more.
    color_weight, density_weight, normal_weight : weights of the colour, log-density and normal
        differences in the growth's edge cost.
    color_threshold : a seed takes no voxel whose colour (RGB in [0, 1], Euclidean) differs from
        its own by this much or more; ``inf`` turns the colour cut off.
    min_segment_voxels : segments of fewer voxels are merged into their largest neighbour.
    crf_pairwise_weight, crf_iterations, crf_unary_smoothing : Potts CRF (``crf_smooth``);
        0 iterations skips it.
    label_outliers : outliers take the segment of their nearest voxel (else -1).
    """

    sor_k: int = 9
    sor_std_ratio: float = 2.0
    sor_window_px: int = 2
    neighbors: str = "auto"
    voxel_size_m: float = 0.03
    graph_k: int = 10
    max_step_m: float = 0.09
    seed_spacing_m: float = 1.0
    min_seed_density: float = 0.1
    depth_threshold_m: float = 0.25
    color_weight: float = 2.0
    density_weight: float = 0.5
    normal_weight: float = 2.0
    color_threshold: float = 0.3
    min_segment_voxels: int = 25
    crf_pairwise_weight: float = 1.0
    crf_iterations: int = 5
    crf_unary_smoothing: float = 0.5
    label_outliers: bool = True

    def __post_init__(self) -> None:
        for name in ("sor_k", "graph_k"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 2:
                raise ValidationError(f"{name}: expected an integer >= 2, got {v!r}")
        for name in ("sor_window_px", "min_segment_voxels", "crf_iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ValidationError(f"{name}: expected an integer >= 0, got {v!r}")
        for name in ("voxel_size_m", "max_step_m", "seed_spacing_m", "depth_threshold_m", "color_threshold",
                     "crf_unary_smoothing"):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.number)) or not v > 0:
                raise ValidationError(f"{name}: expected a value > 0, got {v!r}")
        for name in ("sor_std_ratio", "min_seed_density", "color_weight", "density_weight", "normal_weight",
                     "crf_pairwise_weight"):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.number)) or not np.isfinite(v) or v < 0:
                raise ValidationError(f"{name}: expected a finite value >= 0, got {v!r}")
        if self.neighbors not in NEIGHBOR_MODES:
            raise ValidationError(f"neighbors: expected one of {NEIGHBOR_MODES}, got {self.neighbors!r}")
        if self.neighbors == "organized" and (2 * self.sor_window_px + 1) ** 2 <= self.sor_k - 1:
            raise ValidationError(f"sor_window_px: a {2 * self.sor_window_px + 1}-pixel window holds fewer than "
                                  f"sor_k - 1 = {self.sor_k - 1} neighbours")

    def to_dict(self) -> dict:
        from crossdomain.io.config import config_to_dict
        return config_to_dict(self)

    @classmethod
    def from_dict(cls, data: Mapping) -> "DepthCamConfig":
        from crossdomain.io.config import config_from_dict
        return config_from_dict(cls, dict(data))

    @classmethod
    def load(cls, path: str | os.PathLike) -> "DepthCamConfig":
        from crossdomain.io.config import load_config
        return load_config(cls, path)

    def save(self, path: str | os.PathLike) -> Path:
        from crossdomain.io.config import save_config
        return save_config(self, path)


@dataclass(eq=False)
class DepthCamResult:
    """Segments of one cloud.

    Attributes
    ----------
    clusters : (N,) int32 segment per input point, 0..K-1 (-1: an outlier, when not labelled).
    inliers : (N,) bool, kept by the outlier removal.
    voxel_of_point : (N,) int64 voxel of each inlier, -1 for outliers.
    voxel_centroids : (V, 3) float64, in the cloud's frame.
    voxel_segments : dict of (V,) int32 segments per stage: ``grown``, ``merged``, ``smoothed``.
    seeds : (S,) int64 voxels that seeded the growth (initial seeds first).
    timings : seconds per stage.
    """

    clusters: np.ndarray
    inliers: np.ndarray
    voxel_of_point: np.ndarray
    voxel_centroids: np.ndarray
    voxel_segments: dict[str, np.ndarray]
    seeds: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def n_clusters(self) -> int:
        return int(self.clusters.max()) + 1 if self.clusters.size and self.clusters.max() >= 0 else 0


# stage 1: statistical outlier removal ----------------------------------------------------------
def _pixel_grid(rows: np.ndarray, cols: np.ndarray, image_shape: tuple[int, int] | None) -> np.ndarray | None:
    """(H, W) int64 point index per pixel, or None when pixels are missing or shared."""
    if rows.size == 0 or rows.min() < 0 or cols.min() < 0:
        return None
    h, w = (int(rows.max()) + 1, int(cols.max()) + 1) if image_shape is None else image_shape
    if rows.max() >= h or cols.max() >= w:
        return None
    flat = rows.astype(np.int64) * w + cols
    if np.bincount(flat, minlength=h * w).max() > 1:
        return None
    grid = np.full(h * w, -1, np.int64)
    grid[flat] = np.arange(rows.size)
    return grid.reshape(h, w)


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
    from crossdomain.pipelines import _depthcam_kernels as K

    rows, cols = np.asarray(rows), np.asarray(cols)
    grid = _pixel_grid(rows, cols, image_shape)
    if grid is None:
        raise ValidationError("rows, cols: expected one point per pixel (an organised cloud)")
    mean = np.empty(len(xyz))
    K.window_knn_mean(grid, np.ascontiguousarray(xyz, dtype=np.float64), window_offsets(window_px), int(k) - 1, mean)
    return _statistical_rule(mean, std_ratio)


# stage 2: voxel grid ---------------------------------------------------------------------------
def voxelize(xyz: np.ndarray, voxel_size_m: float) -> tuple[np.ndarray, int]:
    """Voxel id (N,) int64 of every point and the number of voxels V.

    Voxel i is the cube ``floor((p - min) / voxel_size_m)`` of the cloud's bounding-box corner;
    ids 0..V-1 are numbered in order of first appearance in ``xyz`` (a hash, O(N)).

    Examples
    --------
    >>> ids, n = voxelize(np.array([[0.01, 0, 0], [0.5, 0, 0], [0.02, 0.01, 0]]), 0.1)
    >>> ids.tolist(), n
    ([0, 1, 0], 2)
    """
    from crossdomain.pipelines import _depthcam_kernels as K

    if len(xyz) == 0:
        return np.zeros(0, np.int64), 0
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    if ((hi - lo) / voxel_size_m).max() >= 2.0 ** 40:
        raise ValidationError(f"voxel_size_m: {voxel_size_m} m is too small for a cloud of extent "
                              f"{(hi - lo).round(3).tolist()} m")
    ids = np.empty(len(xyz), np.int64)
    n = K.voxel_ids(np.ascontiguousarray(xyz, dtype=np.float64), lo, float(voxel_size_m), ids)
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


# the pipeline ------------------------------------------------------------------------------------
def cluster_cloud(cloud: PointCloud, *, config: DepthCamConfig = DepthCamConfig(), cam_from_cloud: Rigid3 | None = None,
                  image_shape: tuple[int, int] | None = None) -> DepthCamResult:
    """Segment an RGB-D cloud (module docstring, steps 1-8).

    Parameters
    ----------
    cloud : N points in metres; ``colors`` (N, 3) uint8 used when present; ``row`` / ``col``
        (N,) int pixel fields make it organised (``RGBDFrame.to_cloud()`` gives both).
    config : DepthCamConfig.
    cam_from_cloud : pose of the depth camera; depth is the camera-frame z. Identity (the
        cloud is in the camera frame) when None.
    image_shape : (H, W) of an organised cloud's image (largest row / col + 1 when None).

    Returns
    -------
    DepthCamResult

    Raises
    ------
    ValidationError
        Not a PointCloud, ``neighbors="organized"`` for a cloud that is not organised, points
        behind the camera, or fewer than ``sor_k`` points.

    Examples
    --------
    >>> from crossdomain.synthetic.room import make_room_scene
    >>> view = make_room_scene().views[0]
    >>> res = cluster_cloud(view.cloud())
    >>> res.clusters.shape == (view.labels.size,), bool(res.inliers.mean() > 0.95), res.n_clusters > 5
    (True, True, True)
    """
    from scipy.spatial import cKDTree

    from crossdomain.pipelines import _depthcam_kernels as K
    from crossdomain.refine.features import compute_features
    from crossdomain.refine.merge import merge_small_segments
    from crossdomain.refine.neighbors import knn_graph, statistical_inliers

    if not isinstance(cloud, PointCloud):
        raise ValidationError(f"cloud: expected a PointCloud, got {type(cloud).__name__}")
    if not isinstance(config, DepthCamConfig):
        raise ValidationError(f"config: expected a DepthCamConfig, got {type(config).__name__}")
    n = len(cloud)
    if n < config.sor_k:
        raise ValidationError(f"cloud: expected at least sor_k = {config.sor_k} points, got {n}")
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    xyz = cloud.xyz
    depth = xyz[:, 2] if cam_from_cloud is None else cam_from_cloud.apply(xyz)[:, 2]
    if (depth <= 0).any():
        raise ValidationError(f"cloud: {(depth <= 0).sum():,} points are on or behind the camera plane (depth <= 0)")
    colors = cloud.fields.get("colors")

    # 1. statistical outlier removal
    grid = None
    if config.neighbors != "knn" and "row" in cloud.fields and "col" in cloud.fields:
        grid = _pixel_grid(np.asarray(cloud.fields["row"]), np.asarray(cloud.fields["col"]), image_shape)
    if config.neighbors == "organized" and grid is None:
        raise ValidationError("cloud: neighbors='organized' needs row / col fields with one point per pixel")
    if grid is not None:
        mean = np.empty(n)
        K.window_knn_mean(grid, xyz, window_offsets(config.sor_window_px), config.sor_k - 1, mean)
        inliers = _statistical_rule(mean, config.sor_std_ratio)
    else:
        inliers = statistical_inliers(knn_graph(xyz, k=config.sor_k), std_ratio=config.sor_std_ratio)
    timings["outlier_removal"] = time.perf_counter() - t0

    # 2. voxel grid
    t = time.perf_counter()
    kept = np.flatnonzero(inliers)
    voxel_kept, n_vox = voxelize(xyz[kept], config.voxel_size_m)
    if n_vox < config.graph_k:
        raise ValidationError(f"cloud: {n_vox} voxels of {config.voxel_size_m} m after outlier removal; "
                              f"expected at least graph_k = {config.graph_k}")
    centroids, vdepth, vcolor, counts = K.voxel_means(kept, voxel_kept, n_vox, xyz, np.ascontiguousarray(depth),
                                                      np.zeros((0, 3), np.uint8) if colors is None else colors)
    if colors is None:
        vcolor = None
    timings["voxel_grid"] = time.perf_counter() - t

    # 3-4. graph, normalised density, seeds
    t = time.perf_counter()
    graph = knn_graph(centroids, k=config.graph_k)
    feats = compute_features(centroids, graph=graph)
    density = normalised_density(counts, vdepth)
    log_rho = np.log(np.maximum(density, 1e-6))
    seed_colors = np.zeros((n_vox, 1)) if vcolor is None else np.ascontiguousarray(vcolor)
    normals = np.ascontiguousarray(np.nan_to_num(feats["normals"].astype(np.float64)))
    cost = np.empty(graph.n_edges)
    contrast = np.empty(n_vox)
    K.edge_costs(graph.indptr, graph.indices, graph.distances, seed_colors, normals, log_rho,
                 float(config.voxel_size_m), float(config.max_step_m), float(config.color_weight),
                 float(config.density_weight), float(config.normal_weight), cost, contrast)
    scores = seed_scores(feats["surface_variation"].astype(np.float64), contrast, density)
    seeds = select_seeds(centroids, scores, density >= config.min_seed_density, config.seed_spacing_m)
    timings["features_seeds"] = time.perf_counter() - t

    # 5. growth with the depth (and colour) cut
    t = time.perf_counter()
    candidates = np.lexsort((np.arange(n_vox), -scores)).astype(np.int64)
    grown, seed_nodes = K.grow(graph.indptr, graph.indices, cost, vdepth, seed_colors, seeds,
                               candidates, float(config.depth_threshold_m), float(config.color_threshold))
    timings["growth"] = time.perf_counter() - t

    # 6-7. merge small segments, CRF smoothing
    t = time.perf_counter()
    merged = grown.astype(np.int32)
    if config.min_segment_voxels > 1:
        merged = merge_small_segments(grown, graph, min_size=config.min_segment_voxels)
    merged = _compact(merged)
    timings["merge"] = time.perf_counter() - t
    t = time.perf_counter()
    smoothed = _compact(crf_smooth_segments(merged, graph, pairwise_weight=config.crf_pairwise_weight,
                                            iterations=config.crf_iterations,
                                            unary_smoothing=config.crf_unary_smoothing, voxel_colors=vcolor,
                                            color_sigma=config.color_threshold / 2))
    timings["crf"] = time.perf_counter() - t

    # 8. back to every point
    t = time.perf_counter()
    voxel_of_point = np.full(n, -1, np.int64)
    voxel_of_point[kept] = voxel_kept
    clusters = np.full(n, -1, np.int32)
    clusters[kept] = smoothed[voxel_kept]
    outliers = np.flatnonzero(~inliers)
    if config.label_outliers and outliers.size:
        _, nearest = cKDTree(centroids).query(xyz[outliers], k=1, workers=-1)
        clusters[outliers] = smoothed[nearest]
    timings["labels_back"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0
    return DepthCamResult(clusters=clusters, inliers=inliers, voxel_of_point=voxel_of_point, voxel_centroids=centroids,
                          voxel_segments={"grown": grown.astype(np.int32), "merged": merged, "smoothed": smoothed},
                          seeds=seed_nodes, timings=timings)


def evaluate_clusters(clusters: Any, truth: Any, *, num_classes: int, class_names: Any = None,
                      instances: Any = None) -> dict:
    """Score a clustering against ground truth by majority vote per cluster (evaluation only).

    Parameters
    ----------
    clusters : (N,) int cluster ids, -1 none.
    truth : (N,) int true classes 0..C-1, -1 not evaluated.
    num_classes : C.
    class_names : names of the C classes for the per-class scores.
    instances : (N,) int true object ids; the clustering scores compare against them when given
        (else against ``truth``).

    Returns
    -------
    dict with ``oa``, ``mca``, ``miou``, ``per_class`` (of :func:`crossdomain.metrics.segmentation_scores`
    for the majority-vote classes), ``clustering`` (NMI, AMI, ARI, homogeneity, completeness,
    V-measure), ``n_clusters`` and ``predicted`` (N,) int64 majority-vote classes.

    Examples
    --------
    >>> s = evaluate_clusters([0, 0, 1, 1, 2], [1, 1, 0, 0, 1], num_classes=2)
    >>> s["oa"], s["miou"], s["n_clusters"]
    (1.0, 1.0, 3)
    """
    from crossdomain.metrics import clustering_scores, majority_class_per_cluster, segmentation_scores

    predicted = majority_class_per_cluster(clusters, truth)
    scores = segmentation_scores(predicted, truth, num_classes=num_classes, class_names=class_names)
    reference = truth if instances is None else instances
    c = np.asarray(clusters)
    return {
        "oa": scores["oa"], "mca": scores["mca"], "miou": scores["miou"], "per_class": scores["per_class"],
        "clustering": clustering_scores(c, reference),
        "n_clusters": int(np.unique(c[c >= 0]).size),
        "predicted": predicted,
    }

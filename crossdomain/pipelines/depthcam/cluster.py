"""Depth-camera clustering: unsupervised segments of an RGB-D cloud, scored by majority vote.

The method of "Three-dimensional point cloud segmentation algorithm based on depth camera for
large size model point cloud unsupervised class segmentation", made concrete:

0. **Occlusion completion** (frames only, :func:`cluster_frame`): small gaps of the depth image
   are filled, across a dropout inside one surface by inpainting, at an occlusion edge with the
   farther surface continuing behind the occluder
   (:func:`~crossdomain.pipelines.depthcam.stages.complete_depth`). The paper says only that
   "immediate, detectable gaps" are reconstructed; this is our reading.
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
   a seed of its own at first. **Self-supervised pre-training** (``edge_cost="self_supervised"``,
   off by default): the hand-weighted edge cost is replaced by a boundary probability learnt
   without labels from the cloud's own edges, or from other clouds (``edge_model``); see
   :mod:`crossdomain.pipelines.depthcam.pretrain` for the reading. On three views of the
   synthetic room it changes nothing that matters (mean ARI 0.412 either way; the cuts and the
   seed spacing decide the segments), so the default keeps the cheaper weighted cost.
   The paper's sweeps "until no point changes its segment" converge to the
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

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.core.rigid import Rigid3
from crossdomain.pipelines.depthcam.stages import (_compact, _image_shape, _statistical_rule,
                                                  _window_mean_distance, colour_segments, complete_depth, crf_smooth_segments,
                                                  normalised_density, organized_statistical_inliers, seed_scores,
                                                  select_seeds, voxelize, window_offsets)
from crossdomain.io.config import ConfigFile

__all__ = ["DepthCamConfig", "DepthCamResult", "NEIGHBOR_MODES", "cluster_cloud", "cluster_frame", "colour_segments",
           "complete_depth", "cube_clusters",
           "crf_smooth_segments", "evaluate_clusters", "normalised_density", "organized_statistical_inliers",
           "seed_scores", "select_seeds", "voxelize", "window_offsets"]

NEIGHBOR_MODES = ("auto", "organized", "knn")


@dataclass(frozen=True)
class DepthCamConfig(ConfigFile):
    """Settings of the depth-camera clustering (serialisable to YAML/JSON).

    The paper tunes its thresholds on a validation set and prints none; these defaults are
    ours, chosen on three views of the synthetic room (:mod:`crossdomain.synthetic.room`) so
    that the method beats the 1 m cube baseline on ARI and completeness as well as on mIoU
    (``benchmarks/depthcam.py`` prints both), and checked to run sensibly on the Redwood frames
    of Open3D's test data (no ground truth there).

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
    edge_cost : ``"weighted"`` (the colour / density / normal weights above) or
        ``"self_supervised"`` (:mod:`~crossdomain.pipelines.depthcam.pretrain`).
    boundary_weight : self-supervised cost ``D (1 + boundary_weight P(boundary))``.
    completion_max_hole_px, completion_max_step_m : occlusion completion of a frame's depth
        image (:func:`cluster_frame`, :func:`~crossdomain.pipelines.depthcam.stages.complete_depth`):
        largest gap filled, largest depth spread of a gap's ring within one surface; 0 pixels
        turns it off. Clouds given to :func:`cluster_cloud` are used as they are.

    Examples
    --------
    >>> DepthCamConfig(voxel_size_m=0.05).depth_threshold_m
    0.5
    >>> DepthCamConfig(edge_cost="learnt")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: edge_cost: expected 'weighted' or 'self_supervised', got 'learnt'
    """

    sor_k: int = 9
    sor_std_ratio: float = 2.0
    sor_window_px: int = 2
    neighbors: str = "auto"
    voxel_size_m: float = 0.03
    graph_k: int = 10
    max_step_m: float = 0.09
    seed_spacing_m: float = 2.5
    min_seed_density: float = 0.1
    depth_threshold_m: float = 0.5
    color_weight: float = 2.0
    density_weight: float = 0.5
    normal_weight: float = 2.0
    color_threshold: float = 0.2
    min_segment_voxels: int = 25
    crf_pairwise_weight: float = 1.0
    crf_iterations: int = 2
    crf_unary_smoothing: float = 0.1
    label_outliers: bool = True
    completion_max_hole_px: int = 400
    completion_max_step_m: float = 0.1
    edge_cost: str = "weighted"
    boundary_weight: float = 8.0

    def __post_init__(self) -> None:
        for name in ("sor_k", "graph_k"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 2:
                raise ValidationError(f"{name}: expected an integer >= 2, got {v!r}")
        for name in ("sor_window_px", "min_segment_voxels", "crf_iterations", "completion_max_hole_px"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ValidationError(f"{name}: expected an integer >= 0, got {v!r}")
        for name in ("voxel_size_m", "max_step_m", "seed_spacing_m", "depth_threshold_m", "color_threshold",
                     "crf_unary_smoothing", "completion_max_step_m"):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.number)) or not v > 0:
                raise ValidationError(f"{name}: expected a value > 0, got {v!r}")
        for name in ("sor_std_ratio", "min_seed_density", "color_weight", "density_weight", "normal_weight",
                     "crf_pairwise_weight", "boundary_weight"):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.number)) or not np.isfinite(v) or v < 0:
                raise ValidationError(f"{name}: expected a finite value >= 0, got {v!r}")
        if self.edge_cost not in ("weighted", "self_supervised"):
            raise ValidationError(f"edge_cost: expected 'weighted' or 'self_supervised', got {self.edge_cost!r}")
        if self.neighbors not in NEIGHBOR_MODES:
            raise ValidationError(f"neighbors: expected one of {NEIGHBOR_MODES}, got {self.neighbors!r}")
        if self.neighbors == "organized" and (2 * self.sor_window_px + 1) ** 2 <= self.sor_k - 1:
            raise ValidationError(f"sor_window_px: a {2 * self.sor_window_px + 1}-pixel window holds fewer than "
                                  f"sor_k - 1 = {self.sor_k - 1} neighbours")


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
    edge_model : the self-supervised edge model used (``edge_cost="self_supervised"``), None
        otherwise; pass it as ``edge_model`` to segment other clouds with it.

    Examples
    --------
    A red and a blue patch 10 cm apart, 800 points at random on the plane z = 1 m:

    >>> rng = np.random.default_rng(0)
    >>> xy = rng.uniform(0, 0.6, (800, 2))
    >>> red = xy[:, 0] < 0.3
    >>> xy[~red, 0] += 0.1
    >>> colors = np.where(red[:, None], [200, 30, 30], [30, 30, 200]).astype(np.uint8)
    >>> cloud = PointCloud(np.c_[xy, np.ones(800)], {"colors": colors})
    >>> config = DepthCamConfig(voxel_size_m=0.05, max_step_m=0.15, seed_spacing_m=1.0, min_segment_voxels=3)
    >>> res = cluster_cloud(cloud, config=config)
    >>> res.n_clusters, np.unique(res.clusters[red]).tolist(), np.unique(res.clusters[~red]).tolist()
    (2, [1], [0])
    >>> res.voxel_centroids.shape[1], sorted(res.voxel_segments), res.edge_model is None
    (3, ['grown', 'merged', 'smoothed'], True)
    """

    clusters: np.ndarray
    inliers: np.ndarray
    voxel_of_point: np.ndarray
    voxel_centroids: np.ndarray
    voxel_segments: dict[str, np.ndarray]
    seeds: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)
    edge_model: Any = None

    @property
    def n_clusters(self) -> int:
        return int(self.clusters.max()) + 1 if self.clusters.size and self.clusters.max() >= 0 else 0


# the pipeline ------------------------------------------------------------------------------------
def cluster_cloud(cloud: PointCloud, *, config: DepthCamConfig = DepthCamConfig(), cam_from_cloud: Rigid3 | None = None,
                  image_shape: tuple[int, int] | None = None, edge_model: Any = None) -> DepthCamResult:
    """Segment an RGB-D cloud (module docstring, steps 1-8).

    Parameters
    ----------
    cloud : N points in metres; ``colors`` (N, 3) uint8 used when present; ``row`` / ``col``
        (N,) int pixel fields make it organised (``RGBDFrame.to_cloud()`` gives both).
    config : DepthCamConfig.
    cam_from_cloud : pose of the depth camera; depth is the camera-frame z. Identity (the
        cloud is in the camera frame) when None.
    image_shape : (H, W) of an organised cloud's image (largest row / col + 1 when None).
    edge_model : a pre-trained :class:`~crossdomain.pipelines.depthcam.pretrain.EdgeModel`
        (:func:`pretrain_edge_model`) for the growth cost; with ``edge_cost="self_supervised"``
        and none given, one is fitted to this cloud's own edges.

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
    from crossdomain.pipelines.depthcam import _kernels as K
    from crossdomain.refine.merge import merge_small_segments

    points_in_cam = _check_cluster_inputs(cloud, config, cam_from_cloud)
    n, xyz, depth = len(cloud), cloud.xyz, points_in_cam[:, 2]
    colors = cloud.fields.get("colors")
    timings: dict[str, float] = {}
    t0 = t = time.perf_counter()
    inliers = _outlier_removal(cloud, points_in_cam, config, image_shape)                      # 1
    timings["outlier_removal"] = time.perf_counter() - t
    t = time.perf_counter()
    kept, voxel_kept, centroids, vdepth, vcolor, counts = _voxel_grid(xyz, depth, colors, inliers, config)  # 2
    timings["voxel_grid"] = time.perf_counter() - t
    t = time.perf_counter()
    graph, cost, scores, seeds, model, seed_colors = _growth_inputs(centroids, vdepth, vcolor, counts, config,
                                                                    edge_model)                # 3-4
    timings["features_seeds"] = time.perf_counter() - t

    # 5. growth with the depth (and colour) cut
    t = time.perf_counter()
    n_vox = len(centroids)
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
    clusters = _labels_back(xyz, inliers, kept, voxel_kept, centroids, smoothed, config.label_outliers)
    timings["labels_back"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0
    return DepthCamResult(clusters=clusters, inliers=inliers, voxel_of_point=voxel_of_point, voxel_centroids=centroids,
                          voxel_segments={"grown": grown.astype(np.int32), "merged": merged, "smoothed": smoothed},
                          seeds=seed_nodes, timings=timings, edge_model=model)


def _check_cluster_inputs(cloud: Any, config: Any, cam_from_cloud: Rigid3 | None) -> np.ndarray:
    """``points_in_cam`` (N, 3) after the boundary checks of :func:`cluster_cloud`."""
    if not isinstance(cloud, PointCloud):
        raise ValidationError(f"cloud: expected a PointCloud, got {type(cloud).__name__}")
    if not isinstance(config, DepthCamConfig):
        raise ValidationError(f"config: expected a DepthCamConfig, got {type(config).__name__}")
    if len(cloud) < config.sor_k:
        raise ValidationError(f"cloud: expected at least sor_k = {config.sor_k} points, got {len(cloud)}")
    points_in_cam = cloud.xyz if cam_from_cloud is None else cam_from_cloud.apply(cloud.xyz)
    depth = points_in_cam[:, 2]
    if (depth <= 0).any():
        raise ValidationError(f"cloud: {(depth <= 0).sum():,} points are on or behind the camera plane (depth <= 0)")
    return points_in_cam


def _outlier_removal(cloud: PointCloud, points_in_cam: np.ndarray, config: DepthCamConfig,
                     image_shape: tuple[int, int] | None) -> np.ndarray:
    """Step 1: (N,) bool inliers of the statistical outlier rule (image windows when organised)."""
    from crossdomain.refine.neighbors import knn_graph, statistical_inliers

    shape = None
    if config.neighbors != "knn" and "row" in cloud.fields and "col" in cloud.fields:
        rows, cols = np.asarray(cloud.fields["row"]), np.asarray(cloud.fields["col"])
        shape = _image_shape(rows, cols, image_shape)
    if config.neighbors == "organized" and shape is None:
        raise ValidationError("cloud: neighbors='organized' needs row / col fields with one point per pixel")
    if shape is not None:
        mean = _window_mean_distance(points_in_cam, rows, cols, shape, config.sor_k - 1, config.sor_window_px)
        return _statistical_rule(mean, config.sor_std_ratio)
    return statistical_inliers(knn_graph(cloud.xyz, k=config.sor_k), std_ratio=config.sor_std_ratio)


def _voxel_grid(xyz: np.ndarray, depth: np.ndarray, colors: np.ndarray | None, inliers: np.ndarray,
                config: DepthCamConfig) -> tuple:
    """Step 2: ``(kept, voxel_kept, centroids, depth, colors or None, counts)`` of the inliers' voxels."""
    from crossdomain.pipelines.depthcam import _kernels as K

    kept = np.flatnonzero(inliers)
    voxel_kept, n_vox = voxelize(xyz[kept], config.voxel_size_m)
    if n_vox < config.graph_k:
        raise ValidationError(f"cloud: {n_vox} voxels of {config.voxel_size_m} m after outlier removal; "
                              f"expected at least graph_k = {config.graph_k}")
    centroids, vdepth, vcolor, counts = K.voxel_means(kept, voxel_kept, n_vox, xyz, np.ascontiguousarray(depth),
                                                      np.zeros((0, 3), np.uint8) if colors is None else colors)
    return kept, voxel_kept, centroids, vdepth, None if colors is None else vcolor, counts


def _growth_inputs(centroids: np.ndarray, vdepth: np.ndarray, vcolor: np.ndarray | None, counts: np.ndarray,
                   config: DepthCamConfig, edge_model: Any) -> tuple:
    """Steps 3-4: the voxel graph, its edge costs, seed scores and seeds.

    Returns ``(graph, cost, scores, seeds, edge model or None, seed colours)``."""
    from crossdomain.pipelines.depthcam import _kernels as K
    from crossdomain.refine.features import compute_features
    from crossdomain.refine.neighbors import knn_graph

    n_vox = len(centroids)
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
    model = None
    if config.edge_cost == "self_supervised" or edge_model is not None:
        from crossdomain.pipelines.depthcam.pretrain import edge_differences, fit_edge_model

        diff, usable = edge_differences(graph, seed_colors if vcolor is not None else np.zeros((n_vox, 3)),
                                        normals, log_rho, max_step_m=config.max_step_m)
        model = edge_model if edge_model is not None else fit_edge_model([diff[usable]])
        p_boundary = np.zeros(graph.n_edges)
        p_boundary[usable] = model.boundary_probability(diff[usable])
        cost = np.where(usable, graph.distances / config.voxel_size_m * (1.0 + config.boundary_weight * p_boundary),
                        np.inf)
    scores = seed_scores(feats["surface_variation"].astype(np.float64), contrast, density)
    seeds = select_seeds(centroids, scores, density >= config.min_seed_density, config.seed_spacing_m)
    return graph, cost, scores, seeds, model, seed_colors


def _labels_back(xyz: np.ndarray, inliers: np.ndarray, kept: np.ndarray, voxel_kept: np.ndarray,
                 centroids: np.ndarray, voxel_segments: np.ndarray, label_outliers: bool) -> np.ndarray:
    """Step 8: (N,) int32 cluster of every point; outliers take their nearest voxel's when asked, else -1."""
    from scipy.spatial import cKDTree

    clusters = np.full(len(xyz), -1, np.int32)
    clusters[kept] = voxel_segments[voxel_kept]
    outliers = np.flatnonzero(~inliers)
    if label_outliers and outliers.size:
        _, nearest = cKDTree(centroids).query(xyz[outliers], k=1, workers=-1)
        clusters[outliers] = voxel_segments[nearest]
    return clusters


def cluster_frame(frame: Any, *, config: DepthCamConfig = DepthCamConfig()) -> tuple[PointCloud, DepthCamResult]:
    """Occlusion completion of an RGB-D frame, then :func:`cluster_cloud` on its pixels.

    Parameters
    ----------
    frame : :class:`~crossdomain.io.rgbd.RGBDFrame`.
    config : DepthCamConfig (``completion_*`` for the completion).

    Returns
    -------
    cloud : the completed frame's valid pixels (camera frame; ``colors``, ``row``, ``col`` and
        ``completed`` (N,) bool, True for pixels the completion filled).
    result : DepthCamResult aligned with ``cloud``.

    Examples
    --------
    >>> from crossdomain.synthetic.room import make_room_scene
    >>> frame = make_room_scene().views[0].frame
    >>> frame.depth[50:54, 70:74] = 0                # a dropout in the frame
    >>> cloud, res = cluster_frame(frame)
    >>> int(cloud.fields["completed"].sum()), len(cloud) == frame.depth.size, res.n_clusters > 5
    (16, True, True)
    """
    from crossdomain.io.rgbd import RGBDFrame
    from crossdomain.pipelines.depthcam.stages import complete_depth

    if not isinstance(frame, RGBDFrame):
        raise ValidationError(f"frame: expected an RGBDFrame, got {type(frame).__name__}")
    depth, color, filled = complete_depth(frame.depth, frame.color if frame.registered else None,
                                          max_hole_px=config.completion_max_hole_px,
                                          max_depth_step_m=config.completion_max_step_m)
    done = RGBDFrame(frame.color if color is None else color, depth, frame.camera, registered=frame.registered)
    cloud = done.to_cloud()
    cloud.set_field("completed", filled[cloud.fields["row"], cloud.fields["col"]])
    shape = (frame.camera.height, frame.camera.width)
    return cloud, cluster_cloud(cloud, config=config, image_shape=shape)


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
    V-measure; -1 points are scored as singletons), ``ari`` and ``completeness`` (the same,
    at the top level), ``n_clusters``, ``clusters_per_object`` {object id: clusters holding at
    least 5 % of its points} (of ``instances``, else of the classes) and ``predicted`` (N,)
    int64 majority-vote classes.

    OA / MCA / mIoU by majority vote reward over-segmentation (a cluster per point scores 1.0):
    read them with ARI, completeness and the cluster counts, and against
    :func:`cube_clusters`, the 1 m cube baseline.

    Examples
    --------
    >>> s = evaluate_clusters([0, 0, 1, 1, 2], [1, 1, 0, 0, 1], num_classes=2)
    >>> s["oa"], s["miou"], s["n_clusters"], s["clusters_per_object"]
    (1.0, 1.0, 3, {0: 1, 1: 2})
    """
    from crossdomain.metrics import clustering_scores, majority_class_per_cluster, segmentation_scores

    predicted = majority_class_per_cluster(clusters, truth)
    scores = segmentation_scores(predicted, truth, num_classes=num_classes, class_names=class_names)
    reference = truth if instances is None else instances
    c = np.asarray(clusters)
    ref = np.asarray(reference)
    clustering = clustering_scores(c, reference)
    per_object = {}
    for obj in np.unique(ref[ref >= 0]).tolist():
        mine = c[(ref == obj) & (c >= 0)]
        counts = np.unique(mine, return_counts=True)[1]
        per_object[int(obj)] = int((counts >= 0.05 * (ref == obj).sum()).sum())
    return {
        "oa": scores["oa"], "mca": scores["mca"], "miou": scores["miou"], "per_class": scores["per_class"],
        "clustering": clustering, "ari": clustering["ari"], "completeness": clustering["completeness"],
        "n_clusters": int(np.unique(c[c >= 0]).size), "clusters_per_object": per_object,
        "predicted": predicted,
    }


def cube_clusters(xyz: Any, *, size_m: float = 1.0) -> np.ndarray:
    """The baseline: (N,) int32 cluster = the cube of side ``size_m`` a point falls in.

    No algorithm at all; a clustering method should beat it on ARI and completeness, not only on
    majority-vote OA / mIoU (which any fine partition scores well on).

    Examples
    --------
    >>> cube_clusters(np.array([[0.1, 0, 0], [0.9, 0, 0], [1.2, 0, 0]])).tolist()
    [0, 0, 1]
    """
    ids, _ = voxelize(np.asarray(xyz, dtype=np.float64), size_m)
    return ids.astype(np.int32)

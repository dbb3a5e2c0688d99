"""Instance masks lifted to points and merged across views.

Each view's instance masks become a per-pixel instance image (where masks overlap, the
higher-scoring instance wins) and are looked up at the points the view sees, exactly like
semantic labels (:func:`~crossdomain.transfer.visibility.view_votes`). Every (view, instance)
pair then covers a set of points. The merge rule: two instances of **the same class** from
different views are one object when their point sets overlap with an intersection over union of
at least ``min_iou`` (default 0.25); objects are the connected components of that relation. A point
takes the object that most of its views assign it to (ties: the smaller object id), and -1 when
no view put it in an instance.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.segmentation import Segmentation
from crossdomain.transfer.visibility import view_votes


@dataclass(eq=False)
class InstanceResult:
    """instance (N,) int32 object id per point (-1: none), instance_class (K,) int32 class of each
    object, instance_score (K,) float32 mean detector score of its masks.

    Examples
    --------
    >>> r = InstanceResult(np.array([0, 0, -1], np.int32), np.array([3], np.int32), np.array([0.9], np.float32))
    >>> r.instance_class[r.instance[:2]].tolist(), float(r.instance_score[0]) > 0.5
    ([3, 3], True)
    """

    instance: np.ndarray
    instance_class: np.ndarray
    instance_score: np.ndarray


def instance_image(seg: Segmentation, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) int32 index into ``seg.instances``, -1 where no mask; higher scores win overlaps.

    Examples
    --------
    >>> from crossdomain.core.segmentation import InstanceMask
    >>> left = np.zeros((3, 4), bool); left[:, :2] = True
    >>> mid = np.zeros((3, 4), bool); mid[:, 1:3] = True
    >>> seg = Segmentation(labels=np.ones((3, 4), np.int32),
    ...                    instances=[InstanceMask(left, 1, 0.9), InstanceMask(mid, 1, 0.6)])
    >>> instance_image(seg, (3, 4))[0].tolist()   # column 1: both masks, the 0.9 one wins
    [0, 0, 1, -1]
    """
    out = np.full(shape, -1, np.int32)
    best = np.full(shape, -np.inf, np.float32)
    for k, inst in enumerate(seg.instances):
        m = np.asarray(inst.mask, dtype=bool)
        if m.shape != tuple(shape):
            raise ValidationError(f"instance mask {k}: shape {m.shape}, expected {tuple(shape)}")
        take = m & (inst.score > best)
        out[take] = k
        best[take] = inst.score
    return out


@dataclass(frozen=True)
class LiftedInstances:
    """The instances of one view at the points it sees: point_index (M,), local instance id (M,)
    into ``classes`` / ``scores`` (K,) of that view.

    Examples
    --------
    >>> li = LiftedInstances(np.array([0, 1, 2]), np.array([0, 0, 1]), np.array([1, 1], np.int32),
    ...                      np.array([0.9, 0.6], np.float32))
    >>> li.classes[li.local_id].tolist()     # class of the instance each point is in
    [1, 1, 1]
    """

    point_index: np.ndarray
    local_id: np.ndarray
    classes: np.ndarray
    scores: np.ndarray


def lift_instances(view: Any, seg: Segmentation, points_in_world: np.ndarray, *, radius_px: int | None = None,
                   normals: np.ndarray | None = None, abs_tol_m: float = 0.02, rel_tol: float = 0.005,
                   visibility: str = "zbuffer", observed: np.ndarray | None = None) -> LiftedInstances:
    """Look one view's instance image up at the points the view sees (same visibility as labels).

    Examples
    --------
    A 2 x 1 px view with one instance mask over its right pixel; point 2 is hidden behind point 1:

    >>> from crossdomain.core import PinholeCamera, Rigid3
    >>> from crossdomain.core.segmentation import InstanceMask
    >>> from crossdomain.io.cameras import RigView
    >>> view = RigView("b.png", PinholeCamera(width=2, height=1, fx=1.0, fy=1.0, cx=0.5, cy=0.0), Rigid3.identity())
    >>> seg = Segmentation(labels=[[0, 1]], instances=[InstanceMask(np.array([[False, True]]), label=1, score=0.8)])
    >>> xyz = np.array([[-0.5, 0.0, 1.0], [0.5, 0.0, 1.0], [1.5, 0.0, 3.0]])
    >>> li = lift_instances(view, seg, xyz, radius_px=0)
    >>> li.point_index.tolist(), li.local_id.tolist(), li.classes.tolist()
    ([1], [0], [1])
    """
    shape = (view.camera.height, view.camera.width)
    vv = view_votes(view.camera, view.cam_from_world, points_in_world, instance_image(seg, shape),
                    radius_px=radius_px, normals=normals, abs_tol_m=abs_tol_m, rel_tol=rel_tol,
                    visibility=visibility, observed=observed)
    hit = vv.labels >= 0
    return LiftedInstances(vv.point_index[hit], vv.labels[hit].astype(np.int64),
                           np.array([int(i.label) for i in seg.instances], np.int32),
                           np.array([float(i.score) for i in seg.instances], np.float32))


def merge_instances(num_points: int, views: Sequence[Any], segmentations: Mapping[str, Segmentation],
                    points_in_world: np.ndarray, *, min_iou: float = 0.25, radius_px: int | None = None,
                    normals: np.ndarray | None = None,
                    abs_tol_m: float = 0.02, rel_tol: float = 0.005) -> InstanceResult:
    """Per-point object ids from the instance masks of several views (rule in the module docstring).

    Parameters
    ----------
    num_points : N.
    views : objects with ``name``, ``camera``, ``cam_from_world``.
    segmentations : view name -> Segmentation with ``instances``.
    points_in_world : (N, 3) float64.
    min_iou : overlap two same-class instances need to be merged, in (0, 1].

    Examples
    --------
    View ``a`` splits the points in two instances of class 1, view ``b`` sees one covering both;
    ``b``'s instance overlaps each of ``a``'s enough, so all three are one object:

    >>> from crossdomain.core import PinholeCamera, Rigid3
    >>> from crossdomain.core.segmentation import InstanceMask
    >>> from crossdomain.io.cameras import RigView
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> rows, cols = np.mgrid[0:3, 0:4]
    >>> points = np.c_[cols.ravel() - 1.5, rows.ravel() - 1.0, np.full(12, 2.0)]   # one per pixel, 2 m ahead
    >>> left = np.zeros((3, 4), bool); left[:, :2] = True
    >>> mid = np.zeros((3, 4), bool); mid[:, 1:3] = True
    >>> seg = Segmentation(labels=np.ones((3, 4), np.int32),
    ...                    instances=[InstanceMask(left, 1, 0.9), InstanceMask(mid, 1, 0.6)])
    >>> views = [RigView("a.png", cam, Rigid3.identity()), RigView("b.png", cam, Rigid3.identity())]
    >>> seg_b = Segmentation(labels=np.ones((3, 4), np.int32), instances=[InstanceMask(left | mid, 1, 0.8)])
    >>> res = merge_instances(12, views, {"a.png": seg, "b.png": seg_b}, points, radius_px=0)
    >>> res.instance.reshape(3, 4)[0].tolist(), res.instance_class.tolist(), round(float(res.instance_score[0]), 3)
    ([0, 0, 0, -1], [1], 0.767)
    """
    if not 0 < min_iou <= 1:
        raise ValidationError(f"min_iou: expected a value in (0, 1], got {min_iou}")
    lifted = [lift_instances(v, segmentations[v.name], points_in_world, radius_px=radius_px,
                             normals=normals, abs_tol_m=abs_tol_m, rel_tol=rel_tol)
              for v in views if v.name in segmentations and segmentations[v.name].instances]
    return merge_lifted(num_points, lifted, min_iou=min_iou)


def merge_lifted(num_points: int, lifted: Sequence[LiftedInstances], *, min_iou: float = 0.25) -> InstanceResult:
    """Merge the lifted instances of several views into objects (rule in the module docstring).

    Examples
    --------
    Two views' instances of class 1 over points {0, 1, 2} and {1, 2, 3}: IoU 0.5.

    >>> def lifted(points, score):      # one instance of class 1 over ``points``
    ...     return LiftedInstances(np.array(points), np.zeros(3, np.int64), np.array([1], np.int32),
    ...                            np.array([score], np.float32))
    >>> a, b = lifted([0, 1, 2], 0.9), lifted([1, 2, 3], 0.7)
    >>> merge_lifted(5, [a, b]).instance.tolist()
    [0, 0, 0, 0, -1]
    >>> merge_lifted(5, [a, b], min_iou=0.6).instance.tolist()   # two objects; ties go to the smaller id
    [0, 0, 0, 1, -1]
    """
    from scipy.sparse import coo_matrix, csr_matrix
    from scipy.sparse.csgraph import connected_components

    if not 0 < min_iou <= 1:
        raise ValidationError(f"min_iou: expected a value in (0, 1], got {min_iou}")
    pts_idx, node_idx, node_class, node_score = [], [], [], []
    base = 0
    for li in lifted:
        pts_idx.append(li.point_index)
        node_idx.append(li.local_id + base)
        node_class.append(li.classes)
        node_score.append(li.scores)
        base += li.classes.size
    if base == 0:
        return InstanceResult(np.full(num_points, -1, np.int32), np.zeros(0, np.int32), np.zeros(0, np.float32))
    p = np.concatenate(pts_idx)
    q = np.concatenate(node_idx)
    k = base
    cls = np.concatenate(node_class)
    node_score = np.concatenate(node_score)
    membership = csr_matrix((np.ones(p.size, np.float32), (p, q)), shape=(num_points, k))
    inter = (membership.T @ membership).tocoo()
    sizes = np.asarray(membership.sum(axis=0)).ravel()
    iou = inter.data / (sizes[inter.row] + sizes[inter.col] - inter.data)
    keep = (inter.row != inter.col) & (iou >= min_iou) & (cls[inter.row] == cls[inter.col])
    graph = coo_matrix((np.ones(keep.sum()), (inter.row[keep], inter.col[keep])), shape=(k, k))
    ncomp, comp = connected_components(graph, directed=False)
    # drop objects that no point ended up in, renumber 0..K-1
    votes = csr_matrix((np.ones(p.size, np.float32), (p, comp[q])), shape=(num_points, ncomp))
    votes.sum_duplicates()
    vc = votes.tocoo()
    order = np.lexsort((vc.col, -vc.data, vc.row))  # per point: most votes first, then smaller id
    rows_sorted = vc.row[order]
    first = np.ones(order.size, bool)
    first[1:] = rows_sorted[1:] != rows_sorted[:-1]
    best = np.full(num_points, -1, np.int64)
    best[rows_sorted[first]] = vc.col[order][first]
    has = best >= 0
    instance = np.where(has, best, -1)
    used = np.unique(instance[instance >= 0])
    remap = np.full(ncomp, -1, np.int64)
    remap[used] = np.arange(used.size)
    instance = np.where(instance >= 0, remap[np.maximum(instance, 0)], -1).astype(np.int32)
    comp_class = np.zeros(ncomp, np.int32)
    comp_class[comp] = cls
    comp_score = np.bincount(comp, weights=np.asarray(node_score), minlength=ncomp) / np.bincount(comp, minlength=ncomp)
    return InstanceResult(instance=instance, instance_class=comp_class[used], instance_score=comp_score[used].astype(np.float32))

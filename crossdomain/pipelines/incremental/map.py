"""The running instance map (incremental instance segmentation, after the paper's Algorithm 1).

For every scan (points in the sensor frame, semantic labels, ``world_from_scan``):

1. **Crop** to +-``crop_m`` around the sensor in x, y and z of the scan frame (the paper's 15 m).
2. **Voxel hash**: each point falls in a voxel of ``voxel_size_m`` (the paper's 0.1 m). The
   first point of the scan in a voxel that the map does not hold yet is *new*; every other point
   is a duplicate and is dropped. So the map holds at most one point per voxel (the paper's
   0.1 m downsampling) and only the new points are processed.
3. **Neighbours** of each new point within ``radius_m`` among the map's and the new points, of
   its own class, from a spatial hash that the map keeps (cells of ``radius_m``, a chain of
   points per cell): a query costs the points near it, never the map's size.
4. **Normals** (PCA of those neighbourhoods, :func:`crossdomain.refine.compute_features`) of the
   new points and, as Algorithm 1 does, of their neighbours in the map, whose neighbourhoods
   the new points complete. A normal is *undefined* where fewer than 3 points or a linear
   neighbourhood (linearity above ``max_linearity``: a single scan line) leave it unknown.
5. **Class smoothing** (``join_rule="robust"``, before 3): a new point takes the most frequent
   class of its neighbours of any class unless its own holds a fifth of them
   (:data:`KEEP_CLASS_SHARE`); a point so changed links to its nearest neighbour only.
6. **Join or open**: a new point and a neighbour are linked when their classes match and their
   normals agree within ``normal_angle_deg`` (unoriented, ``|n_p . n_q| >= cos``), or one of
   the two normals is undefined. A group of linked new points joins the oldest instance of the
   map points it reaches; one that reaches none opens a new instance. With the robust rule an
   instance under ``min_instance_points`` reads -1 until it grows.
7. **Merge** (robust rule only; Algorithm 1 has none): when one group reaches map points of two
   or more instances (of its class, by construction), union-find keeps the oldest id and the
   merge is recorded in the scan's report. Map points keep the id they were given; ids resolve
   through the union-find when read.

Points labelled -1 (or with a class in ``ignore_labels``) are stored and deduplicated but get
no instance (-1). The paper gives no neighbour distance or normal threshold; the defaults
(0.5 m, 15 degrees) are ours, set on the synthetic VLP-16 corridor (docs/incremental.md).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.core.validation import as_points
from crossdomain.pipelines.incremental.config import (JOIN_RULES, KEEP_CLASS_SHARE, SMALL_POINTS,  # noqa: F401
                                                      IncrementalConfig, ScanReport)
from crossdomain.pipelines.incremental._hash import (VoxelTable, link_components, localise, neighbourhood_class, pack_cells,
                                                     radius_rows)

FORMAT_VERSION = 2


def _beyond_by_class(given: np.ndarray, inside: np.ndarray) -> tuple[tuple[int, int, int], ...]:
    """(class, points beyond the crop, points given) per class >= 0 of a scan's labels."""
    classes, total = np.unique(given[given >= 0], return_counts=True)
    kept = dict(zip(*np.unique(inside[inside >= 0], return_counts=True)))
    return tuple((int(c), int(n - kept.get(c, 0)), int(n)) for c, n in zip(classes, total))


def _single_threaded(fn, *args):
    """Run ``fn`` with numba's parallel kernels on one thread: a scan's arrays are small
    (thousands of rows), so thread wake-ups cost more than they save (60 ms against 300-500 ms
    per corridor scan on a busy 2-core machine, benchmarks/incremental.py)."""
    import numba
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return fn(*args)
    finally:
        numba.set_num_threads(threads)


class _Grow:
    """Columns of equal length with amortised O(1) appends (capacity doubling)."""

    def __init__(self, columns: dict[str, tuple[tuple[int, ...], Any, Any]]):
        self.n = 0
        self.cols = {k: np.full((16,) + shape, fill, dtype) for k, (shape, dtype, fill) in columns.items()}
        self.fill = {k: fill for k, (_, _, fill) in columns.items()}

    def reserve(self, extra: int) -> None:
        cap = next(iter(self.cols.values())).shape[0]
        if self.n + extra <= cap:
            return
        while cap < self.n + extra:
            cap *= 2
        for k, a in self.cols.items():
            b = np.full((cap,) + a.shape[1:], self.fill[k], a.dtype)
            b[:self.n] = a[:self.n]
            self.cols[k] = b

    def __getitem__(self, name: str) -> np.ndarray:
        return self.cols[name]

    def view(self, name: str) -> np.ndarray:
        return self.cols[name][:self.n]


_POINT_COLUMNS = {"xyz": ((3,), np.float64, 0.0), "labels": ((), np.int32, -1), "classes": ((), np.int32, -1),
                  "instance": ((), np.int32, -1),
                  "normals": ((3,), np.float32, np.nan), "scan": ((), np.int32, -1), "next": ((), np.int64, -1),
                  "slot": ((), np.int64, -1)}
_SAVED_POINT_COLUMNS = ("xyz", "labels", "classes", "instance", "normals", "scan")
_INSTANCE_COLUMNS = {"parent": ((), np.int64, -1), "label": ((), np.int32, -1), "count": ((), np.int64, 0),
                     "lo": ((3,), np.float64, np.inf), "hi": ((3,), np.float64, -np.inf),
                     "first": ((), np.int32, -1), "last": ((), np.int32, -1)}


class InstanceMap:
    """A map of labelled points with object instances, updated one registered scan at a time.

    Parameters
    ----------
    config : :class:`IncrementalConfig` (the paper's values by default).

    Examples
    --------
    >>> wall = np.stack(np.meshgrid(np.arange(0, 3, 0.1), [2.0], np.arange(0, 2, 0.1)), -1).reshape(-1, 3)
    >>> m = InstanceMap()
    >>> r = m.add_scan(wall, np.full(len(wall), 2), Rigid3.identity())
    >>> r.points_new, r.opened, len(m), int(m.instance_ids.max())
    (600, (0,), 600, 0)
    >>> m.add_scan(wall, np.full(len(wall), 2), Rigid3.identity()).points_new
    0
    """

    def __init__(self, config: IncrementalConfig = IncrementalConfig()):
        if not isinstance(config, IncrementalConfig):
            raise ValidationError(f"config: expected an IncrementalConfig, got {type(config).__name__}")
        self.config = config
        self.origin: np.ndarray | None = None
        self.scans = 0
        self.names: list[str] = []
        self._points = _Grow(_POINT_COLUMNS)
        self._instances = _Grow(_INSTANCE_COLUMNS)
        self._voxels = VoxelTable()
        self._cells = VoxelTable()
        self._updated = np.zeros(0, np.int64)

    @property
    def min_points(self) -> int:
        """Points an instance needs to be shown (``min_instance_points``; 1 with the paper's rule)."""
        return self.config.min_instance_points if self.config.join_rule == "robust" else 1

    # --- read access --------------------------------------------------------------------------
    def __len__(self) -> int:
        return self._points.n

    @property
    def points_in_world(self) -> np.ndarray:
        """(N, 3) float64 map points, world frame, metres (a copy)."""
        return self._points.view("xyz") + (self.origin if self.origin is not None else 0.0)

    @property
    def labels(self) -> np.ndarray:
        """(N,) int32 semantic labels (as given with the scan that added the point)."""
        return self._points.view("labels").copy()

    @property
    def classes(self) -> np.ndarray:
        """(N,) int32 classes the instance step used: the given labels smoothed over each point's
        neighbourhood (``join_rule="robust"``; the labels themselves with ``"paper"``). Every
        point of an instance has the instance's class."""
        return self._points.view("classes").copy()

    @property
    def instance_ids(self) -> np.ndarray:
        """(N,) int32 instance ids after all merges, -1 for none (also for the points of a group
        still under :attr:`min_points`, which keeps its id until it grows)."""
        raw = self._points.view("instance")
        out = np.full(raw.shape, -1, np.int32)
        has = raw >= 0
        out[has] = self._find(raw[has])
        if self.min_points > 1:
            out[has & (self._instances["count"][np.maximum(out, 0)] < self.min_points)] = -1
        return out

    @property
    def normals(self) -> np.ndarray:
        """(N, 3) float32 unit normals, NaN where undefined."""
        return self._points.view("normals").copy()

    @property
    def first_scan(self) -> np.ndarray:
        """(N,) int32 index of the scan that added each point."""
        return self._points.view("scan").copy()

    def instances(self) -> dict[str, np.ndarray]:
        """Per live instance: ``id``, ``label``, ``points``, ``bbox_min`` / ``bbox_max`` (K, 3)
        world metres, ``first_scan``, ``last_scan`` (scans that added points), by id."""
        t = self._instances
        ids = np.flatnonzero((t.view("parent") == np.arange(t.n)) & (t.view("count") >= self.min_points))
        shift = self.origin if self.origin is not None else np.zeros(3)
        return {"id": ids.astype(np.int64), "label": t.view("label")[ids].copy(), "points": t.view("count")[ids].copy(),
                "bbox_min": t.view("lo")[ids] + shift, "bbox_max": t.view("hi")[ids] + shift,
                "first_scan": t.view("first")[ids].copy(), "last_scan": t.view("last")[ids].copy()}

    def _find(self, ids: np.ndarray) -> np.ndarray:
        parent = self._instances["parent"]
        r = parent[ids]
        while True:
            up = parent[r]
            if np.array_equal(up, r):
                return r.astype(np.int32)
            r = up

    # --- the scan step ------------------------------------------------------------------------
    def add_scan(self, points_in_scan: Any, labels: Any, world_from_scan: Any, *, name: str = "") -> ScanReport:
        """Add one registered scan; returns what changed.

        Parameters
        ----------
        points_in_scan : (N, 3) float64, sensor frame, metres.
        labels : (N,) int semantic labels, -1 for unlabelled.
        world_from_scan : Rigid3 or (4, 4) / (3, 4) matrix, the scan's pose.
        name : recorded in the report and :attr:`names`.

        Raises
        ------
        ValidationError
            Wrong shapes, NaN coordinates, non-integer labels, a pose that is not rigid.
        """
        t0 = time.perf_counter()
        cfg = self.config
        points = as_points(points_in_scan, name="points_in_scan")
        lab = np.asarray(labels)
        if lab.shape != (len(points),) or not (np.issubdtype(lab.dtype, np.integer) or lab.size == 0):
            raise ValidationError(f"labels: expected ({len(points)},) integers like points_in_scan, got shape "
                                  f"{lab.shape} {lab.dtype}")
        lab = lab.astype(np.int32)
        if not isinstance(world_from_scan, Rigid3):
            world_from_scan = Rigid3.from_matrix(world_from_scan, name="world_from_scan")
        n_in = len(points)
        input_rows = np.arange(n_in)
        given = lab
        if cfg.crop_m is not None:
            inside = (np.abs(points) <= cfg.crop_m).all(axis=1)
            points, lab, input_rows = points[inside], lab[inside], input_rows[inside]
        beyond = _beyond_by_class(given, lab)
        n_crop = len(points)
        origin = world_from_scan.translation.copy() if self.origin is None else self.origin
        local = world_from_scan.apply(points) - origin if n_crop else np.zeros((0, 3))
        keys = pack_cells(local, np.zeros(3), cfg.voxel_size_m, "points_in_scan")
        self.origin = origin  # the first scan's sensor position, once its points fit the hash
        _, first = np.unique(keys, return_index=True)
        first.sort()
        fresh = first[self._voxels.get(keys[first]) < 0]
        scan = self.scans
        self.scans += 1
        self.names.append(str(name))
        self._updated = np.zeros(0, np.int64)
        if fresh.size == 0:
            return ScanReport(scan, str(name), n_in, n_crop, 0, 0, 0, 0, (), (), (), time.perf_counter() - t0,
                              **self._sizes(), beyond_by_class=beyond)
        # insert the new points
        p = self._points
        start, n_new = p.n, len(fresh)
        p.reserve(n_new)
        p.n += n_new
        rows_new = np.arange(start, start + n_new)
        p["xyz"][rows_new] = local[fresh]
        p["labels"][rows_new] = lab[fresh]
        p["classes"][rows_new] = lab[fresh]
        p["scan"][rows_new] = scan
        self._voxels.put(keys[fresh], rows_new)
        self._cells.push_chain(pack_cells(local[fresh], np.zeros(3), cfg.radius_m, "points_in_scan"), start, p["next"])
        report = _single_threaded(self._assign, rows_new, scan)
        return ScanReport(scan, str(name), n_in, n_crop, n_new, *report[:6], time.perf_counter() - t0,
                          new_rows=input_rows[fresh], **self._sizes(),
                          beyond_by_class=beyond)

    def _sizes(self) -> dict:
        """Instances shown, those under SMALL_POINTS points, the share of points in them and the
        points of groups still under min_points."""
        t = self._instances
        roots = (t.view("parent") == np.arange(t.n)) & (t.view("count") > 0)
        counts = t.view("count")[roots]
        shown = counts >= self.min_points
        small = shown & (counts < SMALL_POINTS)
        total = int(counts[shown].sum())
        return {"instances": int(shown.sum()), "small_instances": int(small.sum()),
                "small_share": float(counts[small].sum() / total) if total else 0.0,
                "pending": int(counts[~shown].sum())}

    def _active(self, classes: np.ndarray) -> np.ndarray:
        active = classes >= 0
        if self.config.ignore_labels:
            active &= ~np.isin(classes, self.config.ignore_labels)
        return active

    def _query(self, rows: np.ndarray, *, any_class: bool = False, by_distance: bool = True):
        c = self._cells
        return radius_rows(self._points["xyz"], self._points["classes"], self._points["next"], c.keys, c.vals, c.bits,
                           self.config.radius_m, self.config.radius_m, rows, any_class, by_distance)

    def _assign(self, rows_new: np.ndarray, scan: int):
        from crossdomain.refine.features import compute_features
        from crossdomain.refine.neighbors import NeighborGraph

        cfg = self.config
        p = self._points
        if cfg.join_rule == "robust":
            # the class of a new point: the most frequent among its neighbours of any class
            # (map points with their smoothed class, new points with the given one)
            ptr_t, idx_t, dist_t = self._query(rows_new, any_class=True, by_distance=False)
            p["classes"][rows_new] = neighbourhood_class(ptr_t, idx_t, p["classes"], p["labels"][rows_new],
                                                           KEEP_CLASS_SHARE)
        active = self._active(p["classes"][rows_new])
        rows_a = rows_new[active]
        n_a = len(rows_a)
        if cfg.join_rule == "robust":  # the same-class lists are those lists filtered, in their order
            owner = np.repeat(np.arange(len(rows_new)), np.diff(ptr_t))
            kept = active[owner] & (p["classes"][idx_t] == p["classes"][rows_new][owner])
            ptr_n = np.zeros(n_a + 1, np.int64)
            np.cumsum(np.bincount(owner[kept], minlength=len(rows_new))[active], out=ptr_n[1:])
            idx_n, dist_n = idx_t[kept], dist_t[kept]
        else:
            ptr_n, idx_n, dist_n = self._query(rows_a)
        # local numbering: the active new points, their map neighbours, then the points the
        # neighbours' rows reach (a scratch column maps map rows to local ids, reset at the end)
        slot = p["slot"]
        local_rows = np.empty(n_a + len(idx_n), np.int64)
        _, nl = localise(rows_a, slot, local_rows, 0)
        loc_n, nl = localise(idx_n, slot, local_rows, nl)
        n1 = nl
        neigh_loc = np.arange(n_a, n1)
        # Algorithm 1 recomputes the normals of the new points' neighbours; a neighbour whose
        # normal is defined already keeps it (the new points change it little), one whose
        # normal is undefined (a lone scan line) gets a new one from the completed neighbourhood
        redo_loc = neigh_loc[np.isnan(p["normals"][local_rows[neigh_loc], 0])]
        ptr_m, idx_m, dist_m = self._query(local_rows[redo_loc])
        local_rows = np.concatenate([local_rows[:nl], np.empty(len(idx_m), np.int64)])
        loc_m, nl = localise(idx_m, slot, local_rows, nl)
        local_rows = local_rows[:nl]
        slot[local_rows] = -1
        deg = np.zeros(nl, np.int64)
        deg[:n_a] = np.diff(ptr_n)
        deg[redo_loc] = np.diff(ptr_m)
        indptr = np.zeros(nl + 1, np.int64)
        np.cumsum(deg, out=indptr[1:])
        graph = NeighborGraph(indptr, np.concatenate([loc_n, loc_m]).astype(np.int32),
                              np.concatenate([dist_n, dist_m]), np.arange(nl, dtype=np.int64), radius_m=cfg.radius_m)
        feats = compute_features(p["xyz"][local_rows], graph=graph)
        pca_loc = np.concatenate([np.arange(n_a), redo_loc])
        normals = feats["normals"][pca_loc]
        defined = feats["valid"][pca_loc] & (feats["linearity"][pca_loc] <= cfg.max_linearity)
        normals[~defined] = np.nan
        p["normals"][local_rows[pca_loc]] = normals
        self._updated = local_rows[redo_loc]  # older points whose normals changed (for the journal)
        # links: from the rows of the new points only. A point whose class the smoothing changed
        # links to its nearest neighbour of that class alone (it joins a group, never bridges
        # two); the others link to each other
        r_loc = np.repeat(np.arange(n_a), np.diff(ptr_n))
        keep = r_loc != loc_n
        sure = p["classes"][local_rows] == p["labels"][local_rows]
        if not sure.all():
            both = keep & sure[r_loc] & sure[loc_n]
            lone = np.flatnonzero(keep & ~sure[r_loc] & sure[loc_n])
            lone = lone[np.lexsort((dist_n[lone], r_loc[lone]))]  # per point, nearest first
            _, nearest = np.unique(r_loc[lone], return_index=True)
            keep = both
            keep[lone[nearest]] = True
        comp, _ = link_components(nl, r_loc[keep], loc_n[keep], p["normals"][local_rows],
                                  float(np.cos(np.radians(cfg.normal_angle_deg))))
        return (n1 - n_a, nl, int(keep.sum())) + self._resolve(rows_a, local_rows, comp, n_a, scan)

    def _resolve(self, rows_a: np.ndarray, local_rows: np.ndarray, comp: np.ndarray, n_a: int, scan: int):
        """Join, merge or open instances for the groups (components) of the new points."""
        p, t = self._points, self._instances
        nl = len(local_rows)
        comp_new = comp[:n_a]
        of_new = np.zeros(nl, bool)
        of_new[comp_new] = True
        raw = p["instance"][local_rows[n_a:]]
        has = raw >= 0
        cm = comp[n_a:][has]
        sel = of_new[cm]
        cm = cm[sel].astype(np.int64)
        im = self._find(raw[has][sel]).astype(np.int64)
        code = np.unique(cm * (t.n + 1) + im)  # (component, instance) pairs, sorted
        pc, pi = code // (t.n + 1), code % (t.n + 1)
        starts = np.flatnonzero(np.r_[True, pc[1:] != pc[:-1]]) if len(pc) else np.zeros(0, np.int64)
        target = np.full(nl, -1, np.int64)
        target[pc[starts]] = pi[starts]  # the smallest (oldest) id of each group
        merges: list[tuple[int, int]] = []
        sizes = np.diff(np.r_[starts, len(pc)])
        if self.config.join_rule == "robust":  # the paper's rule never merges: a group joins the oldest
            for s, size in zip(starts[sizes > 1], sizes[sizes > 1]):
                ids = np.unique(self._find(pi[s:s + size]))  # merges earlier in this scan resolved
                for other in ids[1:]:
                    self._merge(int(ids[0]), int(other))
                    merges.append((int(ids[0]), int(other)))
        joined = np.unique(self._find(pi[starts])) if len(starts) else np.zeros(0, np.int32)
        comps, first = np.unique(comp_new, return_index=True)
        fresh = target[comps] < 0
        opened = np.arange(t.n, t.n + int(fresh.sum()), dtype=np.int64)
        if len(opened):
            t.reserve(len(opened))
            t.n += len(opened)
            t["parent"][opened] = opened
            t["label"][opened] = p["classes"][rows_a[first[fresh]]]
            target[comps[fresh]] = opened
        final = self._find(target[comp_new]) if n_a else np.zeros(0, np.int32)
        p["instance"][rows_a] = final
        if n_a:
            self._grow_stats(final, p["xyz"][rows_a], scan)
        return tuple(opened.tolist()), tuple(joined.tolist()), tuple(merges)

    def _merge(self, keep: int, other: int) -> None:
        t = self._instances
        t["parent"][other] = keep
        t["count"][keep] += t["count"][other]
        t["count"][other] = 0
        t["lo"][keep] = np.minimum(t["lo"][keep], t["lo"][other])
        t["hi"][keep] = np.maximum(t["hi"][keep], t["hi"][other])
        t["first"][keep] = min(t["first"][keep], t["first"][other])
        t["last"][keep] = max(t["last"][keep], t["last"][other])

    def _grow_stats(self, ids: np.ndarray, xyz: np.ndarray, scan: int) -> None:
        t = self._instances
        u, inv, counts = np.unique(ids, return_inverse=True, return_counts=True)
        t["count"][u] += counts
        lo = np.full((len(u), 3), np.inf)
        hi = np.full((len(u), 3), -np.inf)
        np.minimum.at(lo, inv, xyz)
        np.maximum.at(hi, inv, xyz)
        t["lo"][u] = np.minimum(t["lo"][u], lo)
        t["hi"][u] = np.maximum(t["hi"][u], hi)
        t["first"][u] = np.where(t["first"][u] < 0, scan, t["first"][u])
        t["last"][u] = scan

    # --- persistence --------------------------------------------------------------------------
    def to_arrays(self, *, first_point: int = 0) -> dict[str, np.ndarray]:
        """The map's state as plain arrays (points from ``first_point`` on, all instances)."""
        from crossdomain.io.config import config_to_dict
        import json
        p, t = self._points, self._instances
        out = {f"point_{k}": p.view(k)[first_point:].copy() for k in _SAVED_POINT_COLUMNS}
        out.update({f"instance_{k}": t.view(k).copy() for k in _INSTANCE_COLUMNS})
        out["origin"] = np.zeros(3) if self.origin is None else self.origin.copy()
        out["meta"] = np.array(json.dumps({"version": FORMAT_VERSION, "scans": self.scans, "names": self.names,
                                           "has_origin": self.origin is not None, "points": len(self),
                                           "first_point": first_point, "config": config_to_dict(self.config)}))
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], *, where: str = "arrays") -> "InstanceMap":
        """Rebuild a map from :meth:`to_arrays` (with ``first_point`` 0); the hashes are rebuilt
        in point order, so the map continues exactly as the one saved."""
        import json

        from crossdomain.io.config import config_from_dict
        try:
            meta = json.loads(str(arrays["meta"]))
            config = config_from_dict(IncrementalConfig, meta["config"], where=f"{where}: config")
            m = cls(config)
            n = int(meta["points"])
            arrays = dict(arrays)
            arrays.setdefault("point_classes", arrays["point_labels"])  # format 1: no smoothing
            for k in _SAVED_POINT_COLUMNS:
                if len(arrays[f"point_{k}"]) != n:
                    raise FileFormatError(f"{where}: {len(arrays[f'point_{k}']):,} rows of point_{k}, expected {n:,}")
            m.scans, m.names = int(meta["scans"]), list(meta["names"])
            m.origin = np.asarray(arrays["origin"], np.float64).copy() if meta["has_origin"] else None
            nt = len(arrays["instance_parent"])
            m._instances.reserve(nt)
            m._instances.n = nt
            for k in _INSTANCE_COLUMNS:
                m._instances[k][:nt] = arrays[f"instance_{k}"]
        except (KeyError, ValueError, TypeError) as exc:
            if isinstance(exc, (FileFormatError, ValidationError)):
                raise
            raise FileFormatError(f"{where}: not an instance map ({type(exc).__name__}: {exc})") from None
        p = m._points
        p.reserve(n)
        p.n = n
        for k in _SAVED_POINT_COLUMNS:
            p[k][:n] = arrays[f"point_{k}"]
        if n:
            local = p.view("xyz")
            m._voxels.put(pack_cells(local, np.zeros(3), config.voxel_size_m, where), np.arange(n))
            m._cells.push_chain(pack_cells(local, np.zeros(3), config.radius_m, where), 0, p["next"])
        return m

    def last_scan_delta(self, first_point: int) -> dict[str, np.ndarray]:
        """What the last :meth:`add_scan` changed in the point arrays: the rows from
        ``first_point`` on and the older rows whose normals it updated (``updated_rows``,
        ``updated_normals``). With :meth:`to_arrays` ``(first_point=len(map))`` as the head,
        :meth:`from_journal` replays such deltas into the same map."""
        p = self._points
        out = {f"point_{k}": p.view(k)[first_point:].copy() for k in _SAVED_POINT_COLUMNS}
        old = self._updated[self._updated < first_point]
        out["updated_rows"] = old.copy()
        out["updated_normals"] = p["normals"][old].copy()
        return out

    @classmethod
    def from_journal(cls, head: dict[str, np.ndarray], deltas: list[dict[str, np.ndarray]], *,
                     where: str = "journal") -> "InstanceMap":
        """Rebuild a map from a head (:meth:`to_arrays` without points) and the deltas of its
        scans in order (:meth:`last_scan_delta`)."""
        arrays = dict(head)
        cols = {}
        for k in _SAVED_POINT_COLUMNS:
            cols[k] = [d.get(f"point_{k}", d["point_labels"]) for d in deltas]  # format 1: no classes
        sizes = np.cumsum([0] + [len(c) for c in cols["xyz"]])
        for k in _SAVED_POINT_COLUMNS:
            arrays[f"point_{k}"] = np.concatenate(cols[k]) if deltas else head.get(f"point_{k}", head["point_labels"])[:0]
        for d, end in zip(deltas, sizes[1:]):
            rows = d["updated_rows"]
            if rows.size and rows.max() >= end:
                raise FileFormatError(f"{where}: a delta updates row {rows.max()} beyond the {end:,} points before it")
            arrays["point_normals"][rows] = d["updated_normals"]
        return cls.from_arrays(arrays, where=where)

    def save(self, path: str | Path) -> Path:
        """Write the map to one ``.npz`` file, atomically."""
        from crossdomain.io.atomic import write_atomic
        arrays = self.to_arrays()

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as f:
                np.savez(f, **arrays)
        return write_atomic(Path(path), write)

    @classmethod
    def load(cls, path: str | Path) -> "InstanceMap":
        """Read a map written by :meth:`save`.

        Raises
        ------
        FileNotFoundError, FileFormatError
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such map file")
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise FileFormatError(f"{path}: not a saved instance map ({exc})") from None
        return cls.from_arrays(arrays, where=str(path))

    def __repr__(self) -> str:
        return f"InstanceMap({len(self):,} points, {len(self.instances()['id'])} instances, {self.scans} scans)"

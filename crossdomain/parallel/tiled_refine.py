"""The bridge refinement (:func:`~crossdomain.pipelines.bridge.refine_labels`) over tiles with a halo.

Per tile (one Dask task): the tile's own points (the *core*) and the points of the other tiles
within ``halo`` metres (XY) of its AABB are loaded, in input order, and get their kNN graph and
PCA features. A kNN list is the whole cloud's when the point's k-th neighbour lies nearer than
the border of the loaded box (or the box reaches past the cloud on that side): every core point
and every point adjacent to one must pass that check, else the tile is redone with twice the
halo. The default halo is twice the largest k-th-neighbour distance among the core points
alone (an upper bound of the true one), so a tile is seldom redone. The tile then unions the
passing growth edges (curvature and verticality differences below the thresholds, both ends
valid and inliers) that touch a core point, and reports per component its core points' size,
seed (most planar point, lowest input row) and class counts.

Between tiles: the components of two tiles that share a point (a halo point of one is a core
point of the other) are merged (connected components over (tile, component) pairs). Every
growth edge of the whole cloud touches a core point of some tile and is found there with the
whole cloud's features, so the merged components are the untiled regions, numbered the same
way (by seed planarity, then input row) and relabelled by the same majority and background
rules. The quantile filters need each rule's quantile over the whole class: that step gathers
the labels, the inlier flags and the rules' features of all points (``4 + 1 + 4 F`` bytes a
point, the only step whose memory grows with the cloud).

Equality with the untiled run: labels, regions and features are those of the whole cloud as
long as the kNN lists are (the check above makes sure of it) and a tile's float sums equal the
whole cloud's. Both hold bit for bit, rounded coordinates (a LAS scale of 1 cm, regular grids)
included: :func:`~crossdomain.refine.knn_graph` takes distances from differences of the
caller's coordinates (not of a frame local to the tile) and lists equal distances by input row,
and a tile's points keep the input order, so a tile lists the same neighbours in the same order;
the features are sums of offsets from each point in that order.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.parallel.tiles import TileSet

#: Per-point output of the tiled refinement, in tile order (``WORK/refined/<tile>.npy``).
REFINED_DTYPE = np.dtype([("labels", np.int32), ("outlier_removal", np.int32), ("region_growing", np.int32),
                          ("filtered", np.int32), ("region", np.int32)])


def _neighbourhood(tileset: TileSet, t: int, halo: float):
    """(xyz, input rows, owner tile, position in owner, is-core) of tile ``t`` and its halo, in input order,
    and the loaded box's XY bounds (inf where the box reaches past the cloud)."""
    lower, upper = tileset.bounds()
    tile = tileset.tiles[t]
    lo = np.asarray(tile.lower[:2]) - halo
    hi = np.asarray(tile.upper[:2]) + halo
    parts = []
    for u in np.flatnonzero((lower[:, 0] <= hi[0]) & (upper[:, 0] >= lo[0]) & (lower[:, 1] <= hi[1])
                            & (upper[:, 1] >= lo[1])):
        other = tileset.tiles[u]
        xyz, rows = tileset.xyz(other), tileset.index(other)
        keep = np.flatnonzero((xyz[:, 0] >= lo[0]) & (xyz[:, 0] <= hi[0]) & (xyz[:, 1] >= lo[1])
                              & (xyz[:, 1] <= hi[1])) if u != t else np.arange(len(rows))
        parts.append((xyz[keep], rows[keep], np.full(len(keep), u, np.int64), keep, np.full(len(keep), u == t)))
    xyz, rows, owner, pos, core = (np.concatenate(a) for a in zip(*parts))
    order = np.argsort(rows, kind="stable")
    box_lo = np.where(lo > lower[:, :2].min(axis=0), lo, -np.inf)
    box_hi = np.where(hi < upper[:, :2].max(axis=0), hi, np.inf)
    return xyz[order], rows[order], owner[order], pos[order], core[order], box_lo, box_hi


def _tile_task(tileset: TileSet, t: int, work: str, config: Any, halo: float | None, rule_features: tuple,
               num_classes: int) -> dict:
    """Features, the kNN check and the components of tile ``t`` (module docstring), into ``work/refine``."""
    import numba

    threads = numba.get_num_threads()
    if tileset.tiles[t].count < _SMALL_TILE:
        numba.set_num_threads(1)   # waking the kernels' threads costs more than a small tile's work
    try:
        return _tile(tileset, t, work, config, halo, rule_features, num_classes)
    finally:
        numba.set_num_threads(threads)


#: Tiles with fewer points run the refine kernels on the calling thread only.
_SMALL_TILE = 200_000


def _tile(tileset, t, work, config, halo, rule_features, num_classes) -> dict:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from crossdomain.refine import compute_features, knn_graph
    from crossdomain.refine.neighbors import distance_inliers

    tile = tileset.tiles[t]
    k = config.k
    if halo is None:
        core_xyz = tileset.xyz(tile)
        if len(core_xyz) > k:
            halo = 2.0 * float(knn_graph(core_xyz, k=k).as_dense()[1][:, -1].max())
        else:
            halo = tileset.tile_size_m
    labels_all = np.load(Path(work) / "result" / f"{tile.name}.npy")["labels"]
    while True:
        xyz, rows, owner, pos, core, box_lo, box_hi = _neighbourhood(tileset, t, halo)
        everything = np.isinf(box_lo).all() and np.isinf(box_hi).all()
        if len(xyz) <= k:
            if everything:
                raise ValidationError(f"cloud: {len(xyz)} points, k is {k}")
            halo *= 2.0
            continue
        graph = knn_graph(xyz, k=k)
        lists, dist = graph.as_dense()
        margin = np.minimum(np.minimum(xyz[:, 0] - box_lo[0], box_hi[0] - xyz[:, 0]),
                            np.minimum(xyz[:, 1] - box_lo[1], box_hi[1] - xyz[:, 1]))
        certified = dist[:, -1].astype(np.float64) * (1 + 1e-6) < margin
        needed = core.copy()
        needed[lists[core].ravel()] = True
        needed |= core[lists].any(axis=1)
        if certified[needed].all() or everything:
            break
        halo *= 2.0
    features = compute_features(xyz, graph=graph)
    inliers = np.ones(len(xyz), bool) if config.outlier_distance_m is None else \
        distance_inliers(graph, max_distance_m=config.outlier_distance_m)
    valid = np.asarray(features["valid"], bool) & inliers
    curv = np.asarray(features[config.curvature_feature], np.float64)
    vert = np.asarray(features["verticality"], np.float64)
    i = np.repeat(np.arange(len(xyz)), k)
    j = lists.ravel().astype(np.int64)
    ok = (i != j) & (core[i] | core[j]) & valid[i] & valid[j]
    ok &= np.abs(curv[i] - curv[j]) < config.curvature_threshold
    ok &= np.abs(vert[i] - vert[j]) < config.verticality_threshold_deg
    n_comp, comp = connected_components(coo_matrix((np.ones(int(ok.sum()), np.int8), (i[ok], j[ok])),
                                                   shape=(len(xyz), len(xyz))), directed=False)
    if config.min_region_size > 1:
        # a point with no growth edge here has none in the whole cloud (every edge touching a
        # core point is found here): a region of one point, never kept; only the others go to
        # the driver, so its merge holds the components of two points or more, not every point
        alone = np.bincount(comp, minlength=n_comp) == 1
        renumber = np.where(alone, -1, np.cumsum(~alone) - 1)
        comp, n_comp = renumber[comp], int((~alone).sum())
    # the core points, in the tile's own order (the tile files' order)
    core_at = np.flatnonzero(core)
    core_at = core_at[np.argsort(pos[core_at])]
    lab = np.where(inliers[core_at], labels_all, -1)
    member = valid[core_at]
    member &= comp[core_at] >= 0
    cc = comp[core_at]
    size = np.bincount(cc[member], minlength=n_comp)
    planarity = np.asarray(features["planarity"], np.float64)[core_at]
    seed_p = np.full(n_comp, -np.inf)
    seed_row = np.full(n_comp, np.iinfo(np.int64).max)
    if member.any():
        by = np.lexsort((rows[core_at][member], -planarity[member], cc[member]))
        first = np.r_[True, np.diff(cc[member][by]) != 0]
        seed_p[cc[member][by][first]] = planarity[member][by][first]
        seed_row[cc[member][by][first]] = rows[core_at][member][by][first]
    counts = np.zeros((n_comp, num_classes), np.int64)
    inside = member & (lab >= 0)
    np.add.at(counts, (cc[inside], lab[inside]), 1)
    halo_at = np.flatnonzero(~core)
    out = Path(work) / "refine"
    out.mkdir(parents=True, exist_ok=True)
    np.savez(out / f"{tile.name}.npz", comp=np.where(member, cc, -1), labels=lab.astype(np.int32),
             inliers=inliers[core_at], size=size, seed_p=seed_p, seed_row=seed_row, counts=counts,
             link_comp=comp[halo_at], link_owner=owner[halo_at], link_pos=pos[halo_at],
             **{f"feature_{name}": np.asarray(features[name])[core_at] for name in rule_features})
    return {"t": t, "components": int(n_comp), "halo_m": float(halo)}


def _merge_components(parts: list, done: list, class_map: Any, config: Any) -> tuple:
    """The tiles' growth components joined across their halos, and ``label_regions`` +
    ``background_competes`` per joined component.

    Returns ``(component offsets per tile, root of each component, regions, region of each root,
    winning class, whether the region takes it)``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    offsets = np.r_[0, np.cumsum([d["components"] for d in done])]
    a, b = [], []
    for t, p in enumerate(parts):
        owner, pos, here = p["link_owner"], p["link_pos"], p["link_comp"]
        there = np.full(len(owner), -1, np.int64)
        for u in np.unique(owner):
            sel = owner == u
            there[sel] = parts[u]["comp"][pos[sel]]
        keep = (there >= 0) & (here >= 0)
        a.append(offsets[t] + here[keep])
        b.append(offsets[owner[keep]] + there[keep])
    a, b = np.concatenate(a).astype(np.int64), np.concatenate(b).astype(np.int64)
    n_nodes = int(offsets[-1])
    _, root = connected_components(coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(n_nodes, n_nodes)),
                                   directed=False)
    size = np.bincount(root, weights=np.concatenate([p["size"] for p in parts]), minlength=n_nodes).astype(np.int64)
    seed_p, seed_row = np.concatenate([p["seed_p"] for p in parts]), np.concatenate([p["seed_row"] for p in parts])
    by = np.lexsort((seed_row, -seed_p, root))
    first = np.r_[True, np.diff(root[by]) != 0]
    root_p = np.full(n_nodes, -np.inf)
    root_row = np.full(n_nodes, np.iinfo(np.int64).max)
    root_p[root[by][first]], root_row[root[by][first]] = seed_p[by][first], seed_row[by][first]
    counts = np.zeros((n_nodes, len(class_map)), np.int64)
    np.add.at(counts, root, np.concatenate([p["counts"] for p in parts]))
    regions = np.flatnonzero(size >= config.min_region_size)
    regions = regions[np.lexsort((root_row[regions], -root_p[regions]))]
    region_of = np.full(n_nodes, -1, np.int64)
    region_of[regions] = np.arange(len(regions))
    # label_regions + background_competes, per merged component
    labelled = counts[:, 1:].sum(axis=1)
    winner = np.argmax(np.c_[np.zeros(n_nodes, np.int64), counts[:, 1:]], axis=1)
    take = (region_of >= 0) & (labelled >= max(config.min_labelled_points, 1)) & \
        (labelled >= config.min_labelled_fraction * size)
    if config.background_competes:
        take &= ~(counts[:, 0] > counts[np.arange(n_nodes), winner])
    return offsets, root, regions, region_of, winner, take


def refine_tiled(tileset: TileSet, work: str | os.PathLike, class_map: Any, *, config: Any = None,
                 halo_m: float | None = None, scheduler: str = "sync", workers: int | None = None,
                 progress: bool = True) -> dict:
    """Refine the labels of a :func:`~crossdomain.parallel.tiled.transfer_tiled` run in ``work``
    tile by tile (module docstring) into ``work/refined/<tile>.npy`` (:data:`REFINED_DTYPE`).

    Parameters
    ----------
    tileset : the run's tiles; ``work/result`` holds its per-tile labels.
    class_map : the classes of the labels (the filter rules name them).
    config : :class:`~crossdomain.pipelines.bridge.BridgeConfig`.
    halo_m : the first halo tried per tile; default: twice the tile's largest k-th-neighbour distance.

    Returns
    -------
    dict: ``regions`` (count), ``halo_m`` (largest halo used), ``warnings`` (filter rules skipped).

    Examples
    --------
    A flat 2 m x 1.2 m patch in four tiles, every 7th point left unlabelled by the transfer: one
    region grows over the tiles and gives those points the deck label:

    >>> import tempfile
    >>> from crossdomain.core import ClassMap
    >>> from crossdomain.parallel.tiled import RESULT_DTYPE, result_chunks
    >>> from crossdomain.parallel.tiles import tile_points
    >>> from crossdomain.pipelines.bridge.workflow import BridgeConfig
    >>> work = Path(tempfile.mkdtemp())
    >>> ts = tile_points(np.c_[np.mgrid[0:10, 0:6].reshape(2, -1).T * 0.2, np.zeros(60)], work / "tiles", tile_size_m=1.0)
    >>> (work / "result").mkdir()
    >>> for tile in ts.tiles:
    ...     transferred = np.zeros(tile.count, RESULT_DTYPE)
    ...     transferred["labels"] = np.where(ts.index(tile) % 7 == 0, -1, 1)
    ...     np.save(work / "result" / f"{tile.name}.npy", transferred)
    >>> info = refine_tiled(ts, work, ClassMap(("background", "deck")),
    ...                     config=BridgeConfig(k=5, min_region_size=5, rules=()), progress=False)
    >>> len(ts.tiles), info["regions"], info["warnings"]
    (4, 1, [])
    >>> refined = np.concatenate(list(result_chunks(ts, work, "refined")))
    >>> int((refined["outlier_removal"] == -1).sum()), np.unique(refined["labels"]).tolist()
    (9, [1])
    """
    import warnings

    from tqdm.auto import tqdm

    from crossdomain.parallel.tiled import _save_npy
    from crossdomain.parallel.views import _runner
    from crossdomain.pipelines.bridge.workflow import BridgeConfig
    from crossdomain.refine.filters import FilterRuleWarning

    config = BridgeConfig() if config is None else config
    if halo_m is not None and not halo_m > 0:
        raise ValidationError(f"halo_m: expected a distance > 0 in metres, got {halo_m!r}")
    work = Path(work).resolve()
    rule_features = tuple(sorted({r.feature for r in config.rules}))
    n_tiles = len(tileset.tiles)
    bar = tqdm(total=n_tiles, desc="refine tiles", unit="tile", disable=not progress)
    with _runner(scheduler, workers) as run:
        done = run([(tileset, t, str(work), config, halo_m, rule_features, len(class_map)) for t in range(n_tiles)],
                   fn=_tile_task)
    bar.update(n_tiles)
    bar.close()
    parts = [np.load(work / "refine" / f"{tile.name}.npz") for tile in tileset.tiles]
    offsets, root, regions, region_of, winner, take = _merge_components(parts, done, class_map, config)
    # per tile: the grown labels; the filter's whole-cloud quantiles and per-class counts are
    # streamed over the tiles (parallel.quantiles: exact), so no step holds the whole cloud
    (work / "refined").mkdir(exist_ok=True)
    for t, (tile, p) in enumerate(zip(tileset.tiles, parts)):
        node = np.where(p["comp"] >= 0, root[offsets[t] + np.maximum(p["comp"], 0)], -1)
        reg = np.where(node >= 0, region_of[np.maximum(node, 0)], -1)
        relabel = (reg >= 0) & take[np.maximum(node, 0)]
        g = np.where(relabel, winner[np.maximum(node, 0)], p["labels"])
        out = np.empty(tile.count, REFINED_DTYPE)
        out["region_growing"] = np.where(p["inliers"], g, -1)
        out["outlier_removal"], out["region"] = p["labels"], reg
        out["labels"] = out["filtered"] = out["region_growing"]
        _save_npy(work / "refined" / f"{tile.name}.npy", out)
    outcome = _filter_tiles(tileset, work, parts, config, class_map)
    for message in outcome["warnings"]:
        warnings.warn(message, FilterRuleWarning, stacklevel=2)
    return {"regions": int(len(regions)), "halo_m": max(d["halo_m"] for d in done),
            "warnings": list(outcome["warnings"])}


def _filter_tiles(tileset: TileSet, work: Path, parts: list, config: Any, class_map: Any) -> dict:
    """:func:`~crossdomain.refine.filters.filter_labels` of the whole cloud (``valid`` = inliers),
    tile by tile: ``labels`` / ``filtered`` of ``work/refined/<tile>.npy`` become the filtered
    labels. The rules' thresholds are the whole cloud's quantiles (exact, streamed), a class is
    exempt from a rule on its whole-cloud counts, and each tile is then filtered with those
    thresholds and exemptions. Returns ``thresholds`` and ``warnings``."""
    from crossdomain.parallel.quantiles import linear_quantile, order_statistics
    from crossdomain.parallel.tiled import _save_npy
    from crossdomain.refine.filters import FilterRule, describe_rule, filter_labels

    names = list(class_map.names)
    rules = tuple(config.rules)
    share = float(config.filter_max_class_share)

    def refined(tile):
        return np.load(work / "refined" / f"{tile.name}.npy")

    def feature_values(name):   # the finite values of the inliers, one tile at a time
        for p in parts:
            v = p[f"feature_{name}"][p["inliers"]]
            yield v[np.isfinite(v)]

    present_counts = np.zeros(len(names), np.int64)
    finite = {r.feature: 0 for r in rules}
    dtypes = {}
    for tile, p in zip(tileset.tiles, parts):
        lab, inl = refined(tile)["region_growing"], p["inliers"]
        present_counts += np.bincount(np.maximum(lab[inl], 0), minlength=len(names))[:len(names)]
        for name in finite:
            v = p[f"feature_{name}"]
            dtypes[name] = v.dtype
            finite[name] += int(np.isfinite(v[inl]).sum())
    thresholds = []
    for rule in rules:
        dtype = np.dtype(dtypes.get(rule.feature, np.float64))
        if dtype not in (np.float32, np.float64):
            dtype = np.dtype(np.float64)
        thresholds.append(linear_quantile(
            finite[rule.feature], float(rule.quantile),
            lambda ranks, f=rule.feature, d=dtype: order_statistics(lambda: (v.astype(d) for v in feature_values(f)), ranks, d),
            dtype))
    # per (rule, class) counts over the whole cloud, as filter_labels counts them
    labelled: dict = {}
    breaking: dict = {}
    messages: list[tuple[tuple[int, int], str]] = []   # (rule, place of the class in the rule's order), text
    for t, (tile, p) in enumerate(zip(tileset.tiles, parts)):
        feats = {r.feature: p[f"feature_{r.feature}"] for r in rules}
        res = filter_labels(refined(tile)["region_growing"], feats, rules, class_map=class_map, valid=p["inliers"],
                            thresholds=thresholds)
        if t == 0:   # the class-map warnings (per rule, not data): one per rule at most
            messages = [((next(i for i in range(len(rules)) if m.startswith(f"filter {describe_rule(rules[i], i)} ")),
                          -1), m) for m in res.warnings if "no class" in m]
        for r in res.removals:
            key = (r["rule"] - 1, r["class"])
            labelled[key] = labelled.get(key, 0) + r["labelled"]
            breaking[key] = breaking.get(key, 0) + r["breaking"]
    exempt = set()
    for (i, c), n_class in labelled.items():
        n_hit = breaking[(i, c)]
        if n_class and n_hit > share * n_class:
            exempt.add((i, c))
            named = [names[x] if isinstance(x, int) and 1 <= x < len(names) else x for x in rules[i].classes]
            place = named.index(c) if c in named else names.index(c)   # filter_labels' order of the classes
            messages.append(((i, place), f"filter {describe_rule(rules[i], i)} would remove {n_hit:,} of {n_class:,} "
                                         f"{c} points ({n_hit / n_class:.0%}, more than max_class_share {share:.0%}): "
                                         f"{c} kept"))
    # the rules as applied: every class it targets in the whole cloud but the exempt ones
    applied, applied_thresholds = [], []
    present = [names[c] for c in range(1, len(names)) if present_counts[c]]
    for i, (rule, threshold) in enumerate(zip(rules, thresholds)):
        targets = [names[c] if isinstance(c, int) and 1 <= c < len(names) else c for c in rule.classes] \
            if rule.classes else present
        keep = tuple(c for c in targets if c in names and (i, c) not in exempt)
        if keep:
            applied.append(FilterRule(keep, rule.feature, keep_if=rule.keep_if, quantile=rule.quantile))
            applied_thresholds.append(threshold)
    for tile, p in zip(tileset.tiles, parts):
        out = refined(tile)
        feats = {r.feature: p[f"feature_{r.feature}"] for r in applied}
        res = filter_labels(out["region_growing"], feats, applied, class_map=class_map, valid=p["inliers"],
                            thresholds=applied_thresholds)
        out["labels"] = out["filtered"] = res.labels
        _save_npy(work / "refined" / f"{tile.name}.npy", out)
    # in filter_labels' order: per rule, its class-map warning, then its exempt classes by class id
    return {"thresholds": thresholds, "warnings": [m for _, m in sorted(messages, key=lambda km: km[0])]}


__all__ = ["REFINED_DTYPE", "refine_tiled"]

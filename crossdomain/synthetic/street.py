"""A street lined with parked boxes, scanned by a VLP-16-like lidar driving down it.

The disaster-site paper's instance step runs on the classes a network predicts, on real scans:
sparse far returns, objects that touch, a share of the points per scan. This generator gives a
scan sequence of that kind with the ground truth of every point:

- ``length_m`` (80 m) of ground along +x (from x = 0) and two walls, one each side of a street of
  ``width_m`` (16 m) between them, ``wall_height_m`` (6 m) high;
- ``n_boxes`` (30) boxes along both sides, against the kerb, with random lengths, widths,
  heights and gaps drawn per ``seed`` (a street of parked cars, skips and crates);
  ``touching_pairs`` (3) of them stand nose to tail with a second box of the same class, the
  case a rule that joins by class and adjacency merges;
- ``n_scans`` (36) scans ``step_m`` (2 m) apart down the street, the path wandering sideways
  and in heading; each scan keeps a random ``keep_share`` (a quarter) of its returns within
  ``keep_radius_m`` (15 m) of the sensor, the rest of them beyond as they come.

Classes are :data:`~crossdomain.synthetic.corridor.CORRIDOR_CLASSES` (ground, wall and
clutter for the boxes), so the corridor's photo renderer and class map serve the street too.
"""

from __future__ import annotations

import numpy as np

from crossdomain.core.rigid import Rigid3
from crossdomain.synthetic.corridor import CLUTTER, GROUND, WALL, Box, ScanSequence, cast_rays, vlp16_directions


def street_boxes(*, length_m: float = 80.0, width_m: float = 16.0, wall_height_m: float = 6.0, n_boxes: int = 30,
                 touching_pairs: int = 3, seed: int = 0) -> list[Box]:
    """The street's boxes: ground (instance 0) and two walls (1, 2) from x = 0 to ``length_m``,
    then the parked boxes.

    Boxes stand in one row along each wall, 0-1.5 m in front of it (drawn per box), from x = 2 m to
    ``length_m - 2``. Each box is 2-4.5 m long, 1.6-2.2 m deep and 1.2-2.4 m high; the gaps
    between boxes (at least 0.8 m) share out the rest of the row at random, except in the
    ``touching_pairs`` pairs (drawn at random on either side), whose second box starts where the
    first ends and is 0.3-0.8 m lower or higher (two parked cars nose to tail).

    Raises
    ------
    ValueError
        More pairs than the boxes allow, or more boxes than fit along the street.

    Examples
    --------
    >>> boxes = street_boxes(n_boxes=6, touching_pairs=1, seed=1)
    >>> len(boxes), [b.label for b in boxes[:3]], len({b.instance for b in boxes})
    (9, [1, 2, 2], 9)
    """
    if n_boxes < 2 * touching_pairs:
        raise ValueError(f"touching_pairs: {touching_pairs} pairs need {2 * touching_pairs} boxes, n_boxes is {n_boxes}")
    rng = np.random.default_rng(seed)
    w = width_m / 2
    boxes = [Box((0.0, -w - 1.0, -0.2), (length_m, w + 1.0, 0.0), GROUND, 0),
             Box((0.0, w, 0.0), (length_m, w + 0.3, wall_height_m), WALL, 1),
             Box((0.0, -w - 0.3, 0.0), (length_m, -w, wall_height_m), WALL, 2)]
    per_side = [n_boxes - n_boxes // 2, n_boxes // 2]
    # which boxes (side, index) are the second of a touching pair: never the first of a row
    slots = [(side, k) for side in (0, 1) for k in range(1, per_side[side])]
    chosen: set[tuple[int, int]] = set()
    for j in rng.permutation(len(slots)):
        side, k = slots[j]
        if len(chosen) < touching_pairs and not {(side, k - 1), (side, k + 1)} & chosen:
            chosen.add((side, k))
    ids = iter(range(3, 1_000_000))
    for side, count in enumerate(per_side):
        sign = 1.0 if side == 0 else -1.0
        lengths = rng.uniform(2.0, 4.5, count)
        heights = rng.uniform(1.2, 2.4, count)
        depths = rng.uniform(1.6, 2.2, count)
        setback = rng.uniform(0.0, 1.5, count)
        touch = np.array([(side, k) in chosen for k in range(count)])
        for k in np.flatnonzero(touch):  # the twin differs in height by 0.3-0.8 m
            step = rng.uniform(0.3, 0.8)
            heights[k] = heights[k - 1] + step if heights[k - 1] + step <= 2.8 else heights[k - 1] - step
            depths[k], setback[k] = depths[k - 1], setback[k - 1]
        free = length_m - 4.0 - lengths.sum()
        n_gaps = int((~touch[1:]).sum())
        if free < 0.8 * n_gaps:
            raise ValueError(f"n_boxes: {count} boxes do not fit along {length_m} m of street")
        gaps = 0.8 + (free - 0.8 * n_gaps) * rng.dirichlet(np.ones(n_gaps)) if n_gaps else np.zeros(0)
        x = 2.0
        g = iter(gaps)
        for k in range(count):
            if k and not touch[k]:
                x += next(g)
            y_out = sign * (w - setback[k])
            y_in = y_out - sign * depths[k]
            boxes.append(Box((x, min(y_in, y_out), 0.0), (x + lengths[k], max(y_in, y_out), float(heights[k])),
                             CLUTTER, next(ids)))
            x += lengths[k]
    return boxes


def street_sequence(*, n_scans: int = 36, step_m: float = 2.0, n_boxes: int = 30, touching_pairs: int = 3,
                    length_m: float = 80.0, width_m: float = 16.0, keep_share: float = 0.25,
                    keep_radius_m: float = 15.0, sensor_height_m: float = 1.8, azimuth_step_deg: float = 0.2,
                    range_noise_m: float = 0.01, max_range_m: float = 60.0, seed: int = 0) -> ScanSequence:
    """Scan the street from x = 5 m on, one revolution every ``step_m``.

    Parameters
    ----------
    n_scans, step_m : number of scans and metres between them along x.
    n_boxes, touching_pairs, length_m, width_m : the street (:func:`street_boxes`).
    keep_share : share of each scan's returns within ``keep_radius_m`` of the sensor that are
        kept (a random subset; a quarter by default, as a sensor that drops returns or a
        downsampled stream gives).
    sensor_height_m, azimuth_step_deg, range_noise_m, max_range_m : the VLP-16-like sensor
        (16 beams at -15..15 degrees).
    seed : the street's layout, the path's wobble, the noise and the kept share.

    Returns
    -------
    ScanSequence with points in each scan's frame (x along the street, z up), their classes,
    ground-truth instances, the poses and the boxes.

    Examples
    --------
    >>> seq = street_sequence(n_scans=2, n_boxes=4, touching_pairs=1, azimuth_step_deg=2.0)
    >>> len(seq), seq.points_in_scan[0].shape[1], sorted(set(seq.labels[0].tolist()))
    (2, 3, [0, 1, 2])
    """
    if not 0 < keep_share <= 1:
        raise ValueError(f"keep_share: expected a share in (0, 1], got {keep_share}")
    rng = np.random.default_rng(seed)
    boxes = street_boxes(length_m=length_m, width_m=width_m, n_boxes=n_boxes, touching_pairs=touching_pairs, seed=seed)
    dirs = vlp16_directions(azimuth_step_deg=azimuth_step_deg)
    phase = rng.uniform(0, 2 * np.pi, 2)
    out = ScanSequence([], [], [], [], boxes)
    for i in range(n_scans):
        x = 5.0 + i * step_m
        y = 0.5 * np.sin(0.31 * i + phase[0])
        yaw = np.radians(3.0) * np.sin(0.19 * i + phase[1])
        world_from_scan = Rigid3.from_euler_zyx(yaw, 0.0, 0.0, translation=[x, y, sensor_height_m])
        t, lab, ins = cast_rays(world_from_scan.translation, world_from_scan.apply_direction(dirs), boxes,
                                max_range_m=max_range_m)
        hit = np.isfinite(t)
        r = t[hit] + rng.normal(0.0, range_noise_m, int(hit.sum())) if range_noise_m > 0 else t[hit]
        points = dirs[hit] * r[:, None]
        keep = (np.linalg.norm(points, axis=1) > keep_radius_m) | (rng.random(len(points)) < keep_share)
        out.points_in_scan.append(points[keep])
        out.labels.append(lab[hit][keep])
        out.instance.append(ins[hit][keep])
        out.world_from_scan.append(world_from_scan)
    return out


def flip_labels(labels: np.ndarray, share: float, *, classes: tuple[int, ...] = (CLUTTER, GROUND, WALL),
                seed: int = 0) -> np.ndarray:
    """A segmenter's errors as random flips: ``share`` of the points get another of ``classes``.

    Parameters
    ----------
    labels : (N,) int classes.
    share : the share of points flipped, in [0, 1].
    classes : the classes a flipped point can take (never its own).
    seed : which points and to what.

    Returns
    -------
    (N,) int32 labels, a copy.

    Examples
    --------
    >>> noisy = flip_labels(np.zeros(1000, int), 0.1, classes=(0, 1, 2), seed=0)
    >>> int((noisy != 0).sum()), sorted(set(noisy.tolist()))
    (100, [0, 1, 2])
    """
    if not 0 <= share <= 1:
        raise ValueError(f"share: expected a share in [0, 1], got {share}")
    if len(classes) < 2:
        raise ValueError(f"classes: need two classes or more to flip between, got {classes}")
    rng = np.random.default_rng(seed)
    out = np.asarray(labels).astype(np.int32).copy()
    rows = rng.choice(len(out), int(round(share * len(out))), replace=False)
    choices = np.sort(np.asarray(classes, np.int32))
    pos = np.searchsorted(choices, out[rows]).clip(0, len(choices) - 1)
    own = choices[pos] == out[rows]  # a class outside ``classes`` may become any of them
    shift = rng.integers(1, len(choices), len(rows))
    out[rows] = choices[np.where(own, (pos + shift) % len(choices), rng.integers(0, len(choices), len(rows)))]
    return out

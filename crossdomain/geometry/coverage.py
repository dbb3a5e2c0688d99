"""Coverage-based occlusion: which pixels of a one-pixel z-buffer a nearer surface really covers.

A z-buffer that writes one pixel per point (radius 0) is exact where the points are dense, and
leaks wherever the nearer surface's samples leave a pixel empty: a farther point lands in that
hole and passes the depth test. A uniformly random sample of ``lambda`` points per pixel leaves
``exp(-lambda)`` of its pixels empty (13.5 % at 2 points per pixel), lidar leaves the rows
between its scan lines empty, a sparse SfM model leaves almost everything empty. One splat
radius per view cannot fit all of them: too small leaks, too large hides what lies beside a
surface (the ground in front of a car splats over the car). The rule here measures the
coverage of the radius-0 depth image itself, per image tile and per direction, and changes the
depth image in two ways:

Enclosed holes (the screen-space surround test)
    A pixel whose surface has depth ``d`` is *enclosed* at scale ``S`` (S = 2, 4, 8, 16, 32 px)
    when each of the four closed quadrants of side ``S`` at the pixel, and at least three of
    the four squares of side ``S`` beside it (above, below, left, right), hold a depth below
    ``d - tol(d) - S * pixel_m(d) * slope``, where ``tol(d) = abs_tol_m + rel_tol * d``,
    ``pixel_m(d) = d / f`` is a pixel's size at depth ``d`` and ``slope`` (3, a surface
    tilted 72 degrees) keeps a slanted surface from enclosing its own farther part; and the
    four quadrant minima spread less than the farthest of them lies in front of ``d`` (one
    surface in front, not a nearer object on one side and the pixel's own curved surface on
    the other). Only pixels that hold a point are tested. The pixel's depth becomes the
    farthest of the four quadrant minima: a nearer surface lies around it on every side, so
    it is a hole of that surface. A point beside a surface
    (wall next to a board, car above the ground) has the nearer surface on one side only and
    stays visible; a point at the edge of a surface's silhouette, inside it, is enclosed on
    three sides and hidden.

Silhouette margin (per-direction dilation)
    A sampled surface ends somewhere between its outermost sample and the next, so a farther
    point within half a sample gap of a nearer surface's silhouette is hidden: each pixel takes
    the nearest point within ``rho_rows`` rows and ``rho_cols`` columns, with
    ``rho = min(floor(dilation_share * g), max_dilation_px)`` (``dilation_share`` 0.5),
    ``g = sum(g_i^2) / sum(g_i)`` the tile's gap in that direction weighted by the image length
    each gap spans, over the gaps of the pixels that are *not* enclosed (a dense background seen
    through the holes of a sparse surface in front is hidden and says nothing about that
    surface's silhouette) and no longer than ``2 * max_dilation_px`` (a longer gap would give
    more than the largest margin: its sample is taken for an isolated one, as in a sparse SfM
    model, and gets none). Lidar gets a margin of half its line spacing across the lines and
    none along them; a random sample of 2 points per pixel (``g`` 1.3) none. Which nearer points
    within the margin hide a point is decided by the caller
    (:func:`crossdomain.transfer.visibility.view_votes`: with normals, those in front of the
    point's tangent plane).

Both come from one measurement: for each filled pixel, the distance ``g`` (1..``max_gap_px``)
to the next pixel below and to the right that holds the same surface or a nearer one (depth at
most ``d + tol(d) + g * pixel_m(d) * slope``), histogrammed per tile of ``tile_px`` pixels.
The largest enclosed scale of a tile is the smallest ``S >= 2 * g95``, at most ``max_gap_px`` (``g95``: the 95th
percentile of the tile's gaps, both directions, each gap weighted by its length, so a sparse
surface in front of a dense one is not outvoted by the dense one's many short gaps), taken over
the tile and its eight neighbours: the test closes the holes that the tile's sampling makes and
no larger ones.

Failure modes
-------------
- A real opening narrower than the enclosed scale in a surface sampled that sparsely (a window
  of 10 px in a lidar-sampled wall whose lines are 8 px apart) is closed: what lies behind it
  is hidden. Dense surfaces have small scales and keep their openings.
- A point hidden by a nearer surface that reaches it from one side only (the last pixel
  column behind a silhouette, beyond the silhouette margin) stays visible: the boundary leak
  is at most ``rho`` pixels wide.
- A sparse surface covering less than 5 % of a tile's gap length in front of a denser
  one: the tile's gap percentile is the dense surface's, and holes of the sparse one larger
  than that scale leak.
- Isolated points (a sparse SfM model: no neighbour within ``2 * max_dilation_px``) dilate
  nothing, and enclose only where nearer points surround a pixel on all sides within 32 px:
  almost every point that wins its own pixel is visible. Use the model's own tracks
  (``--visibility tracks``) there.
- A surface whose samples lie more than about ``max_gap_px`` (32 px) apart in the image
  leaks through its holes (its quadrants of side 32 hold no sample). A column 0.8 m in front
  of the camera sampled every 6.5 cm (19 px) is closed at scale 32.
- At the image border the quadrants beyond it are empty: a caller that wants the border
  pixels closed extends the z-buffer by ``max_gap_px`` beyond the image (``view_votes`` does).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crossdomain.core.camera import OrthographicCamera
from crossdomain.core.errors import ValidationError
from crossdomain.core.zbuffer import ZBuffer

__all__ = ["CoverageDepth", "CoverageRule", "coverage_depth"]


@dataclass(frozen=True)
class CoverageRule:
    """Parameters of the coverage rule (module docstring).

    Attributes
    ----------
    tile_px : side of the tiles whose gap statistics set the scales.
    max_gap_px : largest gap measured, and the largest enclosed scale (a power of 2); the
        silhouette margin counts gaps up to ``2 * max_dilation_px`` only.
    dilation_share : silhouette margin as a share of the mean gap.
    max_dilation_px : upper bound of the silhouette margin.
    slope : tan of the steepest surface tilt that still counts as one surface (gaps, enclosure).
    margin_slope : the same for the silhouette margin of a cloud without normals (10, 84 degrees:
        the margin is for silhouettes, so a depth step smaller than this is taken for one
        surface; with normals the same-surface test of ``transfer.visibility`` applies).
    min_sides : side squares (of 4) that must hold the nearer surface.

    Examples
    --------
    >>> CoverageRule(tile_px=16).max_gap_px
    32
    >>> CoverageRule(max_gap_px=24)
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: CoverageRule: tile_px >= 1 and max_gap_px a power of 2 >= 2 expected, got 32, 24
    """

    tile_px: int = 32
    max_gap_px: int = 32
    dilation_share: float = 0.5
    max_dilation_px: int = 6
    slope: float = 3.0
    margin_slope: float = 10.0
    min_sides: int = 3

    def __post_init__(self) -> None:
        if self.tile_px < 1 or self.max_gap_px < 2 or self.max_gap_px & (self.max_gap_px - 1):
            raise ValidationError(f"CoverageRule: tile_px >= 1 and max_gap_px a power of 2 >= 2 expected, got "
                                  f"{self.tile_px}, {self.max_gap_px}")
        if not 0 <= self.min_sides <= 4 or self.dilation_share < 0 or self.max_dilation_px < 0 or self.slope < 0:
            raise ValidationError(f"CoverageRule: invalid parameters {self}")


@dataclass(frozen=True, eq=False)
class CoverageDepth:
    """What :func:`coverage_depth` found for one view.

    Attributes
    ----------
    closed : (H, W) float32 radius-0 depth with enclosed pixels set to the enclosing depth
        (filled pixels only: an empty pixel holds no point to hide).
    dilated : ZBuffer, nearest point within each filled pixel's silhouette margin (empty
        pixels stay empty).
    rho_rows, rho_cols : (TY, TX) int64 silhouette margin per tile, pixels.
    scale_px : (TY, TX) int64 largest enclosed scale per tile (0: none).
    tile_px : tile side.
    enclosed : number of pixels closed by the surround test.

    Examples
    --------
    A board sampled on every other pixel in front of a dense wall (as in :func:`coverage_depth`):

    >>> from crossdomain.core import PinholeCamera
    >>> cam = PinholeCamera(width=40, height=40, fx=40.0, fy=40.0, cx=19.5, cy=19.5)
    >>> depth = np.full((40, 40), 6.0, np.float32)
    >>> depth[10:30:2, 10:30:2] = 3.0
    >>> cov = coverage_depth(cam, ZBuffer(depth=depth, index=np.arange(1600).reshape(40, 40)))
    >>> cov.enclosed, cov.scale_px.tolist(), cov.rho_rows.tolist(), cov.covered_share()
    (261, [[4, 4], [4, 4]], [[0, 0], [0, 0]], 1.0)
    """

    closed: np.ndarray
    dilated: ZBuffer
    rho_rows: np.ndarray
    rho_cols: np.ndarray
    scale_px: np.ndarray
    tile_px: int
    enclosed: int

    def covered_share(self) -> float:
        """Share of the image's pixels that hold a point (closing and the margin change depths,
        not which pixels hold one)."""
        return float(np.isfinite(self.closed).mean()) if self.closed.size else 0.0


def _percentile_from_hist(hist: np.ndarray, q: float) -> np.ndarray:
    """(ty, tx, G + 1) counts of gaps 0..G -> the q-quantile gap of gaps >= 1 (0 where none)."""
    counts = hist[..., 1:]
    total = counts.sum(-1)
    cum = np.cumsum(counts, -1)
    idx = (cum < q * total[..., None]).sum(-1)
    return np.where(total > 0, idx + 1, 0)


def coverage_depth(camera, zb: ZBuffer, *, abs_tol_m: float = 0.02, rel_tol: float = 0.005,
                   rule: CoverageRule = CoverageRule()) -> CoverageDepth:
    """Apply the coverage rule (module docstring) to a radius-0 z-buffer of ``camera``.

    Parameters
    ----------
    camera : PinholeCamera or OrthographicCamera of the z-buffer.
    zb : ZBuffer of radius 0 (one pixel per point).
    abs_tol_m, rel_tol : depth tolerance of one surface, ``abs_tol_m + rel_tol * d``.
    rule : CoverageRule.

    Returns
    -------
    CoverageDepth.

    Examples
    --------
    A 20 x 20 px board sampled on every other pixel in front of a dense wall: the wall pixels
    between the board's samples are closed, the wall around the board is not.

    >>> from crossdomain.core import PinholeCamera
    >>> cam = PinholeCamera(width=40, height=40, fx=40.0, fy=40.0, cx=19.5, cy=19.5)
    >>> depth = np.full((40, 40), 6.0, np.float32)
    >>> depth[10:30:2, 10:30:2] = 3.0
    >>> zb = ZBuffer(depth=depth, index=np.arange(1600).reshape(40, 40))
    >>> cov = coverage_depth(cam, zb)
    >>> float(cov.closed[11, 11]), float(cov.closed[20, 5]), float(cov.closed[20, 31])
    (3.0, 6.0, 6.0)
    """
    from crossdomain.geometry import _ckernels as K

    h, w = zb.shape
    if (h, w) != (camera.height, camera.width):
        raise ValidationError(f"zb: shape {zb.shape} disagrees with the camera's {camera.width}x{camera.height}")
    ortho = isinstance(camera, OrthographicCamera)
    px_m = float(camera.m_per_px) if ortho else 1.0 / float(camera.fx)
    depth = np.ascontiguousarray(zb.depth, dtype=np.float32)
    index = np.ascontiguousarray(zb.index, dtype=np.int64)
    tile, gmax = int(rule.tile_px), int(rule.max_gap_px)
    ty, tx = -(-h // tile), -(-w // tile)
    hist = np.zeros((ty, tx, 2, gmax + 1), np.int64)
    K.gap_histograms(depth, np.zeros((0, 0), np.int8), px_m, ortho, float(abs_tol_m), float(rel_tol),
                     float(rule.slope), gmax, tile, hist)
    gaps = np.arange(gmax + 1, dtype=np.float64)
    # largest enclosed scale: smallest power of 2 >= 2 * g95, max over the 3 x 3 tiles
    g95 = _percentile_from_hist(hist.sum(2) * gaps, 0.95)
    levels = np.where(g95 > 0, np.ceil(np.log2(np.maximum(2 * g95, 2))), 0).astype(np.int64)
    padded = np.pad(levels, 1)
    levels = np.max([padded[i:i + ty, j:j + tx] for i in range(3) for j in range(3)], axis=0)
    top = int(np.log2(gmax))
    levels = np.ascontiguousarray(np.minimum(levels, top))
    closed = np.empty_like(depth)
    level = np.zeros((h, w), np.int8)
    kmax = int(levels.max()) if levels.size else 0
    if kmax > 0:
        pad = 1 << (kmax + 1)
        table = np.empty((kmax + 2, h + 2 * pad, w + 2 * pad), np.float32)
        K.min_pyramid(depth, kmax + 1, pad, table)
        K.close_enclosed(depth, table, pad, levels, tile, px_m, ortho, float(abs_tol_m), float(rel_tol),
                         float(rule.slope), int(rule.min_sides), closed, level)
    else:
        closed[:] = depth
    enclosed = int((level > 0).sum())
    if enclosed:
        # the margin is the silhouette's of the surfaces that stay in front: the gaps of the
        # pixels seen through their holes (enclosed, hidden) do not count
        K.gap_histograms(depth, level, px_m, ortho, float(abs_tol_m), float(rel_tol), float(rule.slope), gmax,
                         tile, hist)
    # silhouette margin per direction from the mean gap; a sample whose gap exceeds twice the
    # largest margin is taken for an isolated one (sparse SfM), with no margin
    hist[..., 2 * rule.max_dilation_px + 1:] = 0
    n = hist[..., 1:].sum(-1)
    first = (hist * gaps).sum(-1)
    mean_gap = np.where(n > 0, (hist * gaps * gaps).sum(-1) / np.maximum(first, 1), 0.0)
    rho = np.minimum(np.floor(rule.dilation_share * mean_gap), rule.max_dilation_px).astype(np.int64)
    rho_rows, rho_cols = np.ascontiguousarray(rho[..., 0]), np.ascontiguousarray(rho[..., 1])
    if rho.any():
        dil_depth = np.empty_like(depth)
        dil_index = np.empty_like(index)
        K.dilate_keys(depth.view(np.uint32), index, rho_rows, rho_cols, tile, dil_depth.view(np.uint32), dil_index)
        dilated = ZBuffer(depth=dil_depth, index=dil_index)
    else:
        dilated = ZBuffer(depth=depth, index=index)
    scale_px = np.where(levels > 0, 1 << levels, 0).astype(np.int64)
    return CoverageDepth(closed=closed, dilated=dilated, rho_rows=rho_rows, rho_cols=rho_cols, scale_px=scale_px,
                         tile_px=tile, enclosed=enclosed)

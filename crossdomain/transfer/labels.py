"""Multi-view label transfer: segment every photo, look labels up at visible points, vote."""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.transfer.visibility import VISIBILITY_MODES, ViewVisibility, view_votes
from crossdomain.transfer.votes import VoteTable, view_fingerprint


@dataclass(frozen=True)
class TransferConfig:
    """How photos vote for point labels.

    Attributes
    ----------
    radius_px : fixed z-buffer splat radius; None applies the coverage rule per view
        (:mod:`crossdomain.geometry.coverage`).
    max_radius_px : upper bound of the coverage rule's silhouette margin.
    visibility : ``"zbuffer"``, ``"tracks"``, ``"both"`` (:mod:`crossdomain.transfer.visibility`)
        or ``"auto"``: ``"tracks"`` for SfM tracks, ``"both"`` for an MVS ``.vis``, ``"zbuffer"``
        for a cloud without observations.
    abs_tol_m, rel_tol : visibility depth tolerance, ``abs_tol_m + rel_tol * depth``.
    weighting : ``"uniform"`` (one vote per view) or ``"confidence"`` (the segmenter's).
    incidence_weighting : down-weight grazing views by ``|cos(incidence)|`` (needs ``normals``).
    distance_scale_m : down-weight far views by ``1 / (1 + (depth / scale)^2)``; None = off.
    min_votes : number of views that must vote for a class at a point before it gets a label
        (a count of views under either weighting, so one confident view labels a point).
    min_agreement : share of the votes the winner needs, in [0, 1].
    instance_min_iou : overlap two views' instances of one class need to be merged into one
        object (instance segmenters only; :mod:`crossdomain.transfer.instances`).

    Examples
    --------
    >>> TransferConfig(min_votes=2, radius_px=1).to_dict()["min_votes"]
    2
    >>> TransferConfig(weighting="max")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: weighting 'max': expected 'uniform' or 'confidence'
    """

    radius_px: int | None = None
    max_radius_px: int = 6
    visibility: str = "auto"
    abs_tol_m: float = 0.02
    rel_tol: float = 0.005
    weighting: str = "uniform"
    incidence_weighting: bool = False
    distance_scale_m: float | None = None
    min_votes: int = 1
    min_agreement: float = 0.5
    instance_min_iou: float = 0.25

    def __post_init__(self) -> None:
        if self.weighting not in ("uniform", "confidence"):
            raise ValidationError(f"weighting {self.weighting!r}: expected 'uniform' or 'confidence'")
        if self.radius_px is not None and self.radius_px < 0:
            raise ValidationError(f"radius_px: expected >= 0 or None, got {self.radius_px}")
        if self.visibility not in ("auto", *VISIBILITY_MODES):
            raise ValidationError(f"visibility {self.visibility!r}: expected one of auto, {', '.join(VISIBILITY_MODES)}")
        if not 0 <= self.min_agreement <= 1:
            raise ValidationError(f"min_agreement: expected a value in [0, 1], got {self.min_agreement}")
        if isinstance(self.min_votes, bool) or float(self.min_votes) != int(self.min_votes) or self.min_votes < 1:
            raise ValidationError(f"min_votes: expected a whole number of views >= 1, got {self.min_votes}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(eq=False)
class PrecomputedSegmentations:
    """Segmentations that already exist (hand masks, another tool's output), keyed by view name.

    Passed where a segmenter goes; the photos themselves are then not needed. Values are
    :class:`~crossdomain.core.segmentation.Segmentation` objects or (H, W) int label images.

    Examples
    --------
    >>> from crossdomain.core import ClassMap
    >>> segs = PrecomputedSegmentations(ClassMap(("background", "deck")), {"a.png": [[0, 1], [1, 1]]})
    >>> segs.for_view("a.png").label_image().tolist()
    [[0, 1], [1, 1]]
    >>> segs.for_view("b.png")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: segmentations: none for view 'b.png'
    """

    class_map: Any
    by_view: Mapping[str, Any]

    def for_view(self, name: str):
        from crossdomain.core.segmentation import Segmentation

        if name not in self.by_view:
            raise ValidationError(f"segmentations: none for view {name!r}")
        seg = self.by_view[name]
        return seg if isinstance(seg, Segmentation) else Segmentation(labels=np.asarray(seg, dtype=np.int32))


@dataclass(eq=False)
class ViewReport:
    """What one view contributed: points seen, votes cast, and how visibility was decided
    (rule, its parameters, share of in-view points hidden, share of the image covered).

    Examples
    --------
    >>> from crossdomain.transfer.visibility import ViewVisibility
    >>> vis = ViewVisibility("radius", 1, (0, 0), (0, 0), 0, in_view=4, visible=3, covered=0.5)
    >>> report = ViewReport("a.png", seen=3, labelled=2, visibility=vis)
    >>> report.radius_px, report.describe()
    (1, 'a.png: 3 seen, 2 labelled; radius 1 px: 25.0% of 4 points in view hidden, 50.0% of the image covered')
    """

    name: str
    seen: int
    labelled: int
    visibility: ViewVisibility

    @property
    def radius_px(self) -> int | None:
        return self.visibility.radius_px

    def describe(self) -> str:
        return f"{self.name}: {self.seen:,} seen, {self.labelled:,} labelled; {self.visibility.describe()}"


def visibility_mode(config: TransferConfig, observations: Any) -> str:
    """The visibility source ``config.visibility`` selects for a cloud with ``observations``
    (an :class:`~crossdomain.core.observations.Observations` or None).

    Examples
    --------
    >>> from crossdomain.core.observations import Observations
    >>> tracks = Observations.from_lists(["a.png"], [[0], [], [0]], kind="tracks")
    >>> visibility_mode(TransferConfig(), None), visibility_mode(TransferConfig(), tracks)
    ('zbuffer', 'tracks')
    >>> visibility_mode(TransferConfig(visibility="tracks"), None)
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: visibility 'tracks': the cloud carries no observations (SfM tracks or an MVS .vis); use 'zbuffer'
    """
    if config.visibility == "auto":
        return "zbuffer" if observations is None else ("tracks" if observations.kind == "tracks" else "both")
    if config.visibility != "zbuffer" and observations is None:
        raise ValidationError(f"visibility {config.visibility!r}: the cloud carries no observations (SfM tracks or "
                              "an MVS .vis); use 'zbuffer'")
    return config.visibility


@dataclass(eq=False)
class TransferResult:
    """The labelled cloud (input points and fields plus ``labels``, ``confidence``, ``votes``,
    ``views``), the vote table it was resolved from and a report per view (points seen, and the
    view's :class:`~crossdomain.transfer.visibility.ViewVisibility`).

    Examples
    --------
    >>> table = VoteTable(2, 3)
    >>> table.add(np.array([0]), np.array([2]))
    >>> result = TransferResult(resolve_cloud(PointCloud(np.zeros((2, 3))), table), table)
    >>> result.cloud.fields["labels"].tolist(), result.views
    ([2, -1], [])
    """

    cloud: PointCloud
    table: VoteTable
    views: list[ViewReport] = field(default_factory=list)


def image_source(images: Any) -> Callable[[Any], tuple[np.ndarray | None, Path | None]]:
    """A function ``view -> (image_rgb, None)`` for a mapping of view name to (H, W, 3) array, or
    ``view -> (None, path)`` for a folder holding ``view.name`` files (read by the caller).

    Raises ``FileNotFoundError`` for a missing folder (here) or image file (when called),
    ``ValidationError`` for a view the mapping lacks.

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera, Rigid3
    >>> from crossdomain.io.cameras import RigView
    >>> view = RigView("a.png", PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0), Rigid3.identity())
    >>> image, path = image_source({"a.png": np.zeros((3, 4, 3), np.uint8)})(view)
    >>> image.shape, path
    ((3, 4, 3), None)
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     load = image_source(tmp)
    ...     try:
    ...         load(view)
    ...     except FileNotFoundError as exc:
    ...         print(str(exc).replace(tmp, "TMP"))
    TMP/a.png: image of view 'a.png' not found
    """
    if isinstance(images, Mapping):
        def from_mapping(view):
            if view.name not in images:
                raise ValidationError(f"images: no image for view {view.name!r}")
            return np.asarray(images[view.name]), None
        return from_mapping
    folder = Path(images)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such image folder")

    def from_folder(view):
        p = folder / view.name
        if not p.is_file():
            raise FileNotFoundError(f"{p}: image of view {view.name!r} not found")
        return None, p
    return from_folder


def segment_view(view: Any, segmenter: Any, load: Callable | None, num_classes: int) -> tuple:
    """(image_rgb or None, Segmentation, (H, W) int32 labels) of one view, checked against its camera and
    ``num_classes``. ``load`` is :func:`image_source`'s function (None for precomputed segmentations).

    Examples
    --------
    >>> from crossdomain.core import ClassMap, PinholeCamera, Rigid3
    >>> from crossdomain.core.segmentation import Segmentation
    >>> from crossdomain.io.cameras import RigView
    >>> segs = PrecomputedSegmentations(ClassMap(("background", "car")), {"b.png": Segmentation(labels=[[0, 1]])})
    >>> view = RigView("b.png", PinholeCamera(width=2, height=1, fx=1.0, fy=1.0, cx=0.5, cy=0.0), Rigid3.identity())
    >>> image, seg, labels = segment_view(view, segs, None, 2)
    >>> image, labels.dtype, labels.tolist()
    (None, dtype('int32'), [[0, 1]])
    >>> segment_view(view, segs, None, 1)
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: segmenter: labels 0..1 for view 'b.png' lie outside its class map (-1..0)
    """
    from crossdomain.io.images import read_image

    image = None
    if isinstance(segmenter, PrecomputedSegmentations):
        seg = segmenter.for_view(view.name)
        view.camera.check_image(seg.label_image(), name=f"segmentation of view {view.name!r}")
    else:
        image, path = load(view)
        if image is None:
            image = read_image(path)
        view.camera.check_image(image, name=f"image of view {view.name!r}")
        if hasattr(segmenter, "segment_view"):  # prompted by the view (transfer.prompts.SeededSegmenter)
            seg = segmenter.segment_view(view, image)
        else:
            seg = segmenter.segment_file(path) if path is not None and hasattr(segmenter, "segment_file") \
                else segmenter.segment(image)
    labels = seg.label_image()
    if labels.shape != (view.camera.height, view.camera.width):
        raise ValidationError(f"segmenter: returned {labels.shape} labels for the "
                              f"{view.camera.width}x{view.camera.height} image of {view.name!r}")
    if labels.size and (labels.max() >= num_classes or labels.min() < -1):
        raise ValidationError(f"segmenter: labels {labels.min()}..{labels.max()} for view {view.name!r} lie outside "
                              f"its class map (-1..{num_classes - 1})")
    return image, seg, labels


def accumulate_views(table: VoteTable, points_in_world: np.ndarray, views: Iterable[Any], segmenter: Any,
                     images: Any, *, config: TransferConfig = TransferConfig(), normals: np.ndarray | None = None,
                     observations: Any = None, progress: bool = True,
                     instances: list | None = None,
                     on_view: Callable[[Any, np.ndarray | None, np.ndarray], None] | None = None) -> list[ViewReport]:
    """Segment each view's photo and add its votes to ``table`` (in place).

    Views whose names ``table.views_done`` already lists are skipped, so a saved table resumes
    where it stopped; the table is checked first (:meth:`VoteTable.check`: same cloud, class
    names and, for the views it holds, the same camera and pose) and a mismatch is an error.
    When ``instances`` is a list, the instance masks of each segmentation are lifted to the
    points too and appended to it (see :mod:`crossdomain.transfer.instances`).
    ``on_view(view, image_rgb, labels)`` is called for each view segmented (``image_rgb`` is None
    for precomputed segmentations), e.g. to keep thumbnails of the photos and masks.

    ``views`` are objects with ``name``, ``camera`` and ``cam_from_world`` (``crossdomain.io.cameras.RigView``,
    synthetic views, ...). ``images`` is a folder holding ``view.name`` files or a mapping from
    view name to (H, W, 3) uint8 RGB arrays. ``observations`` (the cloud's tracks or ``.vis``,
    :class:`~crossdomain.core.observations.Observations`) are used as ``config.visibility`` says.

    Examples
    --------
    >>> from crossdomain.core import ClassMap, PinholeCamera, Rigid3
    >>> from crossdomain.io.cameras import RigView
    >>> view = RigView("b.png", PinholeCamera(width=2, height=1, fx=1.0, fy=1.0, cx=0.5, cy=0.0), Rigid3.identity())
    >>> segs = PrecomputedSegmentations(ClassMap(("background", "car")), {"b.png": [[0, 1]]})
    >>> xyz = np.array([[-0.5, 0.0, 1.0], [0.5, 0.0, 1.0], [1.5, 0.0, 3.0]])   # point 2 behind point 1
    >>> table = VoteTable(3, 2)
    >>> [r.seen for r in accumulate_views(table, xyz, [view], segs, None, progress=False)]
    [2]
    >>> table.votes.tolist()
    [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]
    >>> accumulate_views(table, xyz, [view], segs, None, progress=False)   # done already: skipped
    []
    """
    if table.num_classes != len(segmenter.class_map):
        raise ValidationError(f"segmenter: {len(segmenter.class_map)} classes, the vote table has {table.num_classes}")
    views = list(views)
    table.bind(points_in_world, segmenter.class_map)
    table.check(views=views)
    mode = visibility_mode(config, observations)
    if observations is not None and observations.num_points != len(points_in_world):
        raise ValidationError(f"observations: hold {observations.num_points:,} points, the cloud {len(points_in_world):,}")
    precomputed = isinstance(segmenter, PrecomputedSegmentations)
    load = None if precomputed else image_source(images)
    if not precomputed and not isinstance(images, Mapping) and hasattr(segmenter, "mask_paths"):
        segmenter.mask_paths([Path(images) / v.name for v in views])  # one mask per photo, before any work
    views = [v for v in views if v.name not in table.views_done]
    reports = []
    from tqdm.auto import tqdm

    for view in tqdm(views, desc="views", unit="view", disable=not progress):
        image, seg, labels = segment_view(view, segmenter, load, table.num_classes)
        if on_view is not None:
            on_view(view, image, labels)
        observed = None if mode == "zbuffer" else observations.points_of(view.name)
        vv = view_votes(view.camera, view.cam_from_world, points_in_world, labels,
                        seg.confidence_image() if config.weighting == "confidence" else None,
                        radius_px=config.radius_px, visibility=mode, observed=observed,
                        max_radius_px=config.max_radius_px,
                        abs_tol_m=config.abs_tol_m, rel_tol=config.rel_tol, normals=normals,
                        incidence_weighting=config.incidence_weighting, distance_scale_m=config.distance_scale_m)
        if vv.point_index.size == 0:
            warnings.warn(f"view {view.name!r} sees no point of the cloud: check its pose and camera", stacklevel=2)
        table.add(vv.point_index, vv.labels, vv.weights)
        table.views_done.append(view.name)
        table.view_fingerprints[view.name] = view_fingerprint(view)
        if instances is not None and seg.instances:
            from crossdomain.transfer.instances import lift_instances
            instances.append(lift_instances(view, seg, points_in_world, radius_px=config.radius_px, normals=normals,
                                            abs_tol_m=config.abs_tol_m, rel_tol=config.rel_tol, visibility=mode,
                                            observed=observed))
        reports.append(ViewReport(view.name, int(vv.point_index.size), int((vv.labels >= 0).sum()), vv.visibility))
    return reports


def resolve_cloud(cloud: PointCloud, table: VoteTable, *, config: TransferConfig = TransferConfig()) -> PointCloud:
    """A copy of ``cloud`` with the fields ``labels``, ``confidence``, ``votes`` and ``views`` of
    ``table`` resolved under ``config``'s thresholds (see :func:`transfer_labels`).

    Examples
    --------
    >>> table = VoteTable(3, 3)
    >>> table.add(np.array([0, 0, 2]), np.array([2, 2, 1]))
    >>> out = resolve_cloud(PointCloud(np.zeros((3, 3))), table)
    >>> out.fields["labels"].tolist(), out.fields["views"].tolist()
    ([2, -1, 1], [2, 0, 1])
    >>> resolve_cloud(PointCloud(np.zeros((3, 3))), table, config=TransferConfig(min_votes=2)).fields["labels"].tolist()
    [2, -1, -1]
    """
    res = table.resolve(min_votes=config.min_votes, min_agreement=config.min_agreement)
    out = cloud.copy()
    out.set_field("labels", res.labels)
    out.set_field("confidence", res.confidence)
    out.set_field("votes", res.votes)
    out.set_field("views", res.views)
    return out


def transfer_labels(cloud: PointCloud, views: Sequence[Any], segmenter: Any, *, images: Any = None,
                    config: TransferConfig = TransferConfig(), table: VoteTable | None = None,
                    observations: Any = None, progress: bool = True,
                    on_view: Callable[[Any, np.ndarray | None, np.ndarray], None] | None = None) -> TransferResult:
    """Label a cloud from segmented photos by multi-view majority voting.

    Parameters
    ----------
    cloud : the points (and fields, kept) to label; ``normals`` is used for incidence weighting.
    views : objects with ``name``, ``camera``, ``cam_from_world``.
    segmenter : anything with ``class_map`` and ``segment(image_rgb) -> Segmentation``, or
        :class:`PrecomputedSegmentations`.
    images : folder with one file per ``view.name``, or a mapping name -> RGB array (not needed
        with precomputed segmentations).
    config : TransferConfig.
    table : a saved :class:`VoteTable` to resume from (its votes are kept and added to); it must
        be of this cloud, class map and, for the views it holds, these cameras and poses.
    observations : the cloud's own visibility (SfM tracks, MVS ``.vis``), an
        :class:`~crossdomain.core.observations.Observations`; see ``config.visibility``.
    on_view : called as ``on_view(view, image_rgb, labels)`` after each view is segmented.

    Returns
    -------
    TransferResult whose cloud holds every input point with ``labels`` (int32, -1 where no view
    gave enough evidence), ``confidence`` (winner's vote share), ``votes`` (total weight) and
    ``views`` (number of views that saw the point), and ``instance`` (int32 object id, -1 for
    none) when the segmenter returns instance masks.

    Examples
    --------
    One 4 x 3 px photo whose left half is deck and right half rail; point 1 lies behind point 0:

    >>> from crossdomain.core import ClassMap, PinholeCamera, Rigid3
    >>> from crossdomain.io.cameras import RigView
    >>> view = RigView("a.png", PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0), Rigid3.identity())
    >>> cloud = PointCloud(np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 4.0], [-1.5, 0.0, 2.0]]))  # point 1 behind 0
    >>> segs = PrecomputedSegmentations(ClassMap(("background", "deck", "rail")),
    ...                                 {"a.png": np.tile([1, 1, 2, 2], (3, 1))})   # left deck, right rail
    >>> result = transfer_labels(cloud, [view], segs, progress=False)
    >>> result.cloud.fields["labels"].tolist(), result.cloud.fields["views"].tolist()
    ([2, -1, 1], [1, 0, 1])
    """
    if table is None:
        table = VoteTable(len(cloud), len(segmenter.class_map))
    normals = cloud.fields.get("normals")
    lifted: list = []
    reports = accumulate_views(table, cloud.xyz, views, segmenter, images, config=config, normals=normals,
                               observations=observations, progress=progress, instances=lifted, on_view=on_view)
    out = resolve_cloud(cloud, table, config=config)
    if lifted:
        from crossdomain.transfer.instances import merge_lifted
        out.set_field("instance", merge_lifted(len(cloud), lifted, min_iou=config.instance_min_iou).instance)
    return TransferResult(cloud=out, table=table, views=reports)

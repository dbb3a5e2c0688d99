"""Feature-based filtering (bridge paper, section 3.3.2): rules as data, quantiles of the cloud.

A rule names classes, a feature, the side of a global quantile on which a label is *kept*, and
the quantile: ``FilterRule(("abutment", "railing"), "verticality", keep_if="above",
quantile=0.75)`` relabels abutment and railing points whose verticality is below the 0.75
quantile of verticality over the whole cloud as background. Quantiles are taken over all
points with a finite feature value, before any rule is applied; relabelling to background is
idempotent, so the order of the rules does not matter.

Rules load from and save to YAML or JSON (by file extension)::

    rules:
      - {classes: [abutment, railing], feature: verticality, keep_if: above, quantile: 0.75}
      - {classes: [], feature: surface_variation, keep_if: below, quantile: 0.75}
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterable, Literal, Mapping, Sequence

import numpy as np

from crossdomain.core.classmap import BACKGROUND, ClassMap
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.io.atomic import write_atomic


@dataclass(frozen=True)
class FilterRule:
    """Relabel points of ``classes`` as background unless ``feature`` is on the ``keep_if`` side.

    Parameters
    ----------
    classes : class names (looked up in a ClassMap) or integer labels; ``()`` means every
        class label (>= 1).
    feature : a key of :func:`~crossdomain.refine.compute_features`' output (``verticality``,
        ``surface_variation``, ``curvature``, ``planarity``, ...).
    keep_if : ``"above"``: keep the label where feature >= threshold; ``"below"``: keep it
        where feature <= threshold. Points with a NaN feature keep their label.
    quantile : in [0, 1]; the threshold is this quantile of the feature over the whole cloud.

    Examples
    --------
    >>> FilterRule(("railing",), "verticality", keep_if="above", quantile=0.75).to_dict()
    {'classes': ['railing'], 'feature': 'verticality', 'keep_if': 'above', 'quantile': 0.75}
    """

    classes: tuple[str | int, ...]
    feature: str
    keep_if: Literal["above", "below"]
    quantile: float

    def __post_init__(self) -> None:
        classes = self.classes
        if isinstance(classes, (str, int)):
            classes = (classes,)
        try:
            classes = tuple(classes)
        except TypeError:
            raise ValidationError(f"classes: expected a list of class names or labels, got {self.classes!r}") from None
        for c in classes:
            if isinstance(c, bool) or not isinstance(c, (str, int, np.integer)):
                raise ValidationError(f"classes: expected class names or integer labels, got {c!r}")
        object.__setattr__(self, "classes", tuple(int(c) if isinstance(c, np.integer) else c for c in classes))
        if not isinstance(self.feature, str) or not self.feature:
            raise ValidationError(f"feature: expected a feature name, got {self.feature!r}")
        if self.keep_if not in ("above", "below"):
            raise ValidationError(f"keep_if: expected 'above' or 'below', got {self.keep_if!r}")
        try:
            q = float(self.quantile)
        except (TypeError, ValueError):
            raise ValidationError(f"quantile: expected a number in [0, 1], got {self.quantile!r}") from None
        if not 0.0 <= q <= 1.0:
            raise ValidationError(f"quantile: expected a number in [0, 1], got {self.quantile!r}")
        object.__setattr__(self, "quantile", q)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["classes"] = list(self.classes)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "FilterRule":
        if not isinstance(d, Mapping):
            raise ValidationError(f"rule: expected a mapping, got {type(d).__name__}")
        missing = {"feature", "keep_if", "quantile"} - set(d)
        unknown = set(d) - {"classes", "feature", "keep_if", "quantile"}
        if missing or unknown:
            raise ValidationError(f"rule {dict(d)!r:.120}: missing keys {sorted(missing)}, unknown keys {sorted(unknown)}")
        return cls(tuple(d.get("classes") or ()), d["feature"], d["keep_if"], d["quantile"])


#: The bridge paper's rules (section 3.3.2). The second uses surface variation l3 / S, the
#: quantity the paper's text describes as curvature (see crossdomain.refine.features).
BRIDGE_RULES: tuple[FilterRule, ...] = (
    FilterRule(("abutment", "railing"), "verticality", keep_if="above", quantile=0.75),
    FilterRule((), "surface_variation", keep_if="below", quantile=0.75),
)


def rules_to_dicts(rules: Iterable[FilterRule]) -> list[dict]:
    """Plain dicts (for metadata and files).

    Examples
    --------
    >>> rules_to_dicts([FilterRule((), "curvature", keep_if="below", quantile=0.9)])
    [{'classes': [], 'feature': 'curvature', 'keep_if': 'below', 'quantile': 0.9}]
    """
    return [r.to_dict() for r in rules]


def rules_from_dicts(items: Any) -> tuple[FilterRule, ...]:
    """Rules from a list of dicts, or a mapping with a ``rules`` list.

    Examples
    --------
    >>> rules = rules_from_dicts({"rules": [{"classes": ["deck"], "feature": "planarity",
    ...                                      "keep_if": "above", "quantile": 0.5}]})
    >>> rules[0].classes, rules[0].feature, rules[0].quantile
    (('deck',), 'planarity', 0.5)
    >>> rules_from_dicts({"rule": []})
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: rules: expected a list or a mapping with 'rules', got keys ['rule']
    """
    if isinstance(items, Mapping):
        if "rules" not in items:
            raise ValidationError(f"rules: expected a list or a mapping with 'rules', got keys {sorted(items)}")
        items = items["rules"]
    if not isinstance(items, Sequence) or isinstance(items, (str, bytes)):
        raise ValidationError(f"rules: expected a list of rules, got {type(items).__name__}")
    return tuple(FilterRule.from_dict(d) for d in items)


def _format(path: Path) -> str:
    ext = path.suffix.lower()
    if ext in (".yaml", ".yml"):
        return "yaml"
    if ext == ".json":
        return "json"
    raise UnsupportedFormatError(f"{path}: expected a .yaml, .yml or .json rules file, got {ext or 'no extension'!r}")


def save_rules(rules: Iterable[FilterRule], path: str | os.PathLike) -> Path:
    """Write rules as ``{"rules": [...]}`` to a .yaml/.yml or .json file (atomically).

    Examples
    --------
    >>> import tempfile
    >>> p = save_rules(BRIDGE_RULES[:1], Path(tempfile.mkdtemp()) / "rules.json")
    >>> p.name, json.loads(p.read_text())["rules"][0]["feature"]
    ('rules.json', 'verticality')
    """
    path = Path(path)
    fmt = _format(path)
    doc = {"rules": rules_to_dicts(rules)}
    if fmt == "json":
        text = json.dumps(doc, indent=2) + "\n"
    else:
        import yaml
        text = yaml.safe_dump(doc, sort_keys=False)
    return write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def load_rules(path: str | os.PathLike) -> tuple[FilterRule, ...]:
    """Read rules written by :func:`save_rules` (or by hand in the same form).

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "rules.yaml"
    >>> _ = save_rules(BRIDGE_RULES, p)
    >>> load_rules(p) == BRIDGE_RULES
    True
    """
    path = Path(path)
    fmt = _format(path)
    text = path.read_text(encoding="utf-8")
    try:
        if fmt == "json":
            doc = json.loads(text)
        else:
            import yaml
            doc = yaml.safe_load(text)
    except Exception as exc:
        raise FileFormatError(f"{path}: not valid {fmt.upper()} ({exc})") from None
    try:
        return rules_from_dicts(doc)
    except ValidationError as exc:
        raise FileFormatError(f"{path}: {exc}") from None


def rule_thresholds(features: Mapping[str, np.ndarray], rules: Iterable[FilterRule]) -> list[float]:
    """The global quantile threshold of each rule (NaN when the feature has no finite value).

    Examples
    --------
    >>> feats = {"verticality": np.array([0.0, 10.0, 20.0, np.nan]), "curvature": np.full(4, np.nan)}
    >>> rules = [FilterRule((), "verticality", keep_if="above", quantile=0.5),
    ...          FilterRule((), "curvature", keep_if="below", quantile=0.5)]
    >>> rule_thresholds(feats, rules)
    [10.0, nan]
    """
    out = []
    for rule in rules:
        values = _feature(features, rule.feature)
        finite = values[np.isfinite(values)]
        out.append(float(np.quantile(finite, rule.quantile)) if finite.size else float("nan"))
    return out


def _feature(features: Mapping[str, np.ndarray], name: str) -> np.ndarray:
    if name not in features:
        raise ValidationError(f"rule feature {name!r}: not in the features (have {sorted(features)})")
    values = np.asarray(features[name], dtype=np.float64)
    if values.ndim != 1:
        raise ValidationError(f"rule feature {name!r}: expected an (N,) array, got shape {values.shape}")
    return values


def _class_labels(rule: FilterRule, class_map: ClassMap | None) -> np.ndarray | None:
    if not rule.classes:
        return None
    labels = []
    for c in rule.classes:
        if isinstance(c, str):
            if class_map is None:
                raise ValidationError(f"rule classes {list(rule.classes)}: class names need a class_map")
            labels.append(class_map.index(c))
        else:
            labels.append(int(c))
    return np.asarray(labels, dtype=np.int64)


def apply_filter_rules(labels: Any, features: Mapping[str, np.ndarray], rules: Iterable[FilterRule] = BRIDGE_RULES,
                       *, class_map: ClassMap | None = None, thresholds: Sequence[float] | None = None) -> np.ndarray:
    """Relabel as background (0) the labelled points that break a rule.

    Parameters
    ----------
    labels : (N,) int labels (-1 unlabelled, 0 background, 1.. classes).
    features : per-point (N,) features, as from :func:`~crossdomain.refine.compute_features`.
    rules : the rules; the paper's :data:`BRIDGE_RULES` by default.
    class_map : resolves class names in the rules (required when a rule names classes).
    thresholds : one threshold per rule (default: :func:`rule_thresholds` of ``features``), e.g.
        quantiles of a whole survey when filtering it tile by tile.

    Returns
    -------
    (N,) int32 labels; only points with a class label (>= 1) change, and only to 0.

    Examples
    --------
    >>> cm = ClassMap(("background", "deck", "railing"))
    >>> feats = {"verticality": np.array([5.0, 80.0, 85.0, 90.0]), "surface_variation": np.zeros(4)}
    >>> rule = FilterRule(("railing",), "verticality", keep_if="above", quantile=0.25)
    >>> apply_filter_rules([2, 2, 1, 2], feats, [rule], class_map=cm).tolist()
    [0, 2, 1, 2]
    """
    lab = np.asarray(labels)
    if lab.ndim != 1 or not np.issubdtype(lab.dtype, np.integer):
        raise ValidationError(f"labels: expected an (N,) integer array, got shape {lab.shape} {lab.dtype}")
    rules = tuple(rules)
    for r in rules:
        if not isinstance(r, FilterRule):
            raise ValidationError(f"rules: expected FilterRule items, got {type(r).__name__}")
    if thresholds is None:
        thresholds = rule_thresholds(features, rules)
    if len(thresholds) != len(rules):
        raise ValidationError(f"thresholds: expected {len(rules)} (one per rule), got {len(thresholds)}")
    out = lab.astype(np.int32, copy=True)
    relabel = np.zeros(lab.shape, dtype=bool)
    for rule, threshold in zip(rules, thresholds):
        values = _feature(features, rule.feature)
        if values.shape != lab.shape:
            raise ValidationError(f"rule feature {rule.feature!r}: expected {lab.shape[0]:,} values, got {values.shape[0]:,}")
        if not np.isfinite(threshold):
            continue
        cls = _class_labels(rule, class_map)
        target = lab >= 1 if cls is None else np.isin(lab, cls) & (lab >= 1)
        with np.errstate(invalid="ignore"):
            breaks = values < threshold if rule.keep_if == "above" else values > threshold
        relabel |= target & breaks
    out[relabel] = BACKGROUND
    return out


class FilterRuleWarning(UserWarning):
    """A filter rule was skipped for a class: the class is not in the class map, or the rule
    would remove more than the allowed share of it.

    Examples
    --------
    The bridge workflow issues :attr:`FilterOutcome.warnings` as this category, so a caller can
    silence or collect them:

    >>> import warnings
    >>> cm = ClassMap(("background", "deck"))
    >>> out = filter_labels([1, 1], {"verticality": np.zeros(2), "surface_variation": np.zeros(2)}, class_map=cm)
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always", FilterRuleWarning)
    ...     warnings.warn(out.warnings[0], FilterRuleWarning)
    >>> issubclass(caught[0].category, UserWarning), str(caught[0].message).split(": ")[0]
    (True, 'filter rule 1 (verticality above its 0.75 quantile, abutment, railing) skipped')
    """


def describe_rule(rule: FilterRule, index: int) -> str:
    """One-line description of a rule: ``rule 2 (surface_variation below its 0.75 quantile, all classes)``.

    Examples
    --------
    >>> describe_rule(BRIDGE_RULES[0], 0)
    'rule 1 (verticality above its 0.75 quantile, abutment, railing)'
    """
    who = ", ".join(str(c) for c in rule.classes) if rule.classes else "all classes"
    return f"rule {index + 1} ({rule.feature} {rule.keep_if} its {rule.quantile:g} quantile, {who})"


@dataclass(eq=False)
class FilterOutcome:
    """Labels after filtering and what each rule did.

    Attributes
    ----------
    labels : (N,) int32 filtered labels.
    removals : one dict per (rule, class) the rule targets: ``rule`` (1-based), ``feature``,
        ``class``, ``labelled`` (points of the class before filtering), ``breaking`` (of those,
        points on the wrong side of the threshold), ``removed`` (relabelled to background by
        this rule: ``breaking``, or 0 when the class was exempt), ``right`` (of the removed,
        points whose true class differs from the label removed; None without truth),
        ``exempt`` (why the class kept its points, or None).
    removed_per_class : {class name: points relabelled to background by any rule}.
    warnings : one line per rule or class skipped.
    thresholds : the threshold of each rule.

    Examples
    --------
    >>> cm = ClassMap(("background", "deck"))
    >>> rule = FilterRule(("deck",), "planarity", keep_if="above", quantile=0.5)
    >>> out = filter_labels([1, 1, 1], {"planarity": np.array([0.1, 0.5, 0.9])}, [rule], class_map=cm)
    >>> type(out).__name__, out.labels.tolist(), out.removed_per_class, out.thresholds
    ('FilterOutcome', [0, 1, 1], {'deck': 1}, [0.5])
    """

    labels: np.ndarray
    removals: list[dict]
    removed_per_class: dict[str, int]
    warnings: list[str]
    thresholds: list[float]


def filter_labels(labels: Any, features: Mapping[str, np.ndarray], rules: Iterable[FilterRule] = BRIDGE_RULES, *,
                  class_map: ClassMap, max_class_share: float = 1.0, truth: Any = None, valid: Any = None,
                  thresholds: Sequence[float] | None = None) -> FilterOutcome:
    """:func:`apply_filter_rules` for any class map, with per-class protection and accounting.

    Unlike :func:`apply_filter_rules`, a rule naming classes that the class map lacks does not
    fail: it applies to the named classes that exist, and a warning names the rest (a rule with
    none of its classes is skipped). A rule that would relabel more than ``max_class_share`` of
    a class's labelled points leaves that class alone, with a warning: thin classes (railings,
    cables, poles) have high surface variation everywhere, and the paper's curvature rule takes
    all of them for clutter (its railing recall fell to 8 %).

    Parameters
    ----------
    labels : (N,) int labels (-1 unlabelled, 0 background, 1.. classes).
    features : per-point features (:func:`~crossdomain.refine.compute_features`).
    rules : the rules.
    class_map : names of the labels.
    max_class_share : in (0, 1]; 1 applies every rule in full (the paper).
    truth : optional (N,) int true classes; fills ``right`` in the removals.
    valid : optional (N,) bool; thresholds are quantiles over these points only and other
        points are never relabelled (e.g. the outliers removed before).
    thresholds : one per rule (default: the quantiles over ``valid`` points).

    Returns
    -------
    FilterOutcome

    Examples
    --------
    >>> cm = ClassMap(("background", "board", "wire"))
    >>> feats = {"surface_variation": np.array([0.0, 0.0, 0.0, 0.3, 0.25, 0.25, 0.25]), "verticality": np.zeros(7)}
    >>> rules = (FilterRule(("abutment",), "verticality", keep_if="above", quantile=0.75),
    ...          FilterRule((), "surface_variation", keep_if="below", quantile=0.4))
    >>> out = filter_labels([1, 1, 1, 1, 2, 2, 2], feats, rules, class_map=cm, max_class_share=0.5)
    >>> out.labels.tolist()
    [1, 1, 1, 0, 2, 2, 2]
    >>> [(r["class"], r["removed"]) for r in out.removals]
    [('board', 1), ('wire', 0)]
    >>> len(out.warnings)
    2
    """
    lab, ok, t, share = _check_filter_inputs(labels, max_class_share, valid, truth)
    rules = tuple(rules)
    if thresholds is None:
        masked = {}
        for rule in rules:
            v = _feature(features, rule.feature)
            masked[rule.feature] = v if valid is None else np.where(ok, v, np.nan)
        thresholds = rule_thresholds(masked, rules)
    if len(thresholds) != len(rules):
        raise ValidationError(f"thresholds: expected {len(rules)} (one per rule), got {len(thresholds)}")
    names = list(class_map.names)
    relabel = np.zeros(lab.shape, bool)
    removals: list[dict] = []
    warns: list[str] = []
    present = [c for c in range(1, len(names)) if ((lab == c) & ok).any()]
    for i, (rule, threshold) in enumerate(zip(rules, thresholds)):
        if not isinstance(rule, FilterRule):
            raise ValidationError(f"rules: expected FilterRule items, got {type(rule).__name__}")
        values = _feature(features, rule.feature)
        if values.shape != lab.shape:
            raise ValidationError(f"rule feature {rule.feature!r}: expected {lab.shape[0]:,} values, got {values.shape[0]:,}")
        wanted, warning = _rule_classes(rule, i, names, present)
        if warning:
            warns.append(warning)
        if not np.isfinite(threshold):
            continue
        with np.errstate(invalid="ignore"):
            breaks = (values < threshold if rule.keep_if == "above" else values > threshold) & ok
        for c in wanted:
            mine = (lab == c) & ok
            n_class = int(mine.sum())
            hit = mine & breaks
            n_hit = int(hit.sum())
            exempt = None
            if n_class and n_hit > share * n_class:
                exempt = f"would remove {n_hit / n_class:.0%}, more than {share:.0%}"
                warns.append(f"filter {describe_rule(rule, i)} would remove {n_hit:,} of {n_class:,} {names[c]} points "
                             f"({n_hit / n_class:.0%}, more than max_class_share {share:.0%}): {names[c]} kept")
            else:
                relabel |= hit
            removed = 0 if exempt else n_hit
            right = None if t is None else 0 if exempt else int((hit & (t != c)).sum())
            removals.append({"rule": i + 1, "feature": rule.feature, "class": names[c], "labelled": n_class,
                             "breaking": n_hit, "removed": removed, "right": right, "exempt": exempt})
    out = lab.astype(np.int32, copy=True)
    out[relabel] = BACKGROUND
    per_class = {names[c]: int((relabel & (lab == c)).sum()) for c in range(1, len(names))}
    return FilterOutcome(labels=out, removals=removals, removed_per_class=per_class, warnings=warns,
                         thresholds=[float(x) for x in thresholds])


def _check_filter_inputs(labels: Any, max_class_share: float, valid: Any, truth: Any) -> tuple:
    """``(labels, valid, truth or None, max_class_share)`` of :func:`filter_labels`, checked."""
    lab = np.asarray(labels)
    if lab.ndim != 1 or not np.issubdtype(lab.dtype, np.integer):
        raise ValidationError(f"labels: expected an (N,) integer array, got shape {lab.shape} {lab.dtype}")
    share = float(max_class_share)
    if not 0.0 < share <= 1.0:
        raise ValidationError(f"max_class_share: expected a value in (0, 1], got {max_class_share!r}")
    ok = np.ones(lab.shape, bool) if valid is None else np.asarray(valid, dtype=bool)
    if ok.shape != lab.shape:
        raise ValidationError(f"valid: expected shape {lab.shape}, got {ok.shape}")
    t = None if truth is None else np.asarray(truth)
    if t is not None and t.shape != lab.shape:
        raise ValidationError(f"truth: expected shape {lab.shape}, got {t.shape}")
    return lab, ok, t, share


def _rule_classes(rule: FilterRule, i: int, names: list[str], present: list[int]) -> tuple[list[int], str | None]:
    """``(class ids the rule applies to, warning or None)``: a rule without classes applies to
    every ``present`` class; names missing from the class map are dropped with a warning."""
    if not rule.classes:
        return present, None
    wanted, missing = [], []
    for c in rule.classes:
        if isinstance(c, str):
            (wanted.append(names.index(c)) if c in names else missing.append(c))
        elif 1 <= int(c) < len(names):
            wanted.append(int(c))
        else:
            missing.append(str(c))
    if not missing:
        return wanted, None
    what = "skipped" if not wanted else f"applied to {', '.join(names[c] for c in wanted)} only"
    return wanted, (f"filter {describe_rule(rule, i)} {what}: no class {', '.join(missing)} in the class map "
                    f"({', '.join(names)}); bind rules to your classes with --config (see docs/refine.md)")

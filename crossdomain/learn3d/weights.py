"""The weights file of a trained network: one ``.pt`` that loads with ``torch.load(weights_only=True)``.

Layout (plain containers of tensors, strings and numbers, nothing pickled beyond that)::

    {"format": "crossdomain.learn3d", "version": 1,
     "state_dict": {parameter name: tensor},
     "arch": "dgpointnet" | "pointnet" | "pointnet2" | "dgcnn" | "contextual" (absent: dgpointnet),
     "net": the architecture's config (NetConfig, PointNet2Config, ContextualConfig) as a dict,
     "blocks": BlockConfig as a dict,
     "features": [[field name, channels], ...] (the input features; absent: none),
     "class_map": {"names": [...], "colors": [[r, g, b], ...], "asprs_codes": [...] or None},
     "meta": {"epoch": ..., "val_miou": ..., "train_clouds": [...], ...}}

An ensemble (``crossdomain train3d --ensemble N``) holds ``"members": [state_dict, ...]`` in
place of ``"state_dict"``, all of the one architecture; :func:`load_model` gives it as one
:class:`~crossdomain.learn3d.ensemble_net.Ensemble` whose scores average the members'.

A file that is not of this layout (a torchvision state dict, a checkpoint of another tool), a
state dict that does not fit the architecture it names, or a class map whose size differs from
the network's outputs is a :class:`~crossdomain.core.errors.FileFormatError` naming the file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.learn3d.config import BlockConfig, NetConfig
from crossdomain.learn3d.features import FeatureSpec

FORMAT = "crossdomain.learn3d"
VERSION = 1


@dataclass(frozen=True)
class ModelInfo:
    """What a weights file says besides its parameters (``net``: the config of ``arch``).

    Examples
    --------
    >>> info = ModelInfo(NetConfig(num_classes=2), BlockConfig(), ClassMap(("ground", "car")))
    >>> info.arch, info.features, len(info.class_map)
    ('dgpointnet', (), 2)
    """

    net: NetConfig
    blocks: BlockConfig
    class_map: ClassMap
    meta: dict = field(default_factory=dict)
    arch: str = "dgpointnet"
    features: tuple[FeatureSpec, ...] = ()


def class_map_dict(class_map: ClassMap) -> dict:
    """The ``"class_map"`` entry of a weights file: names, colours and codes as plain lists.

    Examples
    --------
    >>> class_map_dict(ClassMap(("ground", "car"), colors=[[0, 0, 0], [255, 0, 0]]))
    {'names': ['ground', 'car'], 'colors': [[0, 0, 0], [255, 0, 0]], 'asprs_codes': None}
    """
    return {"names": list(class_map.names), "colors": class_map.colors.tolist(),
            "asprs_codes": None if class_map.asprs_codes is None else list(class_map.asprs_codes)}


def weights_payload(net: Any, info: ModelInfo) -> dict:
    """The dict that :func:`save_weights` writes (parameters copied to the CPU).

    Examples
    --------
    >>> from crossdomain.learn3d.ablations import PointNetSeg
    >>> cfg = NetConfig(num_classes=2, k=4).scaled(0.125)
    >>> info = ModelInfo(cfg, BlockConfig(), ClassMap(("ground", "car")), arch="pointnet")
    >>> payload = weights_payload(PointNetSeg(cfg), info)
    >>> payload["format"], payload["arch"], payload["class_map"]["names"], "state_dict" in payload
    ('crossdomain.learn3d', 'pointnet', ['ground', 'car'], True)
    """
    from crossdomain.io.config import config_to_dict

    def state(module: Any) -> dict:
        return {k: v.detach().cpu().clone() for k, v in module.state_dict().items()}

    members = getattr(net, "members", None)
    params = {"members": [state(m) for m in members]} if members is not None else {"state_dict": state(net)}
    return {"format": FORMAT, "version": VERSION, **params, "arch": info.arch,
            "net": config_to_dict(info.net), "blocks": config_to_dict(info.blocks),
            "features": [[f.name, f.channels] for f in info.features],
            "class_map": class_map_dict(info.class_map), "meta": dict(info.meta)}


def save_weights(path: str | os.PathLike, net: Any, info: ModelInfo) -> Path:
    """Write the network's weights, architecture, block settings and class map, atomically.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.learn3d.ablations import PointNetSeg
    >>> cfg = NetConfig(num_classes=2, k=4).scaled(0.125)
    >>> info = ModelInfo(cfg, BlockConfig(), ClassMap(("ground", "car")), arch="pointnet")
    >>> path = save_weights(Path(tempfile.mkdtemp()) / "model.pt", PointNetSeg(cfg), info)
    >>> path.name, read_torch_file(path)["arch"]
    ('model.pt', 'pointnet')
    """
    import torch

    from crossdomain.io.atomic import write_atomic

    payload = weights_payload(net, info)
    return write_atomic(Path(path), lambda tmp: torch.save(payload, tmp))


def read_torch_file(path: str | os.PathLike, *, what: str = "weights") -> Any:
    """``torch.load(path, map_location="cpu", weights_only=True)`` with one-line errors.

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "notes.pt"
    >>> _ = path.write_text("not a torch file")
    >>> try:
    ...     read_torch_file(path)
    ... except FileFormatError as exc:
    ...     print(str(exc).split(": ", 1)[1][:50])
    not a torch file that loads with weights_only=True
    """
    import torch

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such {what} file")
    try:
        return torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # UnpicklingError, RuntimeError, EOFError, ... depending on the file
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise FileFormatError(f"{p}: not a torch file that loads with weights_only=True ({first[:200]})") from None


def parse_info(data: Any, *, path: str | os.PathLike) -> ModelInfo:
    """The :class:`ModelInfo` of a loaded weights payload (see the module docstring).

    Examples
    --------
    >>> parse_info({"conv1.weight": None}, path="resnet.pt")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.FileFormatError: resnet.pt: not a crossdomain 3D network weights file (found a bare state dict; expected one written by 'crossdomain train3d')
    """
    from crossdomain.io.config import config_from_dict

    if not isinstance(data, dict) or data.get("format") != FORMAT:
        kind = "a bare state dict" if isinstance(data, dict) and "format" not in data else type(data).__name__
        raise FileFormatError(f"{path}: not a crossdomain 3D network weights file (found {kind}; "
                              "expected one written by 'crossdomain train3d')")
    if data.get("version") != VERSION:
        raise FileFormatError(f"{path}: weights file version {data.get('version')!r}, this crossdomain reads {VERSION}")
    from crossdomain.learn3d.arch_configs import ARCHS, config_class

    arch = data.get("arch", "dgpointnet")
    if arch not in ARCHS:
        raise FileFormatError(f"{path}: architecture {arch!r}, this crossdomain knows {sorted(ARCHS)}")
    try:
        net = config_from_dict(config_class(arch), data["net"], where=f"{path} net")
        features = tuple(FeatureSpec(str(n), int(c)) for n, c in data.get("features", []))
        blocks = config_from_dict(BlockConfig, {"height_context_m": None, **data["blocks"]},  # older files: whole cloud
                                  where=f"{path} blocks")
        cm = data["class_map"]
        class_map = ClassMap(tuple(cm["names"]), colors=cm.get("colors"), asprs_codes=cm.get("asprs_codes"))
    except (KeyError, TypeError, ValidationError) as exc:
        raise FileFormatError(f"{path}: damaged weights file ({exc})") from None
    if len(class_map) != net.num_classes:
        raise FileFormatError(f"{path}: class map of {len(class_map)} classes {list(class_map.names)} "
                              f"but a network with {net.num_classes} outputs")
    from crossdomain.learn3d.config import IN_CHANNELS
    from crossdomain.learn3d.features import feature_channels

    if net.in_channels != IN_CHANNELS + feature_channels(features):
        raise FileFormatError(f"{path}: a network of {net.in_channels} input channels but features "
                              f"{[[f.name, f.channels] for f in features]} (expected {IN_CHANNELS} + their channels)")
    return ModelInfo(net, blocks, class_map, dict(data.get("meta") or {}), arch, features)


def load_state(net: Any, state: Any, *, path: str | os.PathLike) -> None:
    """Load ``state`` into ``net``, strictly, with one-line errors naming the mismatch.

    Examples
    --------
    >>> import torch
    >>> from crossdomain.learn3d.ablations import PointNetSeg
    >>> _ = torch.manual_seed(0)
    >>> a, b = (PointNetSeg(NetConfig(num_classes=2, k=4).scaled(0.125)) for _ in range(2))
    >>> load_state(b, a.state_dict(), path="model.pt")
    >>> all(torch.equal(a.state_dict()[k], v) for k, v in b.state_dict().items())
    True
    >>> load_state(b, {}, path="model.pt")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.FileFormatError: model.pt: no parameters in the weights file
    """
    from crossdomain.segmenters._torch import load_into

    if not isinstance(state, dict) or not state:
        raise FileFormatError(f"{path}: no parameters in the weights file")
    c = net.config
    if isinstance(c, NetConfig):
        what = (f"the 3D network it describes ({c.num_classes} classes, EdgeConv {list(map(list, c.edge_convs))}, "
                f"PointNet {list(c.point_mlp1)}+{list(c.point_mlp2)}, head {list(c.head)}, {c.in_channels} inputs)")
    else:
        what = (f"the 3D network it describes ({type(net).__name__}, {c.num_classes} classes, "
                f"encoder {list(map(list, c.sa_mlps))}, {c.in_channels} inputs)")
    load_into(net, state, path=path, what=what)


def load_model(path: str | os.PathLike, *, device: str = "cpu") -> tuple[Any, ModelInfo]:
    """The trained network (in eval mode, on ``device``) and its :class:`ModelInfo`.

    Raises
    ------
    FileNotFoundError
        No such file.
    FileFormatError
        Not a crossdomain 3D network file, or one whose parameters or class map do not fit the
        architecture it names (another architecture, width or class count).

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.learn3d.arch_configs import build_network
    >>> cfg = NetConfig(num_classes=3, k=4).scaled(0.125)
    >>> names = ClassMap(("ground", "car", "pole"))
    >>> info = ModelInfo(cfg, BlockConfig(), names, arch="dgcnn")
    >>> out = save_weights(Path(tempfile.mkdtemp()) / "dgcnn.pt", build_network("dgcnn", cfg), info)
    >>> net, info = load_model(out)
    >>> type(net).__name__, net.training, info.arch, info.class_map.names
    ('DGCNNSeg', False, 'dgcnn', ('ground', 'car', 'pole'))
    """
    from crossdomain.learn3d.arch_configs import build_network
    from crossdomain.segmenters._torch import torch_device

    data = read_torch_file(path)
    info = parse_info(data, path=path)
    if "members" in data:
        from crossdomain.learn3d.ensemble_net import Ensemble

        states = data["members"]
        if not isinstance(states, list) or not states:
            raise FileFormatError(f"{path}: an ensemble without members")
        members = [build_network(info.arch, info.net) for _ in states]
        for m, state in zip(members, states):
            load_state(m, state, path=path)
        net = Ensemble(members)
    else:
        net = build_network(info.arch, info.net)
        load_state(net, data.get("state_dict"), path=path)
    return net.to(torch_device(device)).eval(), info

"""The weights file of a trained network: one ``.pt`` that loads with ``torch.load(weights_only=True)``.

Layout (plain containers of tensors, strings and numbers, nothing pickled beyond that)::

    {"format": "crossdomain.learn3d", "version": 1,
     "state_dict": {parameter name: tensor},
     "net": NetConfig as a dict, "blocks": BlockConfig as a dict,
     "class_map": {"names": [...], "colors": [[r, g, b], ...], "asprs_codes": [...] or None},
     "meta": {"epoch": ..., "val_miou": ..., "train_clouds": [...], ...}}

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

FORMAT = "crossdomain.learn3d"
VERSION = 1


@dataclass(frozen=True)
class ModelInfo:
    """What a weights file says besides its parameters."""

    net: NetConfig
    blocks: BlockConfig
    class_map: ClassMap
    meta: dict = field(default_factory=dict)


def class_map_dict(class_map: ClassMap) -> dict:
    return {"names": list(class_map.names), "colors": class_map.colors.tolist(),
            "asprs_codes": None if class_map.asprs_codes is None else list(class_map.asprs_codes)}


def weights_payload(net: Any, info: ModelInfo) -> dict:
    """The dict that :func:`save_weights` writes (parameters copied to the CPU)."""
    from crossdomain.io.config import config_to_dict

    return {"format": FORMAT, "version": VERSION,
            "state_dict": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()},
            "net": config_to_dict(info.net), "blocks": config_to_dict(info.blocks),
            "class_map": class_map_dict(info.class_map), "meta": dict(info.meta)}


def save_weights(path: str | os.PathLike, net: Any, info: ModelInfo) -> Path:
    """Write the network's weights, architecture, block settings and class map, atomically."""
    import torch

    from crossdomain.io.atomic import write_atomic

    payload = weights_payload(net, info)
    return write_atomic(Path(path), lambda tmp: torch.save(payload, tmp))


def read_torch_file(path: str | os.PathLike, *, what: str = "weights") -> Any:
    """``torch.load(path, map_location="cpu", weights_only=True)`` with one-line errors."""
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
    """The :class:`ModelInfo` of a loaded weights payload (see the module docstring)."""
    from crossdomain.io.config import config_from_dict

    if not isinstance(data, dict) or data.get("format") != FORMAT:
        kind = "a bare state dict" if isinstance(data, dict) and "format" not in data else type(data).__name__
        raise FileFormatError(f"{path}: not a crossdomain 3D network weights file (found {kind}; "
                              "expected one written by 'crossdomain train3d')")
    if data.get("version") != VERSION:
        raise FileFormatError(f"{path}: weights file version {data.get('version')!r}, this crossdomain reads {VERSION}")
    try:
        net = config_from_dict(NetConfig, data["net"], where=f"{path} net")
        blocks = config_from_dict(BlockConfig, {"height_context_m": None, **data["blocks"]},  # older files: whole cloud
                                  where=f"{path} blocks")
        cm = data["class_map"]
        class_map = ClassMap(tuple(cm["names"]), colors=cm.get("colors"), asprs_codes=cm.get("asprs_codes"))
    except (KeyError, TypeError, ValidationError) as exc:
        raise FileFormatError(f"{path}: damaged weights file ({exc})") from None
    if len(class_map) != net.num_classes:
        raise FileFormatError(f"{path}: class map of {len(class_map)} classes {list(class_map.names)} "
                              f"but a network with {net.num_classes} outputs")
    return ModelInfo(net, blocks, class_map, dict(data.get("meta") or {}))


def load_state(net: Any, state: Any, *, path: str | os.PathLike) -> None:
    """Load ``state`` into ``net``, strictly, with one-line errors naming the mismatch."""
    from crossdomain.segmenters._torch import load_into

    if not isinstance(state, dict) or not state:
        raise FileFormatError(f"{path}: no parameters in the weights file")
    c = net.config
    what = (f"the 3D network it describes ({c.num_classes} classes, EdgeConv {list(map(list, c.edge_convs))}, "
            f"PointNet {list(c.point_mlp1)}+{list(c.point_mlp2)}, head {list(c.head)})")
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
    """
    from crossdomain.learn3d.net import DGPointNet
    from crossdomain.segmenters._torch import torch_device

    data = read_torch_file(path)
    info = parse_info(data, path=path)
    net = DGPointNet(info.net)
    load_state(net, data.get("state_dict"), path=path)
    return net.to(torch_device(device)).eval(), info

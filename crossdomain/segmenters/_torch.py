"""What the torch segmenters share: device choice, weight files, input normalisation.

torch is imported inside each function, never at module import.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.segmenters.base import check_device

#: ImageNet channel mean and standard deviation (RGB, on [0, 1] intensities).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def torch_device(device: str) -> Any:
    """``torch.device`` for 'cpu', 'cuda' or 'cuda:N'; a clear error when CUDA is not there."""
    import torch

    device = check_device(device)
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            built = torch.version.cuda or "no CUDA"
            raise ValidationError(
                f"device: {device!r} requested but CUDA is not available (torch {torch.__version__}, built with {built}, "
                "sees no GPU); use device='cpu'")
        index = int(device.partition(":")[2] or 0)
        if index >= torch.cuda.device_count():
            raise ValidationError(f"device: {device!r} requested but only {torch.cuda.device_count()} CUDA device(s) are present")
    return torch.device(device)


def load_state_dict_file(path: str | os.PathLike) -> dict[str, Any]:
    """Read a state dict with ``torch.load(..., weights_only=True)`` onto the CPU.

    Accepts a bare state dict or a training checkpoint holding one under ``"model"`` or
    ``"state_dict"`` (the torchvision reference scripts' layout).

    Raises
    ------
    FileNotFoundError
        No such file.
    FileFormatError
        Not a torch file, or not a mapping of parameter names to tensors.
    """
    import torch

    import zipfile

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such weights file")
    expected = ("expected a PyTorch state dict saved with torch.save (.pt / .pth), such as the OUT.pt that "
                "`crossdomain train` writes")
    with open(p, "rb") as f:
        legacy = f.read(1) == b"\x80"  # the pickle protocol mark of torch's pre-1.6 format
    if not (legacy or zipfile.is_zipfile(p)):
        raise FileFormatError(f"{p}: not a torch weights file; {expected}")
    try:
        data = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises UnpicklingError, RuntimeError, EOFError, ... by file
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise FileFormatError(f"{p}: not a torch weights file that holds only tensors ({first[:120]}); {expected}") \
            from None
    if isinstance(data, dict):
        for key in ("model", "state_dict"):
            if key in data and isinstance(data[key], dict):
                data = data[key]
                break
    if not isinstance(data, dict) or not data or not all(isinstance(k, str) and torch.is_tensor(v) for k, v in data.items()):
        raise FileFormatError(f"{p}: expected a state dict (parameter name -> tensor), got {type(data).__name__}")
    return data


def load_into(model: Any, state_dict: dict[str, Any], *, path: str | os.PathLike, what: str) -> None:
    """``model.load_state_dict(state_dict)``, strict except for BatchNorm's ``num_batches_tracked``
    counters (absent from checkpoints of models built with frozen BatchNorm).

    Raises
    ------
    FileFormatError
        The weights do not fit (the message names the file, the model and the first mismatches).
    """
    try:
        result = model.load_state_dict(state_dict, strict=False)
    except RuntimeError as exc:  # size mismatches are raised even when strict=False
        lines = [s.strip() for s in str(exc).splitlines() if "size mismatch" in s][:3]
        raise FileFormatError(f"{path}: weights do not fit {what}: {'; '.join(lines) or str(exc)[:300]}") from None
    missing = [k for k in result.missing_keys if not k.endswith("num_batches_tracked")]
    if missing or result.unexpected_keys:
        parts = []
        if missing:
            parts.append(f"{len(missing)} missing (e.g. {missing[:3]})")
        if result.unexpected_keys:
            parts.append(f"{len(result.unexpected_keys)} unexpected (e.g. {result.unexpected_keys[:3]})")
        raise FileFormatError(f"{path}: weights do not fit {what}: parameters {' and '.join(parts)}")


def to_normalised_batch(images_rgb: np.ndarray, device: Any) -> Any:
    """(B, H, W, 3) uint8 RGB -> (B, 3, H, W) float32 tensor on ``device``, ImageNet-normalised."""
    import torch

    x = torch.from_numpy(np.ascontiguousarray(images_rgb)).to(device).permute(0, 3, 1, 2).float().div_(255.0)
    mean = torch.tensor(IMAGENET_MEAN, device=device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, device=device).view(1, 3, 1, 1)
    return (x - mean) / std

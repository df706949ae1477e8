"""One compact file holding the labels of every frame of a dataset (``labels.npz``, see docs/dataset.md).

Arrays are stacked per frame and padded to the widest frame: ``z``, ``x``, ``range``, ``blind_depth``
(float32, NaN padding) and ``state`` (int8, -1 padding), with ``width`` (N,), ``h_max`` (N,),
``frame_ids`` (N,) and ``meta`` (a JSON string: strategy, parameters, AgniNav version).
The file is written to a temporary name and renamed, so a partial file is never left behind.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agninav import __version__
from agninav.atomic import atomic_output
from agninav.errors import DatasetError
from agninav.labels import ScanLabels

_FIELDS = ("z", "x", "range", "blind_depth")


def save_labels(path: str | os.PathLike, frame_ids: list[str], labels: list[ScanLabels], meta: dict) -> None:
    """Write the labels of several frames to one ``.npz`` file atomically."""
    if len(frame_ids) != len(labels):
        raise DatasetError(f"{len(frame_ids)} frame ids for {len(labels)} labels")
    path = Path(path)
    n = len(labels)
    widths = np.array([lab.width for lab in labels], dtype=np.int32)
    w = int(widths.max()) if n else 0
    arrays: dict[str, Any] = {name: np.full((n, w), np.nan, np.float32) for name in _FIELDS}
    arrays["state"] = np.full((n, w), -1, np.int8)
    for i, lab in enumerate(labels):
        for name in (*_FIELDS, "state"):
            arrays[name][i, : lab.width] = getattr(lab, name)
    arrays.update(
        width=widths,
        h_max=np.array([lab.h_max for lab in labels], dtype=np.float64),
        frame_ids=np.array(frame_ids, dtype=str),
        meta=np.array(json.dumps({**meta, "agninav_version": __version__})),
    )
    with atomic_output(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)


@dataclass(frozen=True)
class LabelFile:
    """The contents of a label file; ``labels(frame_id)`` gives one frame's ScanLabels."""

    frame_ids: list[str]
    meta: dict
    arrays: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.frame_ids)

    def labels(self, frame_id: str) -> ScanLabels:
        """The ScanLabels of one frame.

        Raises:
            DatasetError: when the frame is not in the file.
        """
        try:
            i = self.frame_ids.index(frame_id)
        except ValueError:
            raise DatasetError(f"frame {frame_id!r} is not in this label file") from None
        w = int(self.arrays["width"][i])
        parts = {name: self.arrays[name][i, :w] for name in (*_FIELDS, "state")}
        return ScanLabels(**parts, h_max=float(self.arrays["h_max"][i]))


def load_labels(path: str | os.PathLike) -> LabelFile:
    """Read a label file written by :func:`save_labels`.

    Raises:
        DatasetError: a missing or malformed file, naming it.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: cannot read label file ({exc})") from None
    missing = {*_FIELDS, "state", "width", "h_max", "frame_ids", "meta"} - set(arrays)
    if missing:
        raise DatasetError(f"{path}: not an AgniNav label file (missing {sorted(missing)})")
    return LabelFile([str(f) for f in arrays["frame_ids"]], json.loads(str(arrays["meta"])), arrays)

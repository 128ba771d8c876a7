"""Where the package's data files live: the source tree, else the ament share directory.

A checkout keeps ``config/``, ``launch/`` and ``msg_docs/`` next to the
``shear_cell`` package; a colcon install puts them under
``<prefix>/share/shear_cell/`` for a prefix of ``AMENT_PREFIX_PATH``. Every
reader of these files (the topic contract, the node parameter files, the
launch file) finds them with :func:`share_path`, in that one order.
"""
from __future__ import annotations

import os
from pathlib import Path

from shear_cell.errors import ShearCellError

__all__ = ["PACKAGE", "share_candidates", "share_path"]

PACKAGE = "shear_cell"


def share_candidates(*parts: str) -> list[Path]:
    """Every place :func:`share_path` looks for ``parts``, in order.

    The source tree first (``<checkout>/<parts>``), then
    ``<prefix>/share/shear_cell/<parts>`` for each prefix of
    ``AMENT_PREFIX_PATH``.
    """
    out = [Path(__file__).resolve().parents[1].joinpath(*parts)]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            out.append(Path(prefix, "share", PACKAGE).joinpath(*parts))
    return out


def share_path(*parts: str) -> Path:
    """The first existing file or directory ``parts`` of :func:`share_candidates`.

    Raises
    ------
    ShearCellError
        Nowhere to be found (the message lists every place looked at).
    """
    candidates = share_candidates(*parts)
    for path in candidates:
        if path.exists():
            return path
    raise ShearCellError(f"{'/'.join(parts)} not found in: " + ", ".join(str(p) for p in candidates))

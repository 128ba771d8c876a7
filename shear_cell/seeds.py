"""The one range of random seeds accepted everywhere (CLI, scenes, ROS parameters).

Seeds are recorded in bags and ROS parameters are int64, so every seed is an
integer in ``[0, SEED_MAX]``; larger values would alias smaller ones in
numpy's seeding or be refused by a node only after the graph started.
"""
from __future__ import annotations

import numbers

from shear_cell.errors import ParameterError

__all__ = ["SEED_MAX", "check_seed"]

#: largest accepted seed: the int64 range of a ROS 2 integer parameter
SEED_MAX = 2**63 - 1


def check_seed(seed: object, key: str = "seed") -> int:
    """Return ``seed`` as an int if it is an integer in ``[0, SEED_MAX]``.

    Raises
    ------
    ParameterError
        Naming ``key``, the value and the allowed range.
    """
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or not 0 <= int(seed) <= SEED_MAX:
        raise ParameterError(key, seed, f"an integer in [0, 2**63 - 1 = {SEED_MAX}]")
    return int(seed)

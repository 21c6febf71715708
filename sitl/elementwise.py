"""Elementwise math that runs on plain floats or on (N,) arrays with one source.

The aircraft derivatives are written once against an `Ops` namespace and evaluated
either with `ARRAY_OPS` (numpy, a batch of N aircraft in one call) or with
`SCALAR_OPS` (the `math` module, one aircraft). For N = 1 the scalar path is several
times faster than numpy on length-1 arrays, whose per-call overhead dominates; both
paths run the same expressions, and the tests check they agree.

A `Field` is either a Python float or a float64 array of shape (N,).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

Field = Any


def _clip_scalar(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def _clip_array(x: Field, lo: Field, hi: Field) -> Field:
    return np.minimum(np.maximum(x, lo), hi)


@dataclass(frozen=True)
class Ops:
    """The elementwise functions a derivative may use."""

    sin: Callable[[Field], Field]
    cos: Callable[[Field], Field]
    tan: Callable[[Field], Field]
    exp: Callable[[Field], Field]
    sqrt: Callable[[Field], Field]
    atan2: Callable[[Field, Field], Field]
    asin: Callable[[Field], Field]
    sign: Callable[[Field], Field]
    clip: Callable[[Field, Field, Field], Field]


SCALAR_OPS = Ops(
    sin=math.sin,
    cos=math.cos,
    tan=math.tan,
    exp=math.exp,
    sqrt=math.sqrt,
    atan2=math.atan2,
    asin=math.asin,
    sign=lambda x: math.copysign(1.0, x) if x != 0.0 else 0.0,
    clip=_clip_scalar,
)

ARRAY_OPS = Ops(
    sin=np.sin,
    cos=np.cos,
    tan=np.tan,
    exp=np.exp,
    sqrt=np.sqrt,
    atan2=np.arctan2,
    asin=np.arcsin,
    sign=np.sign,
    clip=_clip_array,
)

"""What the frozen value types of `cad.model` share: read-only arrays, exact `==` and `hash`, an explicit
`isclose`, and their JSON form through `cad.codec`.

- `==` is exact and never raises: same type and field by field equal, numpy arrays by shape and value
  (`np.array_equal`, so a NaN is unequal to itself, as a float is). Fields declared `compare=False`
  (a part's mesh) are left out.
- `hash` is defined and agrees with `==` (arrays hash by value; -0.0 and 0.0 alike). It is sound because
  the types are frozen and their arrays read-only.
- `isclose(a, b, atol=..., rtol=..., angle_tol=...)` compares within tolerances; quaternion fields
  (metadata `QUATERNION`) compare as rotations, so q and -q are close.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, Self

import numpy as np

from . import codec

#: field metadata: the field holds quaternions (x, y, z, w), one per row, compared as rotations
QUATERNION = "quaternion"


def frozen_array(values: Any, shape: tuple[int, ...], dtype: type = float) -> np.ndarray:
    """A read-only copy of `values` as an array of `dtype`, reshaped to `shape` (-1 allowed).

    Read-only: scipy 1.17's `Rotation.apply` and `Rotation.from_rotvec` refuse such buffers
    (scipy issue 24751), so code that hands these arrays to them copies first (`np.array(a)`).
    """
    a: np.ndarray = np.array(values, dtype=dtype).reshape(shape)
    a.flags.writeable = False
    return a


class Value:
    """Base of the frozen dataclasses in `cad.model` (declared `@dataclass(frozen=True, eq=False)`)."""

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(_equal(getattr(self, f.name), getattr(other, f.name)) for f in _compared(self))

    def __hash__(self) -> int:
        return hash((type(self).__name__, *(_hashable(getattr(self, f.name)) for f in _compared(self))))

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of this value (see `cad.codec`)."""
        return codec.encode(self)

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> Self:
        """The value from its JSON object; `cad.codec.CodecError` (a ValueError) names what does not fit."""
        return codec.decode(cls, doc)


def _compared(obj: Any) -> list[dataclasses.Field[Any]]:
    return [f for f in dataclasses.fields(obj) if f.compare]


def _equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and np.array_equal(a, b)
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


def _hashable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return (v.shape, tuple((v + 0).ravel().tolist()))  # + 0 turns -0.0 into 0.0
    if isinstance(v, tuple):
        return tuple(_hashable(x) for x in v)
    return v


def isclose(a: Any, b: Any, *, atol: float = 1e-9, rtol: float = 0.0, angle_tol: float = 1e-9) -> bool:
    """Whether two values of `cad.model` agree within tolerances, field by field.

    Lengths and other numbers: |x - y| <= atol + rtol * |y| (metres for positions and lengths);
    quaternion fields: the angle between the rotations <= angle_tol (rad); strings, integers, booleans
    and None exactly. Values of different types are never close. Never raises.
    """
    return _close(a, b, atol, rtol, angle_tol, quaternion=False)


def _close(a: Any, b: Any, atol: float, rtol: float, angle_tol: float, quaternion: bool) -> bool:
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        if type(a) is not type(b):
            return False
        return all(
            _close(getattr(a, f.name), getattr(b, f.name), atol, rtol, angle_tol, bool(f.metadata.get(QUATERNION)))
            for f in _compared(a)
        )
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)) or a.shape != b.shape:
            return False
        if quaternion:
            qa, qb = a.reshape(-1, 4), b.reshape(-1, 4)
            na, nb = np.linalg.norm(qa, axis=1), np.linalg.norm(qb, axis=1)
            if np.any(na == 0) or np.any(nb == 0):
                return False
            qa, qb = qa / na[:, None], qb / nb[:, None]
            qb = qb * np.where(np.sum(qa * qb, axis=1) < 0, -1.0, 1.0)[:, None]
            # the rotation angle is twice the angle between the unit 4-vectors (atan2: exact near 0)
            angle = 4 * np.arctan2(np.linalg.norm(qa - qb, axis=1), np.linalg.norm(qa + qb, axis=1))
            return bool(np.all(angle <= angle_tol))
        return bool(np.allclose(a, b, rtol=rtol, atol=atol, equal_nan=False))
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(
            _close(x, y, atol, rtol, angle_tol, quaternion) for x, y in zip(a, b, strict=True)
        )
    if isinstance(a, bool | str | None) or isinstance(b, bool | str | None):
        return type(a) is type(b) and a == b
    if isinstance(a, int | float) and isinstance(b, int | float):
        return bool(abs(a - b) <= atol + rtol * abs(b))
    return bool(a == b)

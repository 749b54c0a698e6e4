"""The fused trajectory, stored column-wise: one flat array of doubles, ROW numbers per entry, so that a
step appends without allocating objects. It reads as a sequence of pose dicts (the contract's entries:
t, x, y, yaw, covariance 3x3, gyro_bias, status), keeps at most `limit` entries in memory (the newest),
and counts entries absolutely, so a caller can take those a batch added (`since`)."""

from __future__ import annotations

from array import array
from collections.abc import Iterator, Sequence
from typing import Any, Literal, overload

Status = Literal["tracking", "degraded", "lost", "recovering"]
STATUSES: tuple[Status, ...] = ("tracking", "degraded", "lost", "recovering")
ROW = 12  # t, x, y, yaw, b, P00, P01, P02, P11, P12, P22, status


def entry(v: Sequence[float]) -> dict[str, Any]:
    """The pose dict of one stored row."""
    return {
        "t": v[0],
        "x": v[1],
        "y": v[2],
        "yaw": v[3],
        "covariance": [[v[5], v[6], v[7]], [v[6], v[8], v[9]], [v[7], v[9], v[10]]],
        "gyro_bias": v[4],
        "status": STATUSES[int(v[11])],
    }


class Trajectory(Sequence[dict[str, Any]]):
    """Entries in time order, one per distinct time (a later entry at the same time replaces it)."""

    def __init__(self, limit: int | None = None) -> None:
        if limit is not None and limit < 1:
            raise ValueError("a trajectory limit must be at least 1")
        self.limit = limit
        self._data = array("d")
        self.start = 0  # absolute index of the first entry held
        self.last_t = float("nan")

    def record(self, t: float, row: tuple[float, ...], status: int) -> None:
        d = self._data
        if t == self.last_t:
            del d[-ROW:]
        d.extend((t, *row, status))
        self.last_t = t
        if self.limit is not None and len(d) > 2 * ROW * self.limit:  # trim in blocks: amortised O(1)
            drop = len(d) // ROW - self.limit
            del d[: drop * ROW]
            self.start += drop

    @property
    def total(self) -> int:
        """How many entries were ever recorded (the absolute index of the next one)."""
        return self.start + len(self._data) // ROW

    def __len__(self) -> int:
        n = len(self._data) // ROW
        return min(n, self.limit) if self.limit is not None else n

    def _offset(self) -> int:
        return len(self._data) // ROW - len(self)

    @overload
    def __getitem__(self, i: int) -> dict[str, Any]: ...

    @overload
    def __getitem__(self, i: slice) -> list[dict[str, Any]]: ...

    def __getitem__(self, i: int | slice) -> dict[str, Any] | list[dict[str, Any]]:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        n = len(self)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError("trajectory index out of range")
        k = (self._offset() + i) * ROW
        return entry(self._data[k : k + ROW])

    def __iter__(self) -> Iterator[dict[str, Any]]:
        d = self._data
        for k in range(self._offset() * ROW, len(d), ROW):
            yield entry(d[k : k + ROW])

    def since(self, index: int) -> list[dict[str, Any]]:
        """The entries with absolute index >= index that are still held (the newest `limit`)."""
        first = self.total - len(self)
        return self[max(0, index - first) :]

    def to_list(self) -> list[dict[str, Any]]:
        return list(self)

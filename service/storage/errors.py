"""What the stores raise; each carries the sentence of its 4xx answer in `detail`."""

from __future__ import annotations


class NotFound(LookupError):
    """An unknown id; `detail` is the sentence for the 404."""

    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail


class TooLarge(ValueError):
    """A request over a count limit (413)."""

    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail


class Conflict(ValueError):
    """A resource that exists already (409)."""

    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail


def check_count(n: int, what: str, limit: int) -> None:
    """TooLarge when `n` `what` exceed `limit`."""
    if n > limit:
        raise TooLarge(f"{n} {what} is more than the limit of {limit}.")

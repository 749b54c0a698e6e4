"""What the stores raise; each carries the sentence of its answer in `detail`."""

from __future__ import annotations


class ServiceError(Exception):
    """A refusal with a status and one sentence (`detail`); `headers` go with the answer."""

    status = 400

    def __init__(self, detail: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.headers = headers or {}


class NotFound(ServiceError, LookupError):
    """An unknown id (404)."""

    status = 404


class Conflict(ServiceError):
    """A resource that exists already (409)."""

    status = 409


class TooLarge(ServiceError):
    """A request over a size or count limit (413)."""

    status = 413


class Unprocessable(ServiceError):
    """A well-formed request the service cannot act on (422)."""

    status = 422


class Busy(ServiceError):
    """Every slot of a bounded pool is taken (503, with Retry-After)."""

    status = 503

    def __init__(self, detail: str, retry_after: int = 5) -> None:
        super().__init__(detail, {"Retry-After": str(retry_after)})


def check_count(n: int, what: str, limit: int) -> None:
    """TooLarge when `n` `what` exceed `limit`."""
    if n > limit:
        raise TooLarge(f"{n} {what} is more than the limit of {limit}.")

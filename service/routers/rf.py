"""POST /v1/rf/localize: the single-receiver hybrid (angle + delay) emitter localization."""

from __future__ import annotations

import math
from typing import Any

from fastapi import APIRouter, Depends

from cadloc.robot.errors import RFGeometryError
from cadloc.robot.rf import fix_to_dict, localize, parse_request

from ..deps import edge
from ..schemas.common import errors
from ..schemas.rf import RFFix, RFRequest

router = APIRouter(prefix="/v1/rf", tags=["rf"], dependencies=[Depends(edge)])


def _finite_or_none(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, list):
        return [_finite_or_none(x) for x in v]
    if isinstance(v, dict):
        return {k: _finite_or_none(x) for k, x in v.items()}
    return v


@router.post(
    "/localize",
    response_model=RFFix,
    responses=errors(401, 403, 413, 422),
    summary="Single-receiver hybrid (angle + delay) localization",
)
def rf_localize(req: RFRequest) -> dict[str, Any]:
    """Bearings counter-clockwise from +x (rad); reflecting edges as segments. A path that gives no
    range has `range` null."""
    fix = _finite_or_none(fix_to_dict(localize(**parse_request(req.model_dump(exclude_none=True)))))
    if None in fix["position"] or any(None in row for row in fix["covariance"]):
        raise RFGeometryError("No reflected path gives a finite emitter position.")
    return fix  # type: ignore[no-any-return]

"""What the service stores and how, one store per resource: STEP blobs on disk by SHA-256 (`blobs`),
parts (`parts`), assemblies and their corrections (`assemblies`), robots with their measurements,
snapshots and trajectories (`robots`), all documents in the database. The domain work is done by
cad/, alignment/, robot/."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from cadloc.alignment.model import Observation
from cadloc.cad.model import PartFeatures

from ..db import make_sessionmaker
from ..keys import KeyRing
from ..settings import Settings
from .assemblies import AssemblyStore
from .blobs import BlobStore
from .errors import Busy, Conflict, NotFound, ServiceError, TooLarge, Unprocessable
from .parts import PartStore
from .robots import RobotStore

__all__ = ["Busy", "Conflict", "NotFound", "ServiceError", "Store", "TooLarge", "Unprocessable"]


class Store:
    """The database engine and session factories, and the per-resource stores that share them."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        self.engine, self.session, self.write_session = make_sessionmaker(settings.url())
        self.blobs = BlobStore(settings.data_dir / "blobs")
        self.parts = PartStore(settings, self.session, self.blobs, self.write_session)
        self.assemblies = AssemblyStore(settings, self.session, self.parts, self.write_session)
        self.robots = RobotStore(settings, self.session, self.write_session)
        self.keys = KeyRing(self.session, settings.api_keys, self.write_session)

    def preload_cranfield(self, extract: Callable[[bytes, str], list[PartFeatures]]) -> dict[str, Any]:
        """The Cranfield benchmark assembly `cranfield`, stored once (its parts from generated STEP). It has
        no designed poses: its plan is warmed (`AssemblyStore.warm_up`) with the layout's exact poses and
        Table-1 draws around them, so that the stored plan carries the hypothesis tables of the
        configurations the demo's observations reach (checked again at each start)."""
        warm = cranfield_warm_up()
        found = self.assemblies.find("cranfield")
        if found:
            self.assemblies.warm_up(found["id"], warm)
            return found

        from cadloc.cad.cranfield import cranfield_layout, cranfield_step_files

        files = {k: v for k, v in cranfield_step_files().items() if k != "assembly"}
        with ThreadPoolExecutor(2) as ex:
            got = ex.map(lambda kv: (kv[0], self.parts.ingest(kv[1], f"{kv[0]}.step", extract)), files.items())
            ids = {product: parts[0]["id"] for product, parts in got}
        instances, sequence = cranfield_layout()
        doc = {
            "name": "cranfield",
            "parts": {n: ids[prod] for n, prod, _ in instances},
            "base": "plate_bottom",
            "sequence": [{"part": p, "onto": list(o)} for p, o in sequence],
        }
        return self.assemblies.create(doc, warm)


WARM_DRAWS = 32
"""Table-1 draws in the preloaded Cranfield assembly's warm-up, beside its exact layout."""


def cranfield_warm_up() -> list[dict[str, Observation]]:
    """Warm-up observations of the Cranfield layout (world poses by instance): the exact layout, then
    `WARM_DRAWS` observations under the paper's Table-1 noise (a fixed seed)."""
    from cadloc.alignment.experiment import draw_observations
    from cadloc.cad.cranfield import cranfield_layout

    instances, _ = cranfield_layout()
    exact = {name: Observation(pose) for name, _, pose in instances}
    return [exact, *draw_observations(instances, "plate_bottom", "table1", 1, WARM_DRAWS)]

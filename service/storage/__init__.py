"""What the service stores and how, one store per resource: STEP blobs on disk by SHA-256 (`blobs`),
parts (`parts`), assemblies and their corrections (`assemblies`), robots and their measurements
(`robots`), all documents in the database. The domain work is done by cad/, alignment/, robot/."""

from __future__ import annotations

from ..db import make_sessionmaker
from ..settings import Settings
from .assemblies import AssemblyStore
from .blobs import BlobStore
from .errors import Conflict, NotFound, TooLarge
from .parts import PartStore
from .robots import RobotStore

__all__ = ["Conflict", "NotFound", "Store", "TooLarge"]


class Store:
    """The database engine and session factory, and the per-resource stores that share them."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        self.engine, self.session = make_sessionmaker(settings.url())
        self.blobs = BlobStore(settings.data_dir / "blobs")
        self.parts = PartStore(settings, self.session, self.blobs)
        self.assemblies = AssemblyStore(settings, self.session, self.parts)
        self.robots = RobotStore(settings, self.session)

    def preload_cranfield(self) -> dict:
        """The Cranfield benchmark assembly, stored once (its parts uploaded from generated STEP)."""
        found = self.assemblies.find("cranfield")
        if found:
            return found
        from cadloc.cad.cranfield import cranfield_layout, cranfield_step_files

        files = cranfield_step_files()
        ids = {}
        for product, data in files.items():
            if product != "assembly":
                [p] = self.parts.ingest(data, f"{product}.step")
                ids[product] = p["id"]
        instances, sequence = cranfield_layout()
        doc = {
            "name": "cranfield",
            "parts": {n: ids[prod] for n, prod, _ in instances},
            "base": "plate_bottom",
            "sequence": [{"part": p, "onto": list(o)} for p, o in sequence],
        }
        return self.assemblies.create(doc)

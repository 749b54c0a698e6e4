"""What the service stores and how: STEP blobs on disk by SHA-256, documents in the database, robot
filters rebuilt from their stored measurements. The domain work is done by cad/, alignment/, robot/."""

from __future__ import annotations

import hashlib
import json
import threading
import uuid

from sqlalchemy import select

from cadloc.alignment.correction import GeometryCache, correct
from cadloc.alignment.errors import UnknownPart
from cadloc.alignment.graph import placement_order
from cadloc.alignment.model import Assembly, parse_poses
from cadloc.cad.features import ExtractOptions
from cadloc.cad.model import PartFeatures
from cadloc.cad.sandbox import extract_sandboxed
from cadloc.robot.config import parse_config
from cadloc.robot.localizer import Localizer

from .db import AssemblyRow, CorrectionRow, MeasurementRow, PartRow, RobotRow, make_sessionmaker
from .settings import Settings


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
    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail


class Store:
    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        self.blobs = settings.data_dir / "blobs"
        self.blobs.mkdir(exist_ok=True)
        self.engine, self.session = make_sessionmaker(settings.url())
        self.geometry = GeometryCache()
        self._features: dict[str, PartFeatures] = {}
        self._robots: dict[str, Localizer] = {}
        self._lock = threading.RLock()

    # -------------------------------------------------------------------------------------- blobs
    def put_blob(self, data: bytes) -> str:
        """Keep the bytes under their SHA-256 (atomically); returns the hash."""
        sha = hashlib.sha256(data).hexdigest()
        blob = self.blobs / f"{sha}.step"
        if not blob.exists():
            tmp = self.blobs / f"{sha}.{uuid.uuid4().hex}.tmp"
            tmp.write_bytes(data)
            tmp.replace(blob)
        return sha

    def get_blob(self, sha: str) -> bytes:
        return (self.blobs / f"{sha}.step").read_bytes()

    # -------------------------------------------------------------------------------------- parts
    def known(self, data: bytes) -> list[dict] | None:
        """The stored parts of these exact bytes, if they were uploaded before."""
        sha = hashlib.sha256(data).hexdigest()
        with self.session() as s:
            rows = s.scalars(select(PartRow).where(PartRow.sha256 == sha)).all()
            return [self._part_doc(r) for r in sorted(rows, key=lambda r: r.id)] if rows else None

    def ingest(self, data: bytes, filename: str, extract=None) -> list[dict]:
        """Extract (in a limited child process, or by `extract(data, filename)` elsewhere) and store the
        parts of one STEP file. The same bytes give the same ids; the bytes are kept under their SHA-256
        (the name is data, not a path)."""
        sha = hashlib.sha256(data).hexdigest()
        stored = self.known(data)
        if stored is not None:
            return stored
        parts = (extract or self.extract)(data, filename)
        self.put_blob(data)
        with self.session.begin() as s:
            for p in parts:
                if s.get(PartRow, p.id) is None:
                    s.add(PartRow(id=p.id, sha256=sha, name=p.name, product=p.product, filename=filename[:256],
                                  features=json.dumps(p.to_dict(mesh=True))))
        for p in parts:
            self._features[p.id] = p
        return [{"id": p.id, "name": p.name, "sha256": sha, "features": p.to_dict(mesh=True)} for p in parts]

    def extract(self, data: bytes, filename: str) -> list[PartFeatures]:
        return extract_sandboxed(data, filename, ExtractOptions(mesh=True), timeout=self.settings.extract_timeout,
                                 memory_mb=self.settings.extract_memory_mb)

    def _part_doc(self, r: PartRow) -> dict:
        return {"id": r.id, "name": r.name, "sha256": r.sha256, "features": json.loads(r.features)}

    def part(self, part_id: str) -> dict:
        with self.session() as s:
            r = s.get(PartRow, part_id)
            if r is None:
                raise NotFound(f"There is no part '{part_id}'.")
            return self._part_doc(r)

    def features(self, part_id: str) -> PartFeatures:
        f = self._features.get(part_id)
        if f is None:
            f = self._features[part_id] = PartFeatures.from_dict(self.part(part_id)["features"])
        return f

    # --------------------------------------------------------------------------------- assemblies
    def _count(self, n: int, what: str, limit: int) -> None:
        if n > limit:
            raise TooLarge(f"{n} {what} is more than the limit of {limit}.")

    def create_assembly(self, doc: dict) -> dict:
        if isinstance(doc, dict) and isinstance(doc.get("parts"), dict):
            self._count(len(doc["parts"]), "instances", self.settings.max_instances)
        asm = Assembly.from_dict(doc)
        placement_order(asm)
        for inst, ref in asm.parts.items():
            try:
                self.features(ref)
            except NotFound:
                raise UnknownPart(f"Instance '{inst}' names part '{ref}', which has not been uploaded.") from None
        aid = str(uuid.uuid4())
        stored = asm.to_dict()
        with self.session.begin() as s:
            s.add(AssemblyRow(id=aid, name=asm.name, document=json.dumps(stored)))
        return {"id": aid, **stored}

    def assembly(self, aid: str) -> dict:
        with self.session() as s:
            r = s.get(AssemblyRow, aid)
            if r is None:
                raise NotFound(f"There is no assembly '{aid}'.")
            return {"id": r.id, **json.loads(r.document)}

    def find_assembly(self, name: str) -> dict | None:
        with self.session() as s:
            r = s.scalars(select(AssemblyRow).where(AssemblyRow.name == name).order_by(AssemblyRow.created)).first()
            return None if r is None else {"id": r.id, **json.loads(r.document)}

    def correct(self, aid: str, poses_doc: dict) -> dict:
        doc = self.assembly(aid)
        asm = Assembly.from_dict(doc)
        if isinstance(poses_doc, dict) and isinstance(poses_doc.get("poses"), dict):
            self._count(len(poses_doc["poses"]), "poses", self.settings.max_instances)
        obs = parse_poses(poses_doc, asm)
        parts = {ref: self.features(ref) for ref in set(asm.parts.values())}
        result = correct(asm, parts, obs, cache=self.geometry).to_dict()
        with self.session.begin() as s:
            s.add(CorrectionRow(assembly_id=aid, request=json.dumps(poses_doc), result=json.dumps(result)))
        return result

    def corrections(self, aid: str, limit: int = 100) -> list[dict]:
        """The assembly's correction history, newest first: every request and its result."""
        self.assembly(aid)
        with self.session() as s:
            rows = s.scalars(select(CorrectionRow).where(CorrectionRow.assembly_id == aid)
                             .order_by(CorrectionRow.id.desc()).limit(limit)).all()
            return [{"id": r.id, "created": r.created.isoformat() if r.created else None,
                     "request": json.loads(r.request), "result": json.loads(r.result)} for r in rows]

    # ------------------------------------------------------------------------------------- robots
    def create_robot(self, doc: dict) -> dict:
        cfg = parse_config(doc)
        with self.session.begin() as s:
            if s.get(RobotRow, cfg.id) is not None:
                raise Conflict(f"A robot '{cfg.id}' exists already.")
            s.add(RobotRow(id=cfg.id, config=json.dumps(doc)))
        with self._lock:
            self._robots[cfg.id] = Localizer(cfg)
        return {"id": cfg.id, **cfg.to_dict()}

    def _robot(self, rid: str) -> Localizer:
        with self._lock:
            loc = self._robots.get(rid)
            if loc is not None:
                return loc
            with self.session() as s:
                r = s.get(RobotRow, rid)
                if r is None:
                    raise NotFound(f"There is no robot '{rid}'.")
                rows = s.scalars(select(MeasurementRow).where(MeasurementRow.robot_id == rid)
                                 .order_by(MeasurementRow.id)).all()
                loc = Localizer(parse_config(json.loads(r.config)))
                for m in rows:                 # a restart resumes where it was: replay what was accepted
                    loc.push(json.loads(m.document))
                loc.flush()
            self._robots[rid] = loc
            return loc

    def add_measurements(self, rid: str, measurements: list) -> dict:
        self._count(len(measurements), "measurements", self.settings.max_measurements)
        with self._lock:
            loc = self._robot(rid)
            for i, m in enumerate(measurements):
                loc.check(m, line=i + 1)       # all or nothing: the state moves only for a good batch
            ts = [float(m["t"]) for m in measurements]
            if ts != sorted(ts):
                from cadloc.robot.errors import OutOfOrder

                raise OutOfOrder("The measurements of a batch must be in time order.")
            with self.session.begin() as s:
                for m in measurements:
                    s.add(MeasurementRow(robot_id=rid, document=json.dumps(m)))
            for m in measurements:
                loc.push(m)
            loc.flush()
            return {"accepted": len(measurements), "gates": {"accepted": loc.ekf.stats.accepted,
                                                             "rejected": loc.ekf.stats.rejected}}

    def robot_pose(self, rid: str) -> dict:
        with self._lock:
            return self._robot(rid).pose()

    # ------------------------------------------------------------------------------------ preload
    def preload_cranfield(self) -> dict:
        """The Cranfield benchmark assembly, stored once (its parts uploaded from generated STEP)."""
        found = self.find_assembly("cranfield")
        if found:
            return found
        from cadloc.cad.cranfield import cranfield_layout, cranfield_step_files

        files = cranfield_step_files()
        ids = {}
        for product, data in files.items():
            if product != "assembly":
                [p] = self.ingest(data, f"{product}.step")
                ids[product] = p["id"]
        instances, sequence = cranfield_layout()
        doc = {"name": "cranfield", "parts": {n: ids[prod] for n, prod, _ in instances}, "base": "plate_bottom",
               "sequence": [{"part": p, "onto": list(o)} for p, o in sequence]}
        return self.create_assembly(doc)

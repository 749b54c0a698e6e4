"""Migration 0002 on a database made by the first schema: `/`-joined part ids become `.`-joined in
every document that names them, auto-named instances get their product's name (repeats numbered in
file order), measurements are numbered, robots get their counts and clocks."""

from __future__ import annotations

import json

import sqlalchemy as sa
from alembic import command
from alembic.config import Config

from cadloc.service.db import make_engine, migrate
from cadloc.service.migrations.versions import __path__ as versions_path  # noqa: F401


def _at_0001(url: str) -> sa.Engine:
    from pathlib import Path

    engine = make_engine(url)
    cfg = Config()
    cfg.set_main_option("script_location", str(Path(versions_path[0]).parent))
    with engine.begin() as conn:
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, "0001")
    return engine


def test_part_ids_names_and_robots_are_rewritten(tmp_path):
    url = f"sqlite:///{tmp_path / 'old.sqlite3'}"
    engine = _at_0001(url)
    sha = "ab" * 32
    old = {
        f"{sha[:16]}:0/0": "=>[0:1:1:2]",
        f"{sha[:16]}:0/1": "bolt",
        f"{sha[:16]}:0/2": "=>[0:1:1:4]",
        f"{sha[:16]}:0/10": "bolt",
    }
    with engine.begin() as c:
        for pid, name in old.items():
            c.execute(
                sa.text("insert into parts values (:id, :sha, :name, 'bolt', 'a.step', :f, '2026-01-01 00:00:00')"),
                {"id": pid, "sha": sha, "name": name, "f": json.dumps({"id": pid, "name": name, "product": "bolt"})},
            )
        doc = {"name": "a", "parts": {"x": f"{sha[:16]}:0/0", "y": f"{sha[:16]}:0/1"}, "base": "x", "sequence": []}
        c.execute(
            sa.text("insert into assemblies values ('asm', 'a', :d, '2026-01-01 00:00:00')"), {"d": json.dumps(doc)}
        )
        results = [{"index": 0, "file": "a.step", "parts": [{"id": f"{sha[:16]}:0/2", "name": "x", "sha256": sha}]}]
        c.execute(
            sa.text("insert into jobs values ('j', 'done', '[]', :r, '[]', '2026-01-01 00:00:00')"),
            {"r": json.dumps(results)},
        )
        c.execute(sa.text("insert into robots values ('r', '{}', '2026-01-01 00:00:00')"))
        for t in (3.0, 1.0, 2.0):
            c.execute(
                sa.text("insert into measurements (robot_id, document) values ('r', :d)"), {"d": json.dumps({"t": t})}
            )
        c.execute(sa.text("insert into corrections (assembly_id, request, result) values ('asm', '{}', '{}')"))
    migrate(engine)
    with engine.connect() as c:
        parts = {r.id: r for r in c.execute(sa.text("select id, name, features from parts"))}
        # file order is numeric (0.2 before 0.10); the first unnamed takes the product name; repeats numbered
        assert {pid: r.name for pid, r in parts.items()} == {
            f"{sha[:16]}:0.0": "bolt",
            f"{sha[:16]}:0.1": "bolt_2",
            f"{sha[:16]}:0.2": "bolt_3",
            f"{sha[:16]}:0.10": "bolt_4",
        }
        for pid, r in parts.items():
            assert json.loads(r.features)["id"] == pid and json.loads(r.features)["name"] == r.name
        asm = json.loads(c.execute(sa.text("select document from assemblies")).scalar_one())
        assert asm["parts"] == {"x": f"{sha[:16]}:0.0", "y": f"{sha[:16]}:0.1"}
        job = json.loads(c.execute(sa.text("select results from jobs")).scalar_one())
        assert job[0]["parts"][0]["id"] == f"{sha[:16]}:0.2"
        assert c.execute(sa.text("select seq, clock from robots")).one() == (3, 3.0)
        assert c.execute(sa.text("select seq, t from measurements order by id")).all() == [(1, 3.0), (2, 1.0), (3, 2.0)]
        assert c.execute(sa.text("select public_id from corrections")).scalar_one()
        assert c.execute(sa.text("select version_num from alembic_version")).scalar_one() == "0003"  # the newest
    migrate(engine)  # a second start: nothing to do

"""The service edge: URL-safe part ids, correction ids, robot generations, numbered measurements,
filter snapshots and stored trajectories, indexes for the newest-first lists.

- Part ids of assembly instances joined the instance path with `/` (`<sha256[:16]>:0/1`); they join it
  with `.` now (`<sha256[:16]>:0.1`), and every stored document that names one is rewritten: the part
  rows and their features, the assemblies' `parts`, the jobs' results.
- Instance names follow the naming rule: a kernel auto-name (`=>[0:1:1:2]`, `SOLID`, empty) becomes
  the product's name, and repeats within one file get `_2`, `_3`, ... in file order (the rule of
  `cad.step_import.unique_names`, copied here as it stood: a migration does not change with the code).
- Each correction gets a string `public_id`; each robot a `generation`, its measurement count `seq` and
  its clock; each measurement its number `seq` (in the order it was accepted) and time `t`.

Revision ID: 0002
Revises: 0001
"""

import json
import re
import uuid
from typing import Any

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def new_part_id(old: str) -> str:
    """`<hash>:0/1` -> `<hash>:0.1` (the instance path joined with dots); other ids are unchanged."""
    head, sep, path = old.partition(":")
    return f"{head}{sep}{path.replace('/', '.')}" if sep else old


AUTO_NAME = re.compile(r"^(=>\[[0-9:]*\]|SOLID|)$")


def unique_names(names: list[str]) -> list[str]:
    """The first of a name keeps it, its repeats get _2, _3, ... (never a name that occurs itself)."""
    taken, seen, out = set(names), set(), []
    for name in names:
        if name not in seen:
            seen.add(name)
            out.append(name)
            continue
        k = 2
        while f"{name}_{k}" in taken:
            k += 1
        taken.add(f"{name}_{k}")
        out.append(f"{name}_{k}")
    return out


def _file_order(part_id: str) -> list[int]:
    """The instance path's indices ('0.10.2' -> [0, 10, 2]; a solid suffix ':1' counts after them)."""
    path = part_id.partition(":")[2]
    return [int(x) for x in re.split(r"[.:]", path) if x.isdigit()]


def _rename_instances(conn: sa.Connection) -> None:
    rows = conn.execute(sa.text("SELECT id, sha256, name, product, features FROM parts")).all()
    by_file: dict[str, list[Any]] = {}
    for r in rows:
        by_file.setdefault(r.sha256, []).append(r)
    for group in by_file.values():
        if len(group) == 1 and not AUTO_NAME.match(group[0].name or ""):
            continue
        group.sort(key=lambda r: _file_order(r.id))
        wanted = unique_names([r.product if AUTO_NAME.match(r.name or "") else r.name for r in group])
        for r, name in zip(group, wanted, strict=True):
            if name != r.name:
                doc = json.loads(r.features)
                doc["name"] = name
                conn.execute(
                    sa.text("UPDATE parts SET name = :n, features = :f WHERE id = :id"),
                    {"n": name, "f": json.dumps(doc), "id": r.id},
                )


def _rewrite_part_ids(conn: sa.Connection) -> None:
    parts = conn.execute(sa.text("SELECT id, features FROM parts")).all()
    renamed = {old: new_part_id(old) for old, _ in parts if new_part_id(old) != old}
    existing = {old for old, _ in parts}
    for old, features in parts:
        new = renamed.get(old)
        if new is None:
            continue
        if new in existing:  # both forms stored: keep the new one
            conn.execute(sa.text("DELETE FROM parts WHERE id = :old"), {"old": old})
            continue
        doc = json.loads(features)
        doc["id"] = new
        conn.execute(
            sa.text("UPDATE parts SET id = :new, features = :f WHERE id = :old"),
            {"new": new, "f": json.dumps(doc), "old": old},
        )
    if not renamed:
        return
    for aid, document in conn.execute(sa.text("SELECT id, document FROM assemblies")).all():
        doc = json.loads(document)
        refs = doc.get("parts", {})
        if any(v in renamed for v in refs.values()):
            doc["parts"] = {k: renamed.get(v, v) for k, v in refs.items()}
            conn.execute(
                sa.text("UPDATE assemblies SET document = :d WHERE id = :id"), {"d": json.dumps(doc), "id": aid}
            )
    for jid, results in conn.execute(sa.text("SELECT id, results FROM jobs")).all():
        res = json.loads(results or "[]")
        changed = False
        for r in res:
            for p in r.get("parts", []):
                if p.get("id") in renamed:
                    p["id"], changed = renamed[p["id"]], True
        if changed:
            conn.execute(sa.text("UPDATE jobs SET results = :r WHERE id = :id"), {"r": json.dumps(res), "id": jid})


def upgrade() -> None:
    conn = op.get_bind()
    with op.batch_alter_table("parts") as b:
        b.alter_column("id", type_=sa.String(128), existing_type=sa.String(64))
        b.create_index("ix_parts_created", ["created"])
        b.create_index("ix_parts_name", ["name"])
    _rewrite_part_ids(conn)
    _rename_instances(conn)
    op.create_index("ix_assemblies_created", "assemblies", ["created"])
    op.create_index("ix_jobs_created", "jobs", ["created"])

    op.add_column("corrections", sa.Column("public_id", sa.String(36)))
    for (cid,) in conn.execute(sa.text("SELECT id FROM corrections")).all():
        conn.execute(
            sa.text("UPDATE corrections SET public_id = :p WHERE id = :id"), {"p": uuid.uuid4().hex, "id": cid}
        )
    op.create_index("ix_corrections_public_id", "corrections", ["public_id"], unique=True)

    op.add_column("robots", sa.Column("generation", sa.String(32), server_default=""))
    op.add_column("robots", sa.Column("seq", sa.Integer(), server_default="0"))
    op.add_column("robots", sa.Column("clock", sa.Float(), nullable=True))
    op.create_index("ix_robots_created", "robots", ["created"])
    op.add_column("measurements", sa.Column("seq", sa.Integer()))
    op.add_column("measurements", sa.Column("t", sa.Float()))
    for (rid,) in conn.execute(sa.text("SELECT id FROM robots")).all():
        rows = conn.execute(
            sa.text("SELECT id, document FROM measurements WHERE robot_id = :r ORDER BY id"), {"r": rid}
        ).all()
        clock = None
        for n, (mid, document) in enumerate(rows, 1):
            t = float(json.loads(document)["t"])
            clock = t if clock is None else max(clock, t)
            conn.execute(
                sa.text("UPDATE measurements SET seq = :s, t = :t WHERE id = :id"), {"s": n, "t": t, "id": mid}
            )
        conn.execute(
            sa.text("UPDATE robots SET generation = :g, seq = :s, clock = :c WHERE id = :r"),
            {"g": uuid.uuid4().hex, "s": len(rows), "c": clock, "r": rid},
        )
    with op.batch_alter_table("measurements") as b:
        b.create_unique_constraint("uq_measurements_robot_seq", ["robot_id", "seq"])

    op.create_table(
        "robot_snapshots",
        sa.Column("robot_id", sa.String(128), sa.ForeignKey("robots.id"), primary_key=True),
        sa.Column("seq", sa.Integer()),
        sa.Column("code_version", sa.String(64)),
        sa.Column("state", sa.LargeBinary()),
        sa.Column("created", sa.DateTime(timezone=True)),
    )
    op.create_table(
        "trajectory",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("robot_id", sa.String(128), sa.ForeignKey("robots.id")),
        sa.Column("t", sa.Float()),
        sa.Column("document", sa.Text()),
        sa.UniqueConstraint("robot_id", "t", name="uq_trajectory_robot_t"),
    )
    op.create_index("ix_trajectory_robot_t", "trajectory", ["robot_id", "t"])


def downgrade() -> None:
    op.drop_table("trajectory")
    op.drop_table("robot_snapshots")
    with op.batch_alter_table("measurements") as b:
        b.drop_constraint("uq_measurements_robot_seq", type_="unique")
        b.drop_column("t")
        b.drop_column("seq")
    op.drop_index("ix_robots_created", "robots")
    for c in ("clock", "seq", "generation"):
        op.drop_column("robots", c)
    op.drop_index("ix_corrections_public_id", "corrections")
    op.drop_column("corrections", "public_id")
    op.drop_index("ix_jobs_created", "jobs")
    op.drop_index("ix_assemblies_created", "assemblies")
    with op.batch_alter_table("parts") as b:
        b.drop_index("ix_parts_name")
        b.drop_index("ix_parts_created")

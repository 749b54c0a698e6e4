"""The first schema: parts, assemblies, corrections, robots, measurements, jobs, API keys.

Revision ID: 0001
Revises:
"""

from typing import Any

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def _created() -> sa.Column[Any]:
    return sa.Column("created", sa.DateTime(timezone=True))


def upgrade() -> None:
    op.create_table(
        "parts",
        sa.Column("id", sa.String(64), primary_key=True),
        sa.Column("sha256", sa.String(64), index=True),
        sa.Column("name", sa.String(256)),
        sa.Column("product", sa.String(256)),
        sa.Column("filename", sa.String(256)),
        sa.Column("features", sa.Text()),
        _created(),
    )
    op.create_table(
        "assemblies",
        sa.Column("id", sa.String(36), primary_key=True),
        sa.Column("name", sa.String(256), index=True),
        sa.Column("document", sa.Text()),
        _created(),
    )
    op.create_table(
        "corrections",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("assembly_id", sa.String(36), sa.ForeignKey("assemblies.id"), index=True),
        sa.Column("request", sa.Text()),
        sa.Column("result", sa.Text()),
        _created(),
    )
    op.create_table(
        "robots", sa.Column("id", sa.String(128), primary_key=True), sa.Column("config", sa.Text()), _created()
    )
    op.create_table(
        "measurements",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("robot_id", sa.String(128), sa.ForeignKey("robots.id"), index=True),
        sa.Column("document", sa.Text()),
    )
    op.create_table(
        "jobs",
        sa.Column("id", sa.String(36), primary_key=True),
        sa.Column("status", sa.String(16), index=True),
        sa.Column("files", sa.Text()),
        sa.Column("results", sa.Text()),
        sa.Column("errors", sa.Text()),
        _created(),
    )
    op.create_table(
        "api_keys", sa.Column("hash", sa.String(64), primary_key=True), sa.Column("scope", sa.String(8)), _created()
    )


def downgrade() -> None:
    for t in ("api_keys", "jobs", "measurements", "robots", "corrections", "assemblies", "parts"):
        op.drop_table(t)

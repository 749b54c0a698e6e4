"""Compiled correction plans: one per assembly, by its content key, with the code version that made it
(`alignment.plan.CODE_VERSION`); a plan made by other code is compiled again on first use.

Revision ID: 0003
Revises: 0002
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "assembly_plans",
        sa.Column("assembly_id", sa.String(36), sa.ForeignKey("assemblies.id"), primary_key=True),
        sa.Column("key", sa.String(64)),
        sa.Column("code_version", sa.String(64)),
        sa.Column("plan", sa.LargeBinary()),
        sa.Column("created", sa.DateTime(timezone=True)),
    )
    op.create_index("ix_assembly_plans_key", "assembly_plans", ["key"])


def downgrade() -> None:
    op.drop_index("ix_assembly_plans_key", "assembly_plans")
    op.drop_table("assembly_plans")

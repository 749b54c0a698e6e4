"""Alembic environment: runs on the connection the service passes in (config.attributes["connection"])."""

from alembic import context

from cadloc.service.db import Base

config = context.config
connection = config.attributes.get("connection")
context.configure(connection=connection, target_metadata=Base.metadata, render_as_batch=True)
with context.begin_transaction():
    context.run_migrations()

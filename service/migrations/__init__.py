"""Alembic migrations of the service's schema; applied at start (`db.make_sessionmaker`)."""

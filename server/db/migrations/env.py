"""Alembic environment: runs the server's migrations on the engine the app hands over."""

from __future__ import annotations

from alembic import context
from sqlalchemy import Engine, create_engine

from server.db.models import Base

target_metadata = Base.metadata


def _engine() -> Engine:
    engine = context.config.attributes.get("engine")
    if isinstance(engine, Engine):
        return engine
    return create_engine(context.config.get_main_option("sqlalchemy.url") or "")


def run_migrations_online() -> None:
    """Runs the migrations in one transaction on the app's engine."""
    with _engine().connect() as connection:
        context.configure(
            connection=connection, target_metadata=target_metadata, render_as_batch=True, compare_type=True
        )
        with context.begin_transaction():
            context.run_migrations()


if context.is_offline_mode():
    context.configure(url=context.config.get_main_option("sqlalchemy.url"), target_metadata=target_metadata)
    with context.begin_transaction():
        context.run_migrations()
else:
    run_migrations_online()

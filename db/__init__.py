"""The database: SQLAlchemy 2 models, the engine and sessions, Alembic migrations.

- ``models``: the tables (actuators, tests and their analyses, baselines, alarms and their events,
  keys, audit, test requests, loop tests, webhooks and their outbox);
- ``session``: the engine from ``EMA_DATABASE_URL`` (SQLite embedded, PostgreSQL in production)
  with its pool settings, and the session factory;
- ``migrate``: applies the Alembic migrations of ``migrations/versions/`` at start (one head).
"""

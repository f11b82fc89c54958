"""Alembic migrations of the study app (run with ``crowdnav db upgrade``)."""

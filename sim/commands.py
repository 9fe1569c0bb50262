"""The core commands: run, validate, blocks, schema, check."""

from __future__ import annotations


def register(commands) -> None:
    """Add the core commands to the top-level sub-parser collection."""
    # filled in with the engine

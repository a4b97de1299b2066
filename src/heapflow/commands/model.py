"""``heapflow model``: the continuum models (placeholder until the model issue lands)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    @app.command("model")
    def model_cmd():
        """Run a continuum model of the transition (wedge / moving-front / Fickian /
        nonlinear)."""
        from ..errors import HeapflowError

        raise HeapflowError("model: not implemented yet")

"""CLI sub-commands. Each module defines ``register(app)`` adding its commands to the
typer application; :mod:`heapflow.cli` lists the modules."""

"""swmctl: the open toolkit for Semantic World Models.

Data flows one way: ``envs`` (simulated worlds) -> ``data`` (trajectories, SAQA datasets)
-> ``model`` (the world model) -> ``planning`` (MPPI, gradient) -> ``eval``.
The ``cli`` module is a thin typer layer over these library APIs.
"""

__version__ = "0.1.0"

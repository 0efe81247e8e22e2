"""What ``lw bake --scheduler`` installs on the workers of a Dask cluster (imports Dask:
only imported with ``--scheduler``)."""

from __future__ import annotations

from distributed import WorkerPlugin

__all__ = ["Preload", "PLUGIN_NAME", "quiet_client_logs"]

PLUGIN_NAME = "langwidere-preload"


class Preload(WorkerPlugin):
    """Import the evaluator and the chunk writer (pxr) on each worker as it joins, before it
    runs a chunk.

    A chunk's first run would import them in a task thread while the worker's own threads
    run; pxr's libraries take the GIL in their static initializers, inside ``dlopen``, so any
    other thread loading an extension module meanwhile (holding the GIL, waiting for
    ``dlopen``'s lock) deadlocks the worker. Here they are imported before any task runs, and a
    worker that cannot import them (no langwidere, another pxr) says so at once, not from
    every chunk."""

    name = PLUGIN_NAME

    def setup(self, worker):
        from pipeline.executors import _preload

        _preload()


def quiet_client_logs() -> None:
    """Keep the Dask client's own log records (a lost scheduler logs its reconnection attempts
    with tracebacks) off stderr, where the bake ends in one line saying what happened (they
    are shown with ``--verbose``)."""
    import logging

    logging.getLogger("distributed.client").setLevel(logging.CRITICAL)

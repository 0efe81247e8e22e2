"""``python -m pipeline`` is ``lw``."""

from pipeline.cli import entry

entry()

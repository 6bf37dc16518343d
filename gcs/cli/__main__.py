"""``python -m gcs.cli``: the ``formation`` command (for environments without its script)."""

from . import main

main()

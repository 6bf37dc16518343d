"""Run the ``formation`` command in-process, as a user's shell would, for CLI tests."""

from __future__ import annotations

import sys


def run_main(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    """``formation ARGS...``: its exit code, stdout and stderr (``--help`` exits 0)."""
    from gcs.cli import main

    monkeypatch.setattr(sys, "argv", ["formation", *args])
    code = 0
    try:
        main()
    except SystemExit as exc:
        code = exc.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err

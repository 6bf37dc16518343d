"""Small helpers every ``formation`` command shares: output folders and the stdout console."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Iterable

from gcs.errors import UserError

if TYPE_CHECKING:
    from rich.console import Console


def make_output_folder(folder: Path, option: str = "--out") -> None:
    """Create an output folder (and its parents) and make sure a file can be written in it, or
    say in one line, naming ``option``, why it cannot be one."""
    import tempfile

    if folder.exists() and not folder.is_dir():
        raise UserError(f"{option} {folder} is a file, not a folder")
    for parent in folder.absolute().parents:
        if parent.exists() and not parent.is_dir():
            raise UserError(f"{option} {folder}: {parent} is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise UserError(f"{option} {folder}: cannot write there: {exc.strerror or exc}") from None


def holds_any(folder: Path, names: Iterable[str]) -> bool:
    """Whether ``folder`` holds a file (or anything) of one of ``names``."""
    return any(folder.joinpath(n).exists() or folder.joinpath(n).is_symlink() for n in names)


def new_results_folder(folder: Path, names: Iterable[str], option: str = "--out") -> tuple[Path, bool]:
    """An output folder for results that must never replace earlier ones (a flight: it cannot be
    made again). ``folder`` itself when it holds none of ``names`` (the files these results
    write), else the first of its numbered siblings ``FOLDER-2``, ``FOLDER-3``, ... that holds
    none; made as :func:`make_output_folder` makes one. Returns the folder and whether this call
    created it (so that a start that fails can take it away again with :func:`remove_if_empty`)."""
    names = tuple(names)
    existed = folder.is_dir()
    make_output_folder(folder, option)  # a file in the way or no write access: the line names --out FOLDER
    if not holds_any(folder, names):
        return folder, not existed
    base = folder if folder.name not in ("", ".", "..") else folder.resolve()
    n = 2
    while True:
        candidate = base.with_name(f"{base.name}-{n}")
        if not candidate.exists():
            make_output_folder(candidate, option)
            return candidate, True
        if candidate.is_dir() and not holds_any(candidate, names):
            make_output_folder(candidate, option)
            return candidate, False
        n += 1


def remove_if_empty(folder: Path) -> None:
    """Take away a folder this run created if nothing was written in it."""
    try:
        folder.rmdir()
    except OSError:  # not empty, or already gone
        pass


def stdout_console() -> "Console":
    """Rich console on stdout whose tables fold rather than lose their values when they do not
    fit (:mod:`gcs.cli.fit_tables`). To a file or a pipe it is 160 columns wide (unless
    ``COLUMNS`` says otherwise), so the tables are not squeezed into the 80 columns rich assumes."""
    import os

    from .fit_tables import FittingConsole

    console = FittingConsole()
    if console.is_terminal or (os.environ.get("COLUMNS") or "").isdigit():
        return console
    return FittingConsole(width=160)

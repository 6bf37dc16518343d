"""The ``formation`` command: ``formation --help`` lists what it does.

Each command group lives in its own module and is mounted here. A user's mistake
(:class:`~gcs.errors.UserError` or any ``ValueError``/``OSError`` raised while reading their
input) is printed as one ``error:`` line with exit code 2; set ``FORMATION_DEBUG=1`` to see
the traceback instead.
"""

from __future__ import annotations

import os
import sys

import typer

from .bench import bench_app
from .replay import replay
from .run import connect, run, sim
from .simulate import simulate

app = typer.Typer(
    name="formation",
    help=(
        "Reconfigure formations of multirotor UAVs: assign vehicles to formation slots and fly "
        "them there with an AHPSODE receding-horizon controller, and benchmark the optimizers."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.command("run")(run)
app.command("connect")(connect)
app.command("sim")(sim)
app.command("simulate")(simulate)
app.command("replay")(replay)
app.add_typer(bench_app, name="bench")


def main() -> None:
    """Console entry point: run the app, turning user errors into one line and exit code 2."""
    try:
        # Without standalone mode click returns a command's exit code instead of exiting.
        code = app(standalone_mode=False)
        if isinstance(code, int) and code:
            sys.exit(code)
    except MemoryError:
        typer.echo("error: out of memory: the problem is too large for this machine (fewer vehicles, "
                   "a smaller population or fewer runs)", err=True)
        sys.exit(2)
    except (ValueError, OSError) as exc:  # UserError is a ValueError
        if os.environ.get("FORMATION_DEBUG"):
            raise
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        typer.echo("aborted", err=True)
        sys.exit(130)
    except Exception as exc:
        # Usage errors of typer's click arrive here in non-standalone mode; they know how to
        # show themselves (duck-typed: typer vendors its own click).
        if hasattr(exc, "show") and hasattr(exc, "exit_code"):
            if type(exc).__name__ != "NoArgsIsHelpError":  # help was printed already
                exc.show()
            sys.exit(exc.exit_code)
        raise

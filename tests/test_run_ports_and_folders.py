"""Ports and output folders of ``formation run`` and ``formation connect``.

* A start that fails (its port in use) writes nothing: an earlier flight in ``--out`` stays byte
  for byte as it was, no folder is left behind, and the failure is one ``error:`` line, exit 2.
* A flight never replaces an earlier one: a second run into the same ``--out`` goes into
  ``FOLDER-2`` (``--overwrite`` replaces the earlier files, and only once the link is open).
* ``run`` takes a free loopback port by default, not 14550 (MAVProxy's and QGroundControl's),
  so it starts while something holds 14550; ``connect`` on a port in use says who most likely
  holds it and what to do.

Every socket is on 127.0.0.1; every process a test starts leads its own process group, killed
at the end of the test.
"""

from __future__ import annotations

import errno
import hashlib
import json
import re
import socket
import sys
from contextlib import contextmanager
from pathlib import Path

import pytest

from gcs.bench.station_runs import ChildCommand
from gcs.cli import main
from gcs.cli.common import new_results_folder
from gcs.cli.run import RUN_FILES, STATION_FILES

sys.path.insert(0, str(Path(__file__).parent))
from small_flight import SPEEDUP, small_scenario  # noqa: E402

EARLIER = {
    "flight.tlog": bytes(range(256)) * 40,
    "report.json": b'{"ok": true, "reached": true, "verdict": "OK"}\n',
    "report.md": b"# small-3: OK\n",
    "horizons.csv": b"phase,index,time\nreconfigure,1,0.5\n",
    "flight_paths.png": b"\x89PNG earlier",
    "homes.json": b"[]\n",
    "vehicles.log": b"ready\n",
    "relay.json": b"{}\n",
    "notes.txt": b"the user's own file\n",
}
"""An earlier flight's files (and a file of the user's) in the --out folder."""


@contextmanager
def held_port(port: int = 0):
    """A UDP socket bound to 127.0.0.1:``port`` (0: a free one), as MAVProxy holds 14550; its
    port, or None when ``port`` is already held by someone else (then it is busy anyway)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        try:
            s.bind(("127.0.0.1", port))
        except OSError as exc:
            if exc.errno != errno.EADDRINUSE:
                raise
            yield None
        else:
            yield s.getsockname()[1]
    finally:
        s.close()


def earlier_flight(folder: Path) -> dict[str, str]:
    folder.mkdir(parents=True)
    for name, data in EARLIER.items():
        (folder / name).write_bytes(data)
    return snapshot(folder.parent)


def snapshot(root: Path) -> dict[str, str]:
    """Every file under ``root`` and its SHA-256 (folders as 'dir')."""
    return {str(p.relative_to(root)): "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*"))}


def formation(capsys, *args: str) -> tuple[int, str, str]:
    capsys.readouterr()
    try:
        main([str(a) for a in args])
        code = 0
    except SystemExit as exc:
        code = 0 if exc.code is None else exc.code
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


# ----------------------------------------------------------------------------- a failed start
@pytest.mark.parametrize("overwrite", [False, True], ids=["keep", "overwrite"])
def test_a_run_on_a_busy_port_leaves_an_earlier_flight_byte_identical(tmp_path, capsys, monkeypatch, overwrite):
    monkeypatch.delenv("FORMATION_DEBUG", raising=False)
    scenario = small_scenario(tmp_path)
    root = tmp_path / "results"
    before = earlier_flight(root / "run-small-3")
    with held_port() as port:
        code, out, err = formation(capsys, "run", scenario, "--port", port, "--out", root / "run-small-3",
                                   "--speedup", SPEEDUP, *(["--overwrite"] if overwrite else []))
    assert code == 2, err
    line = one_error_line(err)
    assert line.startswith(f"error: --port {port}: UDP port {port} on 127.0.0.1 is in use"), line
    assert "MAVProxy" in line and "another --port" in line and "leave --port out" in line, line
    assert snapshot(root) == before  # every earlier file as it was, and no run-small-3-2 left behind
    assert out == ""


def test_connect_on_a_busy_port_leaves_the_folder_and_says_what_to_do(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("FORMATION_DEBUG", raising=False)
    scenario = small_scenario(tmp_path)
    root = tmp_path / "results"
    before = earlier_flight(root / "connect-small-3")
    with held_port() as busy:
        free = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        free.bind(("127.0.0.1", 0))
        free_port = free.getsockname()[1]
        free.close()
        for urls in ([f"udpin:127.0.0.1:{busy}"], [f"udpin:127.0.0.1:{free_port}", f"udpin:127.0.0.1:{busy}"]):
            for out in (root / "connect-small-3", root / "new"):
                code, _, err = formation(capsys, "connect", *urls, "--scenario", scenario, "--out", out)
                assert code == 2, err
                line = one_error_line(err)
                assert line.startswith(f"error: cannot open udpin:127.0.0.1:{busy}: UDP port {busy} on 127.0.0.1 is in use"), line
                for words in ("another ground station", "MAVProxy", "QGroundControl", "close it", "another port"):
                    assert words in line, line
                assert snapshot(root) == before  # nothing written, no folder made (not even "new")


def test_the_port_error_names_the_convention_port_too(tmp_path, capsys, monkeypatch):
    """``connect udpin:127.0.0.1:14550`` while something holds 14550 (a MAVProxy: here a socket)."""
    monkeypatch.delenv("FORMATION_DEBUG", raising=False)
    scenario = small_scenario(tmp_path)
    with held_port(14550):  # held by this test, or already by someone else: busy either way
        code, _, err = formation(capsys, "connect", "udpin:127.0.0.1:14550", "--scenario", scenario,
                                 "--out", tmp_path / "out")
    assert code == 2, err
    line = one_error_line(err)
    assert "UDP port 14550 on 127.0.0.1 is in use" in line and "udpin:127.0.0.1:14551" in line, line
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------------- numbered folders
def test_a_folder_holding_results_is_kept_and_the_next_free_sibling_taken(tmp_path):
    names = ("flight.tlog", "report.json")
    assert new_results_folder(tmp_path / "a", names) == (tmp_path / "a", True)  # made by the call
    assert new_results_folder(tmp_path / "a", names) == (tmp_path / "a", False)  # empty: used as it is
    (tmp_path / "a" / "notes.txt").write_text("not a result")
    assert new_results_folder(tmp_path / "a", names) == (tmp_path / "a", False)
    (tmp_path / "a" / "report.json").write_text("{}")
    assert new_results_folder(tmp_path / "a", names) == (tmp_path / "a-2", True)
    (tmp_path / "a-2" / "flight.tlog").write_bytes(b"x")
    (tmp_path / "a-3").write_text("a file in the way")
    (tmp_path / "a-4").mkdir()
    assert new_results_folder(tmp_path / "a", names) == (tmp_path / "a-4", False)
    assert (tmp_path / "a" / "report.json").read_text() == "{}" and (tmp_path / "a-3").is_file()


def test_the_files_a_run_keeps_name_the_figures_it_draws():
    from gcs.station.figures import FIGURES

    assert set(FIGURES) <= set(STATION_FILES) <= set(RUN_FILES)


# ----------------------------------------------------------------------------- real flights
def start(args: list, out: Path) -> ChildCommand:
    return ChildCommand([str(a) for a in args], out, new_session=True)


def test_run_takes_a_free_port_while_14550_is_held_and_never_replaces_a_flight(tmp_path):
    """With 14550 held (as by a MAVProxy), ``formation run`` without --port flies on another
    port; run again into the same --out it keeps the first flight and writes FOLDER-2; with
    --overwrite it replaces the first flight's files."""
    scenario = small_scenario(tmp_path)
    out = tmp_path / "out"
    flight = ["run", scenario, "--out", out, "--speedup", SPEEDUP, "--arm-delay", "2", "--max-horizons", "1"]
    runs: list[ChildCommand] = []
    try:
        with held_port(14550):
            first = start(flight, out)
            runs.append(first)
            assert first.finish(120.0) in (0, 1), first.output  # flown (1: not reached in one horizon), not refused
            sent_to = set(re.findall(r"-> 127\.0\.0\.1:(\d+)", (out / "vehicles.log").read_text()))
            assert len(sent_to) == 1 and int(sent_to.pop()) not in (0, 14550)  # the station's own free port
            report = json.loads((out / "report.json").read_text())
            assert "all 3 vehicles heard" in [e["text"] for e in report["events"]], first.output
            assert report["horizons"] >= 1 and (out / "flight.tlog").stat().st_size > 0, first.output
            kept = snapshot(out)

            second = start(flight, out)
            runs.append(second)
            second.finish(120.0)
            assert f"{out}/ holds an earlier flight, which is kept: this one goes into {out}-2/" in second.output, second.output
            assert snapshot(out) == kept
            assert (tmp_path / "out-2" / "report.json").is_file() and (tmp_path / "out-2" / "flight.tlog").stat().st_size > 0

        (out / "relay.json").write_text("{}")  # an older lossy run's counts: no longer this folder's
        third = start([*flight, "--overwrite"], out)
        runs.append(third)
        third.finish(120.0)
        assert not (tmp_path / "out-3").exists(), third.output
        assert not (out / "relay.json").exists()
        assert snapshot(out)["flight.tlog"] != kept["flight.tlog"] and (out / "report.json").is_file()
    finally:
        for r in runs:
            r.kill()

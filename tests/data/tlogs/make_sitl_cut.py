"""Write ``sitl-copter-2-vehicles-cut.tlog``: the real ArduPilot SITL session of
``/work/shared/sitl-reference`` (786 kB, MAVProxy's .tlog) cut down to the message types a replay
needs, every kept record byte for byte with its original timestamp, written by our TlogWriter.

Run from the repository root: ``.venv/bin/python tests/data/tlogs/make_sitl_cut.py [SOURCE]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))

from mavlink_bridge.tlog import TlogStats, TlogWriter, read_tlog  # noqa: E402

SOURCE = Path("/work/shared/sitl-reference/sitl-copter-2-vehicles-mavproxy.tlog")
OUT = Path(__file__).resolve().parent / "sitl-copter-2-vehicles-cut.tlog"

KEEP = {
    # the timeline: modes and arming, commands and their answers, why an arm was refused
    "HEARTBEAT", "COMMAND_LONG", "COMMAND_ACK", "STATUSTEXT", "REQUEST_DATA_STREAM",
    "SET_POSITION_TARGET_LOCAL_NED", "HOME_POSITION", "GPS_GLOBAL_ORIGIN",
    # the telemetry the metrics are computed from, and what a flight looks like
    "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "VFR_HUD", "EKF_STATUS_REPORT",
}


def main(source: Path = SOURCE) -> None:
    stats = TlogStats()
    kept = 0
    with TlogWriter(OUT, append=False) as out:
        for t, msg in read_tlog(source, stats):
            if msg.get_type() in KEEP:
                out.write(msg.get_msgbuf(), t)
                kept += 1
    print(f"{OUT.name}: kept {kept} of {stats.messages} messages, {OUT.stat().st_size} bytes")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else SOURCE)

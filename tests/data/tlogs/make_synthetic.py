"""Write ``synthetic-3.tlog`` (and its truncated copy ``synthetic-3-truncated.tlog``): three
vehicles flying known straight lines, as a ground station would have logged them.

The truth, in the scenario frame of ``synthetic-3.toml`` (x east, y north, z up, metres, the
site ArduPilot SITL's home with z = 0 at 10 m): each vehicle hovers at its start until
``T_GO``, flies a straight line at constant velocity until ``T_STOP`` and hovers at its end. Vehicles
1 and 2 cross 1.5 m apart at t = 4.2 s (their closest approach); vehicle 3 never comes within
4 m of either. The slots of ``synthetic-3.toml`` are the ends moved by ``SLOT_OFFSETS`` and
listed in another order, so the formation error ends at a known non-zero value.

What the log holds, times in seconds after ``T_START`` (the first record):

* the GCS (system 255) HEARTBEAT at 1 Hz; each vehicle's HEARTBEAT at 1 Hz (STABILIZE, then
  GUIDED at 0.5 s, armed at 0.8 s, vehicle 3 only at 1.3 s after a refusal, LAND asked at
  10.8 s and shown from 11.3 s, the vehicles still hovering when the log ends at 12 s);
* COMMAND_LONGs (DO_SET_MODE, COMPONENT_ARM_DISARM) and their COMMAND_ACKs, vehicle 3's first
  arm refused with MAV_RESULT_FAILED (4) and a CRITICAL STATUSTEXT;
* velocity setpoints (SET_POSITION_TARGET_LOCAL_NED, type_mask 3527) at 10 Hz from 1 to 9 s;
* GLOBAL_POSITION_INT from each vehicle's autopilot at 5 Hz, with seeded jitter, lat/lon
  rounded to 1e-7 degrees and altitudes to millimetres as on the wire;
* traps a judge must not fall into: a GLOBAL_POSITION_INT sent by the GCS itself and one from
  a companion computer (component 191) of vehicle 1, both where the other vehicle is at 4.2 s;
  one with lat = lon = 0 (no position yet); one fix logged twice.

The truncated copy ends in the middle of the first frame after ``CUT_AT`` seconds.
Run from the repository root: ``.venv/bin/python tests/data/tlogs/make_synthetic.py``; the
output is the same byte for byte every time.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))

from mavlink_bridge.dialect import GUIDED, LAND, MASK_VELOCITY, MAV, STABILIZE, new_codec  # noqa: E402
from mavlink_bridge.frames import Site, enu_to_ned  # noqa: E402
from mavlink_bridge.tlog import STAMP_SIZE, TlogWriter  # noqa: E402

HERE = Path(__file__).resolve().parent
SEED = 20240607
T_START = 1_750_000_000.0
"""Epoch seconds of the first record."""
DURATION = 12.0
T_GO, T_STOP = 1.0, 9.0
SITE = Site()  # ArduPilot SITL's home, z = 0 at 10 m above it: synthetic-3.toml's [site]

# Position at T_CLOSE and constant velocity while flying (scenario frame, m and m/s).
T_CLOSE = 4.2
AT_CLOSE = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.5], [6.0, -6.0, 3.0]])
VELOCITY = np.array([[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [-1.5, 1.75, 0.0]])
CLOSEST = {"pair": (1, 2), "distance": 1.5, "time": T_CLOSE}
"""Vehicles 1 and 2: r(t) = (-2, 2, 0)(t - 4.2) + (0, 0, 1.5), so |r| = 1.5 m at 4.2 s."""
STARTS = AT_CLOSE + VELOCITY * (T_GO - T_CLOSE)
ENDS = AT_CLOSE + VELOCITY * (T_STOP - T_CLOSE)
SLOT_OFFSETS = np.array([[0.1, 0.0, 0.0], [0.0, -0.2, 0.0], [0.0, 0.0, 0.05]])
SLOT_ORDER = (2, 0, 1)
"""Slot j of the scenario is vehicle SLOT_ORDER[j]'s end (plus its offset)."""
SLOTS = (ENDS + SLOT_OFFSETS)[list(SLOT_ORDER)]
FIX_PERIOD, FIX_PHASE, FIX_JITTER = 0.2, (0.0, 0.07, 0.13), 0.02
CUT_AT = 6.0


def position(k: int, t: float | np.ndarray) -> np.ndarray:
    """Vehicle ``k`` (0-based) at time(s) ``t`` (s after T_START), scenario frame."""
    tc = np.clip(np.asarray(t, dtype=float), T_GO, T_STOP)
    return AT_CLOSE[k] + VELOCITY[k] * (tc - T_CLOSE)[..., None]


def velocity(k: int, t: float) -> np.ndarray:
    return VELOCITY[k] if T_GO <= t < T_STOP else np.zeros(3)


class _Log:
    def __init__(self) -> None:
        self.codecs: dict[tuple[int, int], object] = {}
        self.records: list[tuple[float, int, bytes]] = []

    def add(self, t: float, sysid: int, comp: int, make: str, *args: object) -> None:
        codec = self.codecs.setdefault((sysid, comp), new_codec(sysid, comp))
        msg = getattr(codec, make + "_encode")(*args)
        frame = bytes(msg.pack(codec))
        codec.seq = (codec.seq + 1) % 256
        self.records.append((t, len(self.records), frame))

    def frames(self) -> list[tuple[float, bytes]]:
        return [(T_START + t, f) for t, _, f in sorted(self.records)]


def _fix(log: _Log, t: float, sysid: int, comp: int, xyz: np.ndarray, v: np.ndarray, boot: float) -> None:
    lat, lon, alt = SITE.to_geodetic(np.asarray(xyz, float))
    vn, ve, vd = enu_to_ned(v)
    log.add(t, sysid, comp, "global_position_int", int(round(boot * 1e3)), int(round(float(lat) * 1e7)),
            int(round(float(lon) * 1e7)), int(round(float(alt) * 1e3)), int(round((float(alt) - SITE.altitude) * 1e3)),
            int(round(vn * 100)), int(round(ve * 100)), int(round(vd * 100)), 65535)


def build() -> list[tuple[float, bytes]]:
    """Every record of the log, in time order: (epoch seconds, frame)."""
    rng = np.random.default_rng(SEED)
    log = _Log()
    guided_at, armed_at, land_at = 0.5, {1: 0.8, 2: 0.8, 3: 1.3}, 10.8
    for k in range(int(DURATION)):
        log.add(k + 0.0, 255, 190, "heartbeat", MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, MAV.MAV_STATE_ACTIVE)
    for sysid in (1, 2, 3):
        for k in range(int(DURATION)):
            t = 0.3 + 0.01 * sysid + k
            mode = LAND if t >= land_at else GUIDED if t >= guided_at else STABILIZE
            armed = t >= armed_at[sysid]
            base = 1 | (8 if mode == GUIDED else 0) | 16 | 64 | (128 if armed else 0)
            status = MAV.MAV_STATE_ACTIVE if T_GO <= t else MAV.MAV_STATE_STANDBY
            log.add(t, sysid, 1, "heartbeat", MAV.MAV_TYPE_QUADROTOR, MAV.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode, status)
    g = lambda t, target, cmd, *p: log.add(t, 255, 190, "command_long", target, 1, cmd, 0, *p, *([0.0] * (7 - len(p))))  # noqa: E731
    ack = lambda t, sysid, cmd, result: log.add(t, sysid, 1, "command_ack", cmd, result)  # noqa: E731
    for sysid in (1, 2, 3):
        g(0.45 + 0.01 * sysid, sysid, MAV.MAV_CMD_DO_SET_MODE, 1.0, float(GUIDED))
        ack(0.455 + 0.01 * sysid, sysid, MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_RESULT_ACCEPTED)
        g(0.75 + 0.01 * sysid, sysid, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        if sysid == 3:
            ack(0.765 + 0.01 * sysid, sysid, MAV.MAV_CMD_COMPONENT_ARM_DISARM, MAV.MAV_RESULT_FAILED)
            log.add(0.766 + 0.01 * sysid, sysid, 1, "statustext", MAV.MAV_SEVERITY_CRITICAL, b"Arm: Need Position Estimate")
            g(1.25, sysid, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            ack(1.256, sysid, MAV.MAV_CMD_COMPONENT_ARM_DISARM, MAV.MAV_RESULT_ACCEPTED)
        else:
            ack(0.755 + 0.01 * sysid, sysid, MAV.MAV_CMD_COMPONENT_ARM_DISARM, MAV.MAV_RESULT_ACCEPTED)
        g(land_at - 0.05 + 0.01 * sysid, sysid, MAV.MAV_CMD_DO_SET_MODE, 1.0, float(LAND))
        ack(land_at - 0.045 + 0.01 * sysid, sysid, MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_RESULT_ACCEPTED)
    for j in range(int(round((T_STOP - T_GO) * 10))):
        t = T_GO + 0.1 * j
        for sysid in (1, 2, 3):
            vn, ve, vd = enu_to_ned(VELOCITY[sysid - 1])
            log.add(t + 0.001 * sysid, 255, 190, "set_position_target_local_ned", 0, sysid, 1,
                    MAV.MAV_FRAME_LOCAL_NED, MASK_VELOCITY, 0, 0, 0, vn, ve, vd, 0, 0, 0, 0, 0)
    for k, sysid in enumerate((1, 2, 3)):
        boot = 30.0 + 5.0 * k  # each autopilot's time since boot at T_START
        times = 0.2 + FIX_PHASE[k] + FIX_PERIOD * np.arange(int(DURATION / FIX_PERIOD))
        times = times + rng.uniform(-FIX_JITTER, FIX_JITTER, times.size)
        kept = times[times < DURATION]
        for t in kept:
            _fix(log, float(t), sysid, 1, position(k, t), velocity(k, t), boot + t)
        if sysid == 2:  # its 11th fix logged twice (heard on two links): the same frame, 1 ms later
            t10, _, frame10 = log.records[-kept.size + 10]
            log.records.append((t10 + 0.001, len(log.records), frame10))
    # Traps: the GCS's own position, a companion computer's, and a fix before the GPS had one.
    _fix(log, T_CLOSE, 255, 190, position(0, T_CLOSE), np.zeros(3), 0.0)
    _fix(log, T_CLOSE + 0.01, 1, 191, position(1, T_CLOSE), np.zeros(3), 0.0)
    log.add(0.1, 2, 1, "global_position_int", 35100, 0, 0, 0, 0, 0, 0, 0, 65535)
    return log.frames()


def write(out_dir: Path = HERE) -> tuple[Path, Path]:
    """Write both files into ``out_dir``; returns their paths."""
    frames = build()
    full, cut = out_dir / "synthetic-3.tlog", out_dir / "synthetic-3-truncated.tlog"
    with TlogWriter(full, append=False) as w:
        for t, f in frames:
            w.write(f, t)
    data = full.read_bytes()
    offset = 0
    for t, f in frames:
        if t - T_START > CUT_AT:
            break
        offset += STAMP_SIZE + len(f)
    cut.write_bytes(data[:offset + STAMP_SIZE + 5])  # inside the next frame's header
    return full, cut


def _check_geometry() -> None:
    t = np.linspace(0.0, DURATION, 120001)
    p = [position(k, t) for k in range(3)]
    d12 = np.linalg.norm(p[0] - p[1], axis=1)
    assert abs(d12.min() - 1.5) < 1e-9 and abs(t[d12.argmin()] - T_CLOSE) < 1e-3
    for a, b in ((0, 2), (1, 2)):
        assert np.linalg.norm(p[a] - p[b], axis=1).min() > 4.0


if __name__ == "__main__":
    _check_geometry()
    for path in write():
        print(f"{path.name}: {path.stat().st_size} bytes")

"""The fleet's dynamics and onboard controllers, without sockets: limits, lag, wind, seeds, rows."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from vehicle_sim import control as C
from vehicle_sim.control import FleetControl, throttle_to_thrust, thrust_to_throttle
from vehicle_sim.physics import GRAVITY, FleetPhysics

DT = 0.01


_HOVER: dict[tuple, FleetControl] = {}


def airborne(n: int = 1, alt: float = 10.0, **physics) -> FleetControl:
    """``n`` vehicles hovering at ``alt`` metres, settled (each call a fresh copy)."""
    key = (n, alt, tuple(sorted(physics.items())))
    if key not in _HOVER:
        ctl = FleetControl(FleetPhysics(n, **physics))
        ctl.armed[:] = True
        for i in range(n):
            ctl.init_pva(i)
            ctl.h_mode[i], ctl.v_mode[i] = C.H_VEL, C.V_POS
            ctl.t_pos[i, 2] = -alt
        run(ctl, 9.0)
        _HOVER[key] = ctl
    return copy.deepcopy(_HOVER[key])


def run(ctl: FleetControl, seconds: float, record=None) -> list:
    out = []
    for _ in range(int(round(seconds / DT))):
        ctl.step(DT)
        if record is not None:
            out.append(record(ctl))
    return out


def test_takeoff_climbs_no_faster_than_wpnav_speed_up_and_settles() -> None:
    ctl = FleetControl(FleetPhysics(1))
    ctl.armed[:] = True
    ctl.init_pva(0)
    ctl.h_mode[0], ctl.v_mode[0] = C.H_VEL, C.V_POS
    ctl.t_pos[0, 2] = -10.0
    vz = np.array(run(ctl, 12.0, lambda c: c.phys.vel[0, 2]))
    assert -vz.min() <= 2.5 * 1.05          # WPNAV_SPEED_UP 250 cm/s
    assert -vz.min() >= 2.3                 # and it does climb that fast on a 10 m climb
    assert abs(ctl.phys.pos[0, 2] + 10.0) < 0.1
    assert np.all(np.abs(ctl.phys.pos[0, :2]) < 0.05)


def test_a_velocity_step_is_followed_with_lag_and_the_acceleration_limit() -> None:
    ctl = airborne()
    ctl.t_vel[0] = (8.0, 0.0, 0.0)
    vn = np.array(run(ctl, 10.0, lambda c: c.phys.vel[0, 0]))
    acc = np.diff(vn) / DT
    t_half = np.argmax(vn >= 4.0) * DT
    assert vn[int(0.3 / DT)] < 0.3                # not instantaneous: jerk, attitude and motor lag
    assert t_half > 4.0 / 2.5                     # cannot beat WPNAV_ACCEL (2.5 m/s^2) to half speed
    assert acc.max() < 2.5 * 1.3                  # shaped acceleration, small tracking overshoot
    assert vn.max() < 8.0 * 1.03                  # no real overshoot of the commanded speed
    assert abs(vn[-1] - 8.0) < 0.1                # and it gets there


def test_a_long_position_leg_respects_wpnav_speed_and_angle_max() -> None:
    ctl = airborne()
    ctl.h_mode[0], ctl.v_mode[0] = C.H_POS, C.V_POS
    ctl.t_pos[0] = (200.0, 0.0, -10.0)
    rec = run(ctl, 40.0, lambda c: (np.hypot(*c.phys.vel[0, :2]),
                                    math.acos(math.cos(c.phys.att[0, 0]) * math.cos(c.phys.att[0, 1]))))
    speed = np.array([r[0] for r in rec])
    tilt = np.array([r[1] for r in rec])
    assert speed.max() <= 10.0 * 1.03             # WPNAV_SPEED 1000 cm/s
    assert speed.max() >= 9.5
    assert tilt.max() <= math.radians(30.0) + 1e-6  # ANGLE_MAX 3000 cdeg
    assert np.linalg.norm(ctl.phys.pos[0] - (200.0, 0.0, -10.0)) < 0.5


def test_descent_respects_wpnav_speed_dn() -> None:
    ctl = airborne(alt=20.0)
    ctl.t_pos[0, 2] = -2.0
    vz = np.array(run(ctl, 20.0, lambda c: c.phys.vel[0, 2]))
    assert vz.max() <= 1.5 * 1.05                 # WPNAV_SPEED_DN 150 cm/s
    assert vz.max() >= 1.4


def test_wind_is_rejected_by_leaning_into_it() -> None:
    ctl = airborne(wind_ned=(0.0, 6.0, 0.0), gust_sigma=0.0)
    start = ctl.phys.pos[0].copy()
    drift = np.array(run(ctl, 20.0, lambda c: np.linalg.norm(c.phys.pos[0, :2] - start[:2])))
    assert drift.max() < 1.0                       # the position loop holds station
    assert ctl.phys.att[0, 0] < -math.radians(5)   # rolled left (west) against an eastward wind


def test_noise_and_gusts_are_seeded() -> None:
    def hover(seed: int) -> FleetControl:
        ctl = FleetControl(FleetPhysics(2, wind_ned=(3.0, 0.0, 0.0), noise=1.0, seed=seed))
        ctl.armed[:] = True
        for i in range(2):
            ctl.init_pva(i)
            ctl.h_mode[i], ctl.v_mode[i] = C.H_VEL, C.V_POS
            ctl.t_pos[i, 2] = -10.0
        run(ctl, 9.0)
        return ctl

    a, b, c = hover(7), hover(7), hover(8)
    np.testing.assert_array_equal(a.phys.pos, b.phys.pos)
    np.testing.assert_array_equal(a.phys.est_err, b.phys.est_err)
    assert not np.allclose(a.phys.pos, c.phys.pos)
    # the autopilot holds its *estimate* at the target; the true position wanders by the error
    assert np.allclose(a.phys.pos_est[:, 2], -10.0, atol=0.3)
    assert np.abs(a.phys.est_err).max() > 0.05


def test_rows_are_independent_one_integrator_for_the_fleet() -> None:
    """Three vehicles stepped together move exactly as each would alone."""
    fleet = airborne(3)
    targets = [(5.0, 0.0, 0.0), (0.0, -3.0, 0.0), (1.0, 1.0, -1.0)]
    for i, v in enumerate(targets):
        fleet.t_vel[i] = v
    run(fleet, 3.0)
    for i, v in enumerate(targets):
        alone = airborne(1)
        alone.t_vel[0] = v
        run(alone, 3.0)
        np.testing.assert_allclose(fleet.phys.pos[i], alone.phys.pos[0], atol=1e-9)


def test_idle_on_the_ground_stays_put_and_disarmed_in_the_air_falls() -> None:
    ctl = FleetControl(FleetPhysics(2))
    ctl.armed[:] = [True, False]
    run(ctl, 2.0)
    assert np.all(ctl.phys.pos == 0.0) and np.all(ctl.phys.on_ground)
    flying = airborne(1)
    flying.armed[0] = False
    flying.set_idle(0)
    vz = np.array(run(flying, 1.0, lambda c: c.phys.vel[0, 2]))
    assert vz[-1] > 7.0                          # free fall, minus a little drag


def test_throttle_curve_round_trips_and_hovers_at_mot_thst_hover() -> None:
    u = np.linspace(0.0, 1.0, 11)
    np.testing.assert_allclose(thrust_to_throttle(throttle_to_thrust(u, 0.65), 0.65), u, atol=1e-12)
    ctl = airborne()
    assert abs(ctl.throttle()[0] - 0.39) < 0.02   # MOT_THST_HOVER of ArduPilot's SITL copter
    assert abs(ctl.phys.thrust[0] - GRAVITY) < 0.05


@pytest.mark.parametrize("yaw_mode", [C.YAW_TRAVEL, C.YAW_HOLD])
def test_yaw_faces_travel_or_holds(yaw_mode: int) -> None:
    ctl = airborne()
    ctl.set_yaw(0, yaw_mode)
    ctl.t_vel[0] = (0.0, -3.0, 0.0)             # west
    run(ctl, 6.0)
    yaw = ctl.phys.att[0, 2]
    expected = -math.pi / 2 if yaw_mode == C.YAW_TRAVEL else 0.0
    assert abs(math.remainder(yaw - expected, 2 * math.pi)) < math.radians(2)

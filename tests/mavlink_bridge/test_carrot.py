"""The stream mode's GUIDED target on ArduPlane (`mavlink_bridge.carrot`): a vehicle that
steers as ArduPlane's GUIDED mode does (the L1 loiter controller towards its target, as the
simulator models AP_L1_Control::update_loiter; a roll-lagged coordinated turn) and gets a new
target every 0.2 s through a delayed link flies the planned path, stays in the capture mode,
and is never sent a target inside a keep-out."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely import LineString, Point, Polygon

from mavlink_bridge.carrot import CARROT_PERIOD_S, Carrot, keepout_area
from mavlink_bridge.schedule_keeper import Schedule
from sim.ap_nav import Circle, l1_loiter_accel, roll_limited_rate
from sim.estimator import NavState

V = 9.0            # ground speed [m/s] (paper_strike's small UAS)
PERIOD, DAMPING = 4.0, 0.75  # NAVL1_PERIOD [s], NAVL1_DAMPING
ROLL_TAU_S = 0.3
BANK_RAD = math.radians(45.0)


def s_curve(radius=40.0, step=0.5):
    """Straight 100 m east, a left quarter circle, a right half circle, straight 100 m:
    samples (x, y, course, curvature) every `step` metres along it."""
    pts = []
    x, y, chi = 0.0, 0.0, 0.0
    for length, kappa in ((100.0, 0.0), (0.5 * math.pi * radius, 1.0 / radius),
                          (math.pi * radius, -1.0 / radius), (100.0, 0.0)):
        for _ in range(int(round(length / step))):
            pts.append((x, y, chi, kappa))
            chi_next = chi + kappa * step
            mid = chi + 0.5 * kappa * step
            x, y, chi = x + step * math.cos(mid), y + step * math.sin(mid), chi_next
    pts.append((x, y, chi, 0.0))
    a = np.array(pts)
    return a[:, 0], a[:, 1], a[:, 2], a[:, 3]


def carrot_on(x, y, chi, kappa, **kw):
    t = np.arange(len(x)) * 0.5 / V
    return Carrot(Schedule.of(t, x, y), chi, kappa, alt_m=30.0, period_s=PERIOD,
                  damping=DAMPING, **kw)


def fly(carrot, x0, y0, chi0, *, latency_s=0.05, age_s=0.1, duration_s=None, dt=0.02,
        turn_efficiency=1.0):
    """The vehicle's flight (its turn rate `turn_efficiency` × that of a coordinated turn at
    its bank) (positions, and per target: when it took effect, the target, the
    vehicle's course and position then; whether the L1 controller was ever in its circle
    mode)."""
    x, y, chi, rate = x0, y0, chi0, 0.0
    t = 0.0
    history = []   # (t, x, y, chi)
    pending = []   # (t_effective, Target)
    targets = []
    active = None
    next_send = 0.0
    on_circle_ever = False
    end = duration_s or (carrot.path.s_m[-1] / V + 5.0)
    last_nu = 0.0
    while t < end:
        history.append((t, x, y, chi))
        if t >= next_send - 1e-9:
            next_send += CARROT_PERIOD_S
            k = max(0, len(history) - 1 - int(round(age_s / dt)))  # the position, age_s old
            _, px, py, pchi = history[k]
            tg = carrot.target(px, py, V * math.cos(pchi), V * math.sin(pchi),
                               age_s + latency_s)
            pending.append((t + latency_s, tg))
        while pending and pending[0][0] <= t + 1e-9:
            active = pending.pop(0)[1]
            targets.append((t, active, chi, x, y))
        acc = 0.0
        if active is not None:
            nav = NavState.of(x, y, chi, V * math.cos(chi), V * math.sin(chi), 0.0, 0.0)
            circle = Circle(active.x_m, active.y_m, active.radius_m or 18.0,
                            1 if active.ccw else -1)
            acc, on_circle, last_nu = l1_loiter_accel(nav, circle, period=PERIOD,
                                                      damping=DAMPING, last_nu=last_nu)
            on_circle_ever |= on_circle and not active.final
        omega = turn_efficiency * roll_limited_rate(acc, V, BANK_RAD)
        rate += (omega - rate) / ROLL_TAU_S * dt
        chi += rate * dt
        x += V * math.cos(chi) * dt
        y += V * math.sin(chi) * dt
        t += dt
    return np.array(history), targets, on_circle_ever


@pytest.mark.parametrize("latency_s, age_s, efficiency, max_m", [
    (0.05, 0.1, 1.0, 0.6), (0.3, 0.3, 1.0, 0.6), (0.05, 0.1, 0.75, 1.0)])
def test_a_vehicle_steering_to_the_targets_flies_the_path(latency_s, age_s, efficiency, max_m):
    """Released 3 m off the path and 11° off its course; the link's latency and the
    position's age as measured on the simulator, and six times that; and an airframe that
    turns at 75 % of the coordinated rate for its bank (ArduPlane SITL's plane at the
    small banks of sitl_strike's turns: 0.75 of g·tan φ / v in the recorded stream flights)."""
    x, y, chi, kappa = s_curve()
    carrot = carrot_on(x, y, chi, kappa)
    hist, targets, on_circle = fly(carrot, x[0], y[0] - 3.0, 0.2, latency_s=latency_s,
                                   age_s=age_s, turn_efficiency=efficiency)
    path = LineString(np.c_[x, y])
    t_end = path.length / V
    after = hist[(hist[:, 0] > 5.0) & (hist[:, 0] < t_end - 0.5)]
    off = np.array([path.distance(Point(px, py)) for px, py in after[:, 1:3]])
    assert off.max() < max_m, f"cross-track up to {off.max():.2f} m"
    assert float(np.sqrt(np.mean(off ** 2))) < max_m / 3
    assert not on_circle  # ArduPlane stays in its capture mode: the bearing steers
    # the loiter direction is opposite to the turn the target asks for
    for _, tg, course, vx, vy in targets:
        if tg.final:
            continue
        turn = math.remainder(math.atan2(tg.y_m - vy, tg.x_m - vx) - course, 2 * math.pi)
        if abs(turn) > 0.05:
            assert tg.ccw == (turn < 0.0)


def test_a_target_inside_a_keep_out_is_moved_out_along_its_bearing():
    x = np.linspace(0.0, 300.0, 601)
    y = np.zeros_like(x)
    zeros = np.zeros_like(x)
    free = carrot_on(x, y, zeros, zeros).target(50.0, 0.0, V, 0.0, 0.1)
    box = [(free.x_m - 3.0, -4.0), (free.x_m + 3.0, -4.0), (free.x_m + 3.0, 4.0),
           (free.x_m - 3.0, 4.0)]
    carrot = carrot_on(x, y, zeros, zeros, keepouts=keepout_area([box]))
    moved = carrot.target(50.0, 0.0, V, 0.0, 0.1)
    assert not Polygon(box).contains(Point(moved.x_m, moved.y_m))
    assert moved.x_m > free.x_m + 3.0
    assert moved.y_m == pytest.approx(free.y_m, abs=1e-6)  # the same bearing (straight on)


def test_past_the_path_end_the_target_lies_ahead_with_the_loiter_radius():
    x, y, chi, kappa = s_curve()  # ends flying south
    carrot = carrot_on(x, y, chi, kappa)
    for k in range(0, len(x), 100):  # the vehicle flies the path
        assert not carrot.target(x[k], y[k], V * math.cos(chi[k]), V * math.sin(chi[k]),
                                 0.1).final
    tg = carrot.target(x[-1], y[-1] - 1.0, 0.0, -V, 0.1)
    assert tg.final and tg.radius_m == 0.0
    ahead = math.hypot(tg.x_m - x[-1], tg.y_m - y[-1])
    assert ahead > 100.0  # on the final course, well beyond the end
    assert math.atan2(tg.y_m - y[-1], tg.x_m - x[-1]) == pytest.approx(
        math.remainder(chi[-1], 2 * math.pi), abs=1e-9)

"""GUIDED tracking: setpoint streams (position + velocity, stamped) followed as a trajectory,
velocity-only setpoints, the setpoint timeout; lockstep, no sockets."""

from __future__ import annotations

import math

import numpy as np

from sim.autopilot import GUIDED_TIMEOUT_S, GuidedTarget, Mode
from sim.world import World

RATE_HZ = 10.0


def guided_world(scenario) -> World:
    world = World.from_scenario(scenario, seed=5, speedup=math.inf, telemetry=False, hold=True,
                                gps_noise_m=0.0, gps_latency_s=0.0, heading_noise_rad=0.0,
                                vehicles=1, autopilot="ideal")
    ap = world.vehicles[0].autopilot
    ap.estimator_ok = ap.armed = True
    ap.wall_clock = lambda: 0.0
    world.run_for(2.0)
    ap.set_mode(Mode.GUIDED)
    return world


def reference(scenario, kind: str, duration: float):
    """(t, x, y, course, speed, course rate) of a stream from the start pose: `straight`, or
    `curved` (straight 3 s, then a γ-limited ramp into a 0.3 rad/s left turn)."""
    a = scenario.aircraft[0]
    v, gmax = a.start_speed_m_s, scenario.limits.gamma_max_rad_s2
    t = np.arange(0.0, duration, 0.01)
    w = np.zeros_like(t) if kind == "straight" else np.clip((t - 3.0) * gmax, 0.0, 0.3)
    chi = a.start_heading_rad + np.concatenate([[0.0], np.cumsum(w[:-1] * 0.01)])
    x = a.start_m[0] + np.concatenate([[0.0], np.cumsum(v * np.cos(chi[:-1]) * 0.01)])
    y = a.start_m[1] + np.concatenate([[0.0], np.cumsum(v * np.sin(chi[:-1]) * 0.01)])
    return t, x, y, chi, np.full_like(t, v), w


def fly_stream(world, ref, *, position: bool = True, until: float | None = None,
               preview: int = 0):
    """Feed the reference at RATE_HZ from the next whole second, each setpoint `preview`
    ticks ahead of its stamp (the first tick sends all up to it); (release, truth log)."""
    t, x, y, chi, v, w = ref
    ap = world.vehicles[0].autopilot
    release = math.ceil(world.sim_time)
    world.run_for(release - world.sim_time)
    end = t[-1] if until is None else until
    n = int(end * RATE_HZ) + 1
    for k in range(n):
        world.run_for(release + k / RATE_HZ - world.sim_time)
        for m in range(0 if k == 0 else k + preview, min(k + preview, n - 1) + 1):
            j = int(round(m / RATE_HZ / 0.01))
            ap.set_guided_target(GuidedTarget(
                x=x[j] if position else math.nan, y=y[j] if position else math.nan,
                alt=30.0, vx=v[j] * math.cos(chi[j]), vy=v[j] * math.sin(chi[j]),
                t_sim=world.sim_time, t_wall=0.0, yaw_rate=math.nan if position else w[j],
                t_stamp=release + m / RATE_HZ))
    return release, world.truth_log(0)


def errors(release, log, ref, t_from: float):
    t, x, y, _, _, _ = ref
    keep = (log.t_s >= release + t_from) & (log.t_s <= release + t[-1])
    px = np.interp(log.t_s[keep] - release, t, x)
    py = np.interp(log.t_s[keep] - release, t, y)
    return np.hypot(log.x_m[keep] - px, log.y_m[keep] - py)


def test_follows_a_straight_stream(scenario):
    world = guided_world(scenario)
    ref = reference(scenario, "straight", 20.0)
    release, log = fly_stream(world, ref)
    err = errors(release, log, ref, 0.0)
    assert err.max() < 0.3  # released on time, on the line, at the speed


def test_follows_a_curved_stream_in_time(scenario):
    world = guided_world(scenario)
    ref = reference(scenario, "curved", 25.0)
    release, log = fly_stream(world, ref)
    late = errors(release, log, ref, 0.0)
    assert late.max() < 1.5
    world = guided_world(scenario)
    release, log = fly_stream(world, ref, preview=4)  # the turn is seen coming: no lag
    err = errors(release, log, ref, 0.0)
    assert err.max() < late.max() and err.max() < 0.7


def test_velocity_only_setpoints_follow_course_and_yaw_rate(scenario):
    world = guided_world(scenario)
    ref = reference(scenario, "curved", 20.0)
    release, log = fly_stream(world, ref, position=False)
    err = errors(release, log, ref, 0.0)
    assert err.max() < 3.0  # no position feedback: only the feed-forward holds it


def test_loiters_on_setpoint_timeout(scenario):
    world = guided_world(scenario)
    ap = world.vehicles[0].autopilot
    ref = reference(scenario, "straight", 30.0)
    fly_stream(world, ref, until=5.0)
    clock = [0.0]
    ap.wall_clock = lambda: clock[0]
    world.run_for(1.0)
    assert ap._guided is not None  # within the timeout: still tracking
    clock[0] = GUIDED_TIMEOUT_S + 0.5
    world.run_for(30.0)
    assert ap._guided is None and ap.mode == Mode.GUIDED
    log = world.truth_log(0)
    last = log.t_s > log.t_s[-1] - 20.0
    cx, cy = ap._loiter.cx, ap._loiter.cy
    r = np.hypot(log.x_m[last] - cx, log.y_m[last] - cy)
    assert abs(r.mean() - ap._loiter.radius) < 0.2 * ap._loiter.radius  # circling there


def test_type_mask_yaw_rate_and_stamp_decoded(scenario):
    """SET_POSITION_TARGET_LOCAL_NED: velocity + yaw rate used (NED → math sign), the stamp
    kept; with YAW_RATE_IGNORE the yaw rate is NaN."""
    from mavlink_bridge.wire import TYPE_MASK_VELOCITY, mavlink
    from sim.link import VehicleLink

    world = guided_world(scenario)
    seen = []
    ap = world.vehicles[0].autopilot
    ap.set_guided_target = lambda tgt: seen.append(tgt)
    link = VehicleLink.__new__(VehicleLink)
    link.ap, link._t, link.vehicle = ap, world.sim_time, world.vehicles[0]
    link._reject = lambda text: seen.append(text)
    for mask in (TYPE_MASK_VELOCITY,
                 TYPE_MASK_VELOCITY | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE):
        msg = mavlink.MAVLink_set_position_target_local_ned_message(
            2500, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, mask, 0, 0, 0, 3.0, 4.0, 0, 0, 0, 0, 0,
            0.25)
        link._on_target_local(msg)
    used, ignored = seen
    assert math.isnan(used.x) and (used.vx, used.vy) == (4.0, 3.0)
    assert used.yaw_rate == -0.25 and used.t_stamp == 2.5
    assert math.isnan(ignored.yaw_rate)


def test_held_vehicle_fed_ahead_is_released_in_its_first_turn(scenario):
    """Setpoints sent before the release (a player's preview): the held vehicle starts in the
    state they describe, turning at the rate between the first two, not straight."""
    world = guided_world(scenario)
    a = scenario.aircraft[0]
    v, w0 = a.start_speed_m_s, 0.5
    t = np.arange(0.0, 8.0, 0.01)
    chi = a.start_heading_rad + w0 * t
    r = v / w0
    cx, cy = a.start_m[0] - r * math.sin(a.start_heading_rad), \
        a.start_m[1] + r * math.cos(a.start_heading_rad)
    x, y = cx + r * np.sin(chi), cy - r * np.cos(chi)
    ref = (t, x, y, chi, np.full_like(t, v), np.full_like(t, w0))
    ap = world.vehicles[0].autopilot
    release = math.ceil(world.sim_time) + 1.0
    preview = 4
    for k in range(-preview, int(7.0 * RATE_HZ)):
        world.run_for(release + k / RATE_HZ - world.sim_time)
        m = k + preview
        j = int(round(m / RATE_HZ / 0.01))
        ap.set_guided_target(GuidedTarget(
            x=x[j], y=y[j], alt=30.0, vx=v * math.cos(chi[j]), vy=v * math.sin(chi[j]),
            t_sim=world.sim_time, t_wall=0.0, yaw_rate=math.nan,
            t_stamp=release + m / RATE_HZ))
        if k < 0:
            assert ap.held  # fed ahead: still waiting for its first setpoint's time
    log = world.truth_log(0)
    at = np.searchsorted(log.t_s, release + 0.05)
    assert abs(log.heading_rate_rad_s[at] - w0) < 0.05
    assert errors(release, log, ref, 0.0).max() < 0.3

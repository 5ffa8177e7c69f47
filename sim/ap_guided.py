"""GUIDED mode of the autopilot (SI units, sim clock): SET_POSITION_TARGET setpoints
(`GuidedTarget`), the trajectory a setpoint with velocity implies (`GuidedReference`), the path
recent setpoints traced (`GuidedPath`), and the guidance tracking them: a position-only setpoint
is flown to at the speed target and orbited at WP_LOITER_RAD; setpoints with velocity are
tracked as a trajectory with course-rate and speed feed-forward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from salvo.scenario import Limits
from sim.ap_nav import BRAKE_FRACTION, K_RATE, TWO_PI
from sim.ap_speed import K_SPEED
from sim.estimator import NavState

#: GUIDED position gain [1/s] of a position-only setpoint, and the setpoint timeout [s, wall
#: clock: the vehicle loiters when no setpoint came for this long].
K_GUIDED = 0.3
GUIDED_TIMEOUT_S = 3.0
#: GUIDED trajectory tracking (setpoints with velocity): along-track position gain [1/s],
#: cross-track convergence time [s], course gain [1/s] and feed-forward leads [s] (the rate
#: and speed loops' time constants, so a ramping reference is met without lag).
K_GUIDED_ALONG = 0.4
GUIDED_XTRACK_S = 4.0
K_GUIDED_COURSE = 0.6
GUIDED_RATE_LEAD_S = 1.0 / K_RATE
GUIDED_SPEED_LEAD_S = 1.0 / K_SPEED
#: A setpoint's time_boot_ms is its time of validity on this vehicle's clock when it lies
#: within [receive − STAMP_MAX_AGE_S, receive + STAMP_MAX_AHEAD_S] (else the receive time is);
#: the reference is extrapolated from it by at most GUIDED_EXTRAPOLATE_S [s].
GUIDED_STAMP_MAX_AGE_S = 1.0
GUIDED_STAMP_MAX_AHEAD_S = 1.0
GUIDED_EXTRAPOLATE_S = 1.0
#: Consecutive setpoints further apart than this [s] give no course or speed rate.
GUIDED_RATE_GAP_S = 0.5
#: Setpoints kept as the path behind the reference, and the segments searched around the
#: last located one.
GUIDED_PATH_POINTS = 100
GUIDED_SEARCH = 12


@dataclass(frozen=True)
class GuidedTarget:
    """GUIDED setpoint: position (x, y [m], alt [m] or NaN) and velocity feed-forward [m/s]
    (NaN when ignored by type_mask), stamped in sim time and wall time [s] of receipt;
    `yaw_rate` [rad/s, math convention, CCW] or NaN when ignored, `t_stamp` the sender's
    time_boot_ms [s] (NaN when unknown)."""

    x: float
    y: float
    alt: float
    vx: float
    vy: float
    t_sim: float
    t_wall: float
    yaw_rate: float = math.nan
    t_stamp: float = math.nan

    @property
    def has_position(self) -> bool:
        return not math.isnan(self.x)

    @property
    def has_velocity(self) -> bool:
        return not math.isnan(self.vx)


@dataclass(frozen=True)
class GuidedReference:
    """The trajectory a GUIDED setpoint with velocity implies around its time of validity t0
    [s, sim clock]: position (NaN without one), course χ [rad], ground speed v [m/s], course
    rate w [rad/s] and its rate wdot [rad/s²] and speed rate vdot [m/s²] (the yaw rate field,
    or differences of consecutive setpoints), extrapolated along an arc of slowly changing
    curvature."""

    t0: float
    x: float
    y: float
    chi: float
    v: float
    w: float
    w_mid: float
    wdot: float
    vdot: float
    w_max: float

    @property
    def has_position(self) -> bool:
        return not math.isnan(self.x)

    def rate(self, tau: float) -> float:
        """Course rate [rad/s] at t0 + tau (clamped to the heading-rate limit)."""
        tau = min(max(tau, -GUIDED_STAMP_MAX_AHEAD_S), GUIDED_EXTRAPOLATE_S)
        w = self.w + self.wdot * tau
        return max(-self.w_max, min(self.w_max, w))

    def speed(self, tau: float) -> float:
        """Ground speed [m/s] at t0 + tau."""
        tau = min(max(tau, -GUIDED_STAMP_MAX_AHEAD_S), GUIDED_EXTRAPOLATE_S)
        return max(0.0, self.v + self.vdot * tau)

    def at(self, tau: float) -> tuple[float, float, float]:
        """(x, y [m], course [rad]) at t0 + tau (position NaN without one)."""
        tau = min(max(tau, -GUIDED_STAMP_MAX_AHEAD_S), GUIDED_EXTRAPOLATE_S)
        chi = self.chi + self.w * tau + 0.5 * self.wdot * tau * tau
        if not self.has_position:
            return self.x, self.y, chi
        # chord of the arc: the course half-way along it, the distance flown
        chi_mid = self.chi + 0.5 * self.w * tau + 0.125 * self.wdot * tau * tau
        d = self.v * tau + 0.5 * self.vdot * tau * tau
        return self.x + d * math.cos(chi_mid), self.y + d * math.sin(chi_mid), chi


def arc_errors(x: float, y: float, chi: float, kappa: float, px: float,
               py: float) -> tuple[float, float, float]:
    """Vehicle at (px, py) against a reference at (x, y) with course chi on an arc of
    curvature kappa [1/m, > 0 turning left]: (along-arc lag [m, > 0 behind the reference],
    offset [m, > 0 when the arc is to the vehicle's left], the arc's course where the vehicle
    is abeam [rad])."""
    c, s = math.cos(chi), math.sin(chi)
    dx, dy = x - px, y - py
    if abs(kappa) < 1e-4:
        return dx * c + dy * s, dy * c - dx * s, chi
    r = 1.0 / kappa
    cx, cy = x - r * s, y + r * c  # centre: r to the left (right when r < 0)
    rx, ry = px - cx, py - cy
    d = math.hypot(rx, ry)
    if d < 1e-3:
        return dx * c + dy * s, dy * c - dx * s, chi
    ox, oy = x - cx, y - cy
    dphi = math.atan2(rx * oy - ry * ox, rx * ox + ry * oy)
    lam = 1.0 if kappa > 0 else -1.0
    return dphi * r, lam * (d - abs(r)), math.atan2(ry, rx) + lam * 0.5 * math.pi


class GuidedPath:
    """The path the recent setpoints with a position trace (points at their times of
    validity: t0, x, y, course, curvature, arc length), to locate the vehicle on it."""

    def __init__(self) -> None:
        self.pts: list[tuple[float, float, float, float, float, float]] = []
        self.hint = 0

    def add(self, ref: GuidedReference) -> None:
        s0 = 0.0
        if self.pts:
            q = self.pts[-1]
            s0 = q[5] + math.hypot(ref.x - q[1], ref.y - q[2])
        self.pts.append((ref.t0, ref.x, ref.y, ref.chi, ref.w / max(ref.v, 1.0), s0))
        drop = len(self.pts) - GUIDED_PATH_POINTS
        if drop > 0:
            del self.pts[:drop]
            self.hint = max(0, self.hint - drop)

    def locate(self, t: float, x: float, y: float, chi: float, kappa_lead: float, px: float,
               py: float, lookahead: float) -> tuple[float, float, float, float]:
        """Vehicle at (px, py) on the path up to the reference point (x, y, course chi) at
        time t: (lag along the path to the reference [m], offset [m, > 0 when the path is to
        the vehicle's left], the path's course abeam [rad], its curvature `lookahead` [m]
        further on [1/m]; the reference's `kappa_lead` beyond the reference point)."""
        pts = self.pts
        cut = len(pts)
        while cut > 1 and pts[cut - 1][0] > t + 1e-6:
            cut -= 1
        last = pts[cut - 1]
        s_ref = last[5] + math.hypot(x - last[1], y - last[2])
        end = (t, x, y, chi, kappa_lead, s_ref)
        n_seg = cut  # segments j: pts[j] → pts[j + 1] (the last one ends at the reference)
        lo = max(0, min(self.hint - 2, n_seg - 1))
        hi = min(n_seg, lo + GUIDED_SEARCH)
        best = None
        for j in range(lo, hi):
            a = pts[j]
            b = pts[j + 1] if j + 1 < cut else end
            ux, uy = b[1] - a[1], b[2] - a[2]
            seg = math.hypot(ux, uy)
            if seg < 1e-6:
                continue
            ux, uy = ux / seg, uy / seg
            f = ((px - a[1]) * ux + (py - a[2]) * uy) / seg
            fc = min(max(f, 0.0), 1.0)
            d2 = (a[1] + fc * seg * ux - px) ** 2 + (a[2] + fc * seg * uy - py) ** 2
            if best is None or d2 < best[0]:
                best = (d2, j, f, fc, seg, ux, uy, a, b)
        if best is None:
            return 0.0, 0.0, chi, kappa_lead
        _, j, f, fc, seg, ux, uy, a, b = best
        self.hint = j
        if j == 0 and f < 0.0:
            fc = f  # behind the oldest point kept: extend its first segment backwards
        s_abeam = a[5] + fc * seg
        qx, qy = a[1] + fc * seg * ux - px, a[2] + fc * seg * uy - py
        cross = qx * -uy + qy * ux
        course = a[3] + min(max(fc, 0.0), 1.0) * math.remainder(b[3] - a[3], TWO_PI)
        s_look = s_abeam + lookahead
        kappa = kappa_lead
        for k in range(j, cut):
            q = pts[k + 1] if k + 1 < cut else None
            if q is None:
                break
            if q[5] >= s_look:
                kappa = q[4]
                break
        return s_ref - s_abeam, cross, course, kappa


def guided_reference(g: GuidedTarget, prev: GuidedReference | None, *,
                     limits: Limits) -> GuidedReference:
    """The reference of setpoint g (with velocity) following `prev` (the previous setpoint's
    reference of the same stream, or None). Its time of validity is the setpoint's stamp when
    that is plausible on the vehicle's clock (see GUIDED_STAMP_MAX_AGE_S), else its receipt."""
    t0, stamp = g.t_sim, g.t_stamp
    if (math.isfinite(stamp)
            and t0 - GUIDED_STAMP_MAX_AGE_S <= stamp <= t0 + GUIDED_STAMP_MAX_AHEAD_S):
        t0 = stamp
    chi, v = math.atan2(g.vy, g.vx), math.hypot(g.vx, g.vy)
    w_max = 1.5 * limits.heading_rate_max_rad_s
    dt = t0 - prev.t0 if prev is not None else 0.0
    paired = prev is not None and 1e-3 <= dt <= GUIDED_RATE_GAP_S
    w = w_mid = wdot = vdot = 0.0
    if not math.isnan(g.yaw_rate):
        w = w_mid = g.yaw_rate
        if paired:
            wdot = (w - prev.w) / dt
    elif paired and v > 0.5 and prev.v > 0.5:
        w_mid = math.remainder(chi - prev.chi, TWO_PI) / dt
        wdot = (w_mid - prev.w_mid) / dt
        w = w_mid + 0.5 * wdot * dt
    if paired and not math.isnan(g.x) and prev.has_position:
        vdot = (v - prev.v) / dt
    gmax, amax = 1.5 * limits.gamma_max_rad_s2, 1.5 * limits.accel_max_m_s2
    return GuidedReference(
        t0=t0, x=g.x, y=g.y, chi=chi, v=v, w=max(-w_max, min(w_max, w)),
        w_mid=max(-w_max, min(w_max, w_mid)), wdot=max(-gmax, min(gmax, wdot)),
        vdot=max(-amax, min(amax, vdot)), w_max=w_max)


class GuidedControl:
    """GUIDED guidance (a mixin of `sim.autopilot.Autopilot`)."""

    def reposition(self, x: float, y: float, alt: float, *, radius_m: float, ccw: bool,
                   change_mode: bool) -> tuple[int, str | None]:
        """MAV_CMD_DO_REPOSITION (ArduPlane model, as GCS_MAVLINK_Plane): in GUIDED, or
        switching to it with the change-mode flag, fly to (x, y) [m] (alt [m] or NaN) and
        loiter there, on `radius_m` > 0 (else WP_LOITER_RAD) clockwise unless `ccw`. With the
        polygon fence enabled, a destination inside an exclusion zone (or outside the inclusion
        zones) is denied (AC_Fence::check_destination_within_fence)."""
        from sim.ap_params import _GUIDED, R_ACCEPTED, R_DENIED, R_FAILED
        from sim.ap_speed import CMD_UNSUPPORTED

        if not self.arduplane:
            return CMD_UNSUPPORTED, None
        if self.fence.active and self.fence.zones.breached(x, y):
            return R_DENIED, "DO_REPOSITION destination outside the fence"
        if self.mode != _GUIDED:
            if not change_mode:
                return R_FAILED, "DO_REPOSITION refused outside GUIDED (no change-mode flag)"
            self.set_mode(int(_GUIDED))
        if radius_m > 0:
            self._guided_radius = (max(radius_m, 1.0), 1 if ccw else -1)
            self._guided_circle = None
        err = self.set_guided_target(GuidedTarget(x=x, y=y, alt=alt, vx=math.nan, vy=math.nan,
                                                  t_sim=self._t, t_wall=0.0))
        if err is not None:
            return R_FAILED, err
        if not math.isnan(alt):
            self.alt_cmd = alt
        return R_ACCEPTED, None

    def _guided_velocity(self, nav: NavState, g: GuidedTarget) -> tuple[float, float]:
        """Desired ground velocity [m/s] to a position-only setpoint: towards it at the
        speed target."""
        dx, dy = g.x - nav.x, g.y - nav.y
        d = max(math.hypot(dx, dy), 1e-6)
        s = self.speed_target
        return s * dx / d, s * dy / d

    def _guided_track(self, nav: NavState) -> tuple[float, float]:
        """(heading-rate demand [rad/s], ground-speed demand [m/s]) tracking the trajectory a
        setpoint with velocity implies (`GuidedReference`) at the vehicle's time.

        With a position, the vehicle is located on the reference's osculating arc (the
        circle of its course rate ÷ speed through the reference point): the along-arc lag
        goes to the speed (K_GUIDED_ALONG, plus the speed an inner or outer lane needs), the
        offset from the arc to a course offset onto it (converging in GUIDED_XTRACK_S), and
        the course feed-forward is the arc's curvature at the vehicle's ground speed. Course
        rate and speed feed-forward are led by the rate and speed loops' time constants; the
        course rate goes through the wind triangle to a heading rate."""
        t = self._t
        ref = self._guided_at(t)
        x, y, chi = ref.at(t - ref.t0)
        r_s = self._guided_at(t + GUIDED_SPEED_LEAD_S)
        v_lead = r_s.speed(t + GUIDED_SPEED_LEAD_S - r_s.t0)
        vg = max(nav.ground_speed, 1.0)
        r_w = self._guided_at(t + GUIDED_RATE_LEAD_S)
        tau_w = t + GUIDED_RATE_LEAD_S - r_w.t0
        kappa = r_w.rate(tau_w) / max(r_w.speed(tau_w), 1.0)
        tau = t - ref.t0
        if ref.has_position:
            k_now = ref.rate(tau) / max(ref.speed(tau), 1.0)
            along, cross, chi_p = arc_errors(x, y, chi, k_now, nav.x, nav.y)
            if along > 0.0:  # behind the reference: on the path the setpoints traced
                along, cross, chi_p, kappa = self._guided_path.locate(
                    self._t, x, y, chi, kappa, nav.x, nav.y, vg * GUIDED_RATE_LEAD_S)
            else:
                self._guided_path.hint = len(self._guided_path.pts) - 1
            lane = min(max(1.0 + kappa * cross, 0.5), 1.5)  # > 1: outside the turn
            ground = v_lead * lane + K_GUIDED_ALONG * along
            chi_d = chi_p + math.atan(cross / (GUIDED_XTRACK_S * vg))
            ff = vg * kappa / min(max(1.0 + kappa * cross, 0.5), 2.0)
        else:
            ground, chi_d, ff = v_lead, chi, vg * kappa
        e = math.remainder(chi_d - nav.course, TWO_PI)
        gmax = self.limits.gamma_max_rad_s2
        mag = min(K_GUIDED_COURSE * abs(e), math.sqrt(2.0 * BRAKE_FRACTION * gmax * abs(e)))
        chi_rate = ff + math.copysign(mag, e)
        # course rate → heading rate for the wind triangle (constant wind and airspeed)
        air = max(math.hypot(nav.vx - nav.wind_e, nav.vy - nav.wind_n), 1.0)
        proj = nav.vx * math.cos(nav.heading) + nav.vy * math.sin(nav.heading)
        return chi_rate * vg * vg / (air * max(proj, 0.5 * vg)), max(0.5, ground)

    def _guided_at(self, t: float) -> GuidedReference:
        """The setpoint reference in force at sim time t (see `_guided_index`)."""
        return self._guided_refs[self._guided_index(t)]

    def _guided_index(self, t: float) -> int:
        """Index of the setpoint reference in force at sim time t: the latest valid by then
        (setpoints may come ahead of their time of validity), else the earliest."""
        refs = self._guided_refs
        i = len(refs) - 1
        while i > 0 and refs[i].t0 > t:
            i -= 1
        return i


"""Vehicle stage: the paper's kinematic unicycle, its disturbances and its sensors (SI units).

State (`Unicycle.state`): x, y [m, local ENU], heading θ [rad, 0 = east, CCW], heading rate
θ̇ [rad/s], airspeed v [m/s], altitude h [m above the scenario origin]. Controls are
γ = θ̈ [rad/s²] and a = v̇ [m/s²], each saturated to the scenario's limits; θ̇ and v are held
inside [-θ̇max, θ̇max] and [v_min, v_max]. Within a step the controls are constant, so θ̇, θ
and v are integrated exactly (polynomials) and the ground track by Simpson's rule (4th order,
like RK4). Altitude follows a first-order climb model with a rate limit.

The ground velocity is the air velocity v·(cos θ, sin θ) plus the wind (`Wind`: steady plus
first-order filtered gusts). `Gps` samples the truth with seeded white noise and a latency;
`Compass` measures heading with seeded noise. Every random draw comes from a generator the
caller passes in, so a seed fixes the whole disturbance history; draws are fetched from it in
blocks (`Normals`), which yields the very same sequence as drawing them one at a time.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from salvo.scenario import Limits

#: Time constant of the first-order altitude response [s].
CLIMB_TAU_S = 3.0
#: Maximum climb or sink rate [m/s].
CLIMB_RATE_MAX_M_S = 3.0
#: Standard normal draws fetched from a generator at once.
NORMAL_BLOCK = 512


class Normals:
    """Standard normal draws of one generator as Python floats, fetched NORMAL_BLOCK at a time
    (numpy's Generator fills an array draw by draw, so the sequence is the one single draws
    give; floats, because numpy scalars are several times slower in scalar arithmetic)."""

    __slots__ = ("rng", "_buf", "_i")

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self._buf: list[float] = []
        self._i = 0

    def take(self, n: int) -> list[float]:
        """The next n draws."""
        i, buf = self._i, self._buf
        if i + n > len(buf):
            buf = self._buf = buf[i:] + self.rng.standard_normal(NORMAL_BLOCK).tolist()
            i = 0
        self._i = i + n
        return buf[i:i + n]

    def one(self) -> float:
        """The next draw."""
        i = self._i
        if i >= len(self._buf):
            self._buf = self.rng.standard_normal(NORMAL_BLOCK).tolist()
            i = 0
        self._i = i + 1
        return self._buf[i]


@dataclass(frozen=True)
class WindSpec:
    """Steady wind plus first-order (Dryden-like) gusts, ENU [m/s], correlation time [s]."""

    east_m_s: float = 0.0
    north_m_s: float = 0.0
    gust_sigma_m_s: float = 0.0
    gust_tau_s: float = 2.0

    @property
    def calm(self) -> bool:
        """True when there is no steady wind and no gusts."""
        return self.east_m_s == 0.0 and self.north_m_s == 0.0 and self.gust_sigma_m_s == 0.0


class Unicycle:
    """Truth state of one aircraft and its saturated integrator.

    `state` is a list [x, y, θ, θ̇, v, h] in SI units (see module docstring); `ground_velocity`
    the last ENU ground velocity [m/s] including wind.
    """

    __slots__ = ("limits", "state", "alt_cmd", "ground_velocity", "climb_rate", "_bounds")

    def __init__(self, limits: Limits, *, x: float, y: float, heading: float, speed: float,
                 altitude: float):
        self.limits = limits
        #: (γmax, amax, θ̇max, v_min, v_max) read at every step: one attribute, not five
        self._bounds = (limits.gamma_max_rad_s2, limits.accel_max_m_s2,
                        limits.heading_rate_max_rad_s, limits.v_min_m_s, limits.v_max_m_s)
        self.state = [x, y, heading, 0.0, speed, altitude]
        self.alt_cmd = altitude
        self.ground_velocity = (speed * math.cos(heading), speed * math.sin(heading))
        self.climb_rate = 0.0

    def step(self, dt: float, gamma: float, accel: float, wind: tuple[float, float]) -> None:
        """Advance by dt [s] with θ̈ = gamma [rad/s²], v̇ = accel [m/s²] and wind (e, n) [m/s]."""
        gmax, amax, rmax, vmin, vmax = self._bounds
        x, y, th, om, v, h = self.state
        gamma = -gmax if gamma < -gmax else (gmax if gamma > gmax else gamma)
        accel = -amax if accel < -amax else (amax if accel > amax else accel)
        # Clip the end-of-step rate and speed; the effective control keeps them polynomial.
        om1 = om + gamma * dt
        om1 = -rmax if om1 < -rmax else (rmax if om1 > rmax else om1)
        gamma = (om1 - om) / dt
        v1 = v + accel * dt
        v1 = vmin if v1 < vmin else (vmax if v1 > vmax else v1)
        accel = (v1 - v) / dt
        half = 0.5 * dt
        th_m = th + om * half + 0.5 * gamma * half * half
        th1 = th + om * dt + 0.5 * gamma * dt * dt
        v_m = v + accel * half
        we, wn = wind
        c0, s0 = v * math.cos(th), v * math.sin(th)
        cm, sm = v_m * math.cos(th_m), v_m * math.sin(th_m)
        c1, s1 = v1 * math.cos(th1), v1 * math.sin(th1)
        x += dt * ((c0 + 4.0 * cm + c1) / 6.0 + we)
        y += dt * ((s0 + 4.0 * sm + s1) / 6.0 + wn)
        climb = (self.alt_cmd - h) / CLIMB_TAU_S
        cmax = CLIMB_RATE_MAX_M_S
        climb = -cmax if climb < -cmax else (cmax if climb > cmax else climb)
        h += climb * dt
        self.climb_rate = climb
        self.ground_velocity = (c1 + we, s1 + wn)
        self.state = [x, y, math.remainder(th1, 2.0 * math.pi), om1, v1, h]

    def freeze(self, heading: float | None = None, rate: float = 0.0,
               speed: float | None = None) -> None:
        """Hold the position (replay hold): ground velocity is the air velocity, no climb; the
        heading and airspeed are kept (or set to `heading` [rad], `speed` [m/s]) and the
        heading rate set to `rate` [rad/s] (the turn the vehicle is in when released; the
        pose does not move)."""
        lim = self.limits
        if heading is not None:
            self.state[2] = math.remainder(heading, 2.0 * math.pi)
        if speed is not None:
            self.state[4] = max(lim.v_min_m_s, min(lim.v_max_m_s, speed))
        _, _, th, _, v, _ = self.state
        rmax = self.limits.heading_rate_max_rad_s
        self.state[3] = max(-rmax, min(rmax, rate))
        self.climb_rate = 0.0
        self.ground_velocity = (v * math.cos(th), v * math.sin(th))


class Wind:
    """Wind at the aircraft: steady part plus a first-order Gauss-Markov gust per axis [m/s]."""

    __slots__ = ("spec", "noise", "gust_e", "gust_n", "_dt", "_phi", "_scale")

    def __init__(self, spec: WindSpec, rng: np.random.Generator):
        self.spec = spec
        self.noise = Normals(rng)
        self.gust_e = 0.0
        self.gust_n = 0.0
        self._dt = self._phi = self._scale = math.nan

    def reset(self, rng: np.random.Generator) -> None:
        """Restart the gust process from zero with a new generator."""
        self.noise = Normals(rng)
        self.gust_e = self.gust_n = 0.0

    def step(self, dt: float) -> tuple[float, float]:
        """Advance the gusts by dt [s]; return the wind (east, north) [m/s]."""
        s = self.spec
        if s.gust_sigma_m_s > 0.0:
            if dt != self._dt:  # the discretisation, kept for the usual constant step
                phi = math.exp(-dt / s.gust_tau_s)
                self._dt, self._phi = dt, phi
                self._scale = s.gust_sigma_m_s * math.sqrt(1.0 - phi * phi)
            phi, scale = self._phi, self._scale
            ne, nn = self.noise.take(2)
            self.gust_e = phi * self.gust_e + scale * ne
            self.gust_n = phi * self.gust_n + scale * nn
        return s.east_m_s + self.gust_e, s.north_m_s + self.gust_n


class GpsFix(NamedTuple):
    """One GPS solution: ENU position [m] and ground velocity [m/s] of time `t_valid_s`
    (a named tuple: cheap to build at every fix)."""

    t_valid_s: float
    x: float
    y: float
    vx: float
    vy: float


class Gps:
    """GPS receiver: samples the truth with white noise and reports it `latency_s` late."""

    __slots__ = ("noise_m", "vel_noise_m_s", "latency_s", "noise", "_history")

    def __init__(self, *, noise_m: float, vel_noise_m_s: float, latency_s: float,
                 rng: np.random.Generator):
        if noise_m < 0 or vel_noise_m_s < 0 or latency_s < 0:
            raise ValueError(f"GPS noise {noise_m} m, {vel_noise_m_s} m/s and latency "
                             f"{latency_s} s must be >= 0")
        self.noise_m = noise_m
        self.vel_noise_m_s = vel_noise_m_s
        self.latency_s = latency_s
        self.noise = Normals(rng)
        self._history: deque[tuple[float, float, float, float, float]] = deque()

    def reset(self, rng: np.random.Generator) -> None:
        """Forget the truth history and draw from a new generator."""
        self.noise = Normals(rng)
        self._history.clear()

    @property
    def empty(self) -> bool:
        """True before the first record (and after `reset`)."""
        return not self._history

    def record(self, t: float, x: float, y: float, vx: float, vy: float) -> None:
        """Remember the truth at sim time t [s] for later, delayed sampling."""
        hist = self._history
        hist.append((t, x, y, vx, vy))
        keep = self.latency_s + 0.5
        while len(hist) > 2 and hist[1][0] <= t - keep:
            hist.popleft()

    def sample(self, t: float) -> GpsFix:
        """The fix reported at time t: truth at t - latency plus noise."""
        want = t - self.latency_s
        chosen = self._history[0]
        for rec in reversed(self._history):
            if rec[0] <= want + 1e-9:
                chosen = rec
                break
        n0, n1, n2, n3 = self.noise.take(4)
        pn, vn = self.noise_m, self.vel_noise_m_s
        return GpsFix(chosen[0], chosen[1] + pn * n0, chosen[2] + pn * n1, chosen[3] + vn * n2,
                      chosen[4] + vn * n3)


class Compass:
    """Heading sensor: truth heading plus seeded white noise [rad]."""

    __slots__ = ("noise_rad", "noise")

    def __init__(self, *, noise_rad: float, rng: np.random.Generator):
        if noise_rad < 0:
            raise ValueError(f"heading noise {noise_rad} rad must be >= 0")
        self.noise_rad = noise_rad
        self.noise = Normals(rng)

    def reset(self, rng: np.random.Generator) -> None:
        """Draw from a new generator."""
        self.noise = Normals(rng)

    def measure(self, heading: float) -> float:
        """Measured heading [rad]."""
        if self.noise_rad == 0.0:
            return heading
        return heading + self.noise_rad * self.noise.one()

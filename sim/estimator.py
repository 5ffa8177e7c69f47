"""Estimator stage: the vehicle's own navigation, a filterpy extended Kalman filter.

State [x, y, θ, w_e, w_n]: ENU position [m], heading [rad, math convention] and wind [m/s].
Inputs are the gyro heading rate [rad/s] and the airspeed [m/s]; the mean is dead-reckoned
every physics step (`propagate`), the covariance is carried to each GPS fix and the fix is
fused (`fuse`) with a latency-compensated measurement model z = [p - L·v_g, v_g, θ_compass].
Guidance reads `nav()`: a `NavState` record. `converged` gates arming.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.linalg as linalg
from filterpy.kalman import ExtendedKalmanFilter
from numpy import dot

from sim.vehicle import GpsFix

#: Converged when the 1-σ position error is below this [m] ...
CONVERGED_POS_SIGMA_M = 3.0
#: ... the 1-σ heading error below this [rad] ...
CONVERGED_HEADING_SIGMA_RAD = 0.1
#: ... and at least this many fixes were fused.
CONVERGED_MIN_FIXES = 5
#: Floors of the measurement noise the filter assumes (noise-free sensors still get weight).
MIN_POS_SIGMA_M = 0.05
MIN_VEL_SIGMA_M_S = 0.02
MIN_HEADING_SIGMA_RAD = 0.005
#: Process noise densities: position [m²/s], heading [rad²/s], wind [(m/s)²/s].
Q_POS, Q_HEADING, Q_WIND = 0.01, 1e-4, 0.01


class NavState(NamedTuple):
    """Navigation solution: ENU position [m], heading [rad], ground velocity and wind [m/s].

    Immutable (a named tuple: built once per physics step, so it must be cheap)."""

    x: float
    y: float
    heading: float
    vx: float
    vy: float
    wind_e: float
    wind_n: float

    @property
    def ground_speed(self) -> float:
        """|v_g| [m/s]."""
        return math.hypot(self.vx, self.vy)

    @property
    def course(self) -> float:
        """Direction of the ground velocity [rad, math convention]."""
        return math.atan2(self.vy, self.vx)


_EYE5 = np.eye(5)
_Q_DENSITY = np.diag([Q_POS, Q_POS, Q_HEADING, Q_WIND, Q_WIND])


def _residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    y = a - b
    y[4] = math.remainder(y[4], 2.0 * math.pi)
    return y


def _ekf_update(ekf: ExtendedKalmanFilter, z: np.ndarray, h_jacobian, hx) -> None:
    """`ekf.update(z, h_jacobian, hx, residual=_residual)`: filterpy's arithmetic, operation for
    operation (so bit for bit the same x and P), without its bookkeeping copies (z, x_post,
    P_post, likelihood caches) that nothing here reads."""
    x, P, R = ekf.x, ekf.P, ekf.R
    H = h_jacobian(x)
    PHT = dot(P, H.T)
    S = dot(H, PHT) + R
    K = PHT.dot(linalg.inv(S))
    ekf.x = x = x + dot(K, _residual(z, hx(x)))
    I_KH = ekf._I - dot(K, H)
    ekf.P = dot(I_KH, P).dot(I_KH.T) + dot(K, R).dot(K.T)


class NavEstimator:
    """Extended Kalman filter over position, heading and wind (see module docstring)."""

    def __init__(self, *, gps_noise_m: float, gps_vel_noise_m_s: float, heading_noise_rad: float,
                 latency_s: float):
        self.latency_s = latency_s
        sp = max(gps_noise_m, MIN_POS_SIGMA_M)
        sv = max(gps_vel_noise_m_s, MIN_VEL_SIGMA_M_S)
        sh = max(heading_noise_rad, MIN_HEADING_SIGMA_RAD)
        self._pos_sigma = sp
        self.ekf = ExtendedKalmanFilter(dim_x=5, dim_z=5)
        self.ekf.R = np.diag([sp * sp, sp * sp, sv * sv, sv * sv, sh * sh])
        self.mean = [0.0, 0.0, 0.0, 0.0, 0.0]
        self.airspeed = 0.0
        self.rate = 0.0
        self.fixes = 0
        self._since_fix = 0.0
        self.initialised = False
        self.converged = False

    def reset(self, *, x: float, y: float, heading: float, pos_sigma_m: float,
              heading_sigma_rad: float, wind_sigma_m_s: float, converged: bool) -> None:
        """Restart from a pose with the given 1-σ uncertainties; wind estimate zero."""
        self.mean = [x, y, heading, 0.0, 0.0]
        self.ekf.P = np.diag([pos_sigma_m ** 2, pos_sigma_m ** 2, heading_sigma_rad ** 2,
                              wind_sigma_m_s ** 2, wind_sigma_m_s ** 2])
        self.fixes = CONVERGED_MIN_FIXES if converged else 0
        self._since_fix = 0.0
        self.initialised = True
        self._judge()

    def propagate(self, dt: float, rate: float, airspeed: float) -> None:
        """Dead-reckon the mean by dt [s] with gyro rate [rad/s] and airspeed [m/s]."""
        m = self.mean
        th = m[2] + 0.5 * rate * dt
        m[0] += (airspeed * math.cos(th) + m[3]) * dt
        m[1] += (airspeed * math.sin(th) + m[4]) * dt
        m[2] = math.remainder(m[2] + rate * dt, 2.0 * math.pi)
        self.airspeed = airspeed
        self.rate = rate
        self._since_fix += dt

    def fuse(self, fix: GpsFix, compass_heading: float) -> None:
        """Carry the covariance to now and fuse one GPS fix plus a compass heading."""
        if not self.initialised:
            sp = 3.0 * self._pos_sigma + 2.0
            self.reset(x=fix.x, y=fix.y, heading=compass_heading, pos_sigma_m=sp,
                       heading_sigma_rad=0.5, wind_sigma_m_s=3.0, converged=False)
            return
        ekf = self.ekf
        m = self.mean
        T = self._since_fix
        va, th = self.airspeed, m[2]
        c, s = math.cos(th), math.sin(th)
        F = _EYE5.copy()
        F[0, 2], F[0, 3] = -va * s * T, T
        F[1, 2], F[1, 4] = va * c * T, T
        Q = _Q_DENSITY * T  # = np.diag([Q_POS * T, ...]) exactly (off-diagonal 0 * T = 0)
        ekf.P = F @ ekf.P @ F.T + Q
        ekf.x = np.array(m)
        L = self.latency_s

        def h_jacobian(_x):
            return np.array([[1.0, 0.0, L * va * s, -L, 0.0],
                             [0.0, 1.0, -L * va * c, 0.0, -L],
                             [0.0, 0.0, -va * s, 1.0, 0.0],
                             [0.0, 0.0, va * c, 0.0, 1.0],
                             [0.0, 0.0, 1.0, 0.0, 0.0]])

        def hx(x):
            vgx = va * math.cos(x[2]) + x[3]
            vgy = va * math.sin(x[2]) + x[4]
            return np.array([x[0] - L * vgx, x[1] - L * vgy, vgx, vgy, x[2]])

        z = np.array([fix.x, fix.y, fix.vx, fix.vy, compass_heading])
        _ekf_update(ekf, z, h_jacobian, hx)
        x = ekf.x
        self.mean = [float(x[0]), float(x[1]), math.remainder(float(x[2]), 2.0 * math.pi),
                     float(x[3]), float(x[4])]
        self.fixes += 1
        self._since_fix = 0.0
        self._judge()

    def _judge(self) -> None:
        """Update `converged`: enough fixes and small position and heading uncertainty."""
        P = self.ekf.P
        self.converged = (self.fixes >= CONVERGED_MIN_FIXES
                          and math.sqrt(P[0, 0] + P[1, 1]) < CONVERGED_POS_SIGMA_M
                          and math.sqrt(P[2, 2]) < CONVERGED_HEADING_SIGMA_RAD)

    def nav(self) -> NavState:
        """The current navigation solution."""
        x, y, th, we, wn = self.mean
        va = self.airspeed
        return NavState(x, y, th, va * math.cos(th) + we, va * math.sin(th) + wn, we, wn)

"""Estimator stage: the vehicle's own navigation, an extended Kalman filter run by filterpy.

State [x, y, θ, w_e, w_n]: ENU position [m], heading [rad, math convention] and wind [m/s].
Inputs are the gyro heading rate [rad/s] and the airspeed [m/s]; the mean is dead-reckoned
every physics step (`propagate`). At each GPS fix (`fuse`) the model is linearised about the
mean and filterpy's `KalmanFilter` predicts the covariance over the time since the last fix
and fuses the fix with a latency-compensated measurement model z = [p - L·v_g, v_g,
θ_compass], in error-state form: the filter's state is the correction to the mean (zero
before each fix), its measurement the residual z - h(mean) (heading wrapped) with H = ∂h/∂x,
and the correction is then added to the mean — the EKF's arithmetic, with the nonlinear parts
outside the linear filter. F, H and R are filled in place (F's time entries and Q only when
the time between fixes changes), and filterpy's `inv` option inverts the 5 × 5 innovation
covariance by one LAPACK Cholesky solve (a fifth of numpy's general inverse).
Guidance reads `nav()`: a `NavState` record. `converged` gates arming.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.linalg import lapack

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


_new_tuple = tuple.__new__


class NavState(NamedTuple):
    """Navigation solution: ENU position [m], heading [rad], ground velocity and wind [m/s],
    ground speed |v_g| [m/s] and course (direction of v_g) [rad, math convention].

    Immutable (a named tuple: built once per physics step, so it must be cheap; build it with
    `of`, which derives the speed and course guidance reads several times per step)."""

    x: float
    y: float
    heading: float
    vx: float
    vy: float
    wind_e: float
    wind_n: float
    ground_speed: float
    course: float

    @classmethod
    def of(cls, x: float, y: float, heading: float, vx: float, vy: float, wind_e: float,
           wind_n: float) -> NavState:
        """The solution with ground speed and course derived from (vx, vy)."""
        # tuple.__new__ as namedtuple's own _make does: skips the generated __new__'s call
        return _new_tuple(cls, (x, y, heading, vx, vy, wind_e, wind_n, math.hypot(vx, vy),
                                math.atan2(vy, vx)))


_Q_DENSITY = np.diag([Q_POS, Q_POS, Q_HEADING, Q_WIND, Q_WIND])
TWO_PI = 2.0 * math.pi
#: The error state before each fix.
_ZERO_5 = np.zeros(5)
_ZERO_5.flags.writeable = False


_EYE_5 = np.eye(5)
_EYE_5.flags.writeable = False


def _spd_inverse(a: np.ndarray) -> np.ndarray:
    """a⁻¹ by one LAPACK Cholesky solve a·X = I (posv): the filter's `inv` (S = HPHᵀ + R is
    symmetric positive definite, R being so)."""
    return lapack.dposv(a, _EYE_5)[1]


class NavEstimator:
    """Extended Kalman filter over position, heading and wind (see module docstring)."""

    def __init__(self, *, gps_noise_m: float, gps_vel_noise_m_s: float, heading_noise_rad: float,
                 latency_s: float):
        self.latency_s = latency_s
        sp = max(gps_noise_m, MIN_POS_SIGMA_M)
        sv = max(gps_vel_noise_m_s, MIN_VEL_SIGMA_M_S)
        sh = max(heading_noise_rad, MIN_HEADING_SIGMA_RAD)
        self._pos_sigma = sp
        self.kf = kf = KalmanFilter(dim_x=5, dim_z=5)
        kf.R = np.diag([sp * sp, sp * sp, sv * sv, sv * sv, sh * sh])
        kf.inv = _spd_inverse
        #: F and H: identity and the constant entries; the rest is filled in at each fix.
        self._F = np.eye(5)
        L = latency_s
        self._H = np.array([[1.0, 0.0, 0.0, -L, 0.0],
                            [0.0, 1.0, 0.0, 0.0, -L],
                            [0.0, 0.0, 0.0, 1.0, 0.0],
                            [0.0, 0.0, 0.0, 0.0, 1.0],
                            [0.0, 0.0, 1.0, 0.0, 0.0]])
        #: Q for the time between fixes `_q_T` [s] (nearly always the GPS period).
        self._q_T = 0.0
        self._Q = _Q_DENSITY * 0.0
        self.mean = [0.0, 0.0, 0.0, 0.0, 0.0]
        self.airspeed = 0.0
        self.fixes = 0
        self._since_fix = 0.0
        self.initialised = False
        self.converged = False

    def reset(self, *, x: float, y: float, heading: float, pos_sigma_m: float,
              heading_sigma_rad: float, wind_sigma_m_s: float, converged: bool) -> None:
        """Restart from a pose with the given 1-σ uncertainties; wind estimate zero."""
        self.mean = [x, y, heading, 0.0, 0.0]
        self.kf.P = np.diag([pos_sigma_m ** 2, pos_sigma_m ** 2, heading_sigma_rad ** 2,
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
        m[2] = math.remainder(m[2] + rate * dt, TWO_PI)
        self.airspeed = airspeed
        self._since_fix += dt

    def fuse(self, fix: GpsFix, compass_heading: float) -> None:
        """Carry the covariance to now and fuse one GPS fix plus a compass heading."""
        if not self.initialised:
            sp = 3.0 * self._pos_sigma + 2.0
            self.reset(x=fix.x, y=fix.y, heading=compass_heading, pos_sigma_m=sp,
                       heading_sigma_rad=0.5, wind_sigma_m_s=3.0, converged=False)
            return
        kf = self.kf
        x, y, th, we, wn = self.mean
        T, va, L = self._since_fix, self.airspeed, self.latency_s
        c, s = math.cos(th), math.sin(th)
        F = self._F
        if self._q_T != T:
            self._q_T, self._Q = T, _Q_DENSITY * T
            F[0, 3] = F[1, 4] = T
        F[0, 2], F[1, 2] = -va * s * T, va * c * T
        kf.x = _ZERO_5  # predict and update replace kf.x, never write into it
        kf.predict(F=F, Q=self._Q)
        H = self._H
        H[0, 2], H[1, 2] = L * va * s, -L * va * c
        H[2, 2], H[3, 2] = -va * s, va * c
        vgx, vgy = va * c + we, va * s + wn
        kf.update(np.array([fix.x - (x - L * vgx), fix.y - (y - L * vgy), fix.vx - vgx,
                            fix.vy - vgy, math.remainder(compass_heading - th, TWO_PI)]), H=H)
        dx, dy, dth, dwe, dwn = kf.x.tolist()
        self.mean = [x + dx, y + dy, math.remainder(th + dth, TWO_PI), we + dwe, wn + dwn]
        self.fixes += 1
        self._since_fix = 0.0
        self._judge()

    def _judge(self) -> None:
        """Update `converged`: enough fixes and small position and heading uncertainty."""
        P = self.kf.P
        self.converged = (self.fixes >= CONVERGED_MIN_FIXES
                          and math.sqrt(P[0, 0] + P[1, 1]) < CONVERGED_POS_SIGMA_M
                          and math.sqrt(P[2, 2]) < CONVERGED_HEADING_SIGMA_RAD)

    def nav(self) -> NavState:
        """The current navigation solution."""
        x, y, th, we, wn = self.mean
        va = self.airspeed
        return NavState.of(x, y, th, va * math.cos(th) + we, va * math.sin(th) + wn, we, wn)

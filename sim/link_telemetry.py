"""Telemetry of a simulated vehicle's link: the message builders (HEARTBEAT, SYS_STATUS,
GLOBAL_POSITION_INT, …, SI state → MAVLink units: degE7, mm, cm/s, rad) and the stream
scheduler on sim time (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM, REQUEST_MESSAGE).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from salvo.geodesy import deg_e7, enu_to_geodetic
from salvo.missionitem import mavlink
from salvo.signing import signing_timestamp
from sim.autopilot import Mode

M = mavlink
#: Standard gravity [m/s²]: ATTITUDE reports the coordinated-turn bank angle atan(v·θ̇/G).
G = 9.80665
#: Re-anchor the local lat/lon linearisation when this far from its anchor [m].
ANCHOR_RADIUS_M = 100.0
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
#: ArduPlane 4.5.0 official, as AUTOPILOT_VERSION encodes it.
FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (0 << 8) | 255
SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | M.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
           | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
           | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_PREARM_CHECK)
NAV_DEPENDENT = M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_PREARM_CHECK
TWO_PI = 2.0 * math.pi
HALF_PI = math.pi / 2


@dataclass
class _Projector:
    """Local ENU → lat/lon by a linearisation re-anchored near the vehicle (exact to well
    below the degE7 resolution within ANCHOR_RADIUS_M), anchored with salvo.geodesy."""

    origin: object
    anchor: tuple[float, float] = (math.inf, math.inf)
    coef: tuple = field(default=())

    def latlon(self, e: float, n: float) -> tuple[float, float]:
        ae, an = self.anchor
        if abs(e - ae) > ANCHOR_RADIUS_M or abs(n - an) > ANCHOR_RADIUS_M:
            self._anchor(e, n)
            ae, an = self.anchor
        lat0, lon0, dlat_de, dlat_dn, dlon_de, dlon_dn = self.coef
        de, dn = e - ae, n - an
        return lat0 + dlat_de * de + dlat_dn * dn, lon0 + dlon_de * de + dlon_dn * dn

    def _anchor(self, e: float, n: float) -> None:
        lat, lon, _ = enu_to_geodetic(self.origin, np.array([e, e + 1.0, e]),
                                      np.array([n, n, n + 1.0]), 0.0)
        self.anchor = (e, n)
        self.coef = (float(lat[0]), float(lon[0]), float(lat[1] - lat[0]),
                     float(lat[2] - lat[0]), float(lon[1] - lon[0]), float(lon[2] - lon[0]))



class TelemetryStreams:
    """Outbound streams (a mixin of `sim.link.VehicleLink`)."""

    # ----------------------------------------------------------------- outbound
    def tick(self, t: float) -> None:
        """At sim time t: forward autopilot events, send due streams, run upload timeouts."""
        self._t = t
        if self.ap.events:
            events, self.ap.events = self.ap.events, []
            for ev in events:
                if ev[0] == "reached":
                    self._send(M.MAVLink_mission_item_reached_message(ev[1]))
                elif ev[0] == "current":
                    self._emit(*self._mission_current())
                elif ev[0] == "fence":  # a new breach or its end: FENCE_STATUS at once
                    self._emit(*self._fence_status())
                else:
                    self._statustext(ev[1], ev[2])
        if self._upload is not None:
            self._upload_timeout()
        if t >= self._next_due:  # one pass over the schedule sends every stream due now
            nxt = math.inf
            schedule, intervals, builders, emit = self._due, self.intervals, self._builders, \
                self._emit
            for mid, due in schedule.items():
                if t >= due - 1e-9:
                    emit(*builders[mid]())
                    period = intervals[mid]
                    due = due + period if due + period > t else t + period
                    schedule[mid] = due
                if due < nxt:
                    nxt = due
            self._next_due = nxt
        if self._out and not self.batch:
            self.flush()

    def _set_interval(self, mid: int, interval_s: float | None) -> None:
        """Stream `mid` every interval_s [s sim]; None stops it."""
        if interval_s is None:
            self.intervals.pop(mid, None)
            self._due.pop(mid, None)
        else:
            self.intervals[mid] = interval_s
            self._due[mid] = self._t
        self._next_due = min(self._due.values(), default=math.inf)

    def _boot_ms(self) -> int:
        return int(self._t * 1000.0) & 0xFFFFFFFF

    def _statustext(self, severity: int, text: str) -> None:
        self._send(M.MAVLink_statustext_message(severity, text[:50].encode()))

    def _heartbeat(self):
        ap = self.ap
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if ap.mode == Mode.MANUAL:
            base |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        else:
            base |= (M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
                     | M.MAV_MODE_FLAG_AUTO_ENABLED)
        if ap.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        state = M.MAV_STATE_ACTIVE if ap.armed else M.MAV_STATE_STANDBY
        if self.signing_key is not None:  # keep the signing clock near the wall clock
            sg = self.tx.signing
            sg.timestamp = max(sg.timestamp, signing_timestamp())
        return M.MAVLink_heartbeat_message, (M.MAV_TYPE_FIXED_WING,
                                             M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(ap.mode),
                                             state, 3)

    def _sys_status(self):
        health = SENSORS
        if not self.ap.estimator_ok:
            health &= ~NAV_DEPENDENT
        if self.vehicle.last_fix is None:
            health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
        errors = min(self.stats.ignored, 65535)
        present, enabled = SENSORS, SENSORS
        fence = self.ap.fence
        if not fence.zones.empty:  # AC_Fence::sys_status_present / _enabled / _failed
            present |= M.MAV_SYS_STATUS_GEOFENCE
            health |= 0 if fence.state.breached else M.MAV_SYS_STATUS_GEOFENCE
            if fence.active and self.ap.params["FENCE_ACTION"] != 0.0:
                enabled |= M.MAV_SYS_STATUS_GEOFENCE
        return M.MAVLink_sys_status_message, (present, enabled, health, 200, 12600, -1, -1, 0,
                                              errors, 0, 0, 0, 0)

    def _fence_status(self):
        """FENCE_STATUS as ArduPilot sends it: breached, count, type (BOUNDARY for polygons
        and circles), time of the last breach [ms since boot]."""
        st = self.ap.fence.state
        return M.MAVLink_fence_status_message, (
            int(st.breached), st.count,
            M.FENCE_BREACH_BOUNDARY if st.breached else M.FENCE_BREACH_NONE,
            int(st.breach_time_s * 1000) & 0xFFFFFFFF, M.FENCE_MITIGATE_NONE)

    def _snapshot(self):
        """(nav, lat, lon, alt_rel, yaw, climb, boot_ms, heading rate, airspeed) of this tick,
        read once for all the position and attitude streams due at it."""
        if self._snap_t != self._t:
            v = self.vehicle
            nav = v.nav()
            lat, lon = self._projector.latlon(nav.x, nav.y)
            body = v.body
            _, _, _, rate, speed, alt = body.state
            self._snap = (nav, lat, lon, alt, _yaw(nav.heading), body.climb_rate,
                          self._boot_ms(), rate, speed)
            self._snap_t = self._t
        return self._snap

    def _global_position(self):
        nav, lat, lon, alt, yaw, climb, boot_ms, _, _ = self._snapshot()
        hdg = int(math.degrees(yaw) * 100) % 36000
        return M.MAVLink_global_position_int_message, (
            boot_ms, round(lat * 1e7), round(lon * 1e7), round((self.origin.alt_m + alt) * 1000),
            round(alt * 1000), _cm(nav.vy), _cm(nav.vx), _cm(-climb), hdg)

    def _wind(self):
        """WIND (ardupilotmega, id 168), as ArduPlane sends its estimate: the compass direction
        the wind blows *from* [deg, 0..360), horizontal speed [m/s], vertical speed 0."""
        nav = self._snapshot()[0]
        speed = math.hypot(nav.wind_e, nav.wind_n)
        from_deg = math.degrees(math.atan2(-nav.wind_e, -nav.wind_n)) % 360.0 if speed else 0.0
        return M.MAVLink_wind_message, (from_deg, speed, 0.0)

    def _local_position(self):
        nav, _, _, alt, _, climb, boot_ms, _, _ = self._snapshot()
        return M.MAVLink_local_position_ned_message, (boot_ms, nav.y, nav.x, -alt, nav.vy,
                                                      nav.vx, -climb)

    def _attitude(self):
        _, _, _, _, yaw, climb, boot_ms, rate, v = self._snapshot()
        roll = -math.atan(v * rate / G)
        yaw = yaw - TWO_PI if yaw > math.pi else yaw
        pitch = math.atan2(climb, max(v, 0.1))
        return M.MAVLink_attitude_message, (boot_ms, roll, pitch, yaw, 0.0, 0.0, -rate)

    def _vfr_hud(self):
        nav, _, _, alt, yaw, climb, _, _, v = self._snapshot()
        hdg = int(round(math.degrees(yaw))) % 360
        # airspeed as an autopilot reports it: equivalent airspeed (the ArduPlane model's
        # truth is true airspeed; the ideal model's ratio is exactly 1)
        return M.MAVLink_vfr_hud_message, (v / self.ap.eas2tas, nav.ground_speed, hdg, 50,
                                           self.origin.alt_m + alt, climb)

    def _gps_raw(self):
        fix = self.vehicle.last_fix
        alt = self.vehicle.body.state[5]
        usec = int((self.epoch_utc_s + self._t) * 1e6)
        if fix is None:
            return M.MAVLink_gps_raw_int_message, (usec, M.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, 65535,
                                                   65535, 65535, 65535, 0)
        lat, lon = self._projector.latlon(fix.x, fix.y)
        cog = math.degrees(_yaw(math.atan2(fix.vy, fix.vx)))
        eph = self._eph
        return M.MAVLink_gps_raw_int_message, (
            usec, M.GPS_FIX_TYPE_3D_FIX, round(lat * 1e7), round(lon * 1e7),
            round((self.origin.alt_m + alt) * 1000), eph, eph,
            _cm(math.hypot(fix.vx, fix.vy)), int(cog * 100) % 36000, 12)

    def _home_position(self):
        hx, hy = home = self.ap.home
        if home != self._home_key:  # the geodesy is costly and home rarely moves
            lat, lon, alt = enu_to_geodetic(self.origin, hx, hy, 0.0)
            self._home_geo = (deg_e7(lat), deg_e7(lon), int(round(float(alt) * 1000)))
            self._home_key = home
        lat7, lon7, alt_mm = self._home_geo
        return M.MAVLink_home_position_message, (
            lat7, lon7, alt_mm, hy, hx, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
            int((self.epoch_utc_s + self._t) * 1e6))

    def _extended_sys_state(self):
        return M.MAVLink_extended_sys_state_message, (M.MAV_VTOL_STATE_UNDEFINED,
                                                      M.MAV_LANDED_STATE_IN_AIR)

    def _system_time(self):
        return M.MAVLink_system_time_message, (int((self.epoch_utc_s + self._t) * 1e6),
                                               self._boot_ms())

    def _mission_current(self):
        ap = self.ap
        total = len(ap.mission.items)
        return M.MAVLink_mission_current_message, (ap.current, total, int(ap.mission_state), 0)

    def _autopilot_version(self):
        uid = self.sysid
        return M.MAVLink_autopilot_version_message, (
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid,
            [0] * 18)



def _yaw(heading: float) -> float:
    """salvo.geodesy.heading_to_yaw_rad for one float, without numpy (the same value: float %
    and np.mod agree)."""
    return (HALF_PI - heading) % TWO_PI


def _cm(v: float) -> int:
    """m/s → cm/s clipped to int16."""
    c = round(v * 100)
    return -32767 if c < -32767 else (32767 if c > 32767 else c)

"""Player stage: send every vehicle's setpoint stream on one clock.

Each tick (the streams' rate) sends, for every vehicle still playing, the setpoint due at t =
clock() − start (the shared start epoch; `clock` is the local monotonic clock, or an
accelerated simulator's clock in a closed-loop check; link-loss detection stays wall-clock).
Along-track lag correction: from the vehicle's last GLOBAL_POSITION_INT the lag behind the
setpoint along the planned track is lag = (p_setpoint − p_vehicle) · track direction [m]; the
commanded velocity gets `lag_gain_per_s` · lag added along the track (clamped to
±`max_correction_m_s`), so a velocity stream does not drift and a position stream's feed-
forward catches up. When no message has come from a vehicle for `link_timeout_s`, or at the end
of its stream, the player stops that vehicle safely: it commands the hold mode (LOITER) and
sends it nothing more.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from mavlink_bridge import wire
from mavlink_bridge.fleet import Fleet, mode_params
from mavlink_bridge.protocol import CommandError, command
from mavlink_bridge.stream import SetpointStream, StreamError
from salvo.geodesy import geodetic_to_enu
from salvo.scenario import Origin


@dataclass(frozen=True)
class PlayOutcome:
    """One vehicle's playback: setpoints sent, why it stopped, lag figures [m]."""

    aircraft_id: str
    sent: int
    stopped: str
    max_lag_m: float
    hold_result: str


class StreamPlayer:
    """Plays streams (by aircraft id) to a fleet's vehicles on one clock."""

    def __init__(self, fleet: Fleet, streams: Mapping[str, SetpointStream], *, origin: Origin,
                 lag_gain_per_s: float = 0.5, max_correction_m_s: float = 2.0,
                 link_timeout_s: float = 1.0, hold_mode: str = "LOITER",
                 clock: Callable[[], float] = time.monotonic):
        rates = {s.rate_hz for s in streams.values()}
        if len(rates) != 1:
            raise StreamError(f"streams must share one rate, got {sorted(rates)} Hz")
        missing = [aid for aid in streams if aid not in fleet.channels]
        if missing:
            raise StreamError(f"no vehicle connected for {', '.join(missing)}")
        self.fleet = fleet
        self.streams = dict(streams)
        self.origin = origin
        self.period_s = 1.0 / rates.pop()
        self.gain = lag_gain_per_s
        self.max_corr = max_correction_m_s
        self.link_timeout_s = link_timeout_s
        self.hold_mode = hold_mode
        self.clock = clock

    def play(self, *, start_at: float | None = None,
             until_s: float | None = None) -> dict[str, PlayOutcome]:
        """Play until every stream ended (or `until_s` [s] after the start) or its link
        dropped; returns per-aircraft outcomes."""
        start = self.clock() if start_at is None else start_at
        active = {aid: {"sent": 0, "max_lag": 0.0} for aid in self.streams}
        outcomes: dict[str, PlayOutcome] = {}
        tick = 0
        while active:
            self._sleep_until(start + tick * self.period_s)
            t = self.clock() - start
            for aid in list(active):
                stream, ch = self.streams[aid], self.fleet.channels[aid]
                state = active[aid]
                last_rx = ch.telemetry.last_rx_at
                if last_rx is None or time.monotonic() - last_rx > self.link_timeout_s:
                    reason = f"link lost at t = {t:.2f} s"
                elif t > stream.duration_s or (until_s is not None and t > until_s):
                    reason = f"stream ended at t = {t:.2f} s"
                else:
                    state["max_lag"] = max(state["max_lag"], self._send(aid, stream, ch, t))
                    state["sent"] += 1
                    continue
                outcomes[aid] = PlayOutcome(aid, state["sent"], reason, state["max_lag"],
                                            self._hold(aid, ch))
                del active[aid]
            tick += 1
        return outcomes

    def _sleep_until(self, due: float) -> None:
        """Wait until `clock()` reaches `due` (polling a clock other than the wall's: a
        simulator's accelerated clock)."""
        if self.clock is time.monotonic:
            time.sleep(max(0.0, due - time.monotonic()))
            return
        while self.clock() < due:
            time.sleep(0.0005)

    def _send(self, aid, stream: SetpointStream, ch, t: float) -> float:
        k = min(int(t / self.period_s + 1e-9), len(stream.setpoints) - 1)
        sp = stream.setpoints[k]
        lag = self._lag(sp, ch)
        speed = math.hypot(sp.vn_m_s, sp.ve_m_s)
        corr = float(np.clip(self.gain * lag, -self.max_corr, self.max_corr))
        scale = 1.0 + corr / speed if speed > 0 else 1.0
        target = wire.PositionTarget(
            time_boot_ms=int(t * 1e3), type_mask=stream.type_mask, lat_e7=sp.lat_e7,
            lon_e7=sp.lon_e7, alt_m=sp.alt_m, vn_m_s=sp.vn_m_s * scale, ve_m_s=sp.ve_m_s * scale,
            vd_m_s=sp.vd_m_s, yaw_rad=sp.yaw_rad, yaw_rate_rad_s=sp.yaw_rate_rad_s)
        ch.send(wire.position_target_message(target, ch.sysid, ch.compid))
        return abs(lag)

    def _lag(self, sp, ch) -> float:
        """Along-track distance the vehicle is behind the setpoint [m] (0 without position)."""
        pos = ch.telemetry.position
        speed = math.hypot(sp.vn_m_s, sp.ve_m_s)
        if pos is None or speed == 0:
            return 0.0
        e0, n0, _ = geodetic_to_enu(self.origin, sp.lat_e7 / 1e7, sp.lon_e7 / 1e7)
        e1, n1, _ = geodetic_to_enu(self.origin, pos.lat_e7 / 1e7, pos.lon_e7 / 1e7)
        return float(((e0 - e1) * sp.ve_m_s + (n0 - n1) * sp.vn_m_s) / speed)

    def _hold(self, aid: str, ch) -> str:
        """Command the hold mode; the result name (a dropped link usually gives a timeout)."""
        try:
            command(ch, wire.mavlink.MAV_CMD_DO_SET_MODE,
                    mode_params(ch, self.hold_mode, aircraft_id=aid), aircraft_id=aid,
                    timeout_s=0.3, retries=2)
        except CommandError as exc:
            return exc.result
        return "MAV_RESULT_ACCEPTED"

"""Player stage: send every vehicle's setpoint stream on one clock.

Each tick (the streams' rate) sends, for every vehicle still playing, the setpoint due at t =
clock() − start (the shared start epoch; `clock` is the local monotonic clock, or an
accelerated simulator's clock in a closed-loop check; link-loss detection stays wall-clock).

Time stamps: every setpoint's time_boot_ms is its time of validity (start + its t) on the
vehicle's boot clock, so the vehicle can extrapolate it to its own time and a setpoint that
travelled for a while is not flown late. The offset between the player's clock and the
vehicle's comes from the vehicle's GLOBAL_POSITION_INT stamps (the smallest clock() −
time_boot seen: the clock offset plus the link's shortest latency).

Position feedback from the vehicle's last GLOBAL_POSITION_INT, compared with the stream at that
message's own time: the along-track lag lag = (p_setpoint − p_vehicle) · track direction [m]
scales the commanded velocity by `lag_gain_per_s` · lag along the track (clamped to
±`max_correction_m_s`), and the cross-track offset turns it by atan(cross_gain · offset / v)
(at most `MAX_CROSS_TURN_RAD`), so a velocity stream does not drift. By default only a velocity
stream is corrected: a position stream carries the position and the vehicle closes the loop
itself (gains `DEFAULT_GAINS`). When no message has come from a vehicle for
`link_timeout_s`, or at the end of its stream, the player stops that vehicle safely: it
commands the hold mode (LOITER) and sends it nothing more.

Preview: with `preview_s` > 0 each setpoint goes out that long before its time of validity (its
stamp says when), so a vehicle that buffers them sees a turn coming and starts it in time (the
simulator's GUIDED mode does); playback then begins `preview_s` before the start epoch, so a
vehicle held for the start has the first setpoints — the state it starts in, turning or not —
before it is released.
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

#: (along-track lag gain [1/s], cross-track gain [1/s]) by stream kind when not given.
DEFAULT_GAINS = {"position": (0.0, 0.0), "velocity": (0.5, 0.3)}
#: Largest course change of the cross-track correction [rad].
MAX_CROSS_TURN_RAD = math.radians(30.0)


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
                 lag_gain_per_s: float | None = None, cross_gain_per_s: float | None = None,
                 max_correction_m_s: float = 2.0, link_timeout_s: float = 1.0,
                 hold_mode: str = "LOITER", clock: Callable[[], float] = time.monotonic,
                 preview_s: float = 0.0):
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
        self.gains = {aid: (DEFAULT_GAINS[st.kind][0] if lag_gain_per_s is None
                            else lag_gain_per_s,
                            DEFAULT_GAINS[st.kind][1] if cross_gain_per_s is None
                            else cross_gain_per_s)
                      for aid, st in self.streams.items()}
        self.max_corr = max_correction_m_s
        self.link_timeout_s = link_timeout_s
        self.hold_mode = hold_mode
        self.clock = clock
        self.preview = max(0, int(round(preview_s / self.period_s)))
        self._track = {}
        for aid, st in self.streams.items():
            sp = st.setpoints
            e, n, _ = geodetic_to_enu(origin, np.array([p.lat_e7 for p in sp]) / 1e7,
                                      np.array([p.lon_e7 for p in sp]) / 1e7)
            self._track[aid] = (np.array([p.t_s for p in sp]), np.asarray(e, float),
                                np.asarray(n, float), np.array([p.ve_m_s for p in sp]),
                                np.array([p.vn_m_s for p in sp]))
        self._offset: dict[str, float] = {}
        self._sent_upto: dict[str, int] = {}

    def play(self, *, start_at: float | None = None,
             until_s: float | None = None) -> dict[str, PlayOutcome]:
        """Play until every stream ended (or `until_s` [s] after the start) or its link
        dropped; returns per-aircraft outcomes."""
        start = self.clock() if start_at is None else start_at
        self._sent_upto = {}
        active = {aid: {"sent": 0, "max_lag": 0.0} for aid in self.streams}
        outcomes: dict[str, PlayOutcome] = {}
        tick = -self.preview
        while active:
            self._sleep_until(start + tick * self.period_s)
            now = self.clock()
            t = now - start
            for aid in list(active):
                stream, ch = self.streams[aid], self.fleet.channels[aid]
                state = active[aid]
                last_rx = ch.telemetry.last_rx_at
                if last_rx is None or time.monotonic() - last_rx > self.link_timeout_s:
                    reason = f"link lost at t = {t:.2f} s"
                elif t > stream.duration_s or (until_s is not None and t > until_s):
                    reason = f"stream ended at t = {t:.2f} s"
                else:
                    lag = self._send(aid, stream, ch, start, now)
                    state["max_lag"] = max(state["max_lag"], lag)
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

    def _send(self, aid, stream: SetpointStream, ch, start: float, now: float) -> float:
        """Send the setpoint `preview` ticks after the one due at `now` (player clock; on a
        late first tick every one up to it); the along-track lag [m]."""
        t = now - start
        n = len(stream.setpoints)
        k = math.floor(t / self.period_s + 1e-9)
        offset = self._clock_offset(aid, ch)
        last = max(0, min(k + self.preview, n - 1))
        lag = 0.0
        for j in range(self._sent_upto.get(aid, -1) + 1, last + 1):
            lag = self._send_one(aid, stream, ch, start, offset, stream.setpoints[j])
        if last <= self._sent_upto.get(aid, -1):  # stream's end already sent: repeat it
            lag = self._send_one(aid, stream, ch, start, offset, stream.setpoints[last])
        self._sent_upto[aid] = last
        return lag

    def _send_one(self, aid, stream: SetpointStream, ch, start: float, offset: float,
                  sp) -> float:
        lag, cross = self._errors(aid, sp, ch, start, offset)
        gain, cross_gain = self.gains[aid]
        speed = math.hypot(sp.vn_m_s, sp.ve_m_s)
        vn, ve = sp.vn_m_s, sp.ve_m_s
        if speed > 0 and (gain or cross_gain):
            corr = float(np.clip(gain * lag, -self.max_corr, self.max_corr))
            turn = float(np.clip(math.atan(cross_gain * cross / speed), -MAX_CROSS_TURN_RAD,
                                 MAX_CROSS_TURN_RAD))
            scale = 1.0 + corr / speed
            c, s = math.cos(turn), math.sin(turn)  # turn left (counter-clockwise) positive
            ve, vn = scale * (c * ve - s * vn), scale * (s * ve + c * vn)
        stamp = start + sp.t_s - offset if math.isfinite(offset) else 0.0
        target = wire.PositionTarget(
            time_boot_ms=int(round(stamp * 1e3)) % 2**32 if stamp > 0 else 0,
            type_mask=stream.type_mask, lat_e7=sp.lat_e7, lon_e7=sp.lon_e7, alt_m=sp.alt_m,
            vn_m_s=vn, ve_m_s=ve, vd_m_s=sp.vd_m_s, yaw_rad=sp.yaw_rad,
            yaw_rate_rad_s=sp.yaw_rate_rad_s)
        ch.send(wire.position_target_message(target, ch.sysid, ch.compid))
        return abs(lag)

    def _clock_offset(self, aid: str, ch) -> float:
        """Player clock − vehicle boot clock [s] (inf before any position report); the clock
        is read after the report, so a report newer than the tick does not bias it low."""
        pos = ch.telemetry.position
        best = self._offset.get(aid, math.inf)
        if pos is not None:
            best = min(best, self.clock() - pos.time_boot_s)
            self._offset[aid] = best
        return best

    def _errors(self, aid: str, sp, ch, start: float, offset: float) -> tuple[float, float]:
        """(along-track lag, cross-track offset) [m] of the vehicle's last reported position
        from the stream at that report's time (the setpoint's track direction; the cross
        offset positive when the stream is to the vehicle's left); (0, 0) without one."""
        pos = ch.telemetry.position
        if pos is None:
            return 0.0, 0.0
        ts, xs, ys, ves, vns = self._track[aid]
        t_rep = pos.time_boot_s + offset - start if math.isfinite(offset) else sp.t_s
        t_rep = min(max(t_rep, ts[0]), ts[-1])
        ve, vn = float(np.interp(t_rep, ts, ves)), float(np.interp(t_rep, ts, vns))
        speed = math.hypot(ve, vn)
        if speed == 0:
            return 0.0, 0.0
        e0, n0 = float(np.interp(t_rep, ts, xs)), float(np.interp(t_rep, ts, ys))
        e1, n1, _ = geodetic_to_enu(self.origin, pos.lat_e7 / 1e7, pos.lon_e7 / 1e7)
        de, dn = e0 - float(e1), n0 - float(n1)
        ue, un = ve / speed, vn / speed
        return de * ue + dn * un, dn * ue - de * un

    def _hold(self, aid: str, ch) -> str:
        """Command the hold mode; the result name (a dropped link usually gives a timeout)."""
        try:
            command(ch, wire.mavlink.MAV_CMD_DO_SET_MODE,
                    mode_params(ch, self.hold_mode, aircraft_id=aid), aircraft_id=aid,
                    timeout_s=0.3, retries=2)
        except CommandError as exc:
            return exc.result
        return "MAV_RESULT_ACCEPTED"

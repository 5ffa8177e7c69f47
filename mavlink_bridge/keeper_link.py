"""The schedule keeper's MAVLink driver: one loop for a fleet that feeds every vehicle's
GLOBAL_POSITION_INT and WIND to its `ScheduleKeeper`, sends the airspeed it wants as
COMMAND_LONG DO_CHANGE_SPEED (param1 = 0, param2 = m/s, param3 = -1) once per `period_s` of
the vehicle's clock, checks the COMMAND_ACKs, and releases each vehicle at its release
instant, early by the measured one-way link latency (half the median ACK round trip of its
speed commands): into AUTO (DO_SET_MODE) for the mission, or, for the stream (`carrots`), by
moving its GUIDED target off the holding circle along its path (`mavlink_bridge.carrot`: a
DO_REPOSITION every `carrot.CARROT_PERIOD_S` from then on, for the last position extrapolated
to when the target takes effect).

ArduPlane forgets a DO_CHANGE_SPEED airspeed on every mode change (Mode::enter), so the
airspeed is commanded again with the first position after the release is acknowledged.
Loss is tolerated: every tick sends a fresh command, so a lost command or ACK only counts as
missing; an unacknowledged release is re-sent every `resend_s`. A vehicle whose positions
stop for `silent_s` is reported (`FleetKeeper.events`, once per silence) and kept on its last
command. Times are on one clock for the fleet, `clock()` [s]: a vehicle's GLOBAL_POSITION_INT
time_boot plus its `time_offsets_s` entry (0 by default: the simulator's vehicles share the
sim clock; on real vehicles the SYSTEM_TIME offset to UTC, with `clock` = UTC). Positions are
converted from degE7 to local ENU metres about `origin`.
"""

from __future__ import annotations

import math
import statistics
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from mavlink_bridge import wire
from mavlink_bridge.carrot import Carrot
from mavlink_bridge.fleet import mode_params
from mavlink_bridge.link import Channel
from mavlink_bridge.schedule_keeper import KeeperOutput, ScheduleKeeper
from mavlink_bridge.wire import mavlink
from salvo.geodesy import geodetic_to_enu

#: tick period of the airspeed commands [s, vehicle clock] (≥ 1 Hz as required: 2 Hz)
PERIOD_S = 0.5
#: a vehicle without a new position for this long is reported silent [s]
SILENT_S = 3.0
#: an unacknowledged release is re-sent after this [s]
RESEND_S = 0.5
#: sends of the stream mode's target beyond the path's end (against loss)
FINAL_SENDS = 3
#: wall-clock poll interval of the loop [s]
POLL_S = 0.002


@dataclass
class VehicleState:
    """What the driver keeps per vehicle: its keeper, its release instant [s] (None: none),
    counts of commands sent / accepted / refused / left unacknowledged, ACK round trips [s],
    the last output, and the release: when it was sent and acknowledged [s]; with a carrot
    (stream mode), the targets sent / accepted / refused and when the next is due [s]."""

    keeper: ScheduleKeeper
    release_at_s: float | None = None
    carrot: Carrot | None = None
    targets_sent: int = 0
    targets_accepted: int = 0
    targets_refused: int = 0
    next_target_s: float | None = None
    final_sent: int = 0
    sent: int = 0
    accepted: int = 0
    refused: int = 0
    missing: int = 0
    rtts_s: list = field(default_factory=list)
    last: KeeperOutput | None = None
    last_pos_s: float | None = None
    next_tick_s: float | None = None
    pending_s: float | None = None
    release_sent_s: float | None = None
    release_acked_s: float | None = None
    silent: bool = False
    log: list = field(default_factory=list)

    @property
    def latency_s(self) -> float:
        """One-way link latency [s]: half the median ACK round trip (0 before any)."""
        return statistics.median(self.rtts_s[-20:]) / 2.0 if self.rtts_s else 0.0


class FleetKeeper:
    """Drive `keepers` {aircraft: ScheduleKeeper} over `channels` {aircraft: Channel}."""

    def __init__(self, channels: Mapping[str, Channel], keepers: Mapping[str, ScheduleKeeper],
                 *, origin, clock: Callable[[], float],
                 releases: Mapping[str, float] | None = None, period_s: float = PERIOD_S,
                 silent_s: float = SILENT_S, release_mode: str = "AUTO",
                 time_offsets_s: Mapping[str, float] | None = None,
                 carrots: Mapping[str, Carrot] | None = None):
        self.channels = dict(channels)
        self.origin = origin
        self.clock = clock
        self.period_s, self.silent_s = period_s, silent_s
        self.release_mode = release_mode
        releases = dict(releases or {})
        carrots = dict(carrots or {})
        self.vehicles = {aid: VehicleState(k, releases.get(aid), carrots.get(aid))
                         for aid, k in keepers.items()}
        self.offsets = {aid: float((time_offsets_s or {}).get(aid, 0.0)) for aid in keepers}
        self.events: list[str] = []
        self._stop = threading.Event()

    def stop(self) -> None:
        self._stop.set()

    def run(self, until_s: float) -> None:
        """Loop until the clock reaches until_s [s] or `stop()`."""
        while not self._stop.is_set() and (now := self.clock()) < until_s:
            for aid, ch in self.channels.items():
                self.step(aid, ch, now)
            time.sleep(POLL_S)

    def start(self, until_s: float) -> threading.Thread:
        thread = threading.Thread(target=self.run, args=(until_s,), name="schedule-keeper",
                                  daemon=True)
        thread.start()
        return thread

    # ------------------------------------------------------------------------------------
    def step(self, aid: str, ch: Channel, now: float) -> None:
        """One pass for one vehicle at clock time `now` [s]."""
        v = self.vehicles[aid]
        self._acks(aid, ch, v, now)
        pos = ch.telemetry.position
        t_pos = None if pos is None else pos.time_boot_s + self.offsets[aid]
        if t_pos is not None and (v.last_pos_s is None or t_pos > v.last_pos_s):
            v.last_pos_s = t_pos
            if v.silent:
                v.silent = False
                self.events.append(f"{aid}: heard again at {now:.1f} s")
            # the schedule ends at the arrival: after it ArduPlane flies its mission's end
            # (RTL) and refuses airspeed commands, so none is sent
            if (v.next_tick_s is None or t_pos >= v.next_tick_s - 1e-9) \
                    and t_pos <= v.keeper.schedule.end_s:
                self._tick(ch, v, pos, t_pos)
        elif v.last_pos_s is not None and not v.silent and now - v.last_pos_s > self.silent_s:
            v.silent = True
            self.events.append(f"{aid}: silent since {v.last_pos_s:.1f} s (no position "
                               f"for {now - v.last_pos_s:.1f} s)")
        if v.release_at_s is None or now < v.release_at_s - v.latency_s:
            return
        if v.carrot is not None:
            # the target beyond the path's end is sent FINAL_SENDS times, then left there
            if pos is not None and v.final_sent < FINAL_SENDS \
                    and (v.next_target_s is None or now >= v.next_target_s):
                self._target(ch, v, pos, t_pos, now)
        elif v.release_acked_s is None \
                and (v.release_sent_s is None or now - v.release_sent_s >= RESEND_S):
            v.release_sent_s = now
            params = mode_params(ch, self.release_mode, aircraft_id=aid)
            ch.send(wire.command_long_message(mavlink.MAV_CMD_DO_SET_MODE, params, 0,
                                              ch.sysid, ch.compid))

    def _target(self, ch: Channel, v: VehicleState, pos: wire.GlobalPosition, t_pos: float,
                now: float) -> None:
        """Move the vehicle's GUIDED target (the first one is its release)."""
        v.next_target_s = now + v.carrot.carrot_period_s if v.next_target_s is None \
            else max(v.next_target_s + v.carrot.carrot_period_s, now)
        e, n, _ = geodetic_to_enu(self.origin, pos.lat_e7 * 1e-7, pos.lon_e7 * 1e-7)
        tg = v.carrot.target(float(e), float(n), pos.ve_m_s, pos.vn_m_s,
                             max(0.0, now - t_pos) + v.latency_s)
        if v.release_sent_s is None:
            v.release_sent_s = now
        v.targets_sent += 1
        v.final_sent += tg.final
        ch.send(wire.command_int_message(
            *wire.reposition_args(self.origin, (tg.x_m, tg.y_m), tg.radius_m, tg.ccw,
                                  v.carrot.alt_m), ch.sysid, ch.compid))

    def _tick(self, ch: Channel, v: VehicleState, pos: wire.GlobalPosition, t: float) -> None:
        v.next_tick_s = t + self.period_s if v.next_tick_s is None \
            else max(v.next_tick_s + self.period_s, t)
        e, n, _ = geodetic_to_enu(self.origin, pos.lat_e7 * 1e-7, pos.lon_e7 * 1e-7)
        we = wn = 0.0
        wind = ch.telemetry.wind
        if wind is not None:  # blowing from `from_deg` (compass) → towards east/north
            rad = math.radians(wind.from_deg)
            we, wn = -wind.speed_m_s * math.sin(rad), -wind.speed_m_s * math.cos(rad)
        out = v.keeper.update(t, float(e), float(n), wind_e_m_s=we, wind_n_m_s=wn,
                              ground_m_s=(pos.ve_m_s, pos.vn_m_s))
        v.last = out
        v.log.append((t, out.error_m, out.airspeed_m_s, out.crosstrack_m))
        if v.pending_s is not None:
            v.missing += 1
        v.pending_s = self.clock()
        v.sent += 1
        ch.send(wire.command_long_message(mavlink.MAV_CMD_DO_CHANGE_SPEED,
                                          (0, out.airspeed_m_s, -1), 0, ch.sysid, ch.compid))

    def _acks(self, aid: str, ch: Channel, v: VehicleState, now: float) -> None:
        while (rec := ch.get(0.0)) is not None:
            if not isinstance(rec, wire.CommandAck):
                continue
            ok = rec.result == mavlink.MAV_RESULT_ACCEPTED
            if rec.command == mavlink.MAV_CMD_DO_CHANGE_SPEED and v.pending_s is not None:
                if ok:
                    v.accepted += 1
                    v.rtts_s.append(now - v.pending_s)
                else:
                    v.refused += 1
                    self.events.append(f"{aid}: DO_CHANGE_SPEED refused "
                                       f"({wire.command_result_name(rec.result)})")
                v.pending_s = None
            elif rec.command == mavlink.MAV_CMD_DO_REPOSITION and v.release_sent_s is not None:
                if ok:
                    v.targets_accepted += 1
                    if v.release_acked_s is None:
                        v.release_acked_s = now
                else:
                    v.targets_refused += 1
                    self.events.append(f"{aid}: DO_REPOSITION refused "
                                       f"({wire.command_result_name(rec.result)})")
            elif rec.command == mavlink.MAV_CMD_DO_SET_MODE and v.release_sent_s is not None:
                if ok:
                    v.release_acked_s = now
                    v.next_tick_s = None  # ArduPlane forgets the airspeed on a mode change
                else:
                    self.events.append(f"{aid}: release refused "
                                       f"({wire.command_result_name(rec.result)})")

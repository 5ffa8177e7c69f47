"""Fuzzing the setpoint-stream CSV reader: random bytes and valid streams mutated (cells, column
counts, the `# salvo stream` line, header, encodings) either load into setpoints that encode as
the MAVLink messages the player sends, or raise the project's one-line error naming the file.
Never another exception, never a warning."""

from __future__ import annotations

import math
import warnings

import pytest
from fuzz_tables import encoded, mutate_rows
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavlink_bridge import files, wire
from mavlink_bridge.stream import build_streams
from salvo.errors import SalvoError

FUZZ = settings(max_examples=200, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])
CELLS = ["nan", "NaN", "inf", "-inf", "1e400", "-1e400", "1e39", "3.4028236e38",
         "99999999999999999999", "2147483648", "-2147483649", "900000001", "-1", "3.5", "",
         " ", "abc", "0x10", "1_0", "\u0661", "True", "null", "1e-400", "-0", "+5", "\x00",
         "é", '"', '"a,b"', "1,2"]
META = ["# salvo stream aircraft=A1 kind=position rate_hz=10.0",
        "# salvo stream aircraft=A1 kind=position rate_hz=nan",
        "# salvo stream aircraft=A1 kind=position rate_hz=-1",
        "# salvo stream aircraft=A1 kind=position rate_hz=0",
        "# salvo stream aircraft=A1 kind=position rate_hz=inf",
        "# salvo stream aircraft=A1 kind=position rate_hz=fast",
        "# salvo stream aircraft= kind=position rate_hz=10",
        "# salvo stream aircraft=A1 kind=orbit rate_hz=10",
        "# salvo stream aircraft=A1 kind=position",
        "# salvo stream aircraft=A1 kind=position rate_hz=10 extra",
        "# salvo stream aircraft=A1 kind=position rate_hz=10 rate_hz=5",
        "# salvo stream aircraft=A1 A2 kind=velocity rate_hz=10",
        "# salvo stream", "salvo stream aircraft=A1 kind=position rate_hz=10", ""]


@pytest.fixture(scope="module")
def valid(plan):
    return files.stream_text(build_streams(plan, rate_hz=5.0)["A2"])


def _loads_or_fails_cleanly(path, data: bytes):
    path.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            stream = files.read_stream(path)
        except SalvoError as exc:
            msg = str(exc)
            assert msg.startswith(f"{path}: "), msg
            assert "\n" not in msg and "\r" not in msg, msg
            return None
    assert stream.rate_hz > 0 and math.isfinite(stream.rate_hz) and stream.aircraft_id
    mav = wire.mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    last = 0.0
    for sp in stream.setpoints:  # what loads must be sendable, as the player sends it
        assert sp.t_s >= last
        last = sp.t_s
        target = wire.PositionTarget(
            time_boot_ms=int(round(sp.t_s * 1e3)) % 2**32, type_mask=stream.type_mask,
            lat_e7=sp.lat_e7, lon_e7=sp.lon_e7, alt_m=sp.alt_m, vn_m_s=sp.vn_m_s,
            ve_m_s=sp.ve_m_s, vd_m_s=sp.vd_m_s, yaw_rad=sp.yaw_rad,
            yaw_rate_rad_s=sp.yaw_rate_rad_s)
        wire.position_target_message(target, 1, 1).pack(mav)
    return stream


def test_a_valid_stream_round_trips(tmp_path, valid):
    stream = _loads_or_fails_cleanly(tmp_path / "A2.stream.csv", valid.encode())
    assert stream is not None and files.stream_text(stream) == valid


@FUZZ
@given(data=st.binary(max_size=400))
def test_random_bytes(tmp_path, data):
    _loads_or_fails_cleanly(tmp_path / "x.stream.csv", data)
    _loads_or_fails_cleanly(tmp_path / "x.stream.csv", (META[0] + "\n").encode() + data)


def _swap(draw, lines, row):
    if row > 2:
        lines[row - 1], lines[row] = lines[row], lines[row - 1]


def _meta(draw, lines, row):
    lines[0] = [draw(st.sampled_from(META) | st.text(max_size=40))]


def _header(draw, lines, row):
    lines[1] = draw(st.sampled_from([["t_s"], ["T_S", *files.STREAM_COLUMNS[1:]],
                                     list(files.STREAM_COLUMNS[::-1]), [""]]))


@st.composite
def mutated_stream(draw, text):
    lines = [line.split(",") for line in text.splitlines()]
    mutate_rows(draw, lines, CELLS, data_from=2,
                extra={"swap_lines": _swap, "meta": _meta, "header": _header})
    return encoded(draw, lines, ",")


@FUZZ
@given(data=st.data())
def test_mutated_streams(tmp_path, valid, data):
    _loads_or_fails_cleanly(tmp_path / "m.stream.csv", data.draw(mutated_stream(valid)))


@pytest.mark.parametrize("meta, row, where", [
    (META[0], "0.0,1,2,3,4,5,6,7", "line 3: expected 9 cells, got 8"),
    (META[0], "0.0,nan,2,3,4,5,6,7,8", "line 3: lat_e7: bad value 'nan'"),
    (META[0], "0.0,1,2,inf,4,5,6,7,8", "line 3: alt_m: bad value 'inf'"),
    (META[0], "0.0,1,2,1e39,4,5,6,7,8", "line 3: alt_m: bad value '1e39'"),
    (META[0], "0.0,900000001,2,3,4,5,6,7,8", "line 3: lat_e7: bad value '900000001'"),
    (META[0], "-1,1,2,3,4,5,6,7,8", "line 3: t_s: bad value '-1'"),
    (META[1], "0.0,1,2,3,4,5,6,7,8", "line 1: rate_hz must be a positive number, got 'nan'"),
    (META[9], "0.0,1,2,3,4,5,6,7,8", "line 1: expected '# salvo stream"),
    ("# salvo stream aircraft kind=position rate_hz=1", "0,1,2,3,4,5,6,7,8", "line 1: expected"),
])
def test_found_stream_crashes_are_errors(tmp_path, meta, row, where):
    """Inputs that used to end in a traceback (a token without '=', a bad rate) or load
    unsendable setpoints (NaN, inf, beyond float32 or int32 degE7)."""
    path = tmp_path / "s.stream.csv"
    path.write_text(f"{meta}\n{','.join(files.STREAM_COLUMNS)}\n{row}\n")
    with pytest.raises(SalvoError) as err:
        files.read_stream(path)
    assert str(err.value).startswith(f"{path}: {where}")


def test_times_must_not_go_back(tmp_path):
    path = tmp_path / "s.stream.csv"
    path.write_text(f"{META[0]}\n{','.join(files.STREAM_COLUMNS)}\n0.2,1,2,3,4,5,6,7,8\n"
                    "0.1,1,2,3,4,5,6,7,8\n")
    with pytest.raises(SalvoError, match=r"line 4: t_s 0.1 is before the previous setpoint's "
                                          r"0.2$"):
        files.read_stream(path)

"""Scenario loading: SI conversion, and one-line errors naming file, field and value."""

import math
import subprocess
import sys
from pathlib import Path

import pytest

from salvo.errors import ScenarioError
from salvo.scenario import FT, load_scenario, parse_scenario


def test_reference_scenario_in_si(paper_scenario):
    sc = paper_scenario
    assert sc.units == "ft"
    assert sc.limits.v_max_m_s == pytest.approx(30 * FT)
    assert sc.limits.heading_rate_max_rad_s == pytest.approx(math.radians(45))
    assert sc.limits.accel_max_m_s2 == pytest.approx(5 * FT)
    assert sc.aircraft[0].start_m == pytest.approx((60 * FT, 60 * FT))
    assert sc.aircraft[2].altitude_m == pytest.approx(160 * FT)
    assert sc.building_offset_m == pytest.approx(10 * FT)
    # offset keep-outs are the footprints grown by 10 ft
    assert sc.keepouts[3].area > sc.footprints[3].area
    assert sc.keepouts[3].bounds == pytest.approx(tuple(v * FT for v in (140, 140, 270, 240)))
    headings = [math.degrees(a.final_heading_rad) % 360 for a in sc.aircraft]
    assert headings == pytest.approx([210, 330, 90])
    assert sc.aircraft[2].arrival_point_m == pytest.approx((500 * FT, 485 * FT))


def test_inward_final_heading(paper_dict):
    for a in paper_dict["aircraft"]:
        a["final_heading_deg"] = "inward"
    sc = parse_scenario(paper_dict)
    assert [round(math.degrees(a.final_heading_rad) % 360, 6) for a in sc.aircraft] == \
        pytest.approx([210, 330, 90], abs=1e-3)


def _mutate(d, path, value):
    *head, last = path
    for key in head:
        d = d[key]
    if value is KeyError:
        del d[last]
    else:
        d[last] = value


CASES = [
    (("units",), "yards", r"units: expected \"ft\" or \"m\", got 'yards'"),
    (("colour",), "red", r"colour: unknown key"),
    (("limits", "v_max"), KeyError, r"limits.v_max: missing required field"),
    (("limits", "v_min"), 40.0, r"limits.v_min: v_min 40 must be below v_max 30"),
    (("limits", "accel_max"), -5.0, r"limits.accel_max: must be positive, got -5"),
    (("limits", "gamma_max_deg_s2"), 0.0, r"limits.gamma_max_deg_s2: must be positive, got 0"),
    (("limits", "v_max"), float("nan"), r"limits.v_max: must be finite, got nan"),
    (("limits", "v_max"), float("inf"), r"limits.v_max: must be finite, got inf"),
    (("limits", "v_max"), "fast", r"limits.v_max: expected a number, got 'fast'"),
    (("target", "polygon"), [[0, 0], [10, 10], [10, 0], [0, 10]],
     r"target.polygon: invalid polygon: self-intersection at \(5, 5\)"),
    (("target", "polygon"), [[0, 0], [10, 10], [20, 20]],
     r"target.polygon: degenerate polygon \(zero area\)"),
    (("target", "polygon"), [[500, 530], [474.019, 485]],
     r"target.polygon: expected a list of at least 3"),
    (("aircraft", 0, "start"), [160, 160], r"aircraft\[0\].start: \(160, 160\) is inside a "
                                           r"building footprint"),
    (("aircraft", 0, "start"), [-5, 60], r"aircraft\[0\].start: \(-5, 60\) is outside the "
                                         r"domain"),
    (("aircraft", 1, "target_edge"), 2, r"aircraft\[1\].target_edge: edge 2 already assigned "
                                        r"to 'A1'"),
    (("aircraft", 1, "target_edge"), 3, r"aircraft\[1\].target_edge: 3 out of range"),
    (("aircraft", 0, "speed"), 50.0, r"aircraft\[0\].speed: 50 outside limits"),
    (("aircraft", 0, "final_heading_deg"), 30.0, r"aircraft\[0\].final_heading_deg: 30 does "
                                                 r"not point into the target"),
    (("aircraft", 0, "heading_deg"), KeyError, r"aircraft\[0\].heading_deg: missing required"),
    (("aircraft", 2, "id"), "A1", r"aircraft\[2\].id: duplicate id 'A1'"),
    (("origin", "lat_deg"), 95.0, r"origin.lat_deg: latitude 95 outside \[-90, 90\]"),
    (("keepouts", "polygons", 0), [[1, 1], [2, 2]], r"keepouts.polygons\[0\]: expected a list"),
]


@pytest.mark.parametrize("path, value, message", CASES, ids=[".".join(map(str, c[0]))
                                                              + "=" + str(c[1])[:12]
                                                              for c in CASES])
def test_bad_input_is_one_clear_line(paper_dict, path, value, message):
    _mutate(paper_dict, path, value)
    with pytest.raises(ScenarioError, match=r"^bad.toml: " + message):
        parse_scenario(paper_dict, path="bad.toml")


def test_more_aircraft_than_target_edges(paper_dict):
    extra = dict(paper_dict["aircraft"][0], id="A4", target_edge=0)
    paper_dict["aircraft"].append(extra)
    with pytest.raises(ScenarioError, match=r"aircraft: 4 aircraft but the target has only 3"):
        parse_scenario(paper_dict, path="bad.toml")


def test_orbit_that_cannot_fit_is_a_warning(paper_dict):
    paper_dict["aircraft"][0]["start"] = [20.0, 20.0]
    paper_dict["aircraft"][0]["heading_deg"] = 45.0
    sc = parse_scenario(paper_dict, path="tight.toml")
    assert any("aircraft[0].start: no orbit circle" in w for w in sc.warnings)


def test_file_level_errors(tmp_path):
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    with pytest.raises(ScenarioError, match="empty.toml: file: empty scenario"):
        load_scenario(empty)
    latin = tmp_path / "latin.toml"
    latin.write_bytes("name = 'caf\xe9'\n".encode("latin-1"))
    with pytest.raises(ScenarioError, match=r"latin.toml: file: not UTF-8 text"):
        load_scenario(latin)
    broken = tmp_path / "broken.toml"
    broken.write_text("units = \n")
    with pytest.raises(ScenarioError, match=r"broken.toml: file: not valid TOML"):
        load_scenario(broken)
    with pytest.raises(ScenarioError, match=r"missing.toml: file: cannot read"):
        load_scenario(tmp_path / "missing.toml")


def test_cli_reports_bad_input_in_one_line_with_exit_code_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("units = 'm'\n")
    proc = subprocess.run([sys.executable, "-m", "harness.cli", "plan", str(bad), "-o",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert lines[0] == f"salvo plan: error: {bad}: origin: missing required field"


def test_bundled_examples_by_name(tmp_path, monkeypatch):
    """`paper_strike` (or `paper_strike.toml`) names the shipped example wherever one runs; a
    file of that name in the working folder wins; an unknown name lists the examples."""
    monkeypatch.chdir(tmp_path)
    by_name = load_scenario("paper_strike")
    assert by_name.path == "paper_strike" and len(by_name.aircraft) == 3
    assert load_scenario("helsinki_block.toml").units == "m"
    text = (Path(__file__).parents[2] / "scenarios" / "paper_strike.toml").read_text()
    (tmp_path / "paper_strike.toml").write_text(text.replace('name = "paper_strike"',
                                                             'name = "local_copy"'))
    assert load_scenario("paper_strike.toml").name == "local_copy"
    with pytest.raises(ScenarioError, match=r"^nowhere: file: cannot read: .*bundled examples: "
                                            r"helsinki_block, paper_strike, sitl_strike\)$"):
        load_scenario("nowhere")
    with pytest.raises(ScenarioError, match=r"cannot read: No such file") as err:
        load_scenario("sub/nowhere.toml")
    assert "bundled" not in str(err.value)


def test_auto_target_edges_get_provisional_free_edges(paper_dict):
    for a in paper_dict["aircraft"][1:]:
        a["target_edge"] = "auto"
        a["final_heading_deg"] = "inward"
    fixed = paper_dict["aircraft"][0]["target_edge"]
    sc = parse_scenario(paper_dict)
    edges = [a.target_edge for a in sc.aircraft]
    assert [a.edge_auto for a in sc.aircraft] == [False, True, True]
    assert edges[0] == fixed and sorted(edges) == [0, 1, 2]


def test_auto_target_edge_needs_the_inward_heading(paper_dict):
    paper_dict["aircraft"][1]["target_edge"] = "auto"
    paper_dict["aircraft"][1]["final_heading_deg"] = 30.0
    message = (r"^<scenario>: aircraft\[1\].final_heading_deg: must be \"inward\" with "
               r"target_edge = \"auto\", got 30.0$")
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(paper_dict)

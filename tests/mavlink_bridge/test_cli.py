"""`salvo export` and `salvo upload` end to end (scripted vehicles for upload)."""

from __future__ import annotations

import json

from bridge_helpers import free_port
from harness.cli import main
from mavlink_bridge import files
from peer import Faults


def test_export_writes_identical_files_per_aircraft(plan_doc, tmp_path, capsys):
    src = tmp_path / "plan.json"
    src.write_text(json.dumps(plan_doc))
    for fmt in ("waypoints", "plan", "stream"):
        for out in ("a", "b"):
            assert main(["export", str(src), "--format", fmt, "-o", str(tmp_path / out),
                         "--release", "2025-05-01T12:00:00Z"]) == 0
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert len(names) == 9 and not any(n.startswith(".") for n in names)
    for n in names:
        assert (tmp_path / "a" / n).read_bytes() == (tmp_path / "b" / n).read_bytes()
    assert files.read_plan_file(tmp_path / "a" / "A2.plan")[1] == \
        files.read_waypoints(tmp_path / "a" / "A2.waypoints")
    assert "A1: 12 items" in capsys.readouterr().out


def test_upload_errors_are_one_line(plan_doc, tmp_path, peers, capsys):
    src = tmp_path / "plan.json"
    src.write_text(json.dumps(plan_doc))
    port = free_port()
    peers(port, sysid=1, faults=Faults(error_at_seq=4))
    code = main(["upload", str(src), "--connect", f"A1=udpin:127.0.0.1:{port}",
                 "--release", "+30"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith("salvo upload: error: A1: item 4: MAV_MISSION_NO_SPACE")
    assert "\n" not in err


def test_upload_succeeds(plan_doc, tmp_path, peers, capsys):
    src = tmp_path / "plan.json"
    src.write_text(json.dumps(plan_doc))
    port = free_port()
    peers(port, sysid=1)
    assert main(["upload", str(src), "--connect", f"A1=udpin:127.0.0.1:{port}"]) == 0
    assert "A1: uploaded and verified" in capsys.readouterr().out


def _city_plan(tmp_path, n_buildings: int):
    """The synthetic plan with the scenario polygons of a row of n small buildings."""
    from shapely.geometry import Polygon

    doc = json.loads(json.dumps(_synthetic()))
    feet = [[[x, 200.0], [x + 5.0, 200.0], [x + 5.0, 205.0], [x, 205.0]]
            for x in range(0, 20 * n_buildings, 20)]
    doc["scenario"].update(
        domain_m=[[-50, -50], [20 * n_buildings + 50, -50], [20 * n_buildings + 50, 300],
                  [-50, 300]],
        building_offset_m=2.0, footprints_m=feet,
        keepouts_m=[[list(c) for c in Polygon(f).buffer(2.0, join_style="mitre")
                     .exterior.coords[:-1]] for f in feet])
    path = tmp_path / "city.json"
    path.write_text(json.dumps(doc))
    return path


def _synthetic():
    from planmaker import synthetic_plan

    return synthetic_plan()


def _one_line_error(capsys, code, prefix):
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith(prefix), err
    assert "\n" not in err and "Traceback" not in err
    return err


def test_export_bad_inputs_are_one_line_exit_2(plan_doc, tmp_path, capsys):
    src = tmp_path / "plan.json"
    src.write_text(json.dumps(plan_doc))
    code = main(["export", str(src), "--format", "shapefile", "-o", str(tmp_path / "o")])
    _one_line_error(capsys, code, "salvo export: error: --format 'shapefile': unknown "
                                  "(expected one of waypoints, plan, stream, geojson, kml)")
    big = _city_plan(tmp_path, 30)  # 31 polygons, 124 vertices: 1058 bytes > 672
    code = main(["export", str(big), "--format", "plan", "-o", str(tmp_path / "o"),
                 "--release", "2025-05-01T12:00:00Z"])
    _one_line_error(capsys, code, f"salvo export: error: {big}: fence: 31 polygons with 124 "
                                  "vertices need 1058 bytes, the autopilot holds 672")
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())
    assert main(["export", str(big), "--format", "plan", "-o", str(tmp_path / "o"),
                 "--release", "2025-05-01T12:00:00Z", "--fence-storage", "1058"]) == 0
    code = main(["export", str(big), "--format", "plan", "-o", str(tmp_path / "o"),
                 "--release", "2025-05-01T12:00:00Z", "--fence-storage", "3"])
    _one_line_error(capsys, code, "salvo export: error: --fence-storage: expected a byte "
                                  "count >= 10, got 3")


def test_upload_fence_bad_inputs_fail_before_connecting(plan_doc, tmp_path, capsys):
    src = tmp_path / "plan.json"
    src.write_text(json.dumps(plan_doc))  # no scenario polygons: no fence to upload
    port = free_port()  # nothing listens: the error must come before any connection
    code = main(["upload", str(src), "--connect", f"A1=udpin:127.0.0.1:{port}", "--fence",
                 "--heartbeat-timeout", "30"])
    _one_line_error(capsys, code, f"salvo upload: error: {src}: scenario.domain_m: missing")
    big = _city_plan(tmp_path, 30)
    code = main(["fly", str(big), "--connect", f"A1=udpin:127.0.0.1:{port}", "--fence",
                 "--heartbeat-timeout", "30"])
    _one_line_error(capsys, code, f"salvo fly: error: {big}: fence: 31 polygons")
    code = main(["upload", str(big), "--connect", f"A1=udpin:127.0.0.1:{port}", "--fence",
                 "--backend", "mavsdk"])
    _one_line_error(capsys, code, "salvo upload: error: --fence: the mavsdk backend does not "
                                  "upload fences")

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

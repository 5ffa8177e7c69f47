"""Closed loop on helsinki_block (4 aircraft through real streets), calm air, both modes.

In wind it does not yet hold: see the project's notes (A1's slow transit cannot fly slower
than v_min against a tailwind; tight bends at low speed need more turn rate than a crosswind
leaves)."""

from __future__ import annotations

import pytest

from factories import HELSINKI
from planner.plan import plan
from planner.planjson import plan_to_dict
from salvo.check_cli import DEFAULT_MARGIN
from salvo.closedloop import RunConfig, fly
from salvo.scenario import load_scenario


@pytest.fixture(scope="module")
def helsinki():
    sc = load_scenario(HELSINKI)
    return sc, plan_to_dict(plan(sc, margin=DEFAULT_MARGIN))


@pytest.mark.parametrize("mode", ["mission", pytest.param("stream", marks=pytest.mark.slow)])
def test_helsinki_calm_arrival(helsinki, mode):
    sc, doc = helsinki
    v = fly(sc, doc, config=RunConfig(mode=mode)).verdict
    assert v.passed, v.reason
    assert v.arrival_spread_s <= 0.1, v.reason
    assert all(a.arrived and a.position_error_m <= 1.5 and a.heading_error_deg <= 10.0
               and a.building_entries == 0 for a in v.aircraft)

"""The closed-loop check through lossy links and with MAVLink 2 signing passes as without."""

from __future__ import annotations

import pytest

from factories import PAPER
from planner.plan import plan
from planner.planjson import plan_to_dict
from salvo.check_cli import DEFAULT_MARGIN
from salvo.closedloop import RunConfig, fly
from salvo.scenario import load_scenario
from salvo.signing import passphrase_to_key


@pytest.fixture(scope="module")
def flight():
    sc = load_scenario(PAPER)
    return sc, plan_to_dict(plan(sc, margin=DEFAULT_MARGIN))


def test_ten_percent_loss_on_every_link_still_passes(flight):
    sc, doc = flight
    run = fly(sc, doc, config=RunConfig(link_loss=0.1))
    assert run.verdict.passed, run.verdict.reason
    assert run.verdict.arrival_spread_s <= 0.5


def test_signed_check_passes_exactly_as_unsigned(flight):
    sc, doc = flight
    plain = fly(sc, doc).verdict
    signed = fly(sc, doc, config=RunConfig(signing_key=passphrase_to_key("salvo-ci"))).verdict
    assert plain.passed and signed.passed, signed.reason
    # the same flight: arrivals agree to the run-to-run jitter of the hold (~1 ms)
    assert [a.arrival_time_s for a in signed.aircraft] == \
        pytest.approx([a.arrival_time_s for a in plain.aircraft], abs=0.01)

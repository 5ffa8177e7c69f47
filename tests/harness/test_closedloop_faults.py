"""The closed-loop check through lossy links and with MAVLink 2 signing passes as without."""

from __future__ import annotations

import pytest

from factories import PAPER
from harness.check_cli import DEFAULT_MARGIN
from harness.closedloop import RunConfig, fly
from planner.plan import plan
from salvo.scenario import load_scenario
from salvo.signing import passphrase_to_key
from truth_check import assert_flown_together, plan_record


@pytest.fixture(scope="module")
def flight():
    sc = load_scenario(PAPER)
    return sc, plan_record(plan(sc.held_by_arduplane(), margin=DEFAULT_MARGIN))


def test_ten_percent_loss_on_every_link_still_passes(flight):
    """10 % of the datagrams lost on every link, each way: parameter reads and DO_REPOSITION
    retried, a lost speed command replaced by the next tick (some are missed), the release
    re-sent until acknowledged."""
    sc, record = flight
    run = fly(sc, record, config=RunConfig(link_loss=0.1))
    assert run.verdict.passed, run.verdict.reason
    assert_flown_together(run, record, sc, spread_s=0.5)
    for aid, v in run.ground.keeper.vehicles.items():
        assert v.missing > 0 and v.release_acked_s is not None, aid


def test_signed_check_flies_as_calm_as_unsigned(flight):
    """MAVLink 2 signing on both sides: the flight holds the calm limits of the unsigned one
    (tests/harness/test_closedloop.py: spread 0.1 s, 1.5 m) and the signed vehicles accepted
    every command the keeper sent them."""
    sc, record = flight
    signed = fly(sc, record, config=RunConfig(signing_key=passphrase_to_key("salvo-ci")))
    assert signed.verdict.passed, signed.verdict.reason
    for aid, v in signed.ground.keeper.vehicles.items():
        assert v.sent > 0 and v.refused == 0 and v.accepted == v.sent, aid
    assert_flown_together(signed, record, sc, spread_s=0.1, position_m=1.5)

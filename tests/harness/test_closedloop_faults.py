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
    return sc, plan_record(plan(sc, margin=DEFAULT_MARGIN))


def test_ten_percent_loss_on_every_link_still_passes(flight):
    sc, record = flight
    run = fly(sc, record, config=RunConfig(link_loss=0.1))
    assert run.verdict.passed, run.verdict.reason
    assert_flown_together(run, record, sc, spread_s=0.5)


def test_signed_check_passes_exactly_as_unsigned(flight):
    sc, record = flight
    plain = fly(sc, record)
    signed = fly(sc, record, config=RunConfig(signing_key=passphrase_to_key("salvo-ci")))
    assert plain.verdict.passed and signed.verdict.passed, signed.verdict.reason
    # every command the keeper sent a signed vehicle was accepted: none lost to signing
    for aid, v in signed.ground.keeper.vehicles.items():
        assert v.refused == 0 and v.accepted == v.sent, aid
    # the same flight: true crossings agree to the run-to-run jitter of the ground-timed
    # release (wall-clocked at 40x: 1 ms of wall time is 40 ms of sim time; five unsigned
    # runs on a quiet machine spread 15 ms, under CI load more)
    flown = assert_flown_together(signed, record, sc, spread_s=0.5)
    assert flown == pytest.approx(assert_flown_together(plain, record, sc, spread_s=0.5),
                                  abs=0.05)

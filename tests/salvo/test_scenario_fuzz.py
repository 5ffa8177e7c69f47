"""Fuzzing the scenario loader: any input loads or raises ScenarioError with one line."""

import copy
import tomllib

from hypothesis import given, settings
from hypothesis import strategies as st

from factories import PAPER
from salvo.errors import ScenarioError
from salvo.scenario import load_scenario, parse_scenario

BASE = tomllib.loads(PAPER.read_text())

leaf = st.one_of(st.integers(-10**12, 10**12), st.floats(allow_nan=True, allow_infinity=True),
                 st.booleans(), st.text(max_size=8),
                 st.lists(st.floats(-2000, 2000), max_size=3),
                 st.lists(st.lists(st.floats(-2000, 2000), min_size=2, max_size=2), max_size=5),
                 st.dictionaries(st.text(max_size=5), st.integers(), max_size=2))


def _paths(d, prefix=()):
    if isinstance(d, dict):
        for k, v in d.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


PATHS = list(_paths(BASE))


def _one_line(exc: ScenarioError):
    text = str(exc)
    assert "\n" not in text and text.startswith("fuzz.toml: ")


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(PATHS), leaf, st.booleans()), min_size=1,
                max_size=3))
def test_mutated_scenarios_load_or_fail_clearly(edits):
    d = copy.deepcopy(BASE)
    for path, value, delete in edits:
        node = d
        try:
            for key in path[:-1]:
                node = node[key]
            if delete:
                del node[path[-1]]
            else:
                node[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            continue
    try:
        parse_scenario(d, path="fuzz.toml")
    except ScenarioError as exc:
        _one_line(exc)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300) | st.text(max_size=300).map(str.encode))
def test_random_bytes_load_or_fail_clearly(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("fuzz") / "fuzz.toml"
    path.write_bytes(raw)
    try:
        load_scenario(path)
    except ScenarioError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(str(path))

"""The transit NLP's defect rows are Hermite–Simpson's, recomputed here in numpy phase by
phase from the decision vector (the NLP itself is formed over all intervals at once)."""

from __future__ import annotations

import numpy as np
import pytest

from planner.ocp import collocation as col


def _reference_defects(layout, structure, z, p):
    out = []
    for k, n in enumerate(structure.intervals):
        x = z[layout.states[k]]                      # (2n+1, NX)
        u = z[layout.controls[k]]                    # (n, NU)
        h = z[layout.tau[k]] / n
        base = col._WEIGHTS + col._PHASE_PARAMS * k
        e_inv = p[base + 6:base + 10].reshape(2, 2)

        def f(xi, ui, e_inv=e_inv):
            vel = np.stack([xi[:, 4] * np.cos(xi[:, 2]), xi[:, 4] * np.sin(xi[:, 2])])
            return np.column_stack([(e_inv @ vel).T, xi[:, 3], ui[:, 0], ui[:, 1]])

        x0, xm, x1 = x[0:-1:2], x[1::2], x[2::2]
        f0, fm, f1 = f(x0, u), f(xm, u), f(x1, u)
        mid = xm - (x0 + x1) / 2 - h / 8 * (f0 - f1)
        end = x1 - x0 - h / 6 * (f0 + 4 * fm + f1)
        out += [mid.ravel(), end.ravel()]            # per interval, the NX states in turn
    return np.concatenate(out)


@pytest.mark.parametrize("intervals", [(1,), (2, 3, 1), (4, 1, 2, 5, 3)])
def test_defect_rows_are_hermite_simpson(intervals):
    structure = col.Structure(intervals)
    solver, layout = col._solver(structure)
    g = solver.get_function("nlp_g")
    rng = np.random.default_rng(len(intervals))
    z = rng.uniform(-2.0, 2.0, layout.n_z)
    z[layout.tau] = rng.uniform(0.5, 3.0, len(intervals))
    p = rng.uniform(-1.5, 1.5, g.size1_in(1))
    rows = np.asarray(g(z, p)).ravel()[layout.defect_rows]
    np.testing.assert_allclose(rows, _reference_defects(layout, structure, z, p), rtol=1e-12,
                               atol=1e-12)

"""The tracker's seeds (app/numerics/stability/tracking.py): real roots keep their order along the axis.

A step's seed is only the history its first pass predicts from: a seed that
pass changes costs a pass over the next two steps.  Real roots cannot pass
each other without colliding, which the passes' matching enforces
(:func:`app.numerics.stability.matching._order_real`), so the seeds follow
the same rule where a linear prediction would make them pass.
"""

from __future__ import annotations

import numpy as np

from app.numerics.stability.tracking import _Track


class _Grid:
    """The grid variable of a sweep: ``q`` itself."""

    @staticmethod
    def t(q):  # noqa: ANN001, ANN205
        return np.asarray(q, dtype=float)


def _passing_roots():
    """Two real roots whose linear predictions pass each other at the last step, and a complex pair.

    Root A goes -1 -> -2 (predicted -3), root B -3 -> -2.9 (predicted -2.8); at the last point the
    real roots are -2.85 and -3.05.  Nearest to the predictions, A would take -3.05 and B -2.85:
    they would have crossed.  In their order, A (the larger) takes -2.85.
    """
    pair = [-0.1 + 5.0j, -0.1 - 5.0j]
    W = np.array([[-1.0, -3.0, *pair],
                  [-2.9, -2.0, *pair],      # columns shuffled: A is column 1 here
                  [-3.05, -2.85, *pair]], dtype=complex)
    W[:, 2:] += np.array([0.0, 0.01, 0.02])[:, None]  # the pair moves a little (not stationary)
    return np.array([0.0, 1.0, 2.0]), W


def test_seeds_keep_real_roots_in_their_order():
    q, W = _passing_roots()
    tr = _Track(_Grid(), q, W)
    a_at_1 = int(tr.P[0][0])
    assert W[1, a_at_1] == -2.0
    assert W[2, tr.P[1][a_at_1]] == -2.85        # A stays the larger real root
    assert W[2, tr.P[1][tr.P[0][1]]] == -3.05


def test_first_pass_keeps_the_ordered_seeds():
    """The first pass finds nothing to change, so the tracking ends after one pass."""
    q, W = _passing_roots()
    tr = _Track(_Grid(), q, W)
    seeds = tr.P.copy()
    changed = tr._compute(np.arange(tr.P.shape[0]))
    assert not changed.any()
    np.testing.assert_array_equal(tr.P, seeds)
    assert not tr.unclear().any()


def test_seeds_leave_a_root_passing_a_stationary_one_to_the_passes():
    """Past a stationary root (e.g. an uncontrollable actuator pole) the order says nothing: seeds stay
    nearest to their predictions."""
    q, W = _passing_roots()
    W = np.concatenate([W, np.full((3, 1), -2.5 + 0j)], axis=1)   # a root that never moves
    tr = _Track(_Grid(), q, W)
    a_at_1 = int(tr.P[0][0])
    assert W[2, tr.P[1][a_at_1]] == -3.05        # nearest its prediction -3

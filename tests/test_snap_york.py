"""`trapeze snap` on real photos: York Urban's labelled segments (issue 21), against York's calibrated camera.

The 54 shared photos (york-urban-subset and york-urban-train; skipped, saying
why, when absent), each photo's labelled segments as lines sets, snapped as
`trapeze snap` snaps them (bench.snapping.york_snaps, which the benchmark's
table uses too). The labels are careful: snapping them must not make any
answer worse. The same labels moved like clicks show that the snapped lines'
covariances are no smaller than their scatter in the solve.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from trapeze import core
from bench import datasets as ds
from bench import snapping as bs
from test_real_data import _need  # tests/, on sys.path through tests/conftest.py


def _need_york():
    for name in (ds.YORK, ds.YORK_TRAIN):
        _need(name)


@pytest.fixture(scope="module")
def labelled():
    _need_york()
    return bs.york_snaps(0.0)


@pytest.fixture(scope="module")
def clicked():
    """The subset's 8 photos (the ones with the most labelled lines: 300 to 600 each) moved like clicks, snapped."""
    _need_york()
    return bs.york_snaps(bs.YORK_CLICK_PX, datasets=(ds.YORK,))


def test_snapping_york_labels_never_makes_a_photos_focal_length_worse(labelled):
    """Each photo alone, principal point known: the median focal error does not grow, and no photo's grows by more
    than a percentage point (before issue 21: 1.81 % -> 2.56 % median, 21 photos worse by more than a point)."""
    before = bs.york_focal_errors({pid: r[0] for pid, r in labelled.items()})
    after = bs.york_focal_errors({pid: r[1] for pid, r in labelled.items()})
    assert len(before) == 54 and all(math.isfinite(v) for v in list(before.values()) + list(after.values()))
    assert np.median(list(after.values())) <= np.median(list(before.values()))
    worse = {pid: (before[pid], after[pid]) for pid in before if after[pid] > before[pid] + 1.0}
    assert not worse, worse


def test_snapping_york_labels_leaves_the_joint_principal_point_no_worse(labelled):
    """All 54 photos jointly (one camera, principal point free): the principal point is no further from York's than
    before, give or take a quarter of its own std (the lines' noise; the 7.5 px it is off is the lens's)."""
    joint_before = bs.york_joint({pid: r[0] for pid, r in labelled.items()})
    joint_after = bs.york_joint({pid: r[1] for pid, r in labelled.items()})
    _, pp_before = bs.york_joint_errors(joint_before)
    _, pp_after = bs.york_joint_errors(joint_after)
    std = next(iter(core.solve(joint_before).photos.values())).std
    assert pp_after <= pp_before + 0.25 * math.hypot(std["u0"], std["v0"]), (pp_before, pp_after, std)


def test_snapped_york_lines_are_never_weighted_above_their_scatter_in_the_solve(clicked):
    """The labels moved up to 2 px across like clicks and snapped: each photo solved from its snapped lines alone
    (principal point known), their residuals over their claimed std (the solver's whitened residuals: 1 when the
    covariances are right, above when too small) stay within what chance allows above 1, pooled over the photos."""
    scatter, dof = bs.york_snapped_scatter(clicked)
    assert dof > 200, dof  # (453 on the subset: enough that the bound is within 15 % of 1)
    assert scatter <= 1.0 + 3.0 * math.sqrt(0.5 / dof), scatter

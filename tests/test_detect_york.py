"""York Urban from the photos alone (issue 24's targets as far as reached; bench/detect.py prints the table):
the 54 shared photos (york-urban-subset and york-urban-train; skipped, saying where they were looked for,
without ../shared/data), each detected and solved with the principal point known."""

import numpy as np
import pytest

from trapeze import core
from bench import datasets as ds
from bench import detect as bd
from test_real_data import _need  # tests/, on sys.path through tests/conftest.py


@pytest.fixture(scope="module")
def york():
    for name in (ds.YORK, ds.YORK_TRAIN):
        _need(name)
    K = ds.york_reference()
    out = {}
    for pid in ds.york_ids((ds.YORK, ds.YORK_TRAIN))[::3]:  # 18 of the 54 (the benchmark runs all)
        d = core.detect_lines(bd.york_image(pid), pid, principal_point=K[:2, 2])
        doc = bd.project([d], {pid: ds.YORK_SIZE}, K[:2, 2].tolist(), False)
        r = core.solve(core.parse_project(doc))
        out[pid] = (r.photos[pid].K[0, 0], r.photos[pid].std["fu"])
    return K[0, 0], out


def test_york_none_refused_most_within_5_percent(york):
    f0, out = york
    e = np.array([abs(f / f0 - 1) for f, _ in out.values()])
    assert len(out) == 18
    assert np.median(e) < 0.03  # measured 2.26 % on these 18 (2.67 % the prototype's 54); the 2 % needs the lens
    assert np.mean(e <= 0.05) >= 0.8


def test_york_std_is_honest(york):
    f0, out = york
    z = np.array([(f - f0) / s for f, s in out.values()])
    assert np.sqrt(np.mean(z**2)) < 2.0  # measured 1.53 on these 18; without the direction noise over 10

"""The bench section of a hand line drawn over a detected one (bench/detected_snap.py): registered, its rule for
the replacing line's ends, its worse / better counts, and one York photo measured every way (skipped without
../shared/data)."""

from types import SimpleNamespace

import numpy as np

from bench import __main__ as bench_main
from bench import datasets as ds
from bench import detected_snap as dsnap
from test_real_data import _need  # tests/, on sys.path through tests/conftest.py


def test_the_section_is_registered_beside_snapping():
    keys = list(bench_main.SECTIONS)
    assert bench_main.SECTIONS["detected_snap"] is dsnap and keys.index("detected_snap") == keys.index("snapping") + 1


def test_an_end_the_image_snap_places_takes_it_the_other_takes_the_detected_fit():
    snapped = SimpleNamespace(ok=True, uv=np.array([10.0, 20.5]), cov=np.array([[1.0, 0.0], [0.0, 0.04]]))
    failed = SimpleNamespace(ok=False, uv=np.array([99.0, 20.0]), cov=None)
    ends, covs = dsnap.replaced_ends([snapped, failed], [[10.0, 20.2], [99.0, 20.3]], [[1.0, 0.0, 0.01], None])
    assert ends == [[10.0, 20.5], [99.0, 20.3]]
    assert covs == [[1.0, 0.0, 0.04], None]


def test_worse_and_better_count_photos_beyond_half_a_point():
    a = np.ones((4, len(dsnap.WAYS)))  # |focal error| % of 4 photos
    a[:, dsnap.WAYS.index("replaced")] += [0.6, -0.6, 0.4, 0.0]  # against detected only: 1 worse, 1 better
    a[:, dsnap.WAYS.index("today")] += [0.0, 0.0, -0.05, 1.0]  # against today the last one is better too
    rows = {row[0]: row for row in dsnap.table_rows(a)}
    assert rows["replaced"][4:] == ["1 worse, 1 better", "1 worse, 2 better"]
    assert rows["detected only"][4] == "" and rows["today"][5] == ""


def test_on_a_york_photo_every_way_solves_to_a_few_percent():
    for name in (ds.YORK, ds.YORK_TRAIN):
        _need(name)
    pid = ds.york_ids((ds.YORK, ds.YORK_TRAIN))[0]
    e = dsnap.photo_errors(pid, ds.york_reference(), np.random.default_rng(0))
    assert set(e) == set(dsnap.WAYS) and all(np.isfinite(v) for v in e.values())
    assert all(v < 20.0 for v in e.values())  # a York photo's detected lines give its focal length to a few %

"""The lens bench section (bench/lens.py): registered, and its trials measure against the right bound."""

import numpy as np

from bench import __main__ as bench_main
from bench import lens


def test_the_lens_section_is_registered():
    assert bench_main.SECTIONS["lens"] is lens


def test_lens_trials_have_errors_of_the_order_of_their_bound():
    """Each trial's noise-free solve hits the truth (trials raises otherwise); the noisy errors are a few
    bounds at most (the seeds are fixed, so this is deterministic), and the std sit near the bound."""
    res = lens.trials(-0.1, 0.0, 2)
    assert res["failures"] == 0
    for q in lens.QUANTITIES:
        err, bound, std = (np.asarray(a) for a in res["q"][q])
        assert len(err) == 2 and np.all(bound > 0)
        assert np.all(np.abs(err) < 4 * bound), (q, err, bound)
        np.testing.assert_allclose(std, bound, rtol=0.5)  # sigma estimated from the residuals, pooled with 1 px

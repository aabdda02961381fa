"""benchmarks/batch_scaling.py's ratio interval (the script itself runs on a tiny budget in
tests/test_docs_commands.py)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.scripts import load_script

batch_scaling = load_script("benchmarks/batch_scaling.py")


def test_equal_ratios_have_a_point_interval():
    assert batch_scaling.ratio_interval([0.97] * 5) == (0.97, 0.97, 0.97)


def test_the_interval_holds_the_median_and_lies_within_the_ratios():
    ratios = [0.82, 0.95, 1.17, 0.99, 0.91, 1.03, 0.88]
    value, low, high = batch_scaling.ratio_interval(ratios)
    assert value == float(np.median(ratios))
    assert min(ratios) <= low <= value <= high <= max(ratios)
    assert low < value < high  # seven different ratios: the median moves between resamples


def test_one_seed_gives_one_interval_and_the_median_does_not_depend_on_it():
    ratios = list(np.random.default_rng(3).uniform(0.8, 1.2, 9))
    assert batch_scaling.ratio_interval(ratios) == batch_scaling.ratio_interval(ratios)
    assert batch_scaling.ratio_interval(ratios, seed=0)[0] == batch_scaling.ratio_interval(ratios, seed=1)[0]


def test_no_ratios_is_a_clear_error():
    with pytest.raises(ValueError, match="at least one ratio"):
        batch_scaling.ratio_interval([])


def test_the_chunked_variant_refuses_a_batch_it_cannot_cut_into_equal_envs():
    with pytest.raises(ValueError, match="at most 1024 or a multiple of it, got B = 1500"):
        batch_scaling.measure(1500, "chunked", 1, 1, 6, 2)

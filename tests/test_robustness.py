"""The fuzz set (pb.random_case): a few hundred seeded valid scenes, each solved with the default
solver, must finish with closed books, non-negative energies and non-decreasing accumulators.
The full set (10⁴ scenes, with costs) is benchmarks/robustness.py."""

import warnings

import numpy as np
import pytest

import powerbalance as pb
from benchmarks.robustness import check

# The first 600 seeds, grouped by row length so that each test compiles one solve.
SEEDS = {}
for _seed in range(600):
    SEEDS.setdefault(pb.random_case(_seed).scene.n, []).append(_seed)
PER_N = 22  # 12 row lengths x 22 = 264 scenes


def test_generator_is_seeded_and_valid():
    a, b = pb.random_case(7), pb.random_case(7)
    assert a.t1 == b.t1 and np.array_equal(np.asarray(a.scene.gap), np.asarray(b.scene.gap))
    for seed in range(200):
        case = pb.random_case(seed)
        s = case.scene
        assert 1 <= s.n <= 12 and 5 <= case.t1 <= 100
        k = np.asarray(s.stiffness)
        assert np.all(np.maximum(k[1:] / k[:-1], k[:-1] / k[1:]) <= 4 + 1e-12)
        lo, hi = (float(x) for x in np.asarray(s.band))
        assert 0 <= lo < hi <= 10
    assert sorted(SEEDS) == list(range(1, 13))


@pytest.mark.slow
@pytest.mark.parametrize("n", range(1, 13))
def test_fuzz_scenes_solve_with_closed_books(n):
    """0 failures, nothing non-finite, books within 1e-9 of the input, energies ≥ −1e-12 of the
    largest, no accumulator falling by more than 1e-12 of the input between saved times (the
    benchmark's measures, benchmarks.robustness.check)."""
    bad = []
    for seed in SEEDS[n][:PER_N]:
        case = pb.random_case(seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", pb.ValidityWarning)
            r = pb.simulate(case.scene, case.t1, n_save=101, width_check=False)
        c = check(r)
        if c["nonfinite"] or c["books"] > 1e-9 or c["min_energy"] < -1e-12 or c["max_decrease"] < -1e-12:
            bad.append((seed, c))
    assert not bad, bad


def _worst_dip(case, **options):
    r = pb.simulate(case.scene, case.t1, width_check=False, **options)
    w = np.asarray(r.collision_work)
    return float(np.min(np.diff(w, axis=0))) / float(np.sum(r.input_work[-1]))


@pytest.mark.slow  # 18 s on 2 cores: the default suite stays within 5 minutes
def test_collision_work_dips_at_most_by_the_tolerance_at_the_default_tolerance():
    """The collision work may dip by an integration error where a step crosses a sharp onset (37
    of 10^4 fuzz scenes beyond 1e-12 of the input, benchmarks/results/robustness.csv), never by
    more than the default rtol 1e-8 of the input. Seed 4355, the worst of the fuzz set: measured
    -1.84e-9 (diffrax and equinox of 2026-12-15), 0 (diffrax 0.7.2, equinox 0.13.8, jax 0.10.2,
    numpy 2.4.6: the step sequence across the onset decides whether a step overshoots; until
    2026-12-24 this was an xfail(strict) of "never dips", which the second environment passes)."""
    assert _worst_dip(pb.random_case(4355)) >= -1e-8


@pytest.mark.slow  # three tight-tolerance solves of their own (34 s on 2 cores): the default suite stays within 5 minutes
def test_the_dip_is_integration_error_and_goes_with_the_tolerance():
    """The dip of seed 4355 (pair 1-2's collision work at its first collision, 0.72 s) shrinks
    with rtol: 1.5e-7 of the input at 1e-6, 1.8e-9 or 0 at 1e-8 (by environment, above), and it
    is gone at 1e-10: an error of the solve, not of the model, whose collision-work rates are ≥ 0."""
    case = pb.random_case(4355)
    coarse, default = _worst_dip(case, rtol=1e-6, atol=1e-10), _worst_dip(case)
    assert coarse < -1e-8 and coarse < 10 * default <= 0
    assert _worst_dip(case, rtol=1e-10, atol=1e-14) >= -1e-15

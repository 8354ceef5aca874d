"""Design by gradient: per-gap infill within bounds, against a grid search of the same cost."""

import functools

import numpy as np
import pytest

import powerbalance as pb
from powerbalance._cli import main

REF = pb.preset("reference")


@functools.lru_cache(maxsize=None)
def designed(objective):
    return pb.design(REF, 12.0, objective=objective)


@pytest.mark.slow  # over 12 s on 2 cores: the default suite stays within 5 minutes
def test_minimising_collision_work_finds_the_soft_lossless_corner():
    """The model's answer: the softest, least damped infill allowed (lower ε loss, eq. 43 and
    A.8): the largest per-pair collision work falls from 0.199 J to 0.0087 J."""
    d = designed("max_collision_work")
    assert d.objective_start == pytest.approx(0.19897, rel=1e-3)
    assert d.objective < 0.05 * d.objective_start
    np.testing.assert_allclose(d.fields["contact_stiffness"], 1.0, rtol=1e-3)
    np.testing.assert_allclose(d.fields["contact_loss_factor"], 0.1, rtol=1e-3)
    assert d.objective <= d.grid_objective * (1 + 1e-6)
    assert d.objective == pytest.approx(float(np.max(d.collision_work)), rel=1e-12)


@pytest.mark.slow  # 37 s; the optimiser itself is checked by the collision-work design above
def test_minimising_internal_work_beats_a_uniform_grid_at_the_same_cost():
    d = designed("max_internal_work")
    assert d.grid_solves <= d.solves
    assert d.objective < d.objective_start and d.objective < d.grid_objective
    for f, (lo, hi) in {"contact_stiffness": (1.0, 1000.0), "contact_loss_factor": (0.1, 2.0)}.items():
        assert np.all(d.fields[f] >= lo * (1 - 1e-9)) and np.all(d.fields[f] <= hi * (1 + 1e-9))
    # the reported objective is the solve's own
    r = pb.simulate(REF.replace(contact_stiffness=d.fields["contact_stiffness"],
                                contact_loss_factor=d.fields["contact_loss_factor"]), 12.0, n_save=2)
    assert float(np.max(r.internal_work[-1])) == pytest.approx(d.objective, rel=1e-6)


def test_design_errors_are_named():
    with pytest.raises(ValueError, match=r"bounds\['contact_stiffness'\]"):
        pb.design(REF, bounds={"contact_stiffness": (10.0, 1.0)})
    with pytest.raises(ValueError, match="not a per-gap field"):
        pb.design(REF, bounds={"mass": (1.0, 2.0)})
    with pytest.raises(ValueError, match="objective"):
        pb.design(REF, objective="nothing", max_steps=1, grid=False)


@pytest.mark.slow  # 13 s on 2 cores: the default suite stays within 5 minutes
def test_design_cli_prints_the_table(capsys):
    assert main(["design", "--steps", "3"]) == 0
    out = capsys.readouterr().out
    assert "contact_stiffness" in out and "grid search of a uniform infill" in out and "1-2" in out

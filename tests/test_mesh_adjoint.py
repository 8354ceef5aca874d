"""The reverse pass along the accepted mesh: the derivative of the same discrete solve as
diffrax's checkpointed adjoint, on a closed-form problem and on the presets."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import PRESETS

import powerbalance as pb
from powerbalance._scene import anonymous
from solvers import final_state_adaptive
from solvers.mesh_adjoint import explicit_tableau, final_state_mesh_adjoint

WRT = ("gap", "contact_stiffness")


class Decay(eqx.Module):
    """dy/dt = −k y: y(t) = y₀ e^{−kt}, d y(t)/dk = −t y(t), d y(t)/d y₀ = e^{−kt}."""

    k: jax.Array

    def __call__(self, t, y, args):
        return {"y": -self.k * y["y"]}


@eqx.filter_jit
def _decay_gradient(k, y0, method, stride):
    def end(k, y0):
        y, _ = final_state_mesh_adjoint(Decay(k), {"y": y0}, jnp.asarray(3.0), method, 1e-12, 1e-15, 10_000, stride)
        return jnp.sum(y["y"])

    return jax.grad(end, argnums=(0, 1))(k, y0)


@pytest.mark.parametrize(
    "method, stride",
    [(diffrax.Tsit5, None), (diffrax.Tsit5, 1), (diffrax.Tsit5, 7), (diffrax.Dopri5, 7), (diffrax.Dopri8, 7),
     (diffrax.Bosh3, 7)],
)
def test_decay_derivatives_match_closed_form(method, stride):
    """Several strides, so that the backward pass crosses segment boundaries (7) or stores every
    step (1); the closed form to the solver's tolerance."""
    k, y0 = jnp.asarray(0.7), jnp.asarray([1.0, 2.0])
    dk, dy0 = _decay_gradient(k, y0, method, stride)
    end = np.exp(-0.7 * 3.0)
    np.testing.assert_allclose(float(dk), -3.0 * end * 3.0, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(dy0), [end, end], rtol=1e-9)


@eqx.filter_jit
def _decay_gradients_both(k, y0, method):
    def end(k, y0, adjoint):
        y, _ = final_state_adaptive(Decay(k), {"y": y0}, jnp.asarray(3.0), method, 1e-6, 1e-9, 10_000, "reverse", adjoint)
        return jnp.sum(y["y"])

    return [jax.grad(end, argnums=(0, 1))(k, y0, adjoint) for adjoint in ("mesh", "checkpoint")]


@pytest.mark.slow  # a program per method (6-7 s each): the default suite stays within 5 minutes
@pytest.mark.parametrize("method", ["heun", "ralston", "midpoint", "dopri8"])
def test_low_and_high_order_methods_give_the_checkpointed_derivative(method):
    """The derivative of the same discrete solve, whatever its accuracy (rtol 1e-6 here)."""
    (dk, dy0), (dk_c, dy0_c) = _decay_gradients_both(jnp.asarray(0.7), jnp.asarray([1.0, 2.0]), method)
    np.testing.assert_allclose(float(dk), float(dk_c), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(dy0), np.asarray(dy0_c), rtol=1e-12)


def test_implicit_methods_are_refused_and_fall_back():
    assert explicit_tableau(diffrax.Kvaerno5()) is None
    assert explicit_tableau(diffrax.Tsit5()) is not None
    with pytest.raises(ValueError, match="method: Kvaerno5"):
        final_state_mesh_adjoint(Decay(jnp.asarray(1.0)), {"y": jnp.ones(1)}, jnp.asarray(1.0), diffrax.Kvaerno5)
    with pytest.raises(ValueError, match="adjoint"):
        final_state_adaptive(Decay(jnp.asarray(1.0)), {"y": jnp.ones(1)}, jnp.asarray(1.0), adjoint="sideways")


@eqx.filter_jit
def _total_work_gradient(params, scene, adjoint):
    def total(params):
        s = eqx.tree_at(lambda sc: [getattr(sc, f) for f in WRT], scene, [params[f] for f in WRT])
        model = pb.PowerBalance(s)
        y, _ = final_state_adaptive(model.vector_field, model.initial_state(), jnp.asarray(12.0), "tsit5",
                                     1e-10, 1e-13, 100_000, "reverse", adjoint)
        return jnp.sum(y.collision_work)

    return jax.grad(total)(params)


@pytest.mark.slow  # both adjoints on every preset (22 s for the first): the default suite stays within 5 minutes
@pytest.mark.parametrize("name", PRESETS)
def test_mesh_and_checkpointed_adjoints_agree(name):
    """Measured 2e-15 to 5e-14 apart: diffrax holds its step-size controller out of the
    derivative, so both differentiate the same Runge–Kutta formulas on the same mesh."""
    scene = pb.preset(name)
    params = {f: jnp.asarray(getattr(scene, f)) for f in WRT}
    mesh = _total_work_gradient(params, anonymous(scene), "mesh")
    checkpoint = _total_work_gradient(params, anonymous(scene), "checkpoint")
    for f in WRT:
        a, b = np.asarray(mesh[f]), np.asarray(checkpoint[f])
        assert np.all(np.isfinite(a))
        assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(b)), (f, a, b)

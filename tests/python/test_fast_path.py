"""`cilia.Cilium`'s fast path (float64 arrays read in place by the core) against its general
path (conversion and checks in Python, then the batch methods): the same numbers bit for bit,
the same shapes, and every input the fast path does not take goes to the general path, which
converts it or raises the error naming the argument."""

from __future__ import annotations

import numpy as np
import pytest

import cilia

METHODS = {
    # name: (arguments after q, general-path batch method of _cilia.Model)
    "tip": ((), "tip"),
    "jacobian": ((), "jacobian"),
    "tip_angle": ((), "tip_angle"),
    "mass_matrix": ((), "mass_matrix"),
    "coriolis": (("qd",), "coriolis"),
    "damping_matrix": ((), "damping_matrix"),
    "drag_matrix": ((), "drag_matrix"),
    "gravity_force": ((), "gravity_force"),
    "forward_dynamics": (("qd", "pressure"), "forward_dynamics"),
    "inverse_dynamics": (("qd", "qdd"), "inverse_dynamics"),
    "kinetic_energy": (("qd",), "kinetic_energy"),
    "potential_energy": ((), "potential_energy"),
}


@pytest.fixture(scope="module", params=["diagonal", "full_drag"])
def cilium(request):
    p = cilia.CiliumParams.default().replace(damping_model=request.param, gravity=(0.0, -9.81))
    return cilia.Cilium(p)


def _inputs(n: int | None, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    shape = (2,) if n is None else (n, 2)
    return {
        "q": rng.uniform(-200.0, 500.0, shape),
        "qd": rng.uniform(-300.0, 300.0, shape),
        "qdd": rng.uniform(-1e4, 1e4, shape),
        "pressure": rng.uniform(0.0, 120e3, shape),
    }


def _general(c: cilia.Cilium, name: str, x: dict[str, np.ndarray]):
    """The general path: the batch method on (N, 2) rows, the single form taken from row 0."""
    extra, raw = METHODS[name]
    single = x["q"].shape == (2,)
    rows = [np.atleast_2d(x[k]) for k in ("q", *extra)]
    out = getattr(c._model, raw)(*rows)
    return out[0] if single else out


@pytest.mark.parametrize("n", [None, 1, 7, 1000])
@pytest.mark.parametrize("name", list(METHODS))
def test_fast_path_equals_the_general_path_bit_for_bit(cilium, name, n):
    x = _inputs(n, seed=hash(name) % 1000)
    extra, _ = METHODS[name]
    args = [x[k] for k in ("q", *extra)]
    fast = getattr(cilium._model, f"try_{name}")(*args)
    assert fast is not None, "a float64 (2,) / (N, 2) input must take the fast path"
    expected = _general(cilium, name, x)
    np.testing.assert_array_equal(np.asarray(fast), np.asarray(expected))
    assert np.shape(fast) == np.shape(expected)
    public = getattr(cilium, name)(*args)
    np.testing.assert_array_equal(np.asarray(public), np.asarray(expected))
    if np.ndim(expected) == 0:
        assert isinstance(public, float)


@pytest.mark.parametrize("n", [None, 5, 1000])
def test_mass_and_coriolis_together_equal_the_separate_calls(cilium, n):
    x = _inputs(n)
    m, c = cilium.mass_and_coriolis(x["q"], x["qd"])
    np.testing.assert_array_equal(m, cilium.mass_matrix(x["q"]))
    np.testing.assert_array_equal(c, cilium.coriolis(x["q"], x["qd"]))
    m_list, c_list = cilium.mass_and_coriolis(x["q"].tolist(), x["qd"].tolist())  # general path
    np.testing.assert_array_equal(m_list, m)
    np.testing.assert_array_equal(c_list, c)


def test_inputs_the_fast_path_does_not_take_give_the_same_numbers(cilium):
    q = np.array([[300.0, 160.0], [120.0, -40.0], [10.0, 400.0]])
    expected = cilium.mass_matrix(q)
    others = {
        "list": q.tolist(),
        "Fortran order": np.asfortranarray(q),
        "every other row": np.repeat(q, 2, axis=0)[::2],
        "float32": q.astype(np.float32),
        "int": np.rint(q).astype(np.int64),
    }
    for label, value in others.items():
        assert cilium._model.try_mass_matrix(value) is None, label
        as_float64 = cilium.mass_matrix(np.array(value, dtype=np.float64))
        np.testing.assert_array_equal(cilium.mass_matrix(value), as_float64, err_msg=label)
        if label in ("list", "Fortran order", "every other row"):
            np.testing.assert_array_equal(as_float64, expected, err_msg=label)
    # A single configuration as a tuple, and arguments of different forms.
    np.testing.assert_array_equal(cilium.tip((300.0, 160.0)), cilium.tip(q[0]))
    assert cilium._model.try_coriolis(q[0], q) is None
    assert cilium._model.try_coriolis(q, q[:2]) is None


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda c: c.mass_matrix(np.array([np.nan, 1.0])), "q must be finite"),
        (lambda c: c.mass_matrix(np.zeros(3)), r"q must have shape \(2,\) or \(N, 2\)"),
        (lambda c: c.coriolis(np.zeros((3, 2)), np.zeros((4, 2))), "qd must have the same shape"),
        (lambda c: c.coriolis(np.zeros(2), np.array([0.0, np.inf])), "qd must be finite"),
        (
            lambda c: c.forward_dynamics(np.zeros(2), np.zeros(2), np.zeros((2, 2))),
            "pressure must have the same shape",
        ),
    ],
)
def test_bad_input_still_gets_the_named_error(cilium, call, message):
    with pytest.raises(ValueError, match=message):
        call(cilium)

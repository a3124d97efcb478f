"""The shipped default cilium, overrides, TOML round trips and validation messages."""

from __future__ import annotations

import math
import re

import pytest

import cilia
from cilia import _cilia


def test_default_toml_is_the_cores_nominal_cilium(params):
    nominal = _cilia.nominal_params()
    d = params.to_dict()
    for key, value in nominal.items():
        assert d[key] == value, key


def test_default_toml_numbers_follow_from_its_stated_assumptions(params):
    # The header of default_cilium.toml states how each number was chosen; check the claims.
    r, rho, rho_f, mu = 0.5e-3, 1030.0, 1261.0, 1.412
    for i, length in enumerate(params.length):
        assert params.mass[i] == pytest.approx(rho * math.pi * r**2 * length, rel=1e-12)
        assert params.added_mass[i] == pytest.approx(rho_f * math.pi * r**2 * length, rel=1e-12)
        m = params.mass[i] + params.added_mass[i]
        assert params.inertia[i] == pytest.approx(m * length**2 / 12 + params.mass[i] * r**2 / 4)
    d = _cilia.slender_body_coefficient(mu, sum(params.length), r)
    assert params.drag_coefficient == pytest.approx(d, rel=1e-12)
    drag0 = cilia.Cilium(params).drag_matrix([0.0, 0.0])
    for i, tau in enumerate((0.08, 0.04)):
        assert drag0[i, i] / params.stiffness[i] == pytest.approx(tau, rel=1e-9)
    q_full = params.static_curvature(params.pressure_max)
    for i in range(2):
        assert math.degrees(q_full[i] * params.length[i]) == pytest.approx(110.0, rel=1e-9)
    q_op = [1.5 * q for q in q_full]
    fit = _cilia.fit_diagonal_damping(list(params.length), params.drag_coefficient, q_op)
    for i in range(2):
        assert list(params.damping[i]) == pytest.approx(fit[i], rel=1e-12)


def test_overrides_and_replace(params):
    p = cilia.CiliumParams.default(stiffness=(1e-10, 2e-11))
    assert p.stiffness == (1e-10, 2e-11)
    assert p.length == params.length
    q = params.replace(damping_model="full_drag")
    assert q.damping_model == "full_drag"
    assert params.damping_model == "diagonal"
    s = params.scaled(stiffness=(1.2, 0.9), damping=1.3)
    assert s.stiffness[0] == pytest.approx(1.2 * params.stiffness[0])
    assert s.damping[1][2] == pytest.approx(1.3 * params.damping[1][2])
    with pytest.raises(ValueError, match="'stifness'"):
        params.replace(stifness=(1.0, 1.0))


def test_params_are_immutable(params):
    with pytest.raises(AttributeError):
        params.length = (1.0, 1.0)  # type: ignore[misc]


def test_toml_round_trip(tmp_path, params):
    path = params.save(tmp_path / "p.toml")
    back = cilia.CiliumParams.load(path)
    assert back == params
    assert not list(tmp_path.glob(".*.tmp")), "temporary file left behind"


def test_unknown_and_missing_toml_keys(tmp_path, params):
    text = tmp_path / "p.toml"
    params.save(text)
    text.write_text(text.read_text() + "\nstiffnes = [1.0, 2.0]\n")
    with pytest.raises(ValueError, match="stiffnes"):
        cilia.CiliumParams.load(text)
    text.write_text("length = [1e-3, 1e-3]\n")
    with pytest.raises(ValueError, match="missing"):
        cilia.CiliumParams.load(text)
    text.write_text("length = [1e-3, \n")
    with pytest.raises(ValueError, match="not valid TOML"):
        cilia.CiliumParams.load(text)
    with pytest.raises(ValueError, match="does not exist"):
        cilia.CiliumParams.load(tmp_path / "nope.toml")


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("length", (-3e-3, 5e-3), "length[0]"),
        ("length", (3e-3, 0.0), "length[1]"),
        ("stiffness", (1e-10, -1.0), "stiffness[1]"),
        ("area", (0.0, 1e-14), "area[0]"),
        ("mass", (float("nan"), 1e-6), "mass"),
        ("length", (1e-3,), "length"),
        ("damping", ((-1.0, 0.0, 0.0), (1e-12, 0.0, 0.0)), "damping[0]"),
        ("damping", ((1e-12, -1.0, 0.0), (1e-12, 0.0, 0.0)), "damping[0]"),
        ("pressure_max", (-1.0, 1e5), "pressure_max[0]"),
        ("damping_model", "viscous", "damping_model"),
        ("drag_coefficient", -2.0, "drag_coefficient"),
        ("fluid_density", float("inf"), "fluid_density"),
    ],
)
def test_validation_names_the_field_and_range(params, field, value, needle):
    with pytest.raises(ValueError, match=re.escape(needle)) as e:
        params.replace(**{field: value})
    if "[" in needle:
        assert "must be" in str(e.value)


def test_damping_must_be_positive_over_the_operating_range(params):
    # d(q) = d0 − |d2| q²: positive at 0, negative within the operating range.
    d0 = params.damping[0][0]
    q_op = 1.5 * params.static_curvature(params.pressure_max)[0]
    bad = ((d0, -2.0 * d0 / q_op**2, 0.0), params.damping[1])
    with pytest.raises(ValueError, match=r"damping\[0\].*d0 \+ d2 q\^2"):
        params.replace(damping=bad)
    # The same polynomial is allowed when the dynamics use the full drag matrix.
    params.replace(damping=bad, damping_model="full_drag")

"""A cilium from its geometry: the PCC prior (CiliumParams.from_geometry) must reproduce the
shipped default from the default geometry, rescale consistently, and refuse bad geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

import cilia


def test_default_geometry_gives_the_shipped_default_cilium(params):
    built = cilia.CiliumParams.from_geometry(cilia.CiliumGeometry())
    for field in ("length", "mass", "added_mass", "inertia", "stiffness", "area", "damping"):
        np.testing.assert_allclose(getattr(built, field), getattr(params, field), rtol=1e-12)
    assert built.drag_coefficient == pytest.approx(params.drag_coefficient, rel=1e-14)
    assert built.pressure_max == params.pressure_max


def test_physical_relations_hold_for_any_geometry():
    g = cilia.CiliumGeometry(
        length=(2e-3, 7e-3),
        radius=0.3e-3,
        youngs_modulus=(1.0e6, 0.5e6),
        area_moment=(5e-11, 2e-11),
        body_density=1100.0,
        fluid_density=1000.0,
        viscosity=0.5,
    )
    p = cilia.CiliumParams.from_geometry(g)
    area = math.pi * 0.3e-3**2
    second = math.pi * 0.3e-3**4 / 4
    for i, length in enumerate(g.length):
        assert p.mass[i] == pytest.approx(1100.0 * area * length, rel=1e-14)
        assert p.added_mass[i] == pytest.approx(1000.0 * area * length, rel=1e-14)
        assert p.stiffness[i] == pytest.approx(g.youngs_modulus[i] * second * length, rel=1e-14)
        # The PCC model's static curvature equals the closed-form uniform-moment arc.
        assert p.static_curvature((1e5, 1e5))[i] == pytest.approx(
            g.static_curvature((1e5, 1e5))[i], rel=1e-12
        )
    log = math.log(9e-3 / 0.3e-3)
    assert p.drag_coefficient == pytest.approx(4 * math.pi * 0.5 / (log + 0.5), rel=1e-12)
    cn, ct = g.drag_coefficients()
    assert cn / ct == pytest.approx(2 * (log - 0.5) / (log + 0.5), rel=1e-12)
    # The diagonal damping is the fit to the drag matrix's diagonal: d0 = D_full,ii(0).
    full = cilia.Cilium(p).drag_matrix([0.0, 0.0])
    assert p.damping[0][0] == pytest.approx(full[0, 0], rel=2e-3)
    assert p.damping[1][0] == pytest.approx(full[1, 1], rel=2e-3)


def test_default_with_another_length_rescales_consistently(params):
    longer = cilia.CiliumParams.default(length=(6e-3, 10e-3))
    for i in range(2):
        assert longer.mass[i] == pytest.approx(2 * params.mass[i], rel=1e-12)
        assert longer.stiffness[i] == pytest.approx(2 * params.stiffness[i], rel=1e-12)
        # Same section, material and cavity: the same curvature per pressure...
        assert longer.stiffness[i] / longer.area[i] == pytest.approx(
            params.stiffness[i] / params.area[i], rel=1e-12
        )
    # ... and the drag matrix of a cilium twice as long is 2^5 times larger at q = 0 (and the
    # diagonal damping is refitted to it, not kept).
    ratio = cilia.Cilium(longer).drag_matrix([0.0, 0.0]) / cilia.Cilium(params).drag_matrix(
        [0.0, 0.0]
    )
    np.testing.assert_allclose(
        ratio, 2**5 * longer.drag_coefficient / params.drag_coefficient, rtol=1e-12
    )
    assert longer.damping[0][0] > 20 * params.damping[0][0]
    assert cilia.CiliumParams.default(length=(6e-3, 10e-3), gravity=(0, -9.8)).gravity == (
        0.0,
        -9.8,
    )


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("length", (0.0, 5e-3), r"length must be > 0 \(m\)"),
        ("length", (True, True), "length must be two numbers"),
        ("length", (3e-3,), "length must be two numbers"),
        ("radius", 2e-3, "radius must be at most a quarter"),
        ("radius", -1.0, "radius must be finite and > 0"),
        ("youngs_modulus", (1e6, float("nan")), "youngs_modulus must be finite"),
        ("wall_modulus", 0.0, "wall_modulus must be finite and > 0"),
        ("area_moment", (1e-11, -1e-11), "area_moment must be > 0"),
        ("viscosity", "honey", "viscosity must be a number"),
        ("fluid_density", 1j, "fluid_density must be a number"),
        ("pressure_max", (0.0, 1e5), "pressure_max must exceed pressure_min"),
    ],
)
def test_bad_geometry_is_named(field, value, message):
    with pytest.raises(ValueError, match=message):
        cilia.CiliumGeometry(**{field: value})


def test_from_geometry_needs_a_geometry():
    with pytest.raises(ValueError, match=r"geometry must be a cilia\.CiliumGeometry"):
        cilia.CiliumParams.from_geometry({"length": (3e-3, 5e-3)})

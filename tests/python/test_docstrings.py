"""Every public name has a numpydoc docstring, and every numeric argument states its unit.

The public API is what the documentation site's reference lists (``documented_names`` of
docs/_ext/cilia_api.py: the classes and functions in ``__all__`` of its public modules, each
under the first module that exports it; constants are described in their module's docstring),
and the public methods and properties their classes define. The check is numpydoc's own
validator (the codes in :data:`CHECKS`) plus the project's unit rule: a parameter whose type is
a number or an array of numbers carries its unit in square brackets at the end of its type,
e.g. ``dt : float [s]``, ``q : array_like, shape (2,) [1/m]``, ``gain : float [-]`` for a pure
number. Integers that count things (frames, workers, cycles) and arrays of bools, integers or
strings need none.
"""

from __future__ import annotations

import importlib
import inspect
import os
import re
import sys
from pathlib import Path

import pytest

# Set CILIA_REQUIRE_EXTRAS=1 (CI does) to make a missing numpydoc a failure, not a skip.
if os.environ.get("CILIA_REQUIRE_EXTRAS") != "1":
    pytest.importorskip("numpydoc", reason="numpydoc (the docs extra)")
import numpydoc.docscrape as docscrape
import numpydoc.validate as numpydoc_validate

# The list the documentation site's API pages are written from (docs/_ext/cilia_api.py).
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "docs" / "_ext"))
from cilia_api import documented_names

# numpydoc's codes: a docstring exists, a one-line summary ending in a period, every parameter
# documented (and no unknown ones) with a type and a description, and a Returns section with a
# description wherever the function returns a value.
CHECKS = {
    "GL08",
    "SS01",
    "SS03",
    "PR01",
    "PR02",
    "PR03",
    "PR04",
    "PR07",
    "PR10",
    "RT01",
    "RT03",
    "YD01",
}

NUMERIC_TYPE = re.compile(r"\b(float|complex|ndarray|array|array_like|number)\b")
NOT_A_QUANTITY = re.compile(r"\b(of|array of|ndarray of) (bool|int|str|object)\b")
UNIT = re.compile(r"\[[^\[\]]+\]\s*$")


def public_objects() -> dict[str, object]:
    """The documented names (the site's pages) and the public members their classes define."""
    found: dict[str, object] = {}
    seen: set[int] = set()
    for module_name, names in documented_names().items():
        module = importlib.import_module(module_name)
        for name in names:
            obj = getattr(module, name)
            found[f"{module_name}.{name}"] = obj
            if not inspect.isclass(obj):
                continue
            for attr, member in vars(obj).items():
                if attr.startswith("_") or inspect.isclass(member) or id(member) in seen:
                    continue
                # A pyo3 class's properties are getset descriptors.
                wrapped = isinstance(member, (property, classmethod, staticmethod)) or (
                    inspect.isgetsetdescriptor(member)
                )
                if callable(member) or wrapped:
                    seen.add(id(member))
                    found[f"{module_name}.{name}.{attr}"] = member
    return found


PUBLIC = public_objects()


def test_the_public_api_is_what_the_reference_documents():
    # Several hundred names: an empty or truncated list would make the checks below vacuous.
    assert len(PUBLIC) > 250
    assert "cilia.simulate" in PUBLIC
    assert "cilia.vision.Tracker.update" in PUBLIC
    assert "cilia.TipLoop.area" in PUBLIC  # a property defined in Rust


def numpydoc_errors(name: str) -> list[str]:
    result = numpydoc_validate.validate(name)
    return [f"{code}: {message}" for code, message in result["errors"] if code in CHECKS]


def unit_errors(obj: object) -> list[str]:
    doc = inspect.getdoc(obj.fget if isinstance(obj, property) else obj) or ""
    parsed = docscrape.NumpyDocString(doc)
    errors = []
    for section in ("Parameters", "Other Parameters", "Attributes"):
        for param in parsed[section]:
            quantity = NUMERIC_TYPE.search(param.type) and not NOT_A_QUANTITY.search(param.type)
            if quantity and not UNIT.search(param.type):
                errors.append(f"{section} {param.name!r}: type {param.type!r} has no [unit]")
    return errors


@pytest.mark.parametrize("name", sorted(PUBLIC))
def test_numpydoc_docstring_with_units(name):
    errors = numpydoc_errors(name) + unit_errors(PUBLIC[name])
    assert not errors, f"{name}:\n  " + "\n  ".join(errors)


@pytest.mark.parametrize(
    ("doc", "expected"),
    [
        ("Summary.\n\nParameters\n----------\ndt : float [s]\n    Step.\n", 0),
        ("Summary.\n\nParameters\n----------\ndt : float\n    Step.\n", 1),
        ("Summary.\n\nParameters\n----------\nq : array_like, shape (2,)\n    Curvature.\n", 1),
        ("Summary.\n\nParameters\n----------\nn : int\n    Count.\n", 0),
        ("Summary.\n\nParameters\n----------\nok : ndarray of bool\n    Mask.\n", 0),
        ("Summary.\n\nAttributes\n----------\nk : ndarray [N m^2]\n    Stiffness.\n", 0),
    ],
)
def test_the_unit_rule_itself(doc, expected):
    def f():
        pass

    f.__doc__ = doc
    assert len(unit_errors(f)) == expected

"""The API reference pages, written from the package itself at the start of every build.

One page per public module (:data:`PUBLIC_MODULES`): the module's docstring, then an
autosummary table of the names in its ``__all__`` with a page for each. A name exported by
several modules is documented once, under the first module that lists it (``cilia.simulate``,
not ``cilia.simulation.simulate``). ``tests/python/test_docstrings.py`` checks the docstrings of
exactly these names, so the reference and the check cannot disagree on what is public.
"""

from __future__ import annotations

import importlib
from pathlib import Path

# In the order of the pipeline; the first module that exports a name documents it.
PUBLIC_MODULES = (
    "cilia",
    "cilia.simulation",
    "cilia.external",
    "cilia.gains",
    "cilia.pcc",
    "cilia.fold",
    "cilia.stream",
    "cilia.plants",
    "cilia.identify",
    "cilia.sync",
    "cilia.vision",
    "cilia.render",
    "cilia.population",
    "cilia.experiments",
    "cilia.rod_study",
    "cilia.reproduce",
)

TITLES = {
    "cilia": "cilia: model, simulation and control",
    "cilia.simulation": "cilia.simulation: runs and their results",
    "cilia.external": "cilia.external: the realistic loop (sensing, estimation, external plants)",
    "cilia.gains": "cilia.gains: feedback gains for the sampled loop",
    "cilia.pcc": "cilia.pcc: piecewise-constant-curvature kinematics in NumPy",
    "cilia.fold": "cilia.fold: cycles folded into one smooth cycle",
    "cilia.stream": "cilia.stream: records streamed to disk",
    "cilia.plants": "cilia.plants: the plants a loop runs on",
    "cilia.identify": "cilia.identify: a model from curvatures and pressures",
    "cilia.sync": "cilia.sync: pressure timing from the valves' clicks",
    "cilia.vision": "cilia.vision: curvatures from video, offline and live",
    "cilia.render": "cilia.render: ground-truth videos of a cilium",
    "cilia.population": "cilia.population: manufacturing-yield sweeps on Dask",
    "cilia.experiments": "cilia.experiments: the paper's experiments",
    "cilia.rod_study": "cilia.rod_study: the pipeline on a Cosserat-rod cilium",
    "cilia.reproduce": "cilia.reproduce: the whole study and its report",
}


def is_documented(obj: object) -> bool:
    """Whether a public name gets its own page: classes and functions (constants do not)."""
    return callable(obj)


def documented_names() -> dict[str, list[str]]:
    """Each public module's names that it documents (not documented by an earlier module)."""
    seen: set[int] = set()
    pages: dict[str, list[str]] = {}
    for module_name in PUBLIC_MODULES:
        module = importlib.import_module(module_name)
        names = []
        for name in module.__all__:
            obj = getattr(module, name)
            if not is_documented(obj) or id(obj) in seen:  # modules and constants: no page
                continue
            seen.add(id(obj))
            names.append(name)
        pages[module_name] = names
    return pages


def page(module_name: str, names: list[str]) -> str:
    title = TITLES[module_name]
    lines = [title, "=" * len(title), "", f".. automodule:: {module_name}", "   :no-members:", ""]
    if names:
        lines += [f".. currentmodule:: {module_name}", "", ".. autosummary::",
                  "   :toctree: generated", "   :nosignatures:", ""]  # fmt: skip
        lines += [f"   {name}" for name in names]
        lines.append("")
    return "\n".join(lines)


def write_pages(app, config=None) -> None:
    out = Path(app.srcdir) / "api"
    out.mkdir(exist_ok=True)
    pages = documented_names()
    for module_name, names in pages.items():
        text = page(module_name, names)
        target = out / f"{module_name}.rst"
        if not target.exists() or target.read_text("utf-8") != text:
            target.write_text(text, "utf-8")
    entries = "\n".join(f"   {m}" for m in pages)
    index = (
        "API reference\n=============\n\n"
        "Every public name, from its docstring. Units are in square brackets after each "
        "argument's type (``dt : float [s]``; ``[-]`` is a pure number), SI throughout "
        "(:doc:`../concepts/conventions`). ``cilia.video`` is another name for "
        ":mod:`cilia.vision`. The Rust crate has its own reference, from ``cargo doc``: "
        "`the cilia crate <../rust/cilia/index.html>`_.\n\n"
        f".. toctree::\n   :maxdepth: 1\n\n{entries}\n"
    )
    target = out / "index.rst"
    if not target.exists() or target.read_text("utf-8") != index:
        target.write_text(index, "utf-8")


def setup(app):
    # At config-inited: Sphinx lists the source files before builder-inited, so pages written
    # later would be missing from a fresh clone's build (and autosummary would find no stubs).
    app.connect("config-inited", write_pages)
    return {"parallel_read_safe": True, "parallel_write_safe": True}

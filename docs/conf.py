"""Sphinx configuration of cilia's documentation site.

Sphinx rather than MkDocs: the field's own tools (NumPy, SciPy, PyElastica, python-control)
document their APIs with numpydoc on Sphinx, autosummary gives every public name its own page
from the docstrings the tests check (tests/python/test_docstrings.py), and sphinx-gallery runs
each tutorial script during the build and keeps its figures, so a tutorial that no longer runs
fails the build instead of rotting. Built by ``bash docs/build`` (warnings are errors).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import cilia

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))

project = "cilia"
author = "the cilia developers"
copyright = "2026, the cilia developers"
release = cilia.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    # MathJax served from the site itself, not a CDN: the pages render on a lab machine
    # without internet and in CI's headless browser.
    "sphinx-mathjax-offline",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
    "matplotlib.sphinxext.plot_directive",
    "cilia_cli",
    "cilia_api",
]

exclude_patterns = ["_build", "tutorials/README.rst", "**/GALLERY_HEADER.rst"]
templates_path = ["_templates"]
nitpicky = False
suppress_warnings: list[str] = []

# API reference: one page per public name (api/*.rst list them), members on the class's page.
autosummary_generate = True
autosummary_imported_members = True
autodoc_member_order = "bysource"
autodoc_typehints = "none"  # the numpydoc sections carry types with units
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_attributes_as_param_list = True
numpydoc_xref_param_type = False

# Tutorials: executed at every build (sphinx-gallery), figures kept. CILIA_DOCS_QUICK=1 (CI)
# asks each tutorial for its short settings; each tutorial states what they are.
os.environ.setdefault("MPLBACKEND", "Agg")
sphinx_gallery_conf = {
    "examples_dirs": ["tutorials"],
    "gallery_dirs": ["auto_tutorials"],
    "filename_pattern": r"/tutorial_",
    "ignore_pattern": r"/_",
    "within_subsection_order": "FileNameSortKey",
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "download_all_examples": False,
    "remove_config_comments": True,
    "show_memory": False,
    "plot_gallery": "True",
    "capture_repr": ("_repr_html_", "__repr__"),
    "matplotlib_animations": False,
    "reset_modules": ("matplotlib",),
}

# Concept pages draw their figures with the plot directive (code run at build time).
plot_include_source = False
plot_html_show_source_link = False
plot_html_show_formats = False
plot_formats = [("png", 110)]

html_theme = "pydata_sphinx_theme"
html_title = f"cilia {release}"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "navbar_align": "left",
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version"],
}
html_sidebars = {"index": []}
html_show_sourcelink = False
# The Rust crate's own reference (cargo doc), copied in by docs/build next to the Python one.
_rust = DOCS / "_build" / "rust-doc"
html_extra_path = [str(_rust)] if _rust.is_dir() else []

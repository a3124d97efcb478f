"""The documentation site as built by ``bash docs/build`` (CI builds it before pytest).

No broken internal link or missing image on any page, a page for every public name, every
tutorial executed with its figures, the Rust crate's reference linked in, and a few pages
rendered by a headless browser (math typeset, figures loaded). Set CILIA_REQUIRE_EXTRAS=1 (CI
does) to make a missing build a failure instead of a skip.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

ROOT = Path(__file__).resolve().parents[2]
SITE = ROOT / "docs" / "_build" / "html"
TUTORIALS = sorted((ROOT / "docs" / "tutorials").glob("tutorial_*.py"))

if not (SITE / "index.html").is_file():
    if os.environ.get("CILIA_REQUIRE_EXTRAS") == "1":
        pytest.fail(f"the documentation site is not built ({SITE}): run bash docs/build",
                    pytrace=False)  # fmt: skip
    pytest.skip("the documentation site is not built (bash docs/build)", allow_module_level=True)

sys.path.insert(0, str(ROOT / "docs" / "_ext"))
from cilia_api import documented_names  # noqa: E402


class Page(HTMLParser):
    """The links (anchors, stylesheets, scripts), images and element ids of one HTML page."""

    def __init__(self) -> None:
        super().__init__()
        self.links: list[str] = []
        self.images: list[str] = []
        self.ids: set[str] = set()

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "a" and a.get("href"):
            self.links.append(a["href"])
        if tag == "img" and a.get("src"):
            self.images.append(a["src"])
        if tag == "link" and a.get("href") and a.get("rel") == "stylesheet":
            self.links.append(a["href"])
        if tag == "script" and a.get("src"):
            self.links.append(a["src"])


def parse(path: Path) -> Page:
    page = Page()
    page.feed(path.read_text("utf-8"))
    return page


# The Python site's own pages (cargo doc's pages under rust/ are rustdoc's business; _static
# holds the theme's templates, not pages).
PAGES = sorted(
    p for p in SITE.rglob("*.html") if p.relative_to(SITE).parts[0] not in ("rust", "_static")
)


def test_the_site_has_its_sections():
    names = {p.relative_to(SITE).as_posix() for p in PAGES}
    for page in ("index.html", "cli.html", "api/index.html", "concepts/conventions.html",
                 "concepts/paper_corrections.html", "auto_tutorials/index.html"):  # fmt: skip
        assert page in names
    names_documented = sum(len(n) for n in documented_names().values())
    assert names_documented > 100
    assert len(PAGES) > names_documented  # a page per public name, and the rest


def test_no_broken_internal_link_image_or_anchor():
    parsed = {p: parse(p) for p in PAGES}
    broken = []
    for path, page in parsed.items():
        for ref in page.links + page.images:
            parts = urlsplit(ref)
            if parts.scheme or ref.startswith("//") or ref.startswith("mailto:"):
                continue  # external: not checked (CI has no internet)
            target = (path.parent / unquote(parts.path)).resolve() if parts.path else path
            if target.is_dir():
                target = target / "index.html"
            if not target.exists():
                broken.append(f"{path.relative_to(SITE)}: {ref}")
                continue
            anchored = parts.fragment and target.suffix == ".html" and target in parsed
            if anchored and unquote(parts.fragment) not in parsed[target].ids:
                broken.append(f"{path.relative_to(SITE)}: {ref} (no such anchor)")
    assert not broken, "\n".join(broken[:40])


def test_every_public_name_has_its_page():
    missing = [
        f"{module}.{name}"
        for module, names in documented_names().items()
        for name in names
        if not (SITE / "api" / "generated" / f"{module}.{name}.html").is_file()
    ]
    assert not missing, missing
    # A class's page documents its methods and properties.
    tracker = (SITE / "api" / "generated" / "cilia.vision.Tracker.html").read_text("utf-8")
    for member in ("update", "stream", "reset", "stats"):
        assert f'id="cilia.vision.Tracker.{member}"' in tracker
    assert 'id="cilia.TipLoop.area"' in (
        SITE / "api" / "generated" / "cilia.TipLoop.html"
    ).read_text("utf-8")
    # Units are on the page, as the docstrings give them.
    simulate = (SITE / "api" / "generated" / "cilia.simulate.html").read_text("utf-8")
    assert "[s]" in simulate


def test_every_tutorial_ran_and_kept_its_output():
    assert len(TUTORIALS) == 5
    for script in TUTORIALS:
        page = SITE / "auto_tutorials" / f"{script.stem}.html"
        text = page.read_text("utf-8")
        assert "Total running time of the script" in text, script.name
        assert "sphx-glr-script-out" in text, f"{script.name}: no printed output"
        images = [i for i in parse(page).images if "sphx_glr_" in i]
        assert images, f"{script.name}: no figure"
        for image in images:
            assert (page.parent / image).stat().st_size > 5_000, image


def test_the_rust_reference_is_linked_in():
    crate = SITE / "rust" / "cilia" / "index.html"
    assert crate.is_file()
    assert "TrackingController" in (SITE / "rust" / "cilia" / "all.html").read_text("utf-8")
    api = (SITE / "api" / "index.html").read_text("utf-8")
    assert "../rust/cilia/index.html" in api


def test_the_cli_page_lists_every_verb():
    from typer.main import get_command

    from cilia.cli import app

    text = (SITE / "cli.html").read_text("utf-8")
    for verb in get_command(app).commands:
        assert f"cilia {verb}" in text
        assert f'id="cli-{verb}"' in text


@pytest.mark.parametrize(
    ("page", "expected"),
    [
        ("index.html", "Where to start"),
        ("concepts/paper_corrections.html", "mjx-container"),  # MathJax typeset the equations
        ("auto_tutorials/tutorial_02_rod_plant.html", "100 fps camera"),
    ],
)
def test_headless_browser_renders(page, expected, tmp_path):
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("no chromium installed (the CI installs it from Debian)")
    args = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
            "--window-size=1200,2000", "--virtual-time-budget=5000"]  # fmt: skip
    url = (SITE / page).as_uri()
    dom = subprocess.run([*args, "--dump-dom", url], capture_output=True, text=True,
                         timeout=120, check=True)  # fmt: skip
    assert expected in dom.stdout
    if expected == "mjx-container":
        body = dom.stdout.split("<body", 1)[-1]
        assert not re.search(r"\\\(|\\\[", body), "raw TeX left on the page: MathJax did not run"
    shot = tmp_path / "page.png"
    subprocess.run([*args, f"--screenshot={shot}", url], capture_output=True, timeout=120,
                   check=True)  # fmt: skip
    assert shot.stat().st_size > 30_000

"""`cilia reproduce --quick` end to end: the report's files, figures and numbers (issue
acceptance), and the HTML itself (well-formed, every linked file present, and rendered by a
headless browser when one is installed)."""

from __future__ import annotations

import json
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest
from typer.testing import CliRunner

import cilia
from cilia.cli import app


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("study") / "report"
    r = CliRunner().invoke(app, ["reproduce", "--quick", "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "report:" in r.output
    return out


def test_report_files_and_figures_exist(report):
    assert (report / "index.html").stat().st_size > 100_000
    for name in ("fig1c", "fig1de", "fig3", "fig4", "fig5a", "fig5b_paper_continuous",
                 "fig5b_robust_sampled", "fig6", "robustness"):  # fmt: skip
        assert (report / "figures" / f"{name}.png").stat().st_size > 5_000, name
    for name in ("fig4", "fig5a", "fig6", "robustness"):
        assert (report / "figures" / f"{name}.svg").exists()
    for table in ("identified_ratios", "control", "matched", "robustness", "conditions"):
        assert (report / "tables" / f"{table}.csv").exists()
        rows = json.loads((report / "tables" / f"{table}.json").read_text())
        assert rows, table
    assert "stiffness" in (report / "identified_params.toml").read_text()
    assert not list(report.parent.glob(".report.*")), "staging folder left behind"


def test_numbers_meet_the_acceptance(report):
    res = json.loads((report / "results.json").read_text())
    control = res["control"]
    # Matched plant: the paper's law reaches >= 95% of the desired area everywhere.
    assert control["matched_paper_continuous_min_area_fraction"] >= 0.95
    # On the true cilium the open loop reaches far less, the closed loop beats it.
    cmp = control["open_vs_robust_at_f0"]
    assert abs(cmp["open_area_fraction"]) < 0.5
    assert abs(cmp["robust_area_fraction"] - 1.0) < abs(cmp["open_area_fraction"] - 1.0)
    assert cmp["robust_rms_error_m"] < 0.2 * cmp["open_rms_error_m"]
    # Where the paper's law fails on the mismatched cilium, the report says so plainly.
    failures = [s["text"] for s in control["statements"] if s["kind"] == "failure"]
    assert any(t.startswith("paper (continuous)") for t in failures)
    # The measurement and identification are accurate against the truth.
    assert max(res["measurement"]["curvature_rms_error_fraction_of_range"]) < 0.03
    assert abs(res["measurement"]["sync_error_s"]) < 0.04
    assert max(res["identification"]["stiffness_ratio_error"]) < 0.05
    assert res["paper_formulation"]["condition_number"] > 100
    robust = {r["scheme"]: r for r in res["robustness"]}
    assert robust["robust (1 kHz)"]["area_fraction_median"] > 0.8


def test_rod_section_compares_each_law_on_each_plant(report):
    # The quick rod study runs one frequency: every law on every plant, with the numbers that
    # tell them apart (the robust law tracks all three; the paper's sampled law loses the loop
    # on the perturbed model and stops there with the saturation error; the open loop sweeps
    # the other way round on every plant).
    rod = json.loads((report / "results.json").read_text())["rod"]
    rows = {(r["law"], r["plant"]): r for r in rod["comparison"]}
    laws, plants = ("open loop", "paper", "robust"), ("model", "perturbed model", "rod")
    assert set(rows) == {(law, plant) for law in laws for plant in plants}
    for plant in plants:
        assert 0.95 <= rows[("robust", plant)]["area_fraction"] <= 1.1, plant
        assert rows[("robust", plant)]["rms_error_fraction_of_size"] < 0.05, plant
        assert rows[("open loop", plant)]["area_fraction"] < 0, plant
    assert abs(rows[("robust", "model")]["area_fraction"] - 1) < 0.01
    assert "saturated" in rows[("paper", "perturbed model")]["error"]
    assert rows[("paper", "model")]["area_fraction"] < 0.5  # sampled at 1 kHz (DESIGN.md §6)
    ratio = rod["loop_over_open_loop_per_frequency"]["1.0"]
    assert ratio == pytest.approx(-1 / rows[("open loop", "rod")]["area_fraction"], rel=1e-9)
    assert (report / "figures" / "rod_comparison.png").stat().st_size > 5_000
    rod_model = cilia.CiliumParams.load(report / "rod_identified_params.toml")
    assert rod_model.damping_model == "full_drag"


def test_yield_section_has_every_law_at_every_spread(report):
    # The quick study's sweep: 12 plants per spread of the default cilium, on a local cluster.
    points = json.loads((report / "results.json").read_text())["yield"]
    by = {(p["law"], p["spread"]): p for p in points}
    laws, spreads = ("open_loop", "paper", "robust"), (0.05, 0.1, 0.2, 0.3)
    assert set(by) == {(law, s) for law in laws for s in spreads}
    for p in points:
        assert p["plants"] == 12
        assert p["ci95"][0] <= p["yield"] <= p["ci95"][1]
    # The robust law holds the ±5% population; the paper's law sampled at 1 kHz holds none.
    assert by[("robust", 0.05)]["yield"] == 1.0
    assert all(by[("paper", s)]["yield"] == 0.0 for s in spreads)
    assert by[("robust", 0.3)]["yield"] <= by[("robust", 0.05)]["yield"]
    assert (report / "figures" / "population_yield.png").stat().st_size > 5_000
    assert (report / "tables" / "population_yield.csv").exists()


class _Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.files: list[str] = []
        self.images = 0
        self.stack: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag not in ("img", "meta", "br"):
            self.stack.append(tag)
        if tag == "img":
            self.images += 1
            assert a["src"].startswith("data:image/png;base64,")
            self.files.append(a["data-file"])
        if tag == "a" and not a["href"].startswith("#"):
            self.files.append(a["href"])

    def handle_endtag(self, tag):
        assert self.stack, f"unbalanced </{tag}>"
        assert self.stack[-1] == tag, f"unbalanced </{tag}>"
        self.stack.pop()


def test_html_is_well_formed_and_every_file_it_names_exists(report):
    parser = _Links()
    parser.feed((report / "index.html").read_text("utf-8"))
    assert not parser.stack, f"unclosed tags {parser.stack}"
    assert parser.images >= 9
    for f in parser.files:
        assert (report / f).exists(), f


def test_headless_browser_renders_the_report(report, tmp_path):
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("no chromium installed (the CI installs it from Debian)")
    shot = tmp_path / "page.png"
    args = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
            "--window-size=1200,3000"]  # fmt: skip
    dom = subprocess.run(
        [*args, "--dump-dom", (report / "index.html").as_uri()],
        capture_output=True, text=True, timeout=120, check=True,
    )  # fmt: skip
    assert "Robustness to plant-model mismatch" in dom.stdout
    assert dom.stdout.count("<img") >= 9
    subprocess.run(
        [*args, f"--screenshot={shot}", (report / "index.html").as_uri()],
        capture_output=True, timeout=120, check=True,
    )  # fmt: skip
    assert shot.stat().st_size > 20_000

"""The README's quickstart runs and says what it prints."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[2] / "README.md"


def test_quickstart_runs_and_its_comments_are_true(capsys):
    code = re.search(r"```python\n(.*?)```", README.read_text("utf-8"), re.S).group(1)
    namespace: dict = {}
    exec(compile(code, "README quickstart", "exec"), namespace)
    run, open_loop, loop = namespace["run"], namespace["open_loop"], namespace["loop"]
    assert run.metrics.area_ratio == pytest.approx(1.0, abs=1e-3)
    assert run.metrics.tracking_rms < 1e-6
    assert open_loop.metrics.swept_area / loop.area == pytest.approx(0.16, abs=0.01)

"""A self-contained HTML report with its figures (PNG + SVG) and tables (CSV + JSON).

The report is written as a cilia output folder (:func:`cilia._io.write_folder`): every file is
staged and renamed into place, ``index.html`` last; an earlier report there is replaced as a
whole (only the files it wrote), anything else in the folder is left alone, and a non-empty
folder that is not a cilia output is refused.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

from cilia._io import check_output_folder, write_folder

matplotlib.use("Agg")
import matplotlib.pyplot as plt

_STYLE = """
body { font-family: system-ui, -apple-system, Segoe UI, sans-serif; margin: 2rem auto;
       max-width: 70rem; padding: 0 1rem; color: #1b1b1b; line-height: 1.45; }
h1 { font-size: 1.7rem; }
h2 { font-size: 1.3rem; margin-top: 2.2rem; border-bottom: 1px solid #ddd; }
figure { margin: 1.2rem 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.9rem; color: #444; }
table { border-collapse: collapse; font-size: 0.85rem; margin: 0.8rem 0; }
th, td { border: 1px solid #ccc; padding: 0.25rem 0.5rem; text-align: right; }
th { background: #f3f3f3; } td.text { text-align: left; }
.note { padding: 0.6rem 0.9rem; border-left: 4px solid #2b7; background: #f2fbf6; margin: 1rem 0; }
.warning { border-left-color: #d80; background: #fff8ec; }
.failure { border-left-color: #c22; background: #fdf0f0; }
code { background: #f4f4f4; padding: 0 0.2rem; }
"""


def _fmt(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "—"
        a = abs(v)
        if a != 0 and (a < 1e-3 or a >= 1e5):
            return f"{v:.3e}"
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return " / ".join(_fmt(x) for x in v)
    return str(v)


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if hasattr(v, "item"):  # numpy scalars
        return _jsonable(v.item())
    return v


@dataclass
class Report:
    """Collects sections, figures and tables, then writes them all at once."""

    title: str
    parts: list[str] = field(default_factory=list)
    files: dict[str, bytes] = field(default_factory=dict)
    data: dict[str, Any] = field(default_factory=dict)

    def heading(self, text: str) -> None:
        """A section heading."""
        self.parts.append(f"<h2>{html.escape(text)}</h2>")

    def paragraph(self, text: str) -> None:
        """A paragraph of plain text (escaped)."""
        self.parts.append(f"<p>{html.escape(text)}</p>")

    def note(self, text: str, kind: str = "note") -> None:
        """A highlighted box: ``kind`` is ``'note'``, ``'warning'`` or ``'failure'``."""
        if kind not in ("note", "warning", "failure"):
            raise ValueError(f"kind must be 'note', 'warning' or 'failure', not {kind!r}")
        cls = "note" if kind == "note" else f"note {kind}"
        self.parts.append(f'<div class="{cls}">{html.escape(text)}</div>')

    def figure(self, name: str, fig, caption: str) -> None:
        """Saves ``fig`` as ``figures/NAME.png`` and ``.svg`` and embeds the PNG."""
        png = io.BytesIO()
        fig.savefig(png, format="png", dpi=130, bbox_inches="tight")
        svg = io.BytesIO()
        fig.savefig(svg, format="svg", bbox_inches="tight")
        plt.close(fig)
        self.files[f"figures/{name}.png"] = png.getvalue()
        self.files[f"figures/{name}.svg"] = svg.getvalue()
        b64 = base64.b64encode(png.getvalue()).decode("ascii")
        self.parts.append(
            f'<figure id="fig-{html.escape(name)}"><img alt="{html.escape(caption)}" '
            f'src="data:image/png;base64,{b64}" data-file="figures/{html.escape(name)}.png">'
            f"<figcaption>{html.escape(caption)} "
            f'(<a href="figures/{html.escape(name)}.png">PNG</a>, '
            f'<a href="figures/{html.escape(name)}.svg">SVG</a>)</figcaption></figure>'
        )

    def attach_image(self, name: str, path: str | Path, caption: str) -> None:
        """Embeds a PNG written by another module (kept as ``figures/NAME.png``)."""
        data = Path(path).read_bytes()
        self.files[f"figures/{name}.png"] = data
        b64 = base64.b64encode(data).decode("ascii")
        self.parts.append(
            f'<figure id="fig-{html.escape(name)}"><img alt="{html.escape(caption)}" '
            f'src="data:image/png;base64,{b64}" data-file="figures/{html.escape(name)}.png">'
            f"<figcaption>{html.escape(caption)} "
            f'(<a href="figures/{html.escape(name)}.png">PNG</a>)</figcaption></figure>'
        )

    def table(
        self,
        name: str,
        rows: Sequence[dict[str, Any]],
        caption: str,
        columns: Sequence[str] | None = None,
    ) -> None:
        """Writes ``tables/NAME.csv`` and ``.json`` and shows the table."""
        rows = [_jsonable(dict(r)) for r in rows]
        cols = list(columns) if columns else list(dict.fromkeys(k for r in rows for k in r))
        buf = io.StringIO()
        writer = csv.writer(buf)
        writer.writerow(cols)
        for r in rows:
            writer.writerow(
                [
                    ";".join(map(str, r.get(c))) if isinstance(r.get(c), list) else r.get(c, "")
                    for c in cols
                ]
            )
        self.files[f"tables/{name}.csv"] = buf.getvalue().encode("utf-8")
        self.files[f"tables/{name}.json"] = json.dumps(rows, indent=2).encode("utf-8")
        self.data[name] = rows
        head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
        body = []
        for r in rows:
            cells = []
            for c in cols:
                v = r.get(c)
                cls = ' class="text"' if isinstance(v, str) else ""
                cells.append(f"<td{cls}>{html.escape(_fmt(v))}</td>")
            body.append("<tr>" + "".join(cells) + "</tr>")
        self.parts.append(
            f'<p><b>{html.escape(caption)}</b> (<a href="tables/{html.escape(name)}.csv">CSV</a>, '
            f'<a href="tables/{html.escape(name)}.json">JSON</a>)</p>'
            f'<table id="table-{html.escape(name)}"><thead><tr>{head}</tr></thead>'
            f"<tbody>{''.join(body)}</tbody></table>"
        )

    def attach(self, name: str, content: bytes) -> None:
        """Adds a file to the report folder (e.g. identified parameters)."""
        self.files[name] = content

    def html(self) -> str:
        """The whole page."""
        return (
            '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f"<title>{html.escape(self.title)}</title><style>{_STYLE}</style></head><body>"
            f"<h1>{html.escape(self.title)}</h1>" + "\n".join(self.parts) + "</body></html>\n"
        )

    def write(self, out: str | Path, summary: dict[str, Any] | None = None) -> Path:
        """Writes ``index.html``, the figures, tables and ``results.json`` into ``out``.

        Raises
        ------
        cilia._io.OutputError
            ``out`` is a file, or a non-empty folder that is not an earlier cilia output.
        """
        results = {"tables": self.data, **(_jsonable(summary) if summary else {})}
        files = dict(self.files)
        files["results.json"] = json.dumps(results, indent=2).encode("utf-8")
        files["index.html"] = self.html().encode("utf-8")
        target = write_folder(out, files, kind="report")
        return target / "index.html"

    @staticmethod
    def check(out: str | Path) -> None:
        """Raises :class:`cilia._io.OutputError` now if :meth:`write` would refuse ``out``."""
        check_output_folder(out)

"""Command line for population sweeps: ``cilia sweep SPEC.toml -o RESULTS``.

Runs on a local Dask cluster (one worker per core) unless ``--scheduler ADDRESS`` names a
running one; prints the dashboard's address, shows progress, writes one Parquet file per chunk
as it completes and resumes a folder that already has some. Exit code 0 when every chunk is in
(the summary is written), 3 when ``--max-chunks`` or an interruption left some for a rerun.
"""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

__all__ = ["app", "sweep"]

app = typer.Typer()
console = Console()


@app.command()
def sweep(
    spec: Path = typer.Argument(..., help="The sweep (TOML; see examples/sweep.toml)."),
    output: Path = typer.Option(..., "--output", "-o", help="Results folder (new, or resumed)."),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="Address of a running Dask scheduler (tcp://host:8786)."
    ),
    workers: int | None = typer.Option(
        None, "--workers", min=1, help="Local cluster worker processes (default: one per core)."
    ),
    max_chunks: int | None = typer.Option(
        None, "--max-chunks", min=1, help="Compute at most this many missing chunks now."
    ),
) -> None:
    """A manufacturing-yield sweep on Dask: yield curves and sensitivities in summary.html."""
    from cilia.population import SweepSpec
    from cilia.population import sweep as run

    if not spec.is_file():
        raise typer.BadParameter(f"{str(spec)!r} is not a file", param_hint="SPEC")
    s = SweepSpec.load(spec)
    console.print(
        f"{s.runs} runs: {s.plants} plants x {len(s.spreads)} spreads x {len(s.laws)} laws x "
        f"{len(s.frequencies)} frequencies x {len(s.loop_sizes)} loop sizes, in chunks of "
        f"{s.chunk} plants"
    )
    result = run(
        s, output, scheduler=scheduler, workers=workers, max_chunks=max_chunks, progress=True
    )
    console.print(
        f"{result.computed} chunks computed, {result.skipped} already there, "
        f"{result.remaining} remaining ({result.seconds:.1f} s)"
    )
    if result.summary is not None:
        console.print(f"summary: [bold]{result.summary}[/]")
    if not result.complete:
        console.print("[yellow]partial:[/] rerun the same command to compute the rest")
        raise typer.Exit(3)

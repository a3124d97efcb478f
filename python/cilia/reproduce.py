"""``cilia reproduce``: the paper's study end to end, written up as a report.

Default (a synthetic experiment from the shipped default cilium, so that every number can be
checked against a known truth):

1. a *true* cilium that differs from the nominal default (manufacturing variability: stiffness
   off by +25% / −15%, area factors by −15% / +15%, 20% more drag, and the full coupled drag
   matrix as its damping; :func:`true_cilium`) is driven by the paper's trapezoid and
   *filmed*: a rendered 640×480 video of six 8-s cycles at 25 fps with the valves' clicks in
   its audio track;
2. the video is measured (:mod:`cilia.video`), synchronised to the valves by the clicks
   (:mod:`cilia.sync`), folded (:mod:`cilia.fold`) and a model identified
   (:mod:`cilia.identify`, the pressure-regression formulation, areas from the nominal design);
3. the true cilium is controlled with the identified model, tracking the design loop, against
   the open-loop trapezoid, at 0.1–1 cycle/s and for the 10% larger loop;
4. the same on a matched plant (the nominal cilium controlled with its own model): the paper's
   simulation setting;
5. a robustness study over plant–model mismatch, the coupled-drag plant and valve lag.

With ``video=`` and ``config=`` the same study runs on a lab's own recording: the prior
parameters (lengths, masses, inertias, pressure limits) come from the config, and the control
studies run on the identified model (there is no truth to compare with).

Every stage is also a function here and a command of the CLI (``extract``, ``fold``,
``identify``, ``track``, ``robustness``).
"""

from __future__ import annotations

import json
import math
import tempfile
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cilia import experiments as ex
from cilia import figures_paper, gains
from cilia._io import check_outputs
from cilia.params import CiliumParams
from cilia.report import Report
from cilia.simulation import TipLoop, Trapezoid

__all__ = ["StudySettings", "reproduce", "true_cilium"]


@dataclass(frozen=True)
class StudySettings:
    """What the study runs; :meth:`quick` is a smaller study for tests and a first look.

    Parameters
    ----------
    video_cycles : int, optional
        Trapezoid cycles filmed in the synthetic experiment. Default 6.
    video_size : tuple of int, optional
        The synthetic video's ``(width, height)`` in pixels. Default ``(640, 480)``.
    fps : float, optional [frames/s]
        The synthetic video's frame rate. Default 25.
    period : float, optional [s]
        Period of the filmed trapezoid (also the period the recording is synchronised, folded
        and identified with). Default 8.
    lead_in : float, optional [s]
        Time the synthetic cilium rests before the valves start. Default 1.
    frequencies : tuple of float, optional [Hz]
        Frequencies of the control study (:func:`cilia.experiments.frequency_sweep`). Default
        ``(0.1, 0.25, 0.5, 0.75, 1.0)``.
    area_ratios : tuple of float, optional [-]
        Desired loop areas over the design loop's. Default ``(1.0, 1.1)``.
    sweep_cycles : float, optional [-]
        Cycles per run of the control study. Default 4.
    spreads : tuple of float, optional [-]
        Relative parameter spreads of the robustness study
        (:func:`cilia.experiments.robustness_study`). Default ``(0.1, 0.2, 0.3)``.
    robustness_samples : int, optional
        Plants per spread of the robustness study. Default 24.
    robustness_cycles : float, optional [-]
        Cycles per run of the robustness study. Default 3.
    valve_time_constants : tuple of float, optional [s]
        Valve lags of the robustness study's extra cases. Default ``(0.01, 0.03)``.
    seed : int, optional
        Seed of the video's rendering and of the yield sweep; the robustness study uses
        ``seed + 1``. Default 0.
    name : str, optional
        The settings' name in the report. Default ``"full"``.
    rod : str, RodStudySettings or None, optional
        The Cosserat-rod study: ``"default"`` (the default), ``"quick"``, explicit settings,
        or ``None`` to leave it out (see :meth:`rod_settings`).
    yield_plants : int, optional
        Plants per spread of the manufacturing-yield sweep; 0 leaves it out. Default 200.
    yield_spreads : tuple of float, optional [-]
        Relative spreads of the yield sweep. Default ``(0.05, 0.1, 0.2, 0.3)``.
    yield_cycles : float, optional [-]
        Cycles per run of the yield sweep. Default 4.
    yield_workers : int or None, optional
        Worker processes of the yield sweep's local Dask cluster. Default ``None``: one per
        core.
    """

    video_cycles: int = 6
    video_size: tuple[int, int] = (640, 480)
    fps: float = 25.0
    period: float = 8.0
    lead_in: float = 1.0
    frequencies: tuple[float, ...] = (0.1, 0.25, 0.5, 0.75, 1.0)
    area_ratios: tuple[float, ...] = (1.0, 1.1)
    sweep_cycles: float = 4.0
    spreads: tuple[float, ...] = (0.1, 0.2, 0.3)
    robustness_samples: int = 24
    robustness_cycles: float = 3.0
    valve_time_constants: tuple[float, ...] = (0.01, 0.03)
    seed: int = 0
    name: str = "full"
    rod: Any = "default"
    yield_plants: int = 200
    yield_spreads: tuple[float, ...] = (0.05, 0.1, 0.2, 0.3)
    yield_cycles: float = 4.0
    yield_workers: int | None = None

    @classmethod
    def quick(cls) -> StudySettings:
        """Three filmed cycles, three frequencies, one spread of 8 plants.

        Returns
        -------
        StudySettings
            Also shorter runs, one valve lag, the quick rod study and a 12-plant yield sweep;
            named ``"quick"``.
        """
        return cls(
            video_cycles=3,
            frequencies=(0.1, 0.5, 1.0),
            sweep_cycles=3.0,
            spreads=(0.2,),
            robustness_samples=8,
            robustness_cycles=2.0,
            valve_time_constants=(0.02,),
            name="quick",
            rod="quick",
            yield_plants=12,
            yield_cycles=2.0,
        )

    def yield_spec(self, base: CiliumParams):
        """The manufacturing-yield sweep of the report.

        Parameters
        ----------
        base : CiliumParams
            The cilium the population scatters around.

        Returns
        -------
        SweepSpec or None
            The sweep (in chunks of half the plants); ``None`` when :attr:`yield_plants` is 0
            or less.
        """
        from cilia.population import SweepSpec

        if self.yield_plants <= 0:
            return None
        return SweepSpec(
            base=base,
            spreads=self.yield_spreads,
            plants=self.yield_plants,
            chunk=max(1, -(-self.yield_plants // 2)),
            cycles=self.yield_cycles,
            seed=self.seed,
            name=f"{base.name or 'the cilium'}, {self.name} study",
        )

    def rod_settings(self):
        """The rod study's settings, from :attr:`rod`.

        Returns
        -------
        RodStudySettings or None
            ``None`` to leave the rod study out.

        Raises
        ------
        ValueError
            :attr:`rod` is not ``None``, ``"default"``, ``"quick"`` or a
            :class:`~cilia.rod_study.RodStudySettings`.
        """
        from cilia.rod_study import RodStudySettings

        if self.rod is None or isinstance(self.rod, RodStudySettings):
            return self.rod
        if self.rod == "quick":
            return RodStudySettings.quick()
        if self.rod == "default":
            return RodStudySettings()
        raise ValueError(
            f"rod must be None, 'default', 'quick' or RodStudySettings, got {self.rod!r}"
        )


def true_cilium(nominal: CiliumParams) -> CiliumParams:
    """The default study's "real" cilium: the nominal one off by manufacturing variability.

    Its damping is the full coupled drag matrix, which the paper's diagonal model cannot
    represent.

    Parameters
    ----------
    nominal : CiliumParams
        The nominal (design) cilium.

    Returns
    -------
    CiliumParams
        ``nominal`` with stiffness ×1.25 / ×0.85, area factors ×0.85 / ×1.15 (segments 1 / 2),
        a drag coefficient ×1.2 and ``damping_model="full_drag"``, named
        ``"true cilium (synthetic)"``.
    """
    return nominal.scaled(stiffness=(1.25, 0.85), area=(0.85, 1.15), drag_coefficient=1.2).replace(
        damping_model="full_drag", name="true cilium (synthetic)"
    )


@dataclass
class _Stages:
    """A progress display over the study's stages (rich), or silence."""

    show: bool
    names: list[str]
    times: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._progress = None
        if self.show:
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self._progress = Progress(
                TextColumn("{task.description:<40}"), BarColumn(), TimeElapsedColumn()
            )
            self._task = self._progress.add_task("cilia reproduce", total=len(self.names))
            self._progress.start()

    def run(self, name: str, fn: Callable[[], Any]) -> Any:
        if self._progress is not None:
            self._progress.update(self._task, description=name)
        start = time.perf_counter()
        try:
            return fn()
        finally:
            self.times[name] = time.perf_counter() - start
            if self._progress is not None:
                self._progress.advance(self._task)

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()


def _film(true: CiliumParams, settings: StudySettings, folder: Path):
    """Simulates the true cilium under the trapezoid and renders the video with clicks."""
    from cilia import render
    from cilia.simulation import simulate

    # The valves drive (and click) only during the filmed cycles; the cilium rests before.
    wave = Trapezoid(period=settings.period, delay=settings.lead_in, cycles=settings.video_cycles)
    duration = settings.lead_in + settings.video_cycles * settings.period
    frame = 1.0 / settings.fps
    run = simulate(true, duration=duration, pressure=wave, record_period=frame, dt=5e-5)
    scene = render.Scene(size=settings.video_size, lengths=true.length)
    video = render.render_video(
        folder / "experiment.mp4",
        run.q,
        fps=settings.fps,
        scene=scene,
        schedule=wave,
        audio="mux",
        seed=settings.seed,
    )
    return run, video, wave


def _measure(video_path: Path, prior: CiliumParams, folder: Path, diameter: float = 1e-3):
    from cilia import video

    return video.extract(
        video_path,
        folder / "curvatures.csv",
        lengths=prior.length,
        diameter=diameter,
        progress=False,
    )


def _synchronise(video_path: Path, extraction, period: float):
    from cilia import sync

    samples, rate = sync.read_audio(video_path)
    clicks = sync.detect_clicks(samples, rate)
    return sync.fit_offset(
        clicks,
        Trapezoid(period=period),
        curvature_times=extraction.time,
        curvatures=extraction.q,
    )


def _identify(extraction, offset: float, prior: CiliumParams, settings: StudySettings):
    from cilia import identify

    wave = Trapezoid(period=settings.period, delay=offset)
    good = np.all(np.isfinite(extraction.q), axis=1)
    data = identify.identification_data(
        extraction.time[good],
        extraction.q[good],
        wave,
        derivatives="fold",
        period=settings.period,
        t0=offset,
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        report = identify.identify(data, prior, formulation="ratio", name="identified cilium")
    # The paper's formulation is expected to misbehave here (DESIGN.md §7); its warnings are
    # reported with it, not as problems of the model the study uses.
    with warnings.catch_warnings(record=True) as caught_paper:
        warnings.simplefilter("always")
        paper = identify.identify(data, prior, formulation="paper", validate=False)
    return report, paper, [str(w.message) for w in caught], [str(w.message) for w in caught_paper]


def _ratios(p: CiliumParams) -> dict[str, float]:
    out = {}
    for i in range(2):
        out[f"k{i + 1}/a{i + 1}"] = p.stiffness[i] / p.area[i]
        for j, name in enumerate(("d0", "d2", "d4")):
            out[f"{name}_{i + 1}/a{i + 1}"] = p.damping[i][j] / p.area[i]
    return out


def _damping_function_error(identified: CiliumParams, truth: CiliumParams, q_range) -> list[float]:
    """Largest relative error of ``d_i(q)/a_i`` over the measured range, against the truth's
    diagonal damping (for a full-drag truth: the diagonal of its drag matrix)."""
    from cilia.model import Cilium

    errs = []
    for i in range(2):
        q = np.linspace(q_range[i][0], q_range[i][1], 50)
        qs = np.zeros((50, 2))
        qs[:, i] = q
        want = Cilium(truth).damping_matrix(qs)[:, i, i] / truth.area[i]
        d = identified.damping[i]
        got = (d[0] + d[1] * q**2 + d[2] * q**4) / identified.area[i]
        errs.append(float(np.max(np.abs(got - want) / np.abs(want))))
    return errs


def reproduce(
    output: str | Path = "cilia-report",
    *,
    settings: StudySettings | None = None,
    video: str | Path | None = None,
    config: str | Path | CiliumParams | None = None,
    progress: bool = True,
) -> Path:
    """Runs the study and writes the report; returns the path of ``index.html``.

    Parameters
    ----------
    output : path
        Report folder: new, empty, or an earlier cilia report (of which only the files it
        wrote are replaced, each atomically, once the study is complete). Anything else is
        refused before the study starts (:func:`cilia._io.check_output_folder`).
    settings : StudySettings, optional
        Default: the full study; ``StudySettings.quick()`` for a smaller one.
    video : path, optional
        A lab's own recording (trapezoidal drive with audible valves); default: a synthetic
        experiment filmed from a known "true" cilium.
    config : path or CiliumParams, optional
        Prior parameters (known lengths, masses, inertias, pressure limits; nominal areas).
        Default: the shipped default cilium.
    progress : bool, optional
        Show a progress display over the stages. Default ``True``.

    Returns
    -------
    pathlib.Path
        The report's ``index.html``.

    Raises
    ------
    ValueError
        ``video`` is not a file, ``config`` cannot be read, or ``output`` is refused
        (:class:`cilia._io.OutputError`, a ``ValueError``).
    RuntimeError
        Identification gave no usable model.
    """
    settings = settings or StudySettings()
    if isinstance(config, CiliumParams):
        prior = config
    elif config is not None:
        prior = CiliumParams.load(config)
    else:
        prior = CiliumParams.default()
    if video is not None and not Path(video).is_file():
        raise ValueError(f"video {video} is not a file")
    # Refuse a bad output folder now, not after minutes of study.
    Report.check(output)
    check_outputs(
        {"output": output},
        {"video": video, "config": config if not isinstance(config, CiliumParams) else None},
        folders=("output",),
    )
    synthetic = video is None
    names = (["film the true cilium"] if synthetic else []) + [
        "extract curvatures",
        "synchronise to the valve clicks",
        "fold and identify",
        "control the cilium",
        "matched plant (paper's setting)",
        "robustness study",
        *(["the Cosserat-rod cilium"] if settings.rod_settings() is not None else []),
        *(["manufacturing yield (Dask)"] if settings.yield_plants > 0 else []),
        "write the report",
    ]
    stages = _Stages(progress, names)
    rep = Report("cilia: model-based control of an artificial cilium")
    summary: dict[str, Any] = {"settings": settings.name, "synthetic": synthetic}
    try:
        with tempfile.TemporaryDirectory(prefix="cilia-reproduce-") as tmp:
            folder = Path(tmp)
            truth = true_cilium(prior) if synthetic else None
            if synthetic:
                _, filmed, _ = stages.run(
                    "film the true cilium", lambda: _film(truth, settings, folder)
                )
                video_path = filmed.path
            else:
                video_path = Path(video)
            extraction = stages.run(
                "extract curvatures", lambda: _measure(video_path, prior, folder)
            )
            sync = stages.run(
                "synchronise to the valve clicks",
                lambda: _synchronise(video_path, extraction, settings.period),
            )
            ident, paper_ident, ident_warnings, paper_warnings = stages.run(
                "fold and identify", lambda: _identify(extraction, sync.offset, prior, settings)
            )
            model = ident.params
            if model is None:
                raise RuntimeError(
                    "identification gave no usable model: " + "; ".join(ident.problems)
                )
            plant = truth if synthetic else model
            control = stages.run("control the cilium", lambda: _control(plant, model, settings))
            # The paper's setting: a cilium controlled with its own model (the nominal design
            # for the synthetic study; for a lab's recording, the identified model).
            design = prior if synthetic else model
            f0 = settings.frequencies[0]
            matched = stages.run(
                "matched plant (paper's setting)", lambda: _control(design, design, settings)
            )
            convergence = ex.run_case(
                design, design, ex.PAPER_CONTINUOUS, f0, cycles=1.0, start=(150.0, 60.0)
            )
            robust = stages.run(
                "robustness study",
                lambda: ex.robustness_study(
                    model,
                    spreads=settings.spreads,
                    samples=settings.robustness_samples,
                    frequency=0.5,
                    cycles=settings.robustness_cycles,
                    valve_time_constants=settings.valve_time_constants,
                    seed=settings.seed + 1,
                ),
            )
            rod_settings = settings.rod_settings()
            rod = None
            if rod_settings is not None:
                rod = stages.run("the Cosserat-rod cilium", lambda: _rod(rod_settings))
            population = None
            if settings.yield_plants > 0:
                population = stages.run(
                    "manufacturing yield (Dask)",
                    lambda: _yield(settings, design, folder / "yield"),
                )
            context = dict(
                rod=rod,
                population=population,
                settings=settings,
                prior=prior,
                truth=truth,
                extraction=extraction,
                sync=sync,
                ident=ident,
                paper_ident=paper_ident,
                ident_warnings=ident_warnings,
                paper_warnings=paper_warnings,
                model=model,
                control=control,
                matched=matched,
                robust=robust,
                convergence=convergence,
                synthetic=synthetic,
                filmed=filmed if synthetic else None,
                folder=folder,
            )
            index = stages.run(
                "write the report", lambda: _write(rep, output, summary, stages, **context)
            )
    finally:
        stages.close()
    return index


def _yield(settings: StudySettings, base: CiliumParams, folder: Path):
    """The yield sweep's ``(spec, rows, run)``, or the reason it could not run (the sweep
    extra missing)."""
    try:
        import distributed  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError:
        return "Dask or PyArrow is not installed: pip install 'cilia[sweep]' adds this section"
    from cilia.population import load_results, sweep

    spec = settings.yield_spec(base)
    run = sweep(spec, folder, workers=settings.yield_workers, summary=False)
    return spec, load_results(folder), run


def _rod(settings):
    """The rod study, or the reason it could not run (PyElastica missing)."""
    from cilia.rod_study import rod_study

    try:
        import elastica  # noqa: F401
    except ImportError:
        return "PyElastica is not installed: pip install 'cilia[rod]' adds this section"
    return rod_study(settings)


def _control(plant: CiliumParams, model: CiliumParams, settings: StudySettings) -> list[ex.Case]:
    return ex.frequency_sweep(
        plant,
        model,
        frequencies=settings.frequencies,
        area_ratios=settings.area_ratios,
        cycles=settings.sweep_cycles,
    )


def _by(cases: list[ex.Case], scheme: str, frequency: float, ratio: float = 1.0) -> ex.Case:
    for c in cases:
        if c.scheme == scheme and c.frequency == frequency and c.area_ratio == ratio:
            return c
    raise KeyError((scheme, frequency, ratio))


def _fraction(case: ex.Case) -> float | None:
    return None if case.metrics is None else case.metrics.swept_area / case.desired_area


def _write(rep: Report, output, summary: dict[str, Any], stages: _Stages, **c) -> Path:
    from cilia import figures_identify, figures_video

    settings: StudySettings = c["settings"]
    model: CiliumParams = c["model"]
    truth: CiliumParams | None = c["truth"]
    folder: Path = c["folder"]
    ident = c["ident"]

    rep.paragraph(
        "This report reproduces Milana et al., 'Model-Based Control Can Improve the Performance "
        "of Artificial Cilia': a cilium's curvatures are measured from video, a dynamic model "
        "is identified, and a model-based controller makes the tip trace the design loop at "
        "any frequency. It also measures what the paper motivates but does not test: how the "
        "controller copes with a cilium that differs from its model."
    )
    if c["synthetic"]:
        rep.note(
            "Synthetic experiment: the 'true' cilium is the shipped default cilium with its "
            "stiffness off by +25% / -15%, its area factors by -15% / +15%, 20% more drag, and "
            "the full coupled drag matrix as its damping. Its video was rendered and then "
            "measured like a real recording, so every identified number has a known truth."
        )

    # --- measurement -------------------------------------------------------------------------
    rep.heading("1. Measurement (paper Sec. II-B, Fig. 1)")
    ext = c["extraction"]
    sync = c["sync"]
    s = ext.summary
    rep.paragraph(
        f"{s.frames} frames measured, {s.failed} without a valid measurement. The valve clicks "
        f"place the pressure schedule at t0 = {sync.offset:.4f} s "
        f"(RMS click residual {sync.rms_residual * 1e3:.2f} ms"
        + (", half-period ambiguity resolved from the curvatures" if sync.ambiguous else "")
        + ")."
    )
    meas = {"frames": s.frames, "failed_frames": s.failed, "sync_offset_s": sync.offset}
    if c["synthetic"]:
        filmed = c["filmed"]
        err = ext.q - filmed.q
        rng = np.ptp(filmed.q, axis=0)
        rel = np.sqrt(np.nanmean(err**2, axis=0)) / rng
        meas["curvature_rms_error_fraction_of_range"] = rel.tolist()
        meas["sync_error_s"] = sync.offset - settings.lead_in
        rep.paragraph(
            f"Against the truth: RMS curvature error {100 * rel[0]:.2f}% / {100 * rel[1]:.2f}% "
            f"of each segment's range; sync error {1e3 * (sync.offset - settings.lead_in):.2f} ms."
        )
    summary["measurement"] = meas
    schedule = sync.schedule
    figs = folder / "figs"
    figs.mkdir(exist_ok=True)
    figures_video.plot_curvatures(ext, figs / "fig1c.png", schedule=schedule)
    rep.attach_image("fig1c", figs / "fig1c.png", "Fig. 1C: measured curvatures over the cycles.")
    fold_fit = ident.data.fold if hasattr(ident.data, "fold") else None
    if fold_fit is not None:
        good = np.all(np.isfinite(ext.q), axis=1)
        figures_video.plot_folded(
            fold_fit, ext.time[good], ext.q[good], figs / "fig1de.png", schedule=schedule
        )
        rep.attach_image(
            "fig1de",
            figs / "fig1de.png",
            "Figs. 1D-E: data folded into one cycle, the fit, and the pressure profile.",
        )

    # --- identification ----------------------------------------------------------------------
    rep.heading("2. Identification (paper Sec. II-C, Fig. 3)")
    rows = []
    got = _ratios(model)
    want = _ratios(truth) if truth is not None and truth.damping_model == "diagonal" else None
    for key, value in got.items():
        row = {"ratio": key, "identified": value}
        row["standard_error"] = ident.ratio_standard_errors.get(key)
        if want is not None:
            row["truth"] = want[key]
        rows.append(row)
    if truth is not None:
        for i in range(2):
            rows[4 * i]["truth"] = truth.stiffness[i] / truth.area[i]
        k_err = [
            abs(model.stiffness[i] / model.area[i] / (truth.stiffness[i] / truth.area[i]) - 1)
            for i in range(2)
        ]
        d_err = _damping_function_error(model, truth, ident.damping_range)
        summary["identification"] = {
            "stiffness_ratio_error": k_err,
            "damping_function_error_vs_true_diagonal_drag": d_err,
        }
        rep.paragraph(
            f"k/a is recovered within {100 * k_err[0]:.2f}% (base) and {100 * k_err[1]:.2f}% "
            "(tip) of the truth. The true damping is the coupled drag matrix, which the paper's "
            f"diagonal model cannot represent: d(q)/a differs from the true matrix's diagonal by "
            f"up to {100 * d_err[0]:.0f}% / {100 * d_err[1]:.0f}% over the measured range, "
            "because the fit absorbs the coupling into the diagonal terms."
        )
    rep.table("identified_ratios", rows, "Identified ratios (what the controller needs)")
    for note in ident.notes:
        rep.paragraph(note)
    for w in c["ident_warnings"]:
        rep.note(w, "warning")
    pi = c["paper_ident"]
    degenerate = [n for n in pi.notes if "degenerate" in n] or list(pi.notes[:1])
    rep.note(
        "The paper's formulation (eq. 3) on the same data: "
        + " ".join(degenerate + [w.rstrip(".") + "." for w in c["paper_warnings"]]),
        "warning",
    )
    summary["paper_formulation"] = {
        "condition_number": pi.fit.condition_number,
        "notes": list(pi.notes),
        "usable": pi.params is not None,
    }
    fig_paths = figures_identify.plot_identification(ident, figs / "fig3.png")
    rep.attach_image(
        "fig3",
        fig_paths,
        "Fig. 3: the fit (top) and the identified model simulated with the measured pressures "
        "against the measurement (bottom).",
    )
    if ident.validation is not None:
        summary["validation"] = {
            "relative_rms": ident.validation.relative_rms.tolist(),
            "r2": ident.validation.r2.tolist(),
        }
    rep.attach("identified_params.toml", model_toml(model))

    # --- control -------------------------------------------------------------------------------
    control: list[ex.Case] = c["control"]
    matched: list[ex.Case] = c["matched"]
    f0 = settings.frequencies[0]
    plant_name = "the true cilium" if c["synthetic"] else "the identified model"
    rep.heading(f"3. Control of {plant_name} (paper Sec. III, Figs. 4-6)")
    path = TipLoop.design(model.length, f0)
    open_case = _by(control, ex.OPEN_LOOP.name, f0)
    closed = [_by(control, s.name, f0) for s in (ex.PAPER_CONTINUOUS, ex.PAPER_SAMPLED, ex.ROBUST)]
    rep.figure(
        "fig5a",
        figures_paper.tip_paths_open_closed(path, open_case, closed),
        f"Fig. 5a: desired loop, open loop and closed loops on {plant_name} at {f0} cycle/s.",
    )
    rep.figure(
        "fig4",
        figures_paper.convergence(c["convergence"]),
        "Fig. 4: reference curvatures q̄ and actual q, the cilium starting at rest off the loop "
        "(matched plant, paper's law in continuous time); the dotted line marks where the tip "
        "error stays below 2% of the loop's size.",
    )
    conv = c["convergence"].metrics
    summary["convergence_time_s"] = None if conv is None else conv.convergence_time
    paths = {r: TipLoop.design(model.length, f0).with_area_ratio(r) for r in settings.area_ratios}
    for scheme in (ex.PAPER_CONTINUOUS, ex.ROBUST):
        rep.figure(
            f"fig5b_{scheme.law}_{scheme.timing}",
            figures_paper.tip_paths_by_frequency(control, paths, scheme.name),
            f"Fig. 5b: {scheme.name} on {plant_name} at each frequency and for the larger loop.",
        )
    rep.figure("fig6", figures_paper.pressure_vs_frequency(control), "Fig. 6: mean and RMS "
               f"pressure against frequency on {plant_name}.")  # fmt: skip
    rep.table("control", [x.row() for x in control], f"Every case on {plant_name}")
    verdicts = _verdicts(control, matched, settings)
    summary["control"] = verdicts
    for v in verdicts["statements"]:
        rep.note(v["text"], v["kind"])

    rep.heading("4. Matched plant: the paper's setting")
    rep.paragraph(
        "The paper's simulations control a cilium whose model is exact. Here: "
        + (
            "the nominal default cilium with its own parameters."
            if c["synthetic"]
            else "the identified model controlling itself."
        )
    )
    rep.table("matched", [x.row() for x in matched], "Every case with the plant equal to the model")

    # --- robustness ----------------------------------------------------------------------------
    rep.heading("5. Robustness to plant-model mismatch")
    robust: ex.RobustnessStudy = c["robust"]
    rep.paragraph(
        f"{robust.samples} plants per spread, their stiffness, area factors, damping "
        "(independently per segment) and lengths (a third of the spread) drawn uniformly "
        "around the controller's model, tracking the design loop at "
        f"{robust.frequency} cycle/s; plus the coupled-drag plant and valve lags."
    )
    rep.figure("robustness", figures_paper.robustness(robust), "Swept-area fraction and RMS tip "
               "error per controller and parameter spread.")  # fmt: skip
    rep.table("robustness", robust.summary_rows(), "Monte Carlo summary")
    rep.table("conditions", robust.conditions, "Coupled-drag plant and valve lag")
    summary["robustness"] = robust.summary_rows()

    _write_rod(rep, summary, c.get("rod"))
    _write_yield(rep, summary, c.get("population"))

    rep.heading("Run")
    rep.table(
        "stages",
        [{"stage": k, "seconds": v} for k, v in stages.times.items()],
        "Time per stage",
    )
    return rep.write(output, summary)


def model_toml(params: CiliumParams) -> bytes:
    """TOML text of parameters (via a temporary file, as :meth:`CiliumParams.save` writes)."""
    with tempfile.TemporaryDirectory() as tmp:
        return params.save(Path(tmp) / "p.toml").read_bytes()


def _verdicts(control: list[ex.Case], matched: list[ex.Case], settings: StudySettings):
    """The acceptance statements, computed from the cases (they go into results.json)."""
    out: dict[str, Any] = {"statements": []}

    def say(text: str, kind: str = "note") -> None:
        out["statements"].append({"text": text, "kind": kind})

    m = [
        _fraction(_by(matched, ex.PAPER_CONTINUOUS.name, f, r))
        for f in settings.frequencies
        for r in settings.area_ratios
    ]
    out["matched_paper_continuous_min_area_fraction"] = min(
        x if x is not None else -math.inf for x in m
    )
    say(
        "Matched plant, paper's law in continuous time: the swept area is at least "
        f"{100 * out['matched_paper_continuous_min_area_fraction']:.1f}% of the desired at every "
        f"frequency {settings.frequencies[0]}-{settings.frequencies[-1]} cycle/s and loop size.",
        "note" if out["matched_paper_continuous_min_area_fraction"] >= 0.95 else "failure",
    )
    opens = {f: _fraction(_by(control, ex.OPEN_LOOP.name, f)) for f in settings.frequencies}
    out["open_loop_area_fraction"] = opens
    best = {}
    for scheme in (ex.PAPER_CONTINUOUS, ex.PAPER_SAMPLED, ex.ROBUST):
        fr = {f: _fraction(_by(control, scheme.name, f)) for f in settings.frequencies}
        err = {}
        for f in settings.frequencies:
            case = _by(control, scheme.name, f)
            err[f] = None if case.metrics is None else case.metrics.tracking_rms
        out[scheme.name] = {"area_fraction": fr, "tracking_rms_m": err}
        failed = [f for f in settings.frequencies if _by(control, scheme.name, f).error]
        sat = [
            f
            for f in settings.frequencies
            if (case := _by(control, scheme.name, f)).metrics
            and max(case.metrics.saturation_fraction) > 0.2
        ]
        bad = [f for f in settings.frequencies if fr[f] is None or abs(fr[f] - 1) > 0.1]
        if failed or sat or bad:
            details = []
            for f in sorted(set(failed + sat + bad)):
                case = _by(control, scheme.name, f)
                if case.error:
                    details.append(f"{f:g} cycle/s: stopped ({case.error.split(';')[0]})")
                    continue
                m = case.metrics
                details.append(
                    f"{f:g} cycle/s: {100 * fr[f]:.0f}% of the area, valves saturated "
                    f"{100 * m.saturation_fraction[0]:.0f}% / "
                    f"{100 * m.saturation_fraction[1]:.0f}% of the time"
                )
            say(f"{scheme.name} falls short on this plant: " + "; ".join(details) + ".", "failure")
        else:
            say(
                f"{scheme.name} reaches "
                f"{100 * min(fr.values()):.1f}-{100 * max(fr.values()):.1f}% of the desired area "
                "at every frequency on this plant."
            )
        best[scheme.name] = fr
    robust_fr = best[ex.ROBUST.name]
    f0 = settings.frequencies[0]
    open_case = _by(control, ex.OPEN_LOOP.name, f0)
    rob_case = _by(control, ex.ROBUST.name, f0)
    if robust_fr[f0] is not None and opens[f0] is not None and rob_case.metrics is not None:
        open_err = _open_loop_error(open_case, rob_case)
        out["open_vs_robust_at_f0"] = {
            "frequency": f0,
            "open_area_fraction": opens[f0],
            "robust_area_fraction": robust_fr[f0],
            "open_rms_error_m": open_err,
            "robust_rms_error_m": rob_case.metrics.tracking_rms,
        }
        say(
            f"At {f0} cycle/s the open loop sweeps {100 * opens[f0]:.0f}% of the desired area "
            f"with an RMS distance of {open_err * 1e6:.0f} µm from the desired loop; the robust "
            f"closed loop sweeps {100 * robust_fr[f0]:.1f}% with an RMS error of "
            f"{rob_case.metrics.tracking_rms * 1e6:.1f} µm "
            f"({open_err / rob_case.metrics.tracking_rms:.0f}× smaller).",
        )
    return out


def _open_loop_error(open_case: ex.Case, reference: ex.Case) -> float:
    """RMS distance of the open loop's last-cycle tip path from the desired loop (m): to each
    open-loop point, the nearest point of the densely sampled desired loop."""
    from cilia.plots import last_cycle

    desired = reference.result.tip_ref
    dense = desired[np.isfinite(desired[:, 0])]
    tip = open_case.result.tip[last_cycle(open_case.result)]
    d = np.sqrt(((tip[:, None, :] - dense[None, ::5, :]) ** 2).sum(-1)).min(axis=1)
    return float(np.sqrt(np.mean(d**2)))


def results_json(index: Path) -> dict[str, Any]:
    """The numbers of a written report."""
    return json.loads((index.parent / "results.json").read_text("utf-8"))


def _write_yield(rep: Report, summary: dict[str, Any], population: Any) -> None:
    """Section 7: the manufacturing-yield sweep (:mod:`cilia.population`)."""
    from cilia.population.summary import add_sweep_section
    from cilia.population.yields import yield_curves

    if population is None:
        return
    rep.heading("7. Manufacturing yield: a population of cilia (Dask)")
    if isinstance(population, str):
        rep.note(population, "warning")
        return
    spec, rows, run = population
    rep.paragraph(
        f"What fraction of the cilia a mould makes meet the spec (swept area at least "
        f"{100 * spec.spec_area:.0f}% of the design loop's, in its sense) with each law, as "
        f"the spread of {', '.join(spec.parameters)} (independent per segment, normal; damping "
        f"log-normal) grows. {spec.plants} plants per spread, the same draws at every spread, "
        f"{spec.cycles:g} cycles at {spec.frequencies[0]:g} cycle/s from rest at the loop's "
        "start; the paper's law sampled at the 1-kHz control period as a valve controller runs "
        f"it. Run by cilia.sweep on a local Dask cluster: {run.chunks} chunks in "
        f"{run.seconds:.1f} s; a full-size sweep is one command (cilia sweep SPEC.toml)."
    )
    add_sweep_section(rep, rows, spec, prefix="population_")
    summary["yield"] = [
        {
            "law": p.law,
            "spread": p.spread,
            "yield": p.fraction,
            "ci95": list(p.interval),
            "plants": p.plants,
        }
        for p in yield_curves(rows)
    ]


def _write_rod(rep: Report, summary: dict[str, Any], rod: Any) -> None:
    """Section 6: the study on the Cosserat-rod cilium (:mod:`cilia.rod_study`)."""
    from cilia import figures_rod

    if rod is None:
        return
    rep.heading("6. A cilium that is not the model: a Cosserat rod")
    if isinstance(rod, str):
        rep.note(rod, "warning")
        return
    s = rod.settings
    rep.paragraph(
        "Everything above runs on the PCC model the controller is designed from. Here the "
        "plant is a continuum: a two-segment Cosserat rod (PyElastica, "
        f"{s.elements[0]} + {s.elements[1]} elements) built from the same geometry, with "
        "resistive-force drag, added mass and a uniform actuation moment per segment; a camera "
        "reports its centreline-fit curvatures and its real tip. The study identifies a model "
        "from the rod's open-loop data, fits the beat loop inside that model's reach, and "
        "closes the loop on the rod with the robust law (gains designed for the sampled loop, "
        "curvature reference on the loop's branch, tip learning, estimator), with every-ms "
        f"measurements and with a {s.camera_fps:g}-fps camera one frame late with "
        f"{100 * s.camera_noise:g}% noise. Inertia is scaled x{s.inertia_scale:g} (the documented "
        "speed-up; its effect on the closed loop is bounded by the test suite)."
    )
    fit = rod.identification
    rep.attach("rod_identified_params.toml", model_toml(rod.model))
    rows = []
    for name, value in fit.ratios.items():
        rows.append(
            {"ratio": name, "coupled drag": value, "standard_error": fit.standard_errors[name]}
        )
    prior = rod.prior
    for i in range(2):
        rows[2 * i]["from geometry"] = prior.stiffness[i] / prior.area[i]
    rep.table("rod_identification", rows, "Identified on the rod (coupled-drag formulation)")
    r2 = rod.held_out_r2
    rep.paragraph(
        "Held-out cycle, R² per segment: coupled drag "
        + " / ".join(f"{v:.4f}" for v in r2.get("coupled", []))
        + (
            "; the paper's diagonal damping " + " / ".join(f"{v:.4f}" for v in r2["diagonal"])
            if "diagonal" in r2
            else ""
        )
        + f" (a {s.identification_period:g}-s trapezoid: the rod's coupled drag matters)."
    )
    open_area = rod.open_loop.result.metrics.swept_area if rod.open_loop.result else float("nan")
    ratio = rod.loop.area / abs(open_area) if open_area else float("nan")
    per_frequency = rod.loop_over_open_loop()
    designed_per_frequency = rod.loop_over_open_loop(per_frequency_design=True)
    lag = gains.design_gains(rod.model).segments
    lags = " / ".join(f"{seg.time_constant:.3f}" for seg in lag)
    faster_tip = (
        "; the tip is the faster, so the open loop runs against the design's beat"
        if lag[1].time_constant < lag[0].time_constant
        else ""
    )
    rep.paragraph(
        f"The loop that fits the identified model's reach at {max(s.frequencies):g} cycle/s "
        f"(margin {100 * s.margin:g}% of each valve's range) sweeps {rod.loop.area * 1e6:.2f} mm²; "
        f"the rod's open-loop trapezoid ({s.open_loop_period:g}-s period) sweeps "
        f"{open_area * 1e6:.2f} mm² (negative: clockwise, the wrong way), so the desired loop "
        f"is {ratio:.2f}x its magnitude; against the trapezoid at each frequency: "
        + ", ".join(f"{v:.2f}x at {f:g} cycle/s" for f, v in sorted(per_frequency.items()))
        + "; with a loop designed for each frequency instead: "
        + ", ".join(f"{v:.2f}x at {f:g}" for f, v in sorted(designed_per_frequency.items()))
        + ". Both valves follow the same trapezoid, so the open loop's area comes from the "
        "segments' different lags (DESIGN.md §9): it grows with frequency, and its sense "
        "depends on which segment lags (the identified model's time constants, base / tip: "
        f"{lags} s{faster_tip}). The loop of the "
        "design's shape that the valves can drive shrinks with frequency instead (the damping "
        "term of the pressure along it), so above some frequency the open loop sweeps more "
        "area, the wrong way."
    )
    rows = rod.rows()
    rep.table(
        "rod_runs", rows, "Runs on the rod: metrics over the last cycle, on the rod's own tip"
    )
    rep.figure(
        "rod_tips",
        figures_rod.tip_paths(rod),
        "The rod's own tip: desired loop, closed loop and open loop (last cycle).",
    )
    rep.figure(
        "rod_learning",
        figures_rod.learning(rod),
        "Per cycle: swept area and RMS tip error (from cycle 2; the first starts from the "
        "straight rod).",
    )
    rep.figure(
        "rod_tracking",
        figures_rod.tracking(rod),
        "Curvatures and tip error with camera sensing at the fastest frequency.",
    )
    perturbation = ", ".join(f"{k} x{v}" for k, v in s.perturbation)
    comparison = rod.comparison_rows()
    rep.paragraph(
        "Each law on each plant: the identified model itself (the controller's own plant), the "
        f"identified model perturbed ({perturbation}) and the rod, every-ms measurements, the "
        "same designed loop and default settings. The paper's law is sampled at 1 kHz as a "
        "valve controller runs it; a run whose valve stays saturated for more than "
        "1 s stops with that error (metrics then cover what it had done)."
    )
    rep.table("rod_comparison", comparison, "Law x plant x frequency (last cycle)")
    rep.figure(
        "rod_comparison",
        figures_rod.comparison(rod),
        "Law x plant x frequency: area, tip error, saturation (crosses: the run stopped).",
    )
    adaptive = rod.adaptation
    if adaptive is not None and adaptive.cycle_area:
        areas = ", ".join(f"{a:.3f}" for a in adaptive.cycle_area[1:])
        k = adaptive.result.stiffness_scale[-1] if adaptive.result is not None else None
        rep.paragraph(
            f"Online adaptation on the rod at {adaptive.frequency:g} cycle/s, the controller's "
            f"model {s.adaptation_stiffness_error:g}x too stiff: swept area per beat after the "
            f"first {areas} of the desired"
            + (
                f"; learnt stiffness multipliers {k[0]:.3f} / {k[1]:.3f} "
                f"(true {1 / s.adaptation_stiffness_error:.3f})"
                if k is not None
                else ""
            )
            + (f"; stopped: {adaptive.error}" if adaptive.error else "")
            + "."
        )
    verdicts = []
    for row in rows:
        if row["run"] != "robust law":
            continue
        area, rms = row.get("area_fraction"), row.get("rms_error_fraction_of_size")
        sat = max(row.get("saturation", [0.0]))
        if row["error"] or area is None:
            rep.note(
                f"{row['frequency']:g} cycle/s, {row['sensing']}: stopped ({row['error']})",
                "failure",
            )
            verdicts.append(False)
            continue
        target = 0.90 if row["sensing"] != "every ms" else 0.95
        good = area >= target and (rms is not None and rms <= 0.05) and sat < 0.1
        verdicts.append(good)
        rep.note(
            f"{row['frequency']:g} cycle/s, {row['sensing']}: {100 * area:.1f}% of the desired "
            f"area, RMS tip error {100 * (rms or float('nan')):.1f}% of the loop's size, valves "
            f"saturated {100 * sat:.1f}% of the time",
            "note" if good else "warning",
        )
    summary["rod"] = {
        "settings": s.name,
        "held_out_r2": r2,
        "loop_area_mm2": rod.loop.area * 1e6,
        "open_loop_area_mm2": open_area * 1e6,
        "loop_over_open_loop": ratio,
        "loop_over_open_loop_per_frequency": {str(f): v for f, v in per_frequency.items()},
        "designed_loop_over_open_loop_per_frequency": {
            str(f): v for f, v in designed_per_frequency.items()
        },
        "comparison": comparison,
        "adaptation_area_per_cycle": list(adaptive.cycle_area) if adaptive else None,
        "runs": rows,
        "all_targets_met": bool(verdicts) and all(verdicts),
    }

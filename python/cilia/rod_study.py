"""The study on a cilium that is not the model: the Cosserat-rod plant (DESIGN.md §10).

What a lab would do with a real cilium, on :class:`cilia.plants.RodCilium`:

1. drive it open loop with the paper's trapezoid and record what a camera sees (the
   centreline-fit curvatures at 100 frames/s; not through rendered video, whose renderer draws
   PCC shapes only);
2. identify a model from two cycles (the coupled-drag formulation, and the paper's diagonal
   one for comparison) and check it on a held-out third cycle;
3. design the beat loop inside the identified model's reach at the fastest frequency, so that
   one loop serves every frequency (the paper's frequency-independent swept area);
4. close the loop on the rod with the robust law (gains designed for the sampled loop, the
   curvature reference on the loop's branch, tip learning, the estimator) at each frequency,
   with the camera's every-millisecond measurement and with a real camera's (100 frames/s,
   one frame late, 0.5% noise; 25 frames/s at one frequency), next to the open loop;
5. compare each law (open loop, the paper's, the robust one) on each plant (the identified
   model itself, that model perturbed, the rod) at each frequency
   (:meth:`RodStudy.comparison_rows`);
6. close the loop with a model whose stiffness is 30% too high and online adaptation on.

Runs are independent and go to worker processes (one per core). The rod uses the documented
inertia speed-up (:attr:`RodStudySettings.inertia_scale`; ``tests/python/test_rod.py`` bounds
its effect on the closed-loop metrics).
"""

from __future__ import annotations

import math
import os
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cilia.geometry import CiliumGeometry
from cilia.params import CiliumParams

__all__ = ["RodRun", "RodStudy", "RodStudySettings", "rod_study"]


@dataclass(frozen=True)
class RodStudySettings:
    """What the rod study runs; :meth:`quick` is a smaller one.

    Parameters
    ----------
    geometry : CiliumGeometry, optional
        The rod's geometry, materials, fluid and valves (and the identification prior, from
        :meth:`cilia.CiliumParams.from_geometry`). Default: the shipped default cilium's.
    elements : tuple of int, optional
        Rod elements per segment (see :class:`cilia.plants.RodCilium`). Default ``(12, 20)``.
    inertia_scale : float, optional [-]
        The rod's inertia speed-up (see :class:`cilia.plants.RodCilium`). Default 16.
    identification_period : float, optional [s]
        Period of the trapezoid that drives the rod for identification. Default 2.
    identification_cycles : int, optional
        Cycles of the identification drive: all but the last are fitted, the last is held out.
        Default 3.
    open_loop_period : float, optional [s]
        Period of the paper's open-loop trapezoid, run for two cycles. Default 8.
    frequencies : tuple of float, optional [Hz]
        Closed-loop frequencies. Default ``(0.1, 0.5, 1.0)``.
    cycles : tuple of float, optional [-]
        Number of cycles of the closed-loop runs, one per frequency. Default ``(1.25, 4, 5)``.
    camera_fps : float, optional [frames/s]
        The real camera's frame rate (one frame late). Default 100.
    camera_noise : float, optional [-]
        The cameras' noise, a fraction of each segment's quasi-static range (see
        :meth:`cilia.Sensing.camera`). Default 0.005.
    slow_camera_fps : float, optional [frames/s]
        Frame rate of the slow camera. Default 25.
    slow_camera_frequency : float or None, optional [Hz]
        The frequency of the slow camera's run; ``None`` leaves it out. Default 0.5.
    margin : float, optional [-]
        Reach margin of the loop's design, a fraction of the valve range (see
        :meth:`cilia.TipLoop.design`). Default 0.1.
    perturbation : tuple of (str, object) pairs, optional
        Factors of :meth:`cilia.CiliumParams.scaled` that make the comparison's perturbed
        model from the identified one. Default: stiffness ``(1.1, 0.9)``, area
        ``(0.95, 1.05)``, drag coefficient 1.1.
    adaptation_stiffness_error : float or None, optional [-]
        Factor on the stiffness of the model that the adaptive run starts from; ``None``
        leaves that run out. Default 1.3.
    adaptation_cycles : int, optional
        Cycles of the adaptive run, at the fastest frequency. Default 5.
    workers : int or None, optional
        Worker processes; ``None`` (the default) or 0: one per core, at most one per run; 1
        runs in this process.
    name : str, optional
        The settings' name in the report. Default ``"full"``.
    """

    geometry: CiliumGeometry = field(default_factory=CiliumGeometry)
    elements: tuple[int, int] = (12, 20)
    inertia_scale: float = 16.0
    identification_period: float = 2.0
    identification_cycles: int = 3
    open_loop_period: float = 8.0
    frequencies: tuple[float, ...] = (0.1, 0.5, 1.0)
    cycles: tuple[float, ...] = (1.25, 4, 5)
    camera_fps: float = 100.0
    camera_noise: float = 0.005
    slow_camera_fps: float = 25.0
    slow_camera_frequency: float | None = 0.5
    margin: float = 0.1
    perturbation: tuple[tuple[str, Any], ...] = (
        ("stiffness", (1.1, 0.9)),
        ("area", (0.95, 1.05)),
        ("drag_coefficient", 1.1),
    )
    adaptation_stiffness_error: float | None = 1.3
    adaptation_cycles: int = 5
    workers: int | None = None
    name: str = "full"

    @classmethod
    def quick(cls) -> RodStudySettings:
        """A coarse rod, one frequency: about 20 s on two cores.

        Returns
        -------
        RodStudySettings
            ``(8, 12)`` elements, a 4-s open-loop trapezoid, four cycles at 1 cycle/s, no slow
            camera and no adaptive run; named ``"quick"``.
        """
        return cls(
            elements=(8, 12),
            inertia_scale=16.0,
            identification_cycles=3,
            open_loop_period=4.0,
            frequencies=(1.0,),
            cycles=(4,),
            slow_camera_frequency=None,
            adaptation_stiffness_error=None,
            name="quick",
        )


@dataclass(frozen=True)
class RodRun:
    """One run on the rod: what drove it and what it did.

    Parameters
    ----------
    label : str
        What drove the run (e.g. ``"robust law"``, ``"open loop"``).
    frequency : float [Hz]
        Cycles per second of the loop or trapezoid.
    sensing : str
        How the controller saw the cilium (``"every ms"``, ``"100 fps"``, ...).
    result : SimulationResult or None
        The run's record (its partial record if it stopped); left out of ``repr``.
    error : str or None, optional
        Why the run stopped; ``None`` (the default) if it completed.
    cycle_area : tuple of float, optional [-]
        Closed loops: each cycle's swept area over the desired loop's. Default empty.
    cycle_rms : tuple of float, optional [-]
        Closed loops: each cycle's RMS tip error over the loop's size. Default empty.
    wall : float, optional [s]
        Wall-clock time the run took. Default 0.
    plant : str, optional
        The plant: ``"rod"`` (the default), ``"model"`` or ``"perturbed model"``.
    law : str, optional
        ``"robust"`` (the default), ``"paper"`` or ``"open loop"``.
    """

    label: str
    frequency: float
    sensing: str
    result: Any = field(repr=False)
    error: str | None = None
    cycle_area: tuple[float, ...] = ()
    cycle_rms: tuple[float, ...] = ()
    wall: float = 0.0
    plant: str = "rod"
    law: str = "robust"

    def row(self, desired_area: float | None, size: float | None) -> dict[str, Any]:
        """A table row: metrics over the last cycle (areas relative to the desired loop).

        Parameters
        ----------
        desired_area : float or None [m^2]
            Signed area of the desired loop; ``None`` or 0 leaves out ``area_fraction``.
        size : float or None [m]
            The desired loop's size (:attr:`RodStudy.loop_size`); ``None`` or 0 leaves out
            ``rms_error_fraction_of_size``.

        Returns
        -------
        dict
            ``run``, ``plant``, ``law``, ``frequency`` (Hz), ``sensing``, ``error`` and
            ``wall_s`` (s); with metrics also ``swept_area_mm2`` (mm²), ``area_fraction``,
            ``rms_error_fraction_of_size`` and ``saturation`` (fraction of samples, per valve);
            for closed loops ``area_fraction_per_cycle`` and ``rms_fraction_per_cycle``.
        """
        m = None if self.result is None else self.result.metrics
        out: dict[str, Any] = {
            "run": self.label,
            "plant": self.plant,
            "law": self.law,
            "frequency": self.frequency,
            "sensing": self.sensing,
            "error": self.error,
            "wall_s": self.wall,
        }
        if m is not None:
            out["swept_area_mm2"] = m.swept_area * 1e6
            if desired_area:
                out["area_fraction"] = m.swept_area / desired_area
            if m.tracking_rms is not None and size:
                out["rms_error_fraction_of_size"] = m.tracking_rms / size
            out["saturation"] = [float(s) for s in m.saturation_fraction]
        if self.cycle_area:
            out["area_fraction_per_cycle"] = [float(a) for a in self.cycle_area]
            out["rms_fraction_per_cycle"] = [float(a) for a in self.cycle_rms]
        return out


@dataclass(frozen=True)
class RodStudy:
    """Everything the rod section of the report shows.

    Parameters
    ----------
    settings : RodStudySettings
        What the study ran.
    prior : CiliumParams
        The model prior from the rod's geometry.
    model : CiliumParams
        The model identified on the rod (coupled drag), which the controllers use.
    diagonal_model : CiliumParams or None
        The model identified with the paper's diagonal damping (ratio formulation), for
        comparison; ``None`` if that identification failed.
    identification : cilia.identify.CoupledFit
        The coupled identification's fit (:func:`cilia.identify.identify_coupled`); left out
        of ``repr``.
    held_out_r2 : dict of str to list of float, optional [-]
        Per model (``"coupled"``, ``"diagonal"``): the coefficient of determination of each
        segment's curvature on the held-out cycle, simulated open loop. Default empty.
    loop : TipLoop, optional
        The desired loop, designed inside the model's reach at the fastest frequency; left out
        of ``repr``.
    runs : list of RodRun, optional
        The closed loops with the robust law at each frequency (every-ms and camera
        measurements, and the slow camera's run), then the open loop at each frequency.
    open_loop : RodRun or None, optional
        The paper's open-loop trapezoid.
    identification_run : RodRun or None, optional
        The identification drive.
    comparison : list of RodRun, optional
        Item 5 of the module notes, apart from the runs on the rod already in ``runs``.
    adaptation : RodRun or None, optional
        The adaptive run from a model with the wrong stiffness (item 6).
    """

    settings: RodStudySettings
    prior: CiliumParams
    model: CiliumParams
    diagonal_model: CiliumParams | None
    identification: Any = field(repr=False)
    held_out_r2: dict[str, list[float]] = field(default_factory=dict)
    loop: Any = field(default=None, repr=False)
    runs: list[RodRun] = field(default_factory=list)
    open_loop: RodRun | None = None
    identification_run: RodRun | None = None
    comparison: list[RodRun] = field(default_factory=list)
    adaptation: RodRun | None = None

    @property
    def loop_size(self) -> float:
        """Diameter of a disc with the desired loop's area.

        A float in m: ``2 √(|area| / π)``, the scale of tracking errors.
        """
        return 2.0 * math.sqrt(abs(self.loop.area) / math.pi)

    def rows(self) -> list[dict[str, Any]]:
        """One row per run on the rod.

        Returns
        -------
        list of dict
            :meth:`RodRun.row` of the open loop, the runs, the adaptive run and the
            comparison's runs on the rod, against the desired loop.
        """
        runs = [*([self.open_loop] if self.open_loop else []), *self.runs]
        if self.adaptation is not None:
            runs.append(self.adaptation)
        runs += [r for r in self.comparison if r.plant == "rod"]
        return [r.row(self.loop.area, self.loop_size) for r in runs]

    def comparison_runs(self) -> list[RodRun]:
        """Each law on each plant at each frequency, every-ms measurements.

        Item 5 of the module notes.

        Returns
        -------
        list of RodRun
            Ordered by law (``LAWS``), plant (``PLANTS``) and frequency.
        """
        runs = [r for r in self.runs if r.sensing == "every ms"] + self.comparison
        laws = {name: i for i, name in enumerate(LAWS)}
        plants = {name: i for i, name in enumerate(PLANTS)}
        runs = [r for r in runs if r.law in laws and r.plant in plants]
        return sorted(runs, key=lambda r: (laws[r.law], plants[r.plant], r.frequency))

    def comparison_rows(self) -> list[dict[str, Any]]:
        """The comparison as table rows.

        Returns
        -------
        list of dict
            Per run of :meth:`comparison_runs`: ``law``, ``plant``, ``frequency`` (Hz),
            ``area_fraction`` (swept area over the desired loop's),
            ``rms_error_fraction_of_size`` (RMS tip error over the loop's size, closed loops),
            ``saturation`` (fraction of samples, per valve) and ``error`` (why a run stopped).
        """
        out = []
        for r in self.comparison_runs():
            row = r.row(self.loop.area, self.loop_size)
            out.append({k: row.get(k) for k in _COMPARISON_COLUMNS})
        return out

    def open_loop_areas(self) -> dict[float, float]:
        """Per frequency, the signed area the rod's open-loop trapezoid sweeps.

        Returns
        -------
        dict of float to float [m^2]
            Frequency (Hz) to swept area (m², positive counter-clockwise like the design's
            beat), for the open-loop runs on the rod that have metrics.
        """
        out = {}
        for r in self.comparison_runs():
            if r.law == "open loop" and r.plant == "rod" and r.result is not None:
                m = r.result.metrics
                if m is not None:
                    out[r.frequency] = m.swept_area
        return out

    def loop_over_open_loop(self, per_frequency_design: bool = False) -> dict[float, float]:
        """Per frequency, the desired loop's area over the rod's open-loop trapezoid's.

        Parameters
        ----------
        per_frequency_design : bool, optional
            Use the loop designed for that frequency (:meth:`cilia.TipLoop.design`) instead of
            the study's one loop. Default ``False``.

        Returns
        -------
        dict of float to float [-]
            Frequency (Hz) to ``|desired area| / |open-loop area|`` (see
            :meth:`open_loop_areas`; frequencies whose open loop swept no area are left out).
        """
        import cilia

        out = {}
        for f, area in self.open_loop_areas().items():
            if not area:
                continue
            loop = self.loop
            if per_frequency_design:
                loop = cilia.TipLoop.design(self.model, f, margin=self.settings.margin)
            out[f] = abs(loop.area) / abs(area)
        return out


LAWS = ("open loop", "paper", "robust")
"""The laws of the comparison: the paper's trapezoid, eq. (5) sampled at 1 kHz, the robust law."""

PLANTS = ("model", "perturbed model", "rod")
"""The plants of the comparison: the identified model (the controller's own), that model with
:attr:`RodStudySettings.perturbation` applied, and the Cosserat rod."""

_COMPARISON_COLUMNS = (
    "law", "plant", "frequency", "area_fraction", "rms_error_fraction_of_size", "saturation",
    "error",
)  # fmt: skip


def _per_cycle(result: Any, period: float, area: float, size: float):
    """Swept-area fraction and RMS tip error (fraction of the loop's size) of each cycle."""
    cycles = result.cycle_metrics(period)
    areas = tuple(m.swept_area / area for m in cycles)
    rms = tuple((m.tracking_rms or math.nan) / size for m in cycles)
    return areas, rms


def _run(job: dict[str, Any]) -> RodRun:
    """One rod run (in a worker process)."""
    import time

    import cilia
    from cilia.plants import RodCilium

    s: RodStudySettings = job["settings"]
    plant_params = job.get("plant_params")
    if plant_params is None:
        plant = RodCilium(s.geometry, elements=s.elements, inertia_scale=s.inertia_scale)
    else:
        from cilia.plants import ModelPlant

        plant = ModelPlant(plant_params)
    law = job.get("law", "robust")
    start = time.perf_counter()
    sensing = job.get("sensing")
    error = None
    try:
        if job["kind"] == "open":
            wave = cilia.Trapezoid(period=job["period"])
            result = cilia.simulate_external(
                plant, wave, duration=job["cycles"] * job["period"], control_period=1e-3,
                record_period=job.get("record", 2e-3), sensing=sensing,
            )  # fmt: skip
        else:
            # Loops are rebuilt here from their design (the Rust object does not pickle).
            model = job["model"]
            design_frequency, margin, f = job["loop"]
            loop = cilia.TipLoop.design(model, design_frequency, margin=margin).with_frequency(f)
            scale = job.get("model_stiffness", 1.0)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ctl = cilia.Controller(
                    model.scaled(stiffness=(scale, scale)), loop, law, sensing=sensing,
                    adapt=job.get("adapt", False), check_reach=scale == 1.0,
                )  # fmt: skip
            result = cilia.simulate_external(
                plant, ctl, duration=job["cycles"] / loop.frequency, control_period=1e-3,
                sensing=sensing, record_period=2e-3,
            )  # fmt: skip
    except cilia.SimulationError as e:
        result, error = getattr(e, "partial", None), str(e)
    wall = time.perf_counter() - start
    areas: tuple[float, ...] = ()
    rms: tuple[float, ...] = ()
    if job["kind"] == "closed" and result is not None and result.time.size > 2:
        size = 2.0 * math.sqrt(abs(loop.area) / math.pi)
        areas, rms = _per_cycle(result, loop.period, loop.area, size)
    label = job["label"]
    return RodRun(
        label, job["frequency"], job["sensing_name"], result, error, areas, rms, wall,
        plant=job.get("plant", "rod"), law="open loop" if job["kind"] == "open" else law,
    )  # fmt: skip


def _map(jobs: list[dict[str, Any]], workers: int | None, progress) -> list[RodRun]:
    n = workers or min(len(jobs), os.cpu_count() or 1)
    if n <= 1:
        out = []
        for j in jobs:
            out.append(_run(j))
            if progress:
                progress()
        return out
    with ProcessPoolExecutor(max_workers=n) as pool:
        futures = [pool.submit(_run, j) for j in jobs]
        out = []
        for f in futures:
            out.append(f.result())
            if progress:
                progress()
        return out


def rod_study(settings: RodStudySettings | None = None, *, progress=None) -> RodStudy:
    """Runs the rod study (module notes).

    Parameters
    ----------
    settings : RodStudySettings or None, optional
        What to run. Default ``RodStudySettings()``, the full study.
    progress : callable or None, optional
        Called with no arguments after each run. Default ``None``.

    Returns
    -------
    RodStudy
        The identified models, the loop and every run.

    Raises
    ------
    ValueError
        ``settings.cycles`` does not give one number of cycles per frequency.
    RuntimeError
        The rod's identification drive failed.
    ImportError
        PyElastica (the ``cilia[rod]`` extra) is not installed.
    """
    import cilia
    from cilia import identify

    s = settings or RodStudySettings()
    if len(s.frequencies) != len(s.cycles):
        raise ValueError("settings.cycles must give one number of cycles per frequency")
    prior = CiliumParams.from_geometry(s.geometry, name="prior from geometry")
    # 1. open loop: the identification drive and the paper's open loop.
    ident_job = {
        "kind": "open", "settings": s, "period": s.identification_period,
        "cycles": s.identification_cycles, "record": 1e-2, "label": "identification drive",
        "frequency": 1.0 / s.identification_period, "sensing_name": "100 fps",
    }  # fmt: skip
    open_job = {
        "kind": "open", "settings": s, "period": s.open_loop_period, "cycles": 2,
        "label": "open loop (paper's trapezoid)", "frequency": 1.0 / s.open_loop_period,
        "sensing_name": "every ms",
    }  # fmt: skip
    ident_run, open_run = _map([ident_job, open_job], s.workers, progress)
    if ident_run.error:
        raise RuntimeError(f"the rod's identification drive failed: {ident_run.error}")
    # 2. identification on all cycles but the last, checked on the last.
    period = s.identification_period
    r = ident_run.result
    train = r.time < (s.identification_cycles - 1) * period - 1e-9
    wave = cilia.Trapezoid(period=period)
    data = identify.identification_data(
        r.time[train], r.q[train], wave, derivatives="fold", period=period
    )
    fit = identify.identify_coupled(data, prior, name="identified on the rod (coupled drag)")
    model = fit.params
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            diagonal = identify.identify(
                data, prior, formulation="ratio", name="identified on the rod (diagonal)"
            ).params
        except ValueError:
            diagonal = None
    held = r.time >= (s.identification_cycles - 1) * period - 1e-9
    r2: dict[str, list[float]] = {}
    for name, m in (("coupled", model), ("diagonal", diagonal)):
        if m is None:
            continue
        c = cilia.Cilium(m)
        step = min(c.stable_step(q)["recommended"] for q in ((0.0, 0.0), (500.0, 300.0)))
        dt = 1e-2 / math.ceil(1e-2 / step)
        sim = cilia.simulate(
            m, duration=float(r.time[-1]), pressure=wave, record_period=1e-2, dt=dt
        )
        scores = []
        for i in range(2):
            y = r.q[held, i]
            e = y - np.interp(r.time[held], sim.time, sim.q[:, i])
            scores.append(float(1.0 - np.mean(e**2) / np.var(y)))
        r2[name] = scores
    # 3. the loop, inside the model's reach at the fastest frequency.
    fastest = max(s.frequencies)
    loop = cilia.TipLoop.design(model, fastest, margin=s.margin)
    # 4. closed loops.
    camera = cilia.Sensing.camera(s.camera_fps, noise=s.camera_noise, params=model)
    jobs = []
    for f, cycles in zip(s.frequencies, s.cycles, strict=True):
        for name, sensing in (("every ms", None), (f"{s.camera_fps:g} fps", camera)):
            jobs.append(
                {
                    "kind": "closed",
                    "settings": s,
                    "model": model,
                    "loop": (fastest, s.margin, f),
                    "cycles": cycles,
                    "sensing": sensing,
                    "label": "robust law",
                    "frequency": f,
                    "sensing_name": name,
                }
            )
    if s.slow_camera_frequency is not None:
        slow = cilia.Sensing.camera(s.slow_camera_fps, noise=s.camera_noise, params=model)
        f = s.slow_camera_frequency
        jobs.append(
            {
                "kind": "closed",
                "settings": s,
                "model": model,
                "loop": (fastest, s.margin, f),
                "cycles": s.cycles[list(s.frequencies).index(f)] if f in s.frequencies else 4,
                "sensing": slow,
                "label": "robust law",
                "frequency": f,
                "sensing_name": f"{s.slow_camera_fps:g} fps",
            }
        )
    for f in s.frequencies:
        jobs.append(
            {
                "kind": "open",
                "settings": s,
                "period": 1.0 / f,
                "cycles": 2,
                "label": "open loop",
                "frequency": f,
                "sensing_name": "every ms",
            }
        )
    primary = len(jobs)
    # 5. the comparison: each law on each plant (the robust law and the open loop on the rod
    # are the runs above).
    perturbed = model.scaled(**dict(s.perturbation)).replace(name="identified model, perturbed")
    for f, cycles in zip(s.frequencies, s.cycles, strict=True):
        for plant_name, params in (("model", model), ("perturbed model", perturbed), ("rod", None)):
            common = {
                "settings": s, "frequency": f, "sensing_name": "every ms", "plant": plant_name,
                "plant_params": params,
            }  # fmt: skip
            if params is not None:
                jobs.append({**common, "kind": "open", "period": 1.0 / f, "cycles": 2,
                             "label": "open loop"})  # fmt: skip
            laws = ("paper", "robust") if params is not None else ("paper",)
            for law in laws:
                jobs.append({**common, "kind": "closed", "model": model,
                             "loop": (fastest, s.margin, f), "cycles": cycles, "sensing": None,
                             "law": law, "label": f"{law} law"})  # fmt: skip
    compared = len(jobs)
    # 6. adaptation from a model whose stiffness is off.
    if s.adaptation_stiffness_error is not None:
        jobs.append(
            {
                "kind": "closed", "settings": s, "model": model,
                "loop": (fastest, s.margin, fastest), "cycles": s.adaptation_cycles,
                "sensing": None, "adapt": True, "model_stiffness": s.adaptation_stiffness_error,
                "label": f"robust law, adaptive, model k x{s.adaptation_stiffness_error:g}",
                "frequency": fastest, "sensing_name": "every ms",
            }
        )  # fmt: skip
    done = _map(jobs, s.workers, progress)
    runs, comparison = done[:primary], done[primary:compared]
    return RodStudy(
        settings=s,
        prior=prior,
        model=model,
        diagonal_model=diagonal,
        identification=fit,
        held_out_r2=r2,
        loop=loop,
        runs=runs,
        open_loop=open_run,
        identification_run=ident_run,
        comparison=comparison,
        adaptation=done[compared] if len(done) > compared else None,
    )

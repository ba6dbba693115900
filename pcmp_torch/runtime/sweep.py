"""Sweeps: the Cartesian grid of motion frequencies x learning rates as batched learning runs.

Every point of the grid is one learning run of the task (:class:`~pcmp_torch.runtime.batched.BatchedRunner`:
its own skill, the P-DMP fitted at its frequency, an empty P-TP, ``periods`` periods of which the first
``baseline_periods`` without learning). ``engine="local"`` runs the whole grid as one batched simulation in
this process; ``engine="ray"`` splits it into ``chunks`` pieces, each one batched simulation in a Ray task
on the connected cluster (``ray.init`` is the caller's; a local cluster is started when none is), with
the same results: each run is independent of the others in its batch. ``learner`` is the P-TP's learner on
``tau_b`` (``"fel"``: the rates are iota, 1/s; ``"memory"``: MemoryFEL's gain per period); ``learner``,
``freq_basis`` and ``rates`` not given are the robot's task's preset's (:func:`~pcmp_torch.presets.for_task`).

Per run: ``sse_ratio`` = SSE of the last baseline period / SSE of the last learning period, exactly the
``sse_ratio`` of the ``learn`` command's ``metrics.json``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import torch

from .._checks import float64_default
from ..presets import describe, for_task, make_skill
from ..tasks import TASKS
from .controller import fill_config
from .records import sse_ratio

ENGINES = ("local", "ray")


def grid(freqs_hz: Sequence[float], rates: Sequence[float]) -> list[tuple[float, float]]:
    """The Cartesian grid ``(freq_hz, rate)``, frequency-major."""
    return [(float(f), float(r)) for f in freqs_hz for r in rates]


def run_points(robot: str, points: Sequence[tuple[float, float]], periods: int, baseline_periods: int = 2,
               backend: str = "eager", freq_basis: str | None = None, nthread: int = 1, learner: str | None = None,
               progress: Callable[[int], None] | None = None, sensors: dict | None = None) -> list[dict]:
    """One batched simulation of the runs ``points`` (``(freq_hz, rate)`` each); one result per run:
    ``freq_hz``, ``rate``, ``sse_ratio``, ``sse_baseline`` and ``sse_last`` (rad^2), ``saturations``,
    ``per_period`` (the runner's records) and ``weights`` (the learned P-TP weights, nested lists).
    ``sensors``: the robots seen through :class:`~pcmp_torch.runtime.sensors.SensedBatchedPlant` with these
    options (run ``i`` of ``points`` with the seed ``seed + i``), ``None``: their exact state."""
    from ..sim import BatchedMujocoPlant
    from .batched import BatchedRunner
    from .sensors import SensedBatchedPlant

    torch.set_num_threads(1)
    learner, freq_basis, _ = _config(robot, learner, freq_basis)
    with float64_default():  # the task, skills and runner in float64 in every process (Ray workers too)
        task = TASKS[robot]()
        freqs, rates = [p[0] for p in points], [p[1] for p in points]
        skills = [make_skill(task, 2 * math.pi * f, freq_basis=freq_basis) for f in freqs]
        plant = None
        if sensors is not None:
            plant = SensedBatchedPlant(BatchedMujocoPlant(task.robot, len(points), compensation=task.compensation,
                                                          timestep=1e-3, nthread=nthread), **sensors)
        runner = BatchedRunner(task, skills, rates=rates, backend=backend, nthread=nthread, learner=learner,
                               plant=plant)
        records = runner.execute(freqs, periods=periods, baseline_periods=baseline_periods, progress=progress)
    results = []
    for f, r, recs, skill in zip(freqs, rates, records, skills, strict=True):
        base = [x["sse"] for x in recs if not x["learning"]]
        results.append({"freq_hz": f, "rate": r, "sse_ratio": sse_ratio(recs), "sse_baseline": base[-1],
                        "sse_last": recs[-1]["sse"], "saturations": sum(x["saturations"] for x in recs),
                        "sim_s": recs[-1]["t"], "per_period": recs, "weights": skill.ptp.weight.detach().tolist()})
    return results


def chunked(points: Sequence, chunks: int) -> list[list]:
    """``points`` in ``chunks`` contiguous pieces of nearly equal size (none empty)."""
    n = max(1, min(int(chunks), len(points)))
    size, extra = divmod(len(points), n)
    out, i = [], 0
    for c in range(n):
        j = i + size + (c < extra)
        out.append(list(points[i:j]))
        i = j
    return out


def sweep(robot: str, freqs_hz: Sequence[float], rates: Sequence[float] | None = None, periods: int = 12,
          baseline_periods: int = 2, engine: str = "local", chunks: int | None = None, backend: str = "eager",
          freq_basis: str | None = None, nthread: int = 1, progress: Callable[[int], None] | None = None,
          learner: str | None = None, sensors: dict | None = None) -> dict:
    """Run the grid ``freqs_hz x rates`` (module docstring); returns the ``results.json`` content:
    ``runs`` (one :func:`run_points` result per grid point, in grid order) and the settings (``config``:
    the preset's name or ``"custom"``, the learner, signal, P-TP structure and back end), ``wall_s`` and
    ``sim_s`` (simulated robot-seconds, all runs). ``progress(k)``: ``k`` more periods done (with Ray, per
    finished chunk). ``chunks``: Ray tasks (default: the cluster's CPUs). ``rates=None``: the one rate of
    the learner's preset (or the learner's own default). ``sensors``: options of
    :class:`~pcmp_torch.runtime.sensors.SensedBatchedPlant` (noise, quantisation, velocity, ...; run ``i``
    of the grid seeded ``seed + i`` on either engine, so the Ray grid measures as the local one), recorded in
    ``config``; ``None``: the exact state."""
    if robot not in TASKS:
        raise ValueError(f"robot: expected one of {tuple(TASKS)}, got {robot!r}")
    learner, freq_basis, rate = _config(robot, learner, freq_basis)
    rates = [rate] if rates is None else rates
    if engine not in ENGINES:
        raise ValueError(f"engine: expected one of {ENGINES}, got {engine!r}")
    if periods < baseline_periods + 1 or baseline_periods < 1:
        raise ValueError(f"periods/baseline_periods: need baseline_periods >= 1 and periods > baseline_periods, got "
                         f"{periods}, {baseline_periods}")
    if not freqs_hz or not rates:
        raise ValueError("freqs_hz/rates: give at least one of each")
    points = grid(freqs_hz, rates)
    tic = time.perf_counter()
    args = (periods, baseline_periods, backend, freq_basis, nthread, learner)
    if engine == "local":
        runs = run_points(robot, points, *args, progress=progress, sensors=sensors)
        n_chunks = 1
    else:
        runs, n_chunks = _on_ray(robot, points, args, chunks, progress, sensors)
    wall = time.perf_counter() - tic
    config = {"freq_basis": freq_basis, "learner": learner, "signal": "tau_b"}
    config = describe({**config, "rate": float(rates[0])} if len(rates) == 1 else config, backend=backend, dt=1e-3,
                      rates=[float(r) for r in rates], sensors=sensors)
    return {"robot": robot, "freqs_hz": [float(f) for f in freqs_hz], "rates": [float(r) for r in rates],
            "periods": periods, "baseline_periods": baseline_periods, "engine": engine, "chunks": n_chunks,
            "backend": backend, "freq_basis": freq_basis, "learner": learner, "config": config, "wall_s": wall,
            "sim_s": sum(r["sim_s"] for r in runs), "runs": runs}


def _config(robot: str, learner: str | None, freq_basis: str | None) -> tuple[str, str, float]:
    """``(learner, freq_basis, rate)``: each part not given from the task's preset (:func:`fill_config`)."""
    task = TASKS[robot]()
    learner, _, rate = fill_config(task, learner, "tau_b", None)
    return learner, freq_basis or for_task(task)["freq_basis"], rate


def _on_ray(robot: str, points: list, args: tuple, chunks: int | None, progress,
            sensors: dict | None) -> tuple[list[dict], int]:
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError("engine 'ray' needs Ray: pip install -e .[ray]") from exc
    if not ray.is_initialized():
        ray.init()
    n = chunks or max(1, int(ray.cluster_resources().get("CPU", 1)))
    pieces = chunked(points, n)
    task = ray.remote(num_cpus=1)(run_points)
    starts = [sum(len(p) for p in pieces[:i]) for i in range(len(pieces))]  # run i of the grid: seed + i, as locally
    pending = {task.remote(robot, piece, *args, sensors=_offset(sensors, start)): i
               for i, (piece, start) in enumerate(zip(pieces, starts, strict=True))}
    done: dict[int, list[dict]] = {}
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        i = pending.pop(ready[0])
        done[i] = ray.get(ready[0])
        if progress:
            progress(sum(len(r["per_period"]) for r in done[i]))
    return [r for i in range(len(pieces)) for r in done[i]], len(pieces)


def _offset(sensors: dict | None, start: int) -> dict | None:
    """The sensor options of a chunk whose first run is run ``start`` of the grid (its seed ``seed + start``)."""
    return None if sensors is None else {**sensors, "seed": sensors.get("seed", 0) + start}


def write(results: dict, out: Path) -> list[Path]:
    """``out/results.json`` and the summary plot ``out/sweep.png`` (SSE ratio over the grid)."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    return [out / "results.json", summary_plot(results, out / "sweep.png")]


def summary_plot(results: dict, path: Path) -> Path:
    """SSE without learning / after learning against the learning rate, one curve per frequency, and the
    SSE per period of every run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    styles = ("-", "--", ":", "-.")
    memory = results.get("learner", "fel") == "memory"
    symbol, unit = ("gain", "") if memory else ("iota", " 1/s")
    axis = "MemoryFEL gain per period" if memory else "FEL learning rate iota [1/s]"
    rates = sorted(results["rates"])
    for i, f in enumerate(results["freqs_hz"]):
        rows = sorted((r for r in results["runs"] if r["freq_hz"] == f), key=lambda r: r["rate"])
        ax[0].plot([r["rate"] for r in rows], [r["sse_ratio"] for r in rows], "o-", color=f"C{i % 10}", label=f"{f:g} Hz")
        for r in rows:
            ax[1].semilogy([p["sse"] for p in r["per_period"]], color=f"C{i % 10}", lw=0.8,
                           ls=styles[rates.index(r["rate"]) % len(styles)])
    for k, rate in enumerate(rates[: len(styles)]):  # the line style of each rate (the colour is the frequency)
        ax[1].plot([], [], color="k", lw=0.8, ls=styles[k], label=f"{symbol} {rate:g}{unit}")
    ax[0].set_xscale("log" if len(results["rates"]) > 1 and min(results["rates"]) > 0 else "linear")
    ax[0].set_xlabel(axis)
    ax[0].set_ylabel("SSE last baseline / last learning period")
    ax[0].legend(fontsize=8)
    ax[1].axvline(results["baseline_periods"] - 0.5, color="C2", lw=0.8, ls="--", label="learning on")
    ax[1].legend(fontsize=7, title="colour: frequency", title_fontsize=7)
    ax[1].set_xlabel("period")
    ax[1].set_ylabel("SSE per period [rad^2]")
    fig.suptitle(f"sweep on {results['robot']}: {len(results['runs'])} runs, {results['sim_s']:.0f} robot-s in "
                 f"{results['wall_s']:.1f} s wall")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path

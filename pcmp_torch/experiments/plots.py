"""Figures of a learning run (matplotlib, Agg backend, PNG files)."""

from __future__ import annotations

import math
from pathlib import Path

import torch


def learning_plots(log, out: Path, prefix: str = "", freq_basis: str = "gaussian") -> list[Path]:
    """Trajectories, torques, SSE per period and the learned weights; returns the written paths. The time plots
    mark where each frequency starts (grey, labelled) and where learning starts at it (green, dashed);
    ``freq_basis``: the P-TP's frequency structure, for the weights' axis names (:func:`weights_plot`)."""
    plt = _plt()
    t = torch.tensor(log.t)
    q, p_d = torch.stack(log.q), torch.stack(log.p_d)
    tau_b, tau_f = torch.stack(log.tau_b), torch.stack(log.tau_f)
    paths = []

    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for j in range(q.shape[1]):
        ax[0].plot(t, p_d[:, j], "--", lw=0.8, color=f"C{j}")
        ax[0].plot(t, q[:, j], lw=0.8, color=f"C{j}", label=f"q{j + 1}")
        ax[1].plot(t, (p_d[:, j] - q[:, j]), lw=0.8, color=f"C{j}", label=f"joint {j + 1}")
    ax[0].set_ylabel("joint position q [rad]\n(solid: measured, dashed: desired p_d)")
    ax[1].set_ylabel("tracking error p_d - q [rad]")
    ax[1].set_xlabel("time [s]")
    _mark_phases(ax, log.periods)
    ax[0].legend(ncol=8, fontsize=7, loc="upper right")
    paths.append(_save(fig, out / f"{prefix}trajectories.png"))

    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for j in range(q.shape[1]):
        ax[0].plot(t, tau_f[:, j], lw=0.8, color=f"C{j}", label=f"joint {j + 1}")
        ax[1].plot(t, tau_b[:, j], lw=0.8, color=f"C{j}")
    ax[0].set_ylabel("feed-forward tau_f (P-TP, eq 16) [Nm]")
    ax[1].set_ylabel("feedback tau_b (eq 20) [Nm]")
    ax[1].set_xlabel("time [s]")
    _mark_phases(ax, log.periods)
    ax[0].legend(ncol=8, fontsize=7, loc="upper right")
    paths.append(_save(fig, out / f"{prefix}torques.png"))

    fig, ax = plt.subplots(figsize=(7, 4))
    freqs = sorted({r["freq_hz"] for r in log.periods})
    for f in freqs:
        rows = [r for r in log.periods if r["freq_hz"] == f]
        ax.semilogy([r["period"] for r in rows], [r["sse"] for r in rows], "o-", label=f"{f} Hz")
    ax.set_xlabel("period (learning from period 2)")
    ax.set_ylabel("SSE per period [rad$^2$]")
    ax.legend()
    paths.append(_save(fig, out / f"{prefix}sse.png"))
    if log.weights:
        paths.append(weights_plot(log.weights[-1], out / f"{prefix}weights.png", freq_basis))
    return paths


def _mark_phases(axes, periods) -> None:
    """Vertical marks on every axis of ``axes``: where each frequency block starts (grey, its frequency in the
    first axis) and where learning starts in it (green, dashed), from the per-window records (each ends at
    its ``t``; a window starts where the previous one ended)."""
    start, prev = 0.0, None
    for r in periods:
        if prev is None or r["freq_hz"] != prev["freq_hz"]:
            for a in axes:
                a.axvline(start, color="0.5", lw=0.8)
            axes[0].annotate(f"{r['freq_hz']:g} Hz", (start, 1.0), xycoords=("data", "axes fraction"), fontsize=7,
                             xytext=(2, -10), textcoords="offset points")
        if r["learning"] and (prev is None or not prev["learning"] or r["freq_hz"] != prev["freq_hz"]):
            for a in axes:
                a.axvline(start, color="C2", lw=0.8, ls="--", label="learning on" if a is axes[-1] else None)
        start, prev = r["t"], r
    if any(r["learning"] for r in periods):
        handles = [h for h in axes[-1].get_lines() if h.get_label() == "learning on"][:1]
        axes[-1].legend(handles=handles, fontsize=7, loc="upper right")


def weights_plot(weight: torch.Tensor, path: Path, freq_basis: str = "gaussian") -> Path:
    """Heat maps of every joint's learned P-TP weight matrix ``v`` (M phase kernels x K frequency terms), one
    panel per joint, one colour scale in Nm: every weight is a torque, both with the Gaussian frequency
    kernels (eq 18) and with the polynomial factors ``x^j``, ``x = Omega / Omega_r`` (dimensionless)."""
    plt = _plt()
    n, _, k = weight.shape
    fig, ax = plt.subplots(1, n, figsize=(2.2 * n + 1.2, 3.2), sharey=True, squeeze=False)
    vmax = float(weight.abs().max()) or 1.0
    for j, a in enumerate(ax[0]):
        im = a.imshow(weight[j].T.numpy(), aspect="auto", origin="lower", cmap="coolwarm", vmin=-vmax, vmax=vmax)
        a.set_title(f"joint {j + 1}")
        a.set_xlabel("phase kernel i")
    if freq_basis == "poly":
        ax[0, 0].set_yticks(range(k), [f"x^{p}" for p in range(k)])
        ax[0, 0].set_ylabel("frequency factor\n(x = Omega / Omega_r)")
    else:
        ax[0, 0].set_ylabel("frequency kernel j (eq 18)")
    fig.subplots_adjust(left=0.07, right=0.9, bottom=0.18, top=0.88, wspace=0.08)
    fig.colorbar(im, cax=fig.add_axes((0.92, 0.18, 0.012, 0.7)), label="weight v_ij [Nm]")
    return _save(fig, path, tight=False)


def _save(fig, path: Path, tight: bool = True) -> Path:
    """Write ``fig`` as PNG and close it (``tight=False`` for figures with a shared colorbar)."""
    if tight:
        fig.tight_layout()
    fig.savefig(path, dpi=90)
    _plt().close(fig)
    return path


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def afo_plots(typical: dict, grids: dict, out: Path) -> list[Path]:
    """Figs 2-3 (input vs approximation, phase offset, frequency) and the offset distribution."""
    plt = _plt()
    t = typical["t"]
    paths = []
    for name in ("sinusoid", "non-sinusoidal"):
        fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for cls, style in (("AFO", "C0"), ("PAFO", "C3")):
            r = typical[(name, cls)]
            ax[0].plot(t, r["q_hat"], color=style, lw=0.8, label=f"{cls} q_hat")
            ax[1].plot(t, r["offset"], color=style, lw=0.8, label=cls)
            ax[2].plot(t, r["omega"] / (2 * torch.pi), color=style, lw=0.8, label=cls)
        ax[0].plot(t, typical[(name, "AFO")]["q"], "k--", lw=0.8, label="input q")
        ax[0].set_ylabel("q, q_hat")
        ax[1].set_ylabel("phase - input phase [rad]")
        ax[2].set_ylabel("Omega [Hz]")
        ax[2].set_xlabel("time [s]")
        for a in ax:
            a.legend(fontsize=7)
        fig.suptitle(f"AFO vs P-AFO, {name} input (kappa 20, eta 2, m 4, coefficients 0.5)")
        paths.append(_save(fig, out / f"afo_{name}.png"))
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5), sharey=True)
    for a, name in zip(ax, ("sinusoid", "non-sinusoidal"), strict=True):
        for cls, color in (("AFO", "C0"), ("PAFO", "C3")):
            a.hist(grids[(name, cls)].numpy(), bins=40, range=(-math.pi, math.pi), color=color, alpha=0.6, label=cls)
        a.set_title(name)
        a.set_xlabel("converged phase offset [rad]")
        a.legend()
    ax[0].set_ylabel("runs")
    paths.append(_save(fig, out / "afo_offset_distribution.png"))
    return paths


def swing_plots(task, curves: dict, profiles: dict, log, baseline: int, out: Path) -> list[Path]:
    """Figs 4-5: desired motion over phase, SSE per period per frequency, 1 Hz run, learned vs ID torque."""
    plt = _plt()
    paths = []
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    phi = torch.arange(task.path.shape[0]) * 2 * math.pi / task.path.shape[0]
    for j in range(task.n):
        ax[0].plot(phi, task.path[:, j], label=f"q{j + 1}")
    ax[0].set_xlabel("phase [rad]")
    ax[0].set_ylabel("desired q_d [rad]")
    ax[0].legend(fontsize=7, ncol=2)
    for f, sse in curves.items():
        ax[1].semilogy(range(len(sse)), sse, "o-", ms=3, label=f"{f} Hz")
    ax[1].axvline(baseline - 0.5, color="k", lw=0.5)
    ax[1].set_xlabel(f"period (learning from period {baseline})")
    ax[1].set_ylabel("SSE per period [rad$^2$]")
    ax[1].legend()
    paths.append(_save(fig, out / "swing_sse.png"))
    fig, ax = plt.subplots(len(profiles), 1, figsize=(8, 2.6 * len(profiles)), sharex=True)
    for a, (f, (phase, learned, target)) in zip(ax, profiles.items(), strict=True):
        for j in range(learned.shape[1]):
            a.plot(phase, target[:, j], "--", color=f"C{j}", lw=0.8)
            a.plot(phase, learned[:, j], color=f"C{j}", lw=0.8)
        a.set_ylabel(f"{f} Hz: tau [Nm]")
    ax[0].set_title("learned tau_f (solid) vs MuJoCo inverse dynamics minus compensation (dashed)")
    ax[-1].set_xlabel("phase [rad]")
    paths.append(_save(fig, out / "swing_torques_vs_id.png"))
    paths.extend(learning_plots(log, out, prefix="swing_1hz_"))
    return paths


def phase_shift_plots(traces: dict, out: Path) -> list[Path]:
    """Fig 6: tracking error and phase offset of the reused skill under AFO and P-AFO."""
    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(10, 5.5), sharex=True)
    for col, cls in enumerate(("AFO", "PAFO")):
        for i, ((_, c), lg) in enumerate((k, v) for k, v in traces.items() if k[0] == cls):
            t = torch.tensor(lg.t)
            err = (torch.stack(lg.p_d) - torch.stack(lg.q)).norm(dim=-1)
            ax[0, col].plot(t, err, lw=0.7, color=f"C{i}", label=str(c))
            ph = torch.tensor(lg.phase)
            ax[1, col].plot(t, ph, lw=0.5, color=f"C{i}")
        ax[0, col].set_title(cls)
        ax[0, col].legend(fontsize=7)
    ax[0, 0].set_ylabel("|q_demo - q| [rad]")
    ax[1, 0].set_ylabel("oscillator phase [rad]")
    for a in ax[1]:
        a.set_xlabel("time [s]")
    return [_save(fig, out / "phase_shift.png")]


def elbow_plots(records: list, rel: list, weights: list, stages: tuple, log, out: Path) -> list[Path]:
    """Fig 8: frequency, SSE, weight convergence over time; snapshots of one joint's weights."""
    plt = _plt()
    t = [r["t"] for r in records]
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    ax[0].plot(log.t, [o / (2 * math.pi) for o in log.omega], lw=0.8)
    ax[0].set_ylabel("commanded frequency [Hz]")
    ax[1].semilogy(t, [r["sse"] for r in records], "o-", ms=3)
    ax[1].set_ylabel("SSE per 5 s [rad$^2$]")
    ax[2].plot(t, rel)
    ax[2].set_ylabel("|v - v_final| / |v_final|")
    ax[2].set_xlabel("time [s]")
    for a in ax:
        for s in stages:
            a.axvline(s, color="k", lw=0.6)
    bounds = (0.0, *stages)
    for s, name in zip(bounds, ("1: no feed-forward", "2: learning (FEL)", "3: frozen, validation"), strict=False):
        ax[0].annotate(f"stage {name}", (s, 1.0), xycoords=("data", "axes fraction"), fontsize=7, xytext=(3, -11),
                       textcoords="offset points")
    ax[0].set_title("Panda elbow stretching, frequency sweep 0.1-0.45 Hz (Fig 8)", fontsize=9)
    paths = [_save(fig, out / "elbow_learning.png")]
    picks = [len(weights) // 4, len(weights) // 2, len(weights) - 1]
    fig, ax = plt.subplots(1, 3, figsize=(11, 3.2))
    joint = 3  # joint 4, the Panda's elbow-like joint, carries the largest share of the load
    vmax = float(weights[-1][joint].abs().max())
    for a, i in zip(ax, picks, strict=True):
        im = a.imshow(weights[i][joint].T.numpy(), aspect="auto", origin="lower", cmap="coolwarm", vmin=-vmax, vmax=vmax)
        a.set_title(f"joint 4 weights, t = {t[i]:.0f} s")
        a.set_xlabel("phase kernel i")
    ax[0].set_ylabel("frequency kernel j (eq 18)")
    fig.colorbar(im, ax=ax, label="weight v_ij [Nm]")
    paths.append(_save(fig, out / "elbow_weights.png", tight=False))
    return paths


def elbow_leader_plot(rows: list, log, leader, out: Path) -> Path:
    """The leader-driven elbow run: the leader's pace and the oscillator's ``Omega / 2 pi``, the SSE per period of
    every plateau (second half) by stage, the oscillator's phase offset to the leader's fundamental."""
    plt = _plt()
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    ax[0].plot(log.t, [leader.source.freq_hz(t) for t in log.t], "k", lw=1.0, label="leader's pace")
    ax[0].plot(log.t, [o / (2 * math.pi) for o in log.omega], lw=0.8, label="oscillator $\\Omega / 2\\pi$ (eqs 2-7)")
    ax[0].set_ylabel("frequency [Hz]")
    ax[0].legend(fontsize=7, loc="lower right")
    colours = {"no feed-forward": "tab:red", "learning": "tab:blue", "frozen": "tab:green"}
    for stage, c in colours.items():
        sel = [r for r in rows if r["stage"] == stage]
        ax[1].semilogy([(r["from_s"] + r["to_s"]) / 2 for r in sel], [r["sse"] for r in sel], "o", color=c, ms=4,
                       label=stage)
    ax[1].set_ylabel("SSE per period [rad$^2$]")
    ax[1].legend(fontsize=7, loc="upper right")
    d = [leader.offset_to([t], [p]) for t, p in zip(log.t[::20], log.phase[::20], strict=True)]
    ax[2].plot(log.t[::20], d, lw=0.6)
    ax[2].set_ylabel("phase offset to the leader [rad]")
    ax[2].set_xlabel("time [s]")
    firsts = [r for i, r in enumerate(rows) if i == 0 or r["pass"] != rows[i - 1]["pass"]]
    for a in ax:
        for r in rows:
            a.axvline(r["from_s"], color="0.85", lw=0.5)  # a change of pace
        for r in firsts:
            a.axvline(r["from_s"], color="k", lw=0.7)
    for r in firsts:
        ax[0].annotate(f"pass {r['pass'] + 1}: {r['stage']}", (r["from_s"], 1.0), xycoords=("data", "axes fraction"),
                       fontsize=7, xytext=(3, -11), textcoords="offset points")
    ax[0].annotate("lead-in", (0.0, 1.0), xycoords=("data", "axes fraction"), fontsize=7, xytext=(3, -11),
                   textcoords="offset points")
    ax[0].set_title("Panda elbow stretching led by a measured elbow, paces 0.1-0.45 Hz", fontsize=9)
    return _save(fig, out / "elbow_leader.png")

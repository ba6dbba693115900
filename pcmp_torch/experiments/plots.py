"""Figures of a learning run (matplotlib, Agg backend, PNG files)."""

from __future__ import annotations

from pathlib import Path

import torch


def learning_plots(log, out: Path) -> list[Path]:
    """Trajectories, torques, SSE per period and the learned weights; returns the written paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = torch.tensor(log.t)
    q, p_d = torch.stack(log.q), torch.stack(log.p_d)
    tau_b, tau_f = torch.stack(log.tau_b), torch.stack(log.tau_f)
    paths = []

    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for j in range(q.shape[1]):
        ax[0].plot(t, p_d[:, j], "--", lw=0.8, color=f"C{j}")
        ax[0].plot(t, q[:, j], lw=0.8, color=f"C{j}", label=f"q{j + 1}")
        ax[1].plot(t, (p_d[:, j] - q[:, j]), lw=0.8, color=f"C{j}")
    ax[0].set_ylabel("joint position [rad]\n(dashed: desired)")
    ax[0].legend(ncol=7, fontsize=7)
    ax[1].set_ylabel("tracking error [rad]")
    ax[1].set_xlabel("time [s]")
    paths.append(_save(fig, out / "trajectories.png"))

    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for j in range(q.shape[1]):
        ax[0].plot(t, tau_f[:, j], lw=0.8, color=f"C{j}")
        ax[1].plot(t, tau_b[:, j], lw=0.8, color=f"C{j}")
    ax[0].set_ylabel("feed-forward tau_f [Nm]")
    ax[1].set_ylabel("feedback tau_b [Nm]")
    ax[1].set_xlabel("time [s]")
    paths.append(_save(fig, out / "torques.png"))

    fig, ax = plt.subplots(figsize=(7, 4))
    freqs = sorted({r["freq_hz"] for r in log.periods})
    for f in freqs:
        rows = [r for r in log.periods if r["freq_hz"] == f]
        ax.semilogy([r["period"] for r in rows], [r["sse"] for r in rows], "o-", label=f"{f} Hz")
    ax.set_xlabel("period (learning from period 2)")
    ax.set_ylabel("SSE per period [rad$^2$]")
    ax.legend()
    paths.append(_save(fig, out / "sse.png"))
    return paths


def weights_plot(weight: torch.Tensor, out: Path, joint: int = 0) -> Path:
    """Heat map of one joint's P-TP weight matrix ``v`` (M x K)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4))
    im = ax.imshow(weight[joint].detach().T, aspect="auto", origin="lower", cmap="coolwarm")
    ax.set_xlabel("phase kernel i")
    ax.set_ylabel("frequency kernel j")
    fig.colorbar(im, label="v_ij [Nm]")
    return _save(fig, out)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path

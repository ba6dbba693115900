"""On-line FEL vs supervised fitting vs gradient descent through the differentiable rollout.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/online_vs_gradient.py [--quick] [--out runs/compare]

Writes ``results.json``, ``table.md`` and ``sse_vs_periods.png`` to ``--out``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from pcmp_torch.experiments import compare


def table(results: dict) -> str:
    rows = ["| task | method | periods executed | periods to 10% SSE | final SSE / no-FF | unseen-freq SSE / no-FF | compute [s] |",
            "|---|---|---|---|---|---|---|"]
    for task, res in results.items():
        for name in compare.METHODS:
            if name not in res:
                continue
            m = res[name]
            final = ", ".join(f"{f} Hz {v:.3f}" for f, v in m["final_sse_ratio"].items())
            rows.append(f"| {task} | {name} | {m['periods_executed']} | {m['periods_to_target']} | {final} | "
                        f"{m['unseen_sse_ratio']:.3f} ({res['unseen_hz']} Hz) | {m['compute_wall_s']:.1f} |")
    return "\n".join(rows)


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(6 * len(results), 4), squeeze=False)
    for ax, (task, res) in zip(axes[0], results.items(), strict=True):
        for name in compare.METHODS:
            if name in res and res[name]["curve"]:
                ax.semilogy([s for _, s in res[name]["curve"]], "o-", ms=3, label=name)
        ax.set_title(f"{task} ({', '.join(map(str, res['freqs_hz']))} Hz alternating)")
        ax.set_xlabel("periods executed")
        ax.set_ylabel("SSE / SSE without feed-forward")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default="runs/compare")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = compare.run(quick=args.quick)
    (out / "results.json").write_text(json.dumps(results, indent=2))
    (out / "table.md").write_text(table(results) + "\n")
    plot(results, out / "sse_vs_periods.png")
    print(table(results))
    return results


if __name__ == "__main__":
    main()

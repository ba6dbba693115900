"""
P-TP + feedback-error learning on the MuJoCo LWR-4
==================================================

The P-CMP of the paper's section 4.2 on the simulated KUKA LWR-4: every joint swings at 1 Hz under a
compliant controller (Kp = 50 Nm/rad) while the plant compensates the robot's own rigid-body model, as
the KUKA controller does. What is left (joint friction and the error of the compliant loop) is
learned on-line by the P-TP with feedback-error learning (eq 21, iota = 10): two periods without
learning, then six with. The tracking error per period (SSE) falls, and the feed-forward torque
``tau_f`` takes over from the feedback torque ``tau_b``. This is the paper's configuration
(``presets.PAPER``: Gaussian frequency kernels, FEL); the task's own default, ``presets.RECOMMENDED``, is what
``Runner(task, make_skill(task, omega))`` runs when nothing is named.
"""

import math

import matplotlib.pyplot as plt
import torch

from pcmp_torch.presets import PAPER, make_skill
from pcmp_torch.runtime import Runner
from pcmp_torch.tasks import swing_task

torch.set_num_threads(1)

task = swing_task()
f_hz = 1.0
skill = make_skill(task, 2 * math.pi * f_hz, freq_basis=PAPER["freq_basis"])  # P-AFO + P-DMP + empty P-TP (25 x 6)
runner = Runner(task, skill, rate=PAPER["rate"], learner=PAPER["learner"])     # the public API ("reference" back end)
records = runner.execute(f_hz, periods=8, baseline_periods=2)

sse = [r["sse"] for r in records]
for i, r in enumerate(records):
    print(f"period {i + 1}: learning {r['learning']!s:5}  SSE {r['sse']:.4f} rad^2")
print(f"SSE of the last baseline period / the last learning period: {sse[1] / sse[-1]:.1f}x")

log = runner.log
t = torch.tensor(log.t)
tau_b = torch.stack(log.tau_b)
tau_f = torch.stack(log.tau_f)

fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
ax[0].semilogy(range(1, len(sse) + 1), sse, "o-")
ax[0].axvline(2.5, color="k", lw=0.8, ls="--")
ax[0].set_xlabel("period")
ax[0].set_ylabel("SSE [rad$^2$]")
ax[0].set_title("tracking error (learning from period 3)")
ax[1].plot(t, tau_b[:, 1], label=r"$\tau_b$ (feedback), joint 2")
ax[1].plot(t, tau_f[:, 1], label=r"$\tau_f$ (P-TP), joint 2")
ax[1].set_xlabel("time [s]")
ax[1].set_ylabel("torque [Nm]")
ax[1].legend()
fig.tight_layout()

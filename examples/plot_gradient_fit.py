"""
Gradient fitting with torch.optim
=================================

The primitives' weights are ordinary ``nn.Parameter`` tensors, so the same P-TP that FEL learns on-line
can be fitted by gradient descent. Here a P-TP (eqs 16-18, 25 phase x 6 frequency kernels on
[0, 4 pi]) learns the inverse dynamics of a 1-DOF pendulum swinging ``q = 0.5 sin(phi)`` from samples
at six frequencies from 0.5 to 2 Hz, first with :func:`pcmp_torch.learn.fit_ptp` (L-BFGS), then with a plain
``torch.optim.Adam`` loop on ``ptp.weight``. Both are evaluated at 1.5 Hz, a frequency not in the data,
where the frequency kernels interpolate between their neighbours. (With fewer training frequencies
nothing constrains the kernels in between and the interpolation is poor: see :doc:`/learning`.)
"""

import math

import matplotlib.pyplot as plt
import torch

import pcmp_torch as pc

torch.set_num_threads(1)
torch.set_default_dtype(torch.float64)

MASS, LENGTH, DAMPING, G = 1.0, 0.5, 0.5, 9.81
INERTIA = MASS * LENGTH**2


def torque(phase: torch.Tensor, omega: torch.Tensor) -> torch.Tensor:
    """Inverse dynamics of the pendulum along q = 0.5 sin(phase) at frequency omega, [N, 1]."""
    q = 0.5 * torch.sin(phase)
    qd = 0.5 * omega * torch.cos(phase)
    qdd = -0.5 * omega**2 * torch.sin(phase)
    return (INERTIA * qdd + DAMPING * qd + MASS * G * LENGTH * torch.sin(q))[:, None]


phase = torch.linspace(0, 2 * math.pi, 201)[:-1]
train_hz = (0.5, 0.75, 1.0, 1.25, 1.75, 2.0)
ph = phase.repeat(len(train_hz))
om = torch.tensor(train_hz).repeat_interleave(len(phase)) * 2 * math.pi
tau = torque(ph, om)

ptp = pc.PTP(1, n_phase=25, n_freq=6, freq_range=(0.0, 4 * math.pi))
history = pc.learn.fit_ptp(ptp, ph, om, tau, iters=10)
print(f"L-BFGS: mean squared error {history[0]:.3g} -> {history[-1]:.3g} Nm^2")

adam_ptp = pc.PTP(1, n_phase=25, n_freq=6, freq_range=(0.0, 4 * math.pi))
opt = torch.optim.Adam(adam_ptp.parameters(), lr=0.2)
basis = adam_ptp.basis(ph, om)                        # normalised activations, [N, 25, 6]
for _ in range(300):
    opt.zero_grad()
    loss = (adam_ptp.evaluate(basis) - tau).pow(2).mean()
    loss.backward()
    opt.step()
print(f"Adam, 300 steps: mean squared error {loss.item():.3g} Nm^2")

test_om = torch.full_like(phase, 2 * math.pi * 1.5)
true = torque(phase, test_om)[:, 0]
with torch.no_grad():
    lbfgs_tau = ptp(phase, test_om)[:, 0]
    adam_tau = adam_ptp(phase, test_om)[:, 0]
for name, est in (("L-BFGS", lbfgs_tau), ("Adam", adam_tau)):
    rel = float((est - true).norm() / true.norm())
    print(f"{name}: relative error at the unseen 1.5 Hz: {rel:.3f}")

fig, ax = plt.subplots(figsize=(6, 3.5))
ax.plot(phase, true, "k", label="inverse dynamics, 1.5 Hz")
ax.plot(phase, lbfgs_tau, "--", label="P-TP, fit_ptp (L-BFGS)")
ax.plot(phase, adam_tau, ":", label="P-TP, Adam")
ax.set_xlabel("phase [rad]")
ax.set_ylabel("torque [Nm]")
ax.legend()
fig.tight_layout()

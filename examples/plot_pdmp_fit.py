"""
P-DMP: fit a demonstration, roll it out at other frequencies
============================================================

A periodic DMP (eqs 8-11) is fitted by batch regression of the target forcing term (eq 12) to one
period of a two-joint demonstration at 1 Hz. Rolled out at 0.5, 1 and 2 Hz the same weights give the
same path in phase: the frequency changes the period, not the shape.
"""

import math

import matplotlib.pyplot as plt
import torch

import pcmp_torch as pc

torch.set_num_threads(1)
torch.set_default_dtype(torch.float64)

dt, omega = 1e-3, 2 * math.pi
phase = torch.arange(1000) * dt * omega
y = torch.stack([0.5 * torch.sin(phase) + 0.1 * torch.cos(2 * phase), 0.3 * torch.cos(phase)], -1)
yd = omega * torch.stack([0.5 * torch.cos(phase) - 0.2 * torch.sin(2 * phase), -0.3 * torch.sin(phase)], -1)
ydd = omega**2 * torch.stack([-0.5 * torch.sin(phase) - 0.4 * torch.cos(2 * phase), -0.3 * torch.cos(phase)], -1)

dmp = pc.PDMP(2, n_kernels=25)
residual = dmp.fit(phase, omega, y, yd, ydd)
print(f"RMS residual of the forcing-term fit per joint: {residual.numpy()}")

fig, ax = plt.subplots(1, 2, figsize=(8, 3.5))
for f_hz in (0.5, 1.0, 2.0):
    w = 2 * math.pi * f_hz
    steps = round(3 / f_hz / dt)                       # three periods
    ph = pc.kernels.wrap_phase(torch.arange(steps) * dt * w)
    with torch.no_grad():
        trace = dmp.rollout(ph, w, dt, state=dmp.initial_state(y[0]))
    last = slice(steps - steps // 3, steps)            # the last period
    ax[0].plot(ph[last], trace.y[last, 0], ".", ms=1, label=f"{f_hz} Hz")
    ax[1].plot(trace.y[last, 0], trace.y[last, 1], lw=1, label=f"{f_hz} Hz")
    nearest = torch.round(ph[last] / (2 * math.pi) * len(phase)).long() % len(phase)
    err = (trace.y[last] - y[nearest]).abs().max()
    print(f"{f_hz} Hz: largest distance to the demonstration at the same phase, last period: {err:.4f} rad")
ax[0].plot(phase, y[:, 0], "k", lw=0.8, label="demonstration")
ax[0].set_xlabel("phase [rad]")
ax[0].set_ylabel("joint 1 [rad]")
ax[0].legend()
ax[1].plot(y[:, 0], y[:, 1], "k", lw=0.8)
ax[1].set_xlabel("joint 1 [rad]")
ax[1].set_ylabel("joint 2 [rad]")
fig.tight_layout()

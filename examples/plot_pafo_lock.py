"""
P-AFO locking onto a periodic signal
====================================

The phase-synchronised adaptive oscillator (eqs 2-7) estimates the phase and the frequency of a
periodic input. Here the input is a non-sinusoidal 0.8 Hz signal and the oscillator starts at 1.2 Hz
from eight different initial phases. The frequency estimate converges to 0.8 Hz, and, because the
P-AFO has no ``B_1 sin(phi)`` term, every run ends at the same phase: the phase of the input's
fundamental cosine (see :doc:`/design`, section "P-AFO phase").
"""

import math

import matplotlib.pyplot as plt
import torch

import pcmp_torch as pc

torch.set_num_threads(1)
torch.set_default_dtype(torch.float64)

dt, seconds, f_in = 2e-3, 20.0, 0.8
omega_in = 2 * math.pi * f_in
t = torch.arange(round(seconds / dt)) * dt
x = omega_in * t
signal = torch.cos(x) + 0.4 * torch.sin(2 * x) + 0.2 * torch.cos(3 * x + 1.0)

osc = pc.PAFO(order=4, kappa=20.0, eta=2.0)
n_runs = 8
state = osc.initial_state((n_runs,), phase=torch.linspace(0, 2 * math.pi, n_runs + 1)[:-1],
                          omega=2 * math.pi * 1.2, coef=0.0)
trace = osc(signal[:, None].expand(-1, n_runs), dt, state=state)   # time-first [T, n_runs]

# phase offset to the input's fundamental cosine, wrapped to (-pi, pi]
offset = torch.remainder(trace.phase - x[:, None] + math.pi, 2 * math.pi) - math.pi

fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
last = slice(-round(3 / dt), None)                   # the last 3 s
ax[0].plot(t[last], signal[last], "k", label="input")
ax[0].plot(t[last], trace.q_hat[last, 0], "--", label="P-AFO estimate (eq 5)")
ax[0].legend(loc="upper right")
ax[1].plot(t, trace.omega / (2 * math.pi))
ax[1].axhline(f_in, color="k", lw=0.8)
ax[1].set_ylabel("frequency [Hz]")
ax[2].plot(t, offset)
ax[2].set_ylabel("phase offset [rad]")
ax[2].set_xlabel("time [s]")
fig.tight_layout()

print(f"final frequency estimates [Hz]: {(trace.omega[-1] / (2 * math.pi)).numpy().round(4)}")
print(f"final phase offsets [rad]:      {offset[-1].numpy().round(4)}")

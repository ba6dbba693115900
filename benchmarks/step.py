"""One full 7-DOF P-CMP control step at batch 1 (P-AFO + P-DMP + P-TP + FEL update + controller),
in every execution path of pcmp_torch, beside the same step in plain NumPy and the peers' DMP-only steps
(movement_primitives DMP.step with "euler" and "euler-cython", pydmps DMPs_rhythmic.step; 7 DOF, 25
kernels), all measured side by side in this one run (interleaved rounds: a change of load hits all alike).

    bash benchmarks/setup && .venv-bench/bin/python benchmarks/step.py [--out runs/bench_step.json]
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

import numpy as np
import torch
from _common import DT, N_DOF, N_KERNELS, interleaved, reference_step, setup, system, write


class NumpyStep:
    """The benchmarked step written in plain NumPy (float64), from the same module's parameters:
    P-AFO with input normalisation (eqs 2-7), P-DMP (eqs 8-11), P-TP (eqs 16-18), eq 20, FEL (eq 21)."""

    def __init__(self, skill, ctrl, fel) -> None:
        osc, dmp, ptp = skill.oscillator, skill.dmp, skill.ptp
        self.osc, self.dmp_cfg, self.ptp_cfg = osc, dmp, ptp
        self.ci = osc.cos_index.numpy().copy()
        self.si = osc.sin_index.numpy().copy()
        self.dc, self.pc, self.fc = (t.numpy().copy() for t in (dmp.centres, ptp.phase_centres, ptp.freq_centres))
        self.W = dmp.weight.detach().numpy().copy()
        self.g = dmp.goal.detach().numpy().copy()
        self.V = ptp.weight.detach().numpy().copy()
        self.kp, self.kd = float(ctrl.kp), float(ctrl.kd)
        self.rate = fel.rate

    def reset(self, state) -> None:
        o, d = state.osc, state.dmp
        self.phase, self.omega = float(o.phase), float(o.omega)
        self.a, self.b, self.scale = o.a.numpy().copy(), o.b.numpy().copy(), float(o.scale)
        self.level = float(o.level) if o.level is not None else 0.5 * self.scale * self.scale
        self.y, self.z = d.y.numpy().copy(), d.z.numpy().copy()

    @staticmethod
    def _softmax(x: np.ndarray) -> np.ndarray:
        e = np.exp(x - x.max())
        return e / e.sum()

    def __call__(self, u: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        osc, dt = self.osc, DT
        ct, st = np.cos(self.ci * self.phase), np.sin(self.si * self.phase)
        eps = min(max(u / self.scale, -5.0), 5.0) - (self.a @ ct + self.b @ st)
        c = abs(self.omega) / (2 * math.pi) if osc.per_period else 1.0  # rates per period (own frequency, Hz)
        coupling = osc.kappa * c * eps * math.sin(self.phase)
        self.phase = (self.phase + dt * (self.omega - coupling)) % (2 * math.pi)
        self.omega = max(self.omega - dt * c * coupling, osc.omega_min)
        e = osc.eta * dt * c * eps
        self.a, self.b = self.a + e * ct, self.b + e * st
        w = dt * c / osc.scale_time  # two-stage mean-square filter: level r_1, then s^2 / 2
        s2 = (1.0 - w) * self.scale * self.scale + 2.0 * w * self.level
        self.level += w * (u * u - self.level)
        self.scale = max(math.sqrt(s2), 1e-9 * osc.input_scale)
        ph, om, dmp = self.phase, self.omega, self.dmp_cfg
        f = self.W @ self._softmax(dmp.width * (np.cos(ph - self.dc) - 1.0))
        zd = om * (dmp.alpha_z * (dmp.beta_z * (self.g - self.y) - self.z) + f)
        self.z = self.z + dt * zd
        self.y = self.y + dt * om * self.z
        ptp = self.ptp_cfg
        basis = np.outer(self._softmax(ptp.phase_width * (np.cos(ph - self.pc) - 1.0)),
                         self._softmax(-ptp.freq_width * (om - self.fc) ** 2))
        tau_f = self.V.reshape(N_DOF, -1) @ basis.ravel()
        tau_b = self.kp * (self.y - q) + self.kd * (om * self.z - qd)
        self.V += (dt * self.rate) * tau_b[:, None, None] * basis
        return tau_b + tau_f


def _inputs(k: int) -> tuple[float, np.ndarray, np.ndarray]:
    return math.cos(2 * math.pi * k * DT), 0.01 * np.sin(np.arange(N_DOF) + k * DT), np.zeros(N_DOF)


def pcmp_paths() -> dict[str, Callable[[], object]]:
    """The step of each pcmp_torch path as a callable (and the NumPy version, checked equal first): the
    reference modules three ways (no autograd, inference mode, autograd on as a plain loop runs them) and
    each fused back end three ways (:func:`fused_steps`)."""
    res = {}
    skill, ctrl, fel = system()
    state0 = skill.initial_state(coef=0.1)
    q_in = torch.tensor(1.0)
    q, qd = (torch.from_numpy(v) for v in _inputs(0)[1:])
    for mode, label in (("no_grad", ""), ("inference_mode", ", inference_mode"), ("autograd on", ", autograd on")):
        skill, ctrl, fel = system()
        res[f"pcmp_torch reference (modules, eager{label})"] = reference_step(skill, ctrl, fel, state0, q_in, q, qd, mode)

    # NumPy version: equal to the reference over 300 steps before it is timed (inputs set in place)
    skill, ctrl, fel = system()
    npstep = NumpyStep(skill, ctrl, fel)
    npstep.reset(state0)
    q_ref, qd_ref, u_ref = q.clone(), qd.clone(), q_in.clone()
    reference = reference_step(skill, ctrl, fel, state0, u_ref, q_ref, qd_ref)
    for k in range(300):
        u, qn, qdn = _inputs(k)
        u_ref.fill_(u)
        q_ref.copy_(torch.from_numpy(qn))
        qd_ref.copy_(torch.from_numpy(qdn))
        err = float(np.abs(npstep(u, qn, qdn) - reference().numpy()).max())
        if err > 1e-12:
            raise AssertionError(f"NumPy step differs from the reference by {err}")
    u, qn, qdn = _inputs(0)
    res["plain NumPy (same step)"] = lambda: npstep(u, qn, qdn)
    for backend in ("eager", "compile", "aoti"):
        res.update(fused_steps(backend))
    return res


def fused_steps(backend: str) -> dict[str, Callable[[], object]]:
    """The fused step on ``backend`` three ways: the default (safe step, input guard), with the LWR-4's torque
    and rate limits, and ``unsafe=True`` (the plain step)."""
    import warnings

    from pcmp_torch.fast import FusedStep
    from pcmp_torch.safety import UnsafeWarning, robot_limits

    _, qn, _ = _inputs(0)
    steps = {}
    for name, options in (("", {}), (" + lwr4 limits", {"limits": robot_limits("lwr4")}), (" unsafe", {"unsafe": True})):
        skill, ctrl, fel = system()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UnsafeWarning)
            fs = FusedStep(skill, ctrl, DT, fel, backend=backend, **options)
        fs.reset(skill.initial_state(coef=0.1))
        fs.meas[fs.layout.u], fs.meas[fs.layout.q] = 1.0, torch.from_numpy(qn)
        steps[f"pcmp_torch fused, {backend}{name}"] = fs.run
    return steps


def peer_paths() -> dict[str, Callable[[], object]]:
    """The peers' DMP-only steps as callables, 7 DOF and 25 kernels, from a fitted demonstration."""
    from movement_primitives.dmp import DMP
    from pydmps.dmp_rhythmic import DMPs_rhythmic

    T = np.linspace(0.0, 1.0, 1001)
    Y = np.stack([np.sin(2 * np.pi * T + i) for i in range(N_DOF)], 1)
    res = {}
    for fn in ("euler", "euler-cython"):
        dmp = DMP(n_dims=N_DOF, execution_time=1.0, dt=DT, n_weights_per_dim=N_KERNELS, int_dt=DT)
        dmp.imitate(T, Y)
        dmp.configure(start_y=Y[0], goal_y=Y[-1])
        y, yd = Y[0].copy(), np.zeros(N_DOF)

        def mp_step(dmp=dmp, fn=fn, y=y, yd=yd):
            if dmp.t > 0.9:  # stay within the execution time
                dmp.reset()
            return dmp.step(y, yd, step_function=fn)

        res[f"movement_primitives DMP.step ({fn}), DMP only"] = mp_step
    rh = DMPs_rhythmic(n_dmps=N_DOF, n_bfs=N_KERNELS, dt=DT)
    rh.imitate_path(Y.T)
    res["pydmps DMPs_rhythmic.step, DMP only"] = rh.step
    return res


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=0.05, help="time per entry and round (15 rounds, median)")
    parser.add_argument("--out", default="runs/bench_step.json")
    args = parser.parse_args(argv)
    setup()
    res = interleaved({**pcmp_paths(), **peer_paths()}, args.seconds)
    base = res["movement_primitives DMP.step (euler), DMP only"]
    print(f"{'path':58s} {'us/step':>9s} {'vs mp euler':>12s}")
    for name, s in res.items():
        print(f"{name:58s} {s * 1e6:9.2f} {s / base:12.2f}")
    fastest = min(v for k, v in res.items() if k.startswith("pcmp_torch"))
    print(f"fastest pcmp_torch full step / movement_primitives euler DMP-only step = {fastest / base:.2f} (target <= 1)")
    write(args.out, {"seconds_per_step": res, "ratio_fastest_to_mp_euler": fastest / base,
                     "ratios_to_mp_euler": {k: v / base for k, v in res.items()}})
    return res


if __name__ == "__main__":
    main()

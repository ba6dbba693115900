"""A differentiable MuJoCo step: ``(q, qd, tau) -> (q', qd')`` as a ``torch.autograd.Function``.

Forward runs the real simulator (``mj_step``, the plant's compensation and torque clipping included).
Backward uses MuJoCo's finite-differenced transition matrices ``mjd_transitionFD`` (``dx' = A dx + B du``,
centred differences) at the step's state and control, chained with

* the compensation's state Jacobian ``d comp / d(q, qd)`` (central differences of ``mj_inverse`` on the
  robot's own model), since the applied torque is ``clip(tau + comp(q, qd))``;
* the clipping: joints that saturated pass no gradient to ``tau`` (and none through ``comp``).

Only models whose every degree of freedom is an actuated robot joint (``lwr4``, ``panda``) are
supported: the state ``x = (q, qd)`` must be the whole MuJoCo state.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch

from .plant import MujocoPlant


class DifferentiableStep:
    """Differentiable one-step transition of a :class:`MujocoPlant` (same model and compensation).

    ``step(q, qd, tau)`` with tensors ``[n]`` (float64) returns ``(q_next, qd_next)`` and supports
    ``backward``. It uses its own ``MjData``: the plant's state is not touched.
    """

    def __init__(self, plant: MujocoPlant, eps: float = 1e-6) -> None:
        if len(plant.passive_dofs) or plant.model.nv != plant.n or plant.model.na:
            raise ValueError("plant: the differentiable step needs a model whose state is the robot's (q, qd) only")
        self.plant = plant
        self.eps = float(eps)
        self.data = mujoco.MjData(plant.model)
        n = plant.n
        self._A = np.zeros((2 * n, 2 * n))
        self._B = np.zeros((2 * n, n))

    def _comp_jacobian(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        n, h = self.plant.n, 1e-6
        J = np.zeros((n, 2 * n))
        if self.plant.compensation == "none":
            return J
        x = np.concatenate([q, qd])
        for i in range(2 * n):
            xp, xm = x.copy(), x.copy()
            xp[i] += h
            xm[i] -= h
            J[:, i] = (self.plant.compensation_torque(xp[:n], xp[n:]) - self.plant.compensation_torque(xm[:n], xm[n:])) / (2 * h)
        return J

    def forward_np(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, need_jac: bool):
        p, m, d = self.plant, self.plant.model, self.data
        d.qpos[p.qpos_adr], d.qvel[p.dof_adr] = q, qd
        total = tau + p.compensation_torque(q, qd)
        ctrl = np.clip(total, p.tau_min, p.tau_max)
        d.ctrl[:] = ctrl
        jac = None
        if need_jac:
            mujoco.mjd_transitionFD(m, d, self.eps, True, self._A, self._B, None, None)
            mask = (ctrl == total).astype(float)
            Bm = self._B * mask  # columns of saturated joints carry no gradient
            jac = (self._A + Bm @ self._comp_jacobian(q, qd), Bm)
        mujoco.mj_step(m, d)
        return d.qpos[p.qpos_adr].copy(), d.qvel[p.dof_adr].copy(), jac

    def __call__(self, q: torch.Tensor, qd: torch.Tensor, tau: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        n = self.plant.n
        for name, t in (("q", q), ("qd", qd), ("tau", tau)):
            if not isinstance(t, torch.Tensor) or t.shape != (n,):
                raise ValueError(f"{name}: expected a tensor of shape [{n}]")
            if not bool(torch.isfinite(t).all()):
                raise ValueError(f"{name}: contains NaN or infinite values")
        return _MujocoStep.apply(q, qd, tau, self)


class _MujocoStep(torch.autograd.Function):
    @staticmethod
    def forward(ctx, q, qd, tau, stepper: DifferentiableStep):
        need = any(ctx.needs_input_grad[:3])
        qn, qdn, jac = stepper.forward_np(
            q.detach().cpu().double().numpy(), qd.detach().cpu().double().numpy(), tau.detach().cpu().double().numpy(), need
        )
        if need:
            ctx.save_for_backward(torch.from_numpy(jac[0].copy()), torch.from_numpy(jac[1].copy()))
        return torch.from_numpy(qn).to(q), torch.from_numpy(qdn).to(q)

    @staticmethod
    def backward(ctx, g_q, g_qd):
        A, B = ctx.saved_tensors
        g = torch.cat([g_q, g_qd]).to(A)
        gx = A.T @ g
        n = g_q.shape[0]
        return gx[:n].to(g_q), gx[n:].to(g_q), (B.T @ g).to(g_q), None

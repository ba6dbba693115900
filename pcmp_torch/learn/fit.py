"""Gradient-based fitting of the primitives' Parameters with ordinary ``torch.optim`` optimizers.

The on-line rules (:class:`~pcmp_torch.learn.RLS`, :class:`~pcmp_torch.learn.FEL`) and these fits
update the same Parameters; only the "optimizer" differs.

* :func:`fit_dmp_rollout`: P-DMP weights and goal from a demonstration, with the loss on the
  *integrated* rollout (back-propagation through eqs 8-9), not only on the forcing term.
* :func:`fit_ptp`: P-TP weights from logged ``(phase, omega, torque)`` samples (e.g. the torques
  applied during a run, or MuJoCo inverse dynamics of the task).
* :func:`closed_loop_loss`: tracking loss of a stretch of controller + P-TP + plant, differentiable
  through :class:`~pcmp_torch.sim.diff.DifferentiableStep` (episodic gradient descent).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from .._checks import as_tensor, check_count, check_dt
from ..control import CompliantController
from ..dmp import PDMP, DMPState
from ..torque import PTP

OptimizerFactory = Callable[[list[torch.nn.Parameter]], torch.optim.Optimizer]


def _lbfgs(params):
    return torch.optim.LBFGS(params, lr=1.0, max_iter=20, tolerance_grad=1e-12, tolerance_change=1e-16,
                             line_search_fn="strong_wolfe")


def _run(optimizer: torch.optim.Optimizer, loss_fn: Callable[[], torch.Tensor], iters: int) -> list[float]:
    history = []

    def closure():
        optimizer.zero_grad()
        loss = loss_fn()
        loss.backward()
        return loss

    for _ in range(iters):
        history.append(float(optimizer.step(closure).detach()))
    return history


def fit_dmp_rollout(
    dmp: PDMP,
    phase: torch.Tensor,
    omega: torch.Tensor | float,
    y: torch.Tensor,
    dt: float,
    state: DMPState | None = None,
    iters: int = 10,
    optimizer: OptimizerFactory = _lbfgs,
    skip: int = 0,
) -> list[float]:
    """Fit ``dmp.weight`` and ``dmp.goal`` so that ``dmp.rollout(phase, omega, dt, state).y`` matches
    ``y [T, n_dof]`` (mean squared error over steps ``skip:``). Returns the loss per iteration.

    Weights and goal are identifiable only up to ``w_i + alpha_z beta_z g`` (eq 8 with a normalised
    basis that sums to 1): adding ``c`` to every ``w_i`` equals moving ``g`` by ``c / (alpha_z beta_z)``.
    Default optimizer: L-BFGS with strong-Wolfe line search and tight tolerances."""
    check_dt(dt)
    check_count("iters", iters)
    y = as_tensor("y", y, dmp.weight)
    if y.dim() != 2 or y.shape != (phase.shape[0], dmp.n_dof):
        raise ValueError(f"y: expected shape [{phase.shape[0]}, {dmp.n_dof}], got {tuple(y.shape)}")
    state = state or dmp.initial_state(y[0])
    opt = optimizer([dmp.weight, dmp.goal])
    return _run(opt, lambda: (dmp.rollout(phase, omega, dt, state).y[skip:] - y[skip:]).pow(2).mean(), iters)


def fit_ptp(
    ptp: PTP,
    phase: torch.Tensor,
    omega: torch.Tensor,
    tau: torch.Tensor,
    iters: int = 10,
    optimizer: OptimizerFactory = _lbfgs,
    weight_decay: float = 0.0,
) -> list[float]:
    """Fit ``ptp.weight`` to logged torques: minimise ``mean |ptp(phase, omega) - tau|^2`` (+ an optional
    ``weight_decay * mean v^2``). ``phase, omega`` ``[N]``, ``tau`` ``[N, n_dof]``."""
    check_count("iters", iters)
    tau = as_tensor("tau", tau, ptp.weight)
    if tau.shape != (phase.shape[0], ptp.n_dof):
        raise ValueError(f"tau: expected shape [{phase.shape[0]}, {ptp.n_dof}], got {tuple(tau.shape)}")
    basis = ptp.basis(phase, omega).detach()
    opt = optimizer([ptp.weight])

    def loss():
        err = (ptp.evaluate(basis) - tau).pow(2).mean()
        return err + weight_decay * ptp.weight.pow(2).mean() if weight_decay else err

    return _run(opt, loss, iters)


def closed_loop_loss(
    ptp: PTP,
    ctrl: CompliantController,
    step: Callable[[torch.Tensor, torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]],
    q0: torch.Tensor,
    qd0: torch.Tensor,
    p_d: torch.Tensor,
    pd_d: torch.Tensor,
    pdd_d: torch.Tensor,
    phase: torch.Tensor,
    omega: torch.Tensor,
) -> torch.Tensor:
    """Sum over ``T`` steps of ``|p_d - q|^2`` under ``tau = ctrl(...) + ptp(phase, omega)`` driving
    ``step`` (e.g. a :class:`~pcmp_torch.sim.diff.DifferentiableStep`); ``p_d, pd_d, pdd_d [T, n]``,
    ``phase, omega [T]``. Differentiable with respect to ``ptp.weight``."""
    q, qd = q0, qd0
    loss = q0.new_zeros(())
    basis = ptp.basis(phase, omega)
    for k in range(p_d.shape[0]):
        tau = ctrl(p_d[k], pd_d[k], pdd_d[k], q, qd) + ptp.evaluate(basis[k])
        q, qd = step(q, qd, tau)
        loss = loss + (p_d[k] - q).pow(2).sum()
    return loss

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

from .._checks import as_tensor, check_count, check_dt, check_positive
from ..control import CompliantController
from ..dmp import PDMP, DMPState
from ..torque import PTP

OptimizerFactory = Callable[[list[torch.nn.Parameter]], torch.optim.Optimizer]


def _lbfgs(params):
    return torch.optim.LBFGS(params, lr=1.0, max_iter=20, tolerance_grad=1e-12, tolerance_change=1e-16,
                             line_search_fn="strong_wolfe")


def _run(
    optimizer: torch.optim.Optimizer,
    loss_fn: Callable[[], torch.Tensor],
    iters: int,
    progress: Callable[[int, float], None] | None = None,
    tol: float | None = None,
) -> list[float]:
    """Up to ``iters`` optimizer steps; the loss at the start of each. With ``tol``, stop after the first step
    that starts at a loss ``<= tol`` (converged: the step can only lower it further)."""
    history = []

    def closure():
        optimizer.zero_grad()
        loss = loss_fn()
        loss.backward()
        return loss

    for i in range(iters):
        history.append(float(optimizer.step(closure).detach()))
        if progress is not None:
            progress(i, history[-1])
        if tol is not None and history[-1] <= tol:
            break
    return history


def fit_dmp_rollout(
    dmp: PDMP,
    phase: torch.Tensor,
    omega: torch.Tensor | float,
    y: torch.Tensor,
    dt: float,
    state: DMPState | None = None,
    iters: int = 1,
    optimizer: OptimizerFactory = _lbfgs,
    skip: int = 0,
    *,
    yd: torch.Tensor | None = None,
    ydd: torch.Tensor | None = None,
    warm_start: bool = True,
    progress: bool | Callable[[int, float], None] = False,
    tol: float | None = None,
) -> list[float]:
    """Fit ``dmp.weight`` and ``dmp.goal`` so that the integrated P-DMP (eqs 8-9) reproduces a demonstration.

    ``y[k]`` is the demonstrated position at ``phase[k]``, the samples ``dt`` apart. The rollout starts at
    sample 0 from ``state`` and ``dmp.rollout(phase[:-1], omega, dt, state).y`` is compared with ``y[1:]``
    (mean squared error over the rollout steps ``skip:``).

    Parameters
    ----------
    dmp : PDMP
        Its ``weight`` and ``goal`` are fitted in place.
    phase : Tensor ``[T]``
        Phase phi of each sample.
    omega : Tensor ``[T]`` or float
        Frequency Omega (rad/s) of each sample.
    y : Tensor ``[T, n_dof]``
        Demonstrated positions.
    dt : float
        Sample spacing, seconds.
    state : DMPState, optional
        State at sample 0. Default: the data's, ``y0 = y[0]``, ``z0 = yd[0] / Omega`` (eq 9), so that the
        rollout has no start-up transient and ``skip`` is not needed.
    iters : int
        Optimizer steps (for L-BFGS: outer iterations). One suffices after the warm start (see Cost).
    optimizer : callable
        ``params -> torch.optim.Optimizer``; default L-BFGS with strong-Wolfe line search and tight
        tolerances (up to 20 rollouts per iteration, plus line-search evaluations).
    skip : int
        Rollout steps left out of the loss.
    yd, ydd : Tensor ``[T, n_dof]``, optional
        Demonstrated velocity and acceleration, for ``state`` and the warm start. Default: second-order
        finite differences of ``y`` (``torch.gradient``, one-sided at the ends), which suit smooth data;
        for noisy data compute them with :func:`pcmp_torch.learn.fit_demonstration`.
    warm_start : bool
        Start from the batch regression :meth:`PDMP.fit` (eq 12) to ``y, yd, ydd`` (default); ``False``
        starts from the current ``dmp.weight`` and ``dmp.goal``.
    progress : bool or callable
        ``True`` shows a tqdm bar (loss, rollouts so far); a callable is called as
        ``progress(iteration, loss)`` after each optimizer step. Default: silent.
    tol : float, optional
        Convergence tolerance on the loss: stop after the first optimizer step that starts at a loss
        ``<= tol`` (``iters`` is then the most steps taken). Default: always ``iters`` steps.

    Returns
    -------
    list of float
        The loss at the start of each optimizer step.

    Notes
    -----
    Weights and goal are identifiable only up to ``w_i + alpha_z beta_z g`` (eq 8 with a normalised basis
    that sums to 1): adding ``c`` to every ``w_i`` equals moving ``g`` by ``c / (alpha_z beta_z)``.

    Cost: every loss evaluation is one rollout of ``T - 1`` steps plus its backward pass (about 1 s for
    2000 steps of 2 DOF, measured on this project's 2-core machine while other jobs shared it); one L-BFGS
    iteration takes up to 20 of them plus line-search evaluations. Measured on the README Quick
    start's motion over 2 s (2000 samples, 25 kernels; ``benchmarks/quickstart.py --part fit``): the defaults
    take 26 rollouts (27 s) to a relative RMS error of 2.1e-4; ``iters=2`` takes 52 rollouts for the same
    2.1e-4; the former defaults (zero weights, ``z0 = 0``, no warm start, 10 iterations) took 233 rollouts
    (282 s) and reached only 1.4e-2.
    """
    check_dt(dt)
    check_count("iters", iters)
    check_count("skip", skip, minimum=0)
    if tol is not None:
        check_positive("tol", tol)
    y = as_tensor("y", y, dmp.weight)
    phase = as_tensor("phase", phase, dmp.weight)
    if phase.dim() != 1 or phase.shape[0] < 2:
        raise ValueError(f"phase: expected shape [T] with T >= 2, got {tuple(phase.shape)}")
    T = phase.shape[0]
    if y.shape != (T, dmp.n_dof):
        raise ValueError(f"y: expected shape [{T}, {dmp.n_dof}], got {tuple(y.shape)}")
    if skip >= T - 1:
        raise ValueError(f"skip: must be < T - 1 = {T - 1} (the rollout has T - 1 steps), got {skip}")
    omega = as_tensor("omega", omega, dmp.weight).expand(T)
    if yd is None:
        yd = torch.gradient(y, spacing=dt, dim=0, edge_order=2)[0]
    if ydd is None:
        ydd = torch.gradient(yd, spacing=dt, dim=0, edge_order=2)[0]
    for name, v in (("yd", yd), ("ydd", ydd)):
        if tuple(v.shape) != (T, dmp.n_dof):
            raise ValueError(f"{name}: expected shape [{T}, {dmp.n_dof}], got {tuple(v.shape)}")
    yd = as_tensor("yd", yd, dmp.weight)
    if warm_start:
        dmp.fit(phase, omega, y, yd, ydd)
    if state is None:
        state = dmp.initial_state(y[0], yd[0] / omega[0])
    target = y[1:][skip:]
    rollouts = 0

    def loss():
        nonlocal rollouts
        rollouts += 1
        return (dmp.rollout(phase[:-1], omega[:-1], dt, state).y[skip:] - target).pow(2).mean()

    opt = optimizer([dmp.weight, dmp.goal])
    if progress is not True:
        return _run(opt, loss, iters, progress or None, tol)
    try:
        from tqdm.auto import tqdm
    except ImportError as exc:
        raise ImportError("progress=True needs tqdm (pip install 'pcmp-torch[experiments]')") from exc
    with tqdm(total=iters, desc="fit_dmp_rollout", unit="iter") as bar:

        def show(_i: int, value: float) -> None:
            bar.set_postfix(loss=f"{value:.3g}", rollouts=rollouts)
            bar.update()

        return _run(opt, loss, iters, show, tol)


def fit_ptp(
    ptp: PTP,
    phase: torch.Tensor,
    omega: torch.Tensor,
    tau: torch.Tensor,
    iters: int = 10,
    optimizer: OptimizerFactory = _lbfgs,
    weight_decay: float = 0.0,
    *,
    tol: float | None = None,
) -> list[float]:
    """Fit ``ptp.weight`` to logged torques: minimise ``mean |ptp(phase, omega) - tau|^2`` (+ an optional
    ``weight_decay * mean v^2``). ``phase, omega`` ``[N]``, ``tau`` ``[N, n_dof]``. ``tol``: stop after the
    first optimizer step that starts at a loss ``<= tol`` (as :func:`fit_dmp_rollout`); returns the loss at
    the start of each step."""
    check_count("iters", iters)
    if tol is not None:
        check_positive("tol", tol)
    tau = as_tensor("tau", tau, ptp.weight)
    if tau.shape != (phase.shape[0], ptp.n_dof):
        raise ValueError(f"tau: expected shape [{phase.shape[0]}, {ptp.n_dof}], got {tuple(tau.shape)}")
    basis = ptp.basis(phase, omega).detach()
    opt = optimizer([ptp.weight])

    def loss():
        err = (ptp.evaluate(basis) - tau).pow(2).mean()
        return err + weight_decay * ptp.weight.pow(2).mean() if weight_decay else err

    return _run(opt, loss, iters, tol=tol)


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

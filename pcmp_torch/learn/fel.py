"""Feedback-error learning of P-TP weights (eq 21; Kawato 1990, Nakanishi & Schaal 2004).

The feedback torque ``tau_b`` of the compliant controller (eq 20) is the learning signal: whatever
the feedback has to supply, the feed-forward P-TP should supply instead.

``rule="weighted"`` (default; docs/design.md, section 'Weighted FEL rule')
    ``v_ij <- v_ij + dt * iota * tau_b * psi_i Psi_j / sum(psi Psi)``: each kernel learns in
    proportion to its normalised activation, so ``tau_f`` learns the *shape* of the torque profile.
``rule="literal"``
    Eq 21 as printed, ``v_ij <- v_ij + dt * iota * tau_b`` for every kernel: all ``v_ij`` of a joint
    move together and ``tau_f`` can only learn a constant (kept for comparison).

Eq 21 is a rate per second, integrated here with explicit Euler over ``dt``.

Normalisation (``normalise=True``, default; beyond the paper, which has only the Gaussian kernels): one update
changes ``tau_f`` at the sample by ``dt * iota * tau_b * |p|^2 |f|^2`` (``p`` the normalised phase factor,
``f`` the frequency factor, the basis ``p (x) f``). With the normalised Gaussian kernels of eq 18 ``f`` sums
to one, so ``|f|^2 <= 1``; the ``"poly"`` structure's ``f = (1, x, .., x^(K-1))``, ``x = Omega / Omega_r`` up
to 2 in the range (4 beyond it), has ``|f|^2`` up to 1365 with K = 6: a gain of that much more at the top of
the range, where eq 21's explicit update overshoots and diverges (measured on a 2-joint point mass at 2 Hz, K =
6, iota 10: SSE 120 -> 3e7 in 25 periods; K = 3 and the Gaussian kernels learn). The normalised rule uses
``f / max(1, |f|^2)`` in the update: the gain at the sample is at most that of kernels summing to one, for
every structure, ``n_freq`` and ``Omega``, and eq 21 is unchanged wherever ``|f|^2 <= 1`` (every Gaussian P-TP,
so the paper's configuration exactly). ``normalise=False`` is eq 21 as printed on any structure.

Learning gate: with ``gate`` set (Nm, per joint or scalar), samples where any ``|tau_b|`` exceeds it
are not learned from (an external push is not task dynamics). ``None`` (default) learns always.
When ``tau_b`` has batch dimensions the updates of all samples are averaged (one shared primitive).
"""

from __future__ import annotations

from typing import Any

import torch

from .._checks import as_tensor, check_dt, check_last_dim, check_positive
from ..torque import PTP
from ._base import OnlineLearner


class FeedbackLearner(OnlineLearner):
    """What the feedback-error learners share: the P-TP they train, the learning gate, the counters
    ``updates`` / ``gated``, and :meth:`step`'s validation, gate and anti-windup mask; a subclass applies the
    update (``_apply``)."""

    def __init__(self, ptp: PTP, gate: float | None = None) -> None:
        if not isinstance(ptp, PTP):
            raise TypeError(f"ptp: expected a PTP, got {type(ptp).__name__}")
        if gate is not None:
            check_positive("gate", gate)
        self.ptp = ptp
        self.gate = None if gate is None else float(gate)
        w = ptp.weight.detach()
        self.updates = torch.zeros((), dtype=torch.int64, device=w.device)
        self.gated = torch.zeros((), dtype=torch.int64, device=w.device)

    @torch.no_grad()
    def step(
        self,
        phase: torch.Tensor | float,
        omega: torch.Tensor | float,
        tau_b: torch.Tensor,
        dt: float,
        basis: torch.Tensor | tuple[torch.Tensor, torch.Tensor] | None = None,
        active: torch.Tensor | None = None,
    ) -> bool:
        """Apply one update with feedback torque ``tau_b [..., n_dof]`` at ``(phase, omega) [...]``.

        ``basis``: the P-TP activations at ``(phase, omega)`` if already computed, either the
        ``[..., M, K]`` basis or its factors ``([..., M], [..., K])`` (``PCMPOutput.factors``).
        ``active``: boolean ``[n_dof]`` mask of the joints that learn from this sample (anti-windup: a
        joint whose command saturated cannot reduce its error, so integrating its ``tau_b`` only winds
        up ``tau_f`` beyond the actuator's limit). Returns ``False`` when the learning gate rejected the
        sample, ``True`` otherwise.
        """
        check_dt(dt)
        tau_b, basis, active = check_step_inputs(self.ptp, phase, omega, tau_b, basis, active)
        if self.gate is not None and not bool(self.admits(tau_b)):
            self.gated += 1
            return False
        if active is not None:
            tau_b = tau_b * active.to(tau_b.dtype)
        self._apply(omega, tau_b, basis, dt)
        self.updates += 1
        return True

    def admits(self, tau_b: torch.Tensor) -> torch.Tensor:
        """The learning gate: boolean tensor, ``False`` when some ``|tau_b|`` exceeds ``gate``."""
        return gate_admits(self.gate, tau_b)

    def _apply(self, omega, tau_b: torch.Tensor, basis, dt: float) -> None:
        raise NotImplementedError


class FEL(FeedbackLearner):
    """On-line feedback-error learning of a :class:`~pcmp_torch.PTP` (eq 21).

    Parameters
    ----------
    ptp : PTP
        The torque primitive trained in place.
    rate : float
        iota, the learning rate (1/s), > 0. Paper: 10.
    rule : {"weighted", "literal"}
        See the module docstring.
    gate : float, optional
        Learning gate on ``|tau_b|`` (Nm); ``None`` disables it.
    normalise : bool
        The weighted rule's update with the frequency factor ``f / max(1, |f|^2)`` (module docstring,
        "Normalisation"): the same gain for every P-TP structure; no change on the Gaussian kernels of eq 18.
        Default True.
    """

    _state_names = ("updates", "gated")

    def __init__(self, ptp: PTP, rate: float = 10.0, rule: str = "weighted", gate: float | None = None,
                 normalise: bool = True) -> None:
        super().__init__(ptp, gate)
        check_positive("rate", rate)
        if rule not in ("weighted", "literal"):
            raise ValueError(f"rule: expected 'weighted' or 'literal', got {rule!r}")
        if not isinstance(normalise, bool):
            raise TypeError(f"normalise: expected a bool, got {type(normalise).__name__}")
        self.rate = float(rate)
        self.rule = rule
        self.normalise = normalise

    def _config(self) -> dict[str, Any]:
        return {"rate": self.rate, "rule": self.rule, "gate": self.gate, "normalise": self.normalise,
                "shape": tuple(self.ptp.weight.shape)}

    def _apply(self, omega, tau_b: torch.Tensor, basis, dt: float) -> None:
        self.ptp.weight.add_(self.increment(tau_b, basis, dt))

    def increment(
        self, tau_b: torch.Tensor, basis: torch.Tensor | tuple[torch.Tensor, torch.Tensor], dt: float,
        rate: float | torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The weight change ``[n_dof, M, K]`` of one update of eq 21 (averaged over batch dims; no checks).

        ``rate``: iota for this update instead of :attr:`rate` (a 0-dim tensor in the per-run fused step of
        :mod:`pcmp_torch.fused`, where every run of a batch has its own learning rate).

        With the basis given as factors ``(p, f)`` the weighted rule is ``sum_b p^T (tau_b f)``, an
        ``[M, B] x [B, n_dof K]`` product that never forms the ``[B, M, K]`` basis; for one sample
        (``B = 1``) it is an outer product, computed elementwise (the same products, no sum), which a
        compiler fuses into its own loops instead of calling a GEMM."""
        ptp = self.ptp
        d, m, k = ptp.n_dof, ptp.n_phase, ptp.n_freq
        tb = tau_b.reshape(-1, d)
        scale = dt * (self.rate if rate is None else rate) / max(tb.shape[0], 1)
        if self.rule == "literal":
            return (scale * tb.sum(0))[:, None, None].expand(d, m, k)
        # Gaussian kernels (eq 18) are a softmax: |f|^2 <= (sum f)^2 = 1, the normalisation divides by 1
        normalise = self.normalise and self.ptp.freq_basis != "gaussian"
        if isinstance(basis, tuple):
            p, f = basis
            if normalise:
                f = f / (f * f).sum(-1, keepdim=True).clamp(min=1.0)
            if tb.shape[0] == 1:  # one sample: the outer product tau_b (x) p (x) f, in the weights' layout
                return (scale * tb).reshape(d, 1, 1) * (p.reshape(m, 1) * f.reshape(1, k))
            x = ((scale * tb)[:, :, None] * f.reshape(-1, 1, k)).reshape(-1, d * k)
            return (p.reshape(-1, m).T @ x).reshape(m, d, k).permute(1, 0, 2)
        if normalise:  # the frequency factor is the basis summed over the phase kernels (they sum to one)
            f = basis.sum(-2)
            basis = basis / (f * f).sum(-1).clamp(min=1.0)[..., None, None]
        return scale * (tb.T @ basis.reshape(-1, m * k)).reshape(d, m, k)


def gate_admits(gate: float | None, tau_b: torch.Tensor) -> torch.Tensor:
    """The learning gate shared by the feedback-error learners: ``False`` when some ``|tau_b| > gate``."""
    if gate is None:
        return torch.ones((), dtype=torch.bool, device=tau_b.device)
    return (tau_b.abs() <= gate).all()


def check_step_inputs(
    ptp: PTP,
    phase: torch.Tensor | float,
    omega: torch.Tensor | float,
    tau_b: torch.Tensor,
    basis: torch.Tensor | tuple[torch.Tensor, torch.Tensor] | None,
    active: torch.Tensor | None,
) -> tuple[torch.Tensor, torch.Tensor | tuple[torch.Tensor, torch.Tensor], torch.Tensor | None]:
    """Validate the arguments of a feedback-error learner's ``step``; returns ``tau_b`` as a tensor, the
    basis (computed from ``(phase, omega)`` when not given) and ``active`` as a boolean ``[n_dof]`` mask
    (or ``None``)."""
    w = ptp.weight
    tau_b = as_tensor("tau_b", tau_b, w)
    check_last_dim("tau_b", tau_b, ptp.n_dof)
    if basis is None:
        basis = ptp.factors(phase, omega)
    if isinstance(basis, tuple):
        if len(basis) != 2 or basis[0].shape[-1] != ptp.n_phase or basis[1].shape[-1] != ptp.n_freq:
            raise ValueError(f"basis: expected factors of shapes [..., {ptp.n_phase}] and [..., {ptp.n_freq}]")
        batch = basis[0].shape[:-1]
    else:
        if basis.shape[-2:] != (ptp.n_phase, ptp.n_freq):
            raise ValueError(f"basis: expected shape [..., {ptp.n_phase}, {ptp.n_freq}], got {tuple(basis.shape)}")
        batch = basis.shape[:-2]
    if batch != tau_b.shape[:-1]:
        raise ValueError(f"tau_b: batch shape {tuple(tau_b.shape[:-1])} differs from phase/omega's {tuple(batch)}")
    if active is not None:
        active = torch.as_tensor(active, dtype=torch.bool, device=w.device)
        if active.shape != (ptp.n_dof,):
            raise ValueError(f"active: expected a boolean mask of shape [{ptp.n_dof}], got {tuple(active.shape)}")
    return tau_b, basis, active

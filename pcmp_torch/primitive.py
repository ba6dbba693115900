"""The periodic compliant movement primitive, P-CMP (eq 1).

``h(Omega, phi) = [p_d; pd_d; pdd_d; tau_f]``: an oscillator (P-AFO or AFO) extracts phase and
frequency from an input signal (or a commanded frequency drives the phase), the P-DMP turns them
into the desired trajectory and the P-TP into the feed-forward torque.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import torch
from torch import nn

from ._checks import as_tensor, check_dt
from ._config import VERSION, check_before_load
from .dmp import PDMP, DMPState
from .kernels import product_basis, wrap_phase
from .oscillator import AFO, PAFO, AdaptiveOscillator, OscillatorState
from .torque import PTP


class PCMPState(NamedTuple):
    """State of a :class:`PCMP`: the oscillator's and the P-DMP's."""

    osc: OscillatorState
    dmp: DMPState


class PCMPOutput(NamedTuple):
    """``h`` of eq 1 plus the phase and frequency that produced it (``[..., n_dof]`` / ``[...]``) and the
    two factors of the P-TP's normalised activations, ``[..., M]`` and ``[..., K]`` (so that a learner
    need not recompute them; :attr:`basis` is their ``[..., M, K]`` outer product)."""

    p: torch.Tensor
    pd: torch.Tensor
    pdd: torch.Tensor
    tau_f: torch.Tensor
    phase: torch.Tensor
    omega: torch.Tensor
    phase_basis: torch.Tensor
    freq_basis: torch.Tensor

    @property
    def basis(self) -> torch.Tensor:
        """The P-TP's normalised activations ``[..., M, K]`` (eq 16)."""
        return product_basis(self.phase_basis, self.freq_basis)

    @property
    def factors(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(phase_basis, freq_basis)``, the form :meth:`FEL.step` takes as ``basis``."""
        return self.phase_basis, self.freq_basis


class PCMP(nn.Module):
    """Composition of eq 1: oscillator -> (P-DMP, P-TP).

    Parameters
    ----------
    oscillator : AdaptiveOscillator
        A :class:`~pcmp_torch.PAFO` (recommended) or :class:`~pcmp_torch.AFO`.
    dmp : PDMP
        The kinematic primitive.
    ptp : PTP
        The torque primitive; must have ``ptp.n_dof == dmp.n_dof``.

    Notes
    -----
    A learned skill is ``PCMP.state_dict()`` (all weights, kernel centres and each part's configuration,
    checked field by field on load) or, self-contained, the file of :meth:`save` / :meth:`load`. When the P-DMP and the
    P-TP have the same phase kernels (``N = M`` and the same width, as with the defaults), one
    evaluation of the normalised phase basis (eqs 10, 16) serves both.
    """

    def __init__(self, oscillator: AdaptiveOscillator, dmp: PDMP, ptp: PTP) -> None:
        super().__init__()
        if not isinstance(oscillator, AdaptiveOscillator):
            raise TypeError(f"oscillator: expected a PAFO or AFO, got {type(oscillator).__name__}")
        if not isinstance(dmp, PDMP):
            raise TypeError(f"dmp: expected a PDMP, got {type(dmp).__name__}")
        if not isinstance(ptp, PTP):
            raise TypeError(f"ptp: expected a PTP, got {type(ptp).__name__}")
        if ptp.n_dof != dmp.n_dof:
            raise ValueError(f"ptp: n_dof {ptp.n_dof} differs from dmp.n_dof {dmp.n_dof}")
        self.oscillator = oscillator
        self.dmp = dmp
        self.ptp = ptp
        self.register_load_state_dict_pre_hook(check_before_load)  # all parts' configurations before any copy
        # same phase kernels (N = M, same width: the centres depend on N only): one evaluation serves both
        self._shared_phase_basis = dmp.n_kernels == ptp.n_phase and dmp.width == ptp.phase_width

    @property
    def n_dof(self) -> int:
        return self.dmp.n_dof

    def save(self, path: str | Path) -> Path:
        """Write the whole skill to ``path``: the parts' classes and configurations, the ``state_dict``
        (weights in their dtype) and the format version; :meth:`load` rebuilds it from the file alone,
        and ``torch.load(path, weights_only=True)`` reads it (a dict of plain values and tensors)."""
        path = Path(path)
        parts = {name: {"class": type(m).__name__, "config": m.config()}
                 for name, m in (("oscillator", self.oscillator), ("dmp", self.dmp), ("ptp", self.ptp))}
        torch.save({"format": SKILL_FORMAT, "version": VERSION, "parts": parts, "state_dict": self.state_dict()}, path)
        return path

    @classmethod
    def load(cls, path: str | Path, map_location: str | torch.device = "cpu") -> PCMP:
        """Rebuild a skill written by :meth:`save` (same outputs bit for bit); ``ValueError`` if ``path`` is
        not such a file or its version is unknown."""
        try:
            blob = torch.load(path, map_location=map_location, weights_only=True)
        except FileNotFoundError:
            raise
        except Exception as exc:  # torch.load raises many types on junk
            raise ValueError(f"path: {path} is not a readable skill file ({type(exc).__name__}: {exc})") from exc
        if not isinstance(blob, dict) or blob.get("format") != SKILL_FORMAT:
            raise ValueError(f"path: {path} is not a {SKILL_FORMAT} file (PCMP.save)")
        if blob.get("version") != VERSION:
            raise ValueError(f"path: {path} has format version {blob.get('version')!r}, this version reads {VERSION}")
        parts, sd = blob["parts"], blob["state_dict"]
        osc_cls = _OSCILLATORS.get(parts["oscillator"]["class"])
        if osc_cls is None:
            raise ValueError(f"path: unknown oscillator class {parts['oscillator']['class']!r}")
        skill = cls(osc_cls(**parts["oscillator"]["config"]), PDMP(**parts["dmp"]["config"]), PTP(**parts["ptp"]["config"]))
        skill.to(sd["ptp.weight"])  # dtype and device of the saved weights, before copying them in
        skill.load_state_dict(sd)
        return skill

    def initial_state(
        self,
        batch_shape: tuple[int, ...] | torch.Size = (),
        phase: float | torch.Tensor = 0.0,
        omega: float | torch.Tensor = 2 * torch.pi,
        coef: float | torch.Tensor = 0.0,
        y0: torch.Tensor | None = None,
    ) -> PCMPState:
        """Oscillator state (see :meth:`AdaptiveOscillator.initial_state`) and P-DMP state at ``y0``
        (default: the goal), broadcast to ``[*batch_shape, n_dof]``."""
        osc = self.oscillator.initial_state(batch_shape, phase, omega, coef)
        d = self.dmp.initial_state(y0)
        shape = (*batch_shape, self.n_dof)
        return PCMPState(osc, DMPState(d.y.expand(shape).clone(), d.z.expand(shape).clone()))

    def step(
        self,
        state: PCMPState,
        q: torch.Tensor | float | None,
        dt: float,
        *,
        omega: torch.Tensor | float | None = None,
    ) -> tuple[PCMPState, PCMPOutput]:
        """Advance by ``dt`` and return the new state and ``h`` (eq 1).

        Exactly one of ``q`` and ``omega`` drives the phase:

        * ``q`` (shape = batch shape): the input signal fed to the oscillator (eqs 2-7);
        * ``omega`` (rad/s, broadcastable to the batch shape): a commanded frequency; the phase then
          integrates ``phi_dot = Omega`` and the Fourier coefficients are left unchanged.
        """
        check_dt(dt)
        if (q is None) == (omega is None):
            raise ValueError("q/omega: give exactly one of the input signal q or a commanded omega")
        phase = state.osc.phase
        if q is not None:
            q = as_tensor("q", q, phase)
            if q.shape != phase.shape:
                raise ValueError(f"q: expected shape {tuple(phase.shape)} (the state's batch shape), got {tuple(q.shape)}")
        else:
            omega = as_tensor("omega", omega, phase).expand_as(phase).clone()
        return self._step(state, q, omega, dt)

    forward = step  # ``skill(state, q, dt)``: step through ``nn.Module.__call__`` (hooks, functional_call see it)

    def _step(
        self,
        state: PCMPState,
        q: torch.Tensor | None,
        omega: torch.Tensor | None,
        dt: float,
        dmp_weight: torch.Tensor | None = None,
        goal: torch.Tensor | None = None,
        ptp_weight: torch.Tensor | None = None,
    ) -> tuple[PCMPState, PCMPOutput]:
        """:meth:`step` on validated tensors; the weights, when given, replace the modules' own
        (the functional form used by :mod:`pcmp_torch.fused`)."""
        osc = state.osc
        if q is not None:
            osc = self.oscillator._step(osc, q, dt)
        else:
            osc = osc._replace(phase=wrap_phase(osc.phase + dt * omega), omega=omega)
        # the oscillator's outputs are finite whenever its inputs were: no second validation
        pb, fb = self.ptp._factors(osc.phase, osc.omega)
        shared = pb if self._shared_phase_basis else None
        dmp_state, pd, pdd = self.dmp._step(state.dmp, osc.phase, osc.omega, dt, goal, 1.0, dmp_weight, shared)
        tau_f = self.ptp.evaluate_factors(pb, fb, ptp_weight)
        return PCMPState(osc, dmp_state), PCMPOutput(dmp_state.y, pd, pdd, tau_f, osc.phase, osc.omega, pb, fb)


SKILL_FORMAT = "pcmp_torch-skill"
"""The ``format`` entry of a :meth:`PCMP.save` file."""

_OSCILLATORS = {"PAFO": PAFO, "AFO": AFO}

"""The periodic compliant movement primitive, P-CMP (eq 1).

``h(Omega, phi) = [p_d; pd_d; pdd_d; tau_f]``: an oscillator (P-AFO or AFO) extracts phase and
frequency from an input signal (or a commanded frequency drives the phase), the P-DMP turns them
into the desired trajectory and the P-TP into the feed-forward torque.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import NamedTuple

import torch
from torch import nn

from ._checks import as_tensor, check_dt
from ._config import check_before_load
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

    def ramped(self, hold: torch.Tensor, anchor: torch.Tensor, r: torch.Tensor, rd: torch.Tensor,
               rdd: torch.Tensor) -> PCMPOutput:
        """The output ramped between a hold pose and the P-CMP (a leader's engagement, docs/leader.md): the
        reference ``hold + r e``, ``e = p - anchor``, with its derivatives ``r pd + r' e`` and ``r pdd + 2 r' pd +
        r'' e``, and ``r tau_f``; exactly this output where ``r == 1``. ``hold, anchor [..., n_dof]``; the weight
        ``r`` in ``[0, 1]`` and its time derivatives ``r', r''`` broadcast against them (``[..., 1]``)."""
        e = self.p - anchor
        full = r == 1.0
        return self._replace(p=torch.where(full, self.p, hold + r * e), pd=torch.where(full, self.pd, r * self.pd + rd * e),
                             pdd=torch.where(full, self.pdd, r * self.pdd + 2.0 * rd * self.pd + rdd * e),
                             tau_f=torch.where(full, self.tau_f, r * self.tau_f))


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
    checked field by field on load) or, self-contained, the file of :meth:`save` / :meth:`load`, which
    also records what the skill was learned on (:attr:`origin`: robot, joint names, model hash, control
    period, compensation, learning configuration) and refuses it for another robot. When the P-DMP and the
    P-TP have the same phase kernels (``N = M`` and the same width, as with the defaults), one
    evaluation of the normalised phase basis (eqs 10, 16) serves both.
    """

    METADATA = ("origin",)
    """Attributes that describe the skill but take no part in its computation (not in a compiled step's
    cache key, :mod:`pcmp_torch.package_cache`)."""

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
        self.origin: dict | None = None  # what the skill was learned on (save / load)

    @property
    def n_dof(self) -> int:
        return self.dmp.n_dof

    def save(self, path: str | Path, *, robot: str | None = None, dt: float | None = None,
             compensation: str | None = None, config: dict | None = None) -> Path:
        """Write the whole skill to ``path``: the parts' classes and configurations, the ``state_dict``
        (weights in their dtype), the format version and what it was learned on; :meth:`load` rebuilds it
        from the file alone, and ``torch.load(path, weights_only=True)`` reads it (a dict of plain values
        and tensors).

        Parameters
        ----------
        path : str or Path
            The file to write.
        robot : str, optional
            The model (``models/``) the skill was learned on: the file records its name, joint names and
            model hash (:func:`~pcmp_torch.robots.identity`), and :meth:`load` with ``robot=`` refuses it
            for another. ``None``: the file records no robot.
        dt : float, optional
            The control period it was learned at, s.
        compensation : str, optional
            The plant's own-model compensation it was learned under ("full", "gravity", "none").
        config : dict, optional
            The learning configuration (preset, learner, signal, rates: plain values).

        Raises ``ValueError`` (and writes nothing) when a weight is non-finite or absurd (``|w| >``
        :data:`MAX_WEIGHT`): such a skill must not reach a robot.
        """
        sd = self.state_dict()
        check_weights(sd, f"skill (saving to {path})")
        origin = {"robot": None, "dt": dt, "compensation": compensation, "config": dict(config or {})}
        if robot is not None:
            from .robots import identity

            origin.update(identity(robot))
            if len(origin["joints"]) != self.n_dof:
                raise ValueError(f"robot: {robot!r} has {len(origin['joints'])} joints, the skill {self.n_dof}")
        parts = {name: {"class": type(m).__name__, "config": m.config()}
                 for name, m in (("oscillator", self.oscillator), ("dmp", self.dmp), ("ptp", self.ptp))}
        blob = {"format": SKILL_FORMAT, "version": SKILL_VERSION, "parts": parts, "origin": origin, "state_dict": sd}
        blob["sha256"] = skill_checksum(blob)
        path = Path(path)
        torch.save(blob, path)
        self.origin = origin
        return path

    @classmethod
    def load(cls, path: str | Path, map_location: str | torch.device = "cpu", *, robot: str | None = None,
             allow_other_robot: bool = False) -> PCMP:
        """Rebuild a skill written by :meth:`save` (same outputs bit for bit); :attr:`origin` is what it
        was learned on.

        Parameters
        ----------
        path : str or Path
            A :meth:`save` file.
        map_location : str or torch.device
            Where the weights go.
        robot : str, optional
            The robot the skill is for (a model name of ``models/``): the file must record this robot,
            its joint names and the same model hash, else ``ValueError`` naming both.
        allow_other_robot : bool
            Load it for ``robot`` anyway (an expert's choice, e.g. a skill moved to a revised model).

        Raises ``ValueError`` naming the file and the field for anything but an intact skill file of this
        format version: unreadable or not a skill file, another version, a part's configuration that
        does not build, a tensor missing or of another shape than its configuration gives, a non-finite
        or absurd weight (:data:`MAX_WEIGHT`), another robot. ``FileNotFoundError`` if there is no file.
        """
        try:
            blob = torch.load(path, map_location=map_location, weights_only=True)
        except FileNotFoundError:
            raise
        except Exception as exc:  # torch.load raises many types on junk; its message may advise weights_only=False
            raise ValueError(f"path: {path} is not a readable skill file (not a file torch.load reads with "
                             f"weights_only=True: {type(exc).__name__})") from None
        if not isinstance(blob, dict) or blob.get("format") != SKILL_FORMAT:
            raise ValueError(f"path: {path} is not a {SKILL_FORMAT} file (PCMP.save)")
        if blob.get("version") != SKILL_VERSION:
            raise ValueError(f"path: {path} has format version {blob.get('version')!r}, this version reads "
                             f"{SKILL_VERSION} (re-save the skill with this version's PCMP.save)")
        parts, sd, origin = blob.get("parts"), blob.get("state_dict"), blob.get("origin")
        if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) or k.endswith("_extra_state") for k, v in sd.items()):
            raise ValueError(f"path: {path}: field 'state_dict' is not a dict of tensors")
        try:
            intact = blob.get("sha256") == skill_checksum(blob)
        except (TypeError, ValueError, AttributeError):
            intact = False
        if not intact:
            raise ValueError(f"path: {path}: field 'sha256' does not match the content (the file is corrupted)")
        skill = cls(*(_part(path, parts, name) for name in ("oscillator", "dmp", "ptp")))
        _check_shapes(path, skill.state_dict(), sd)
        check_weights(sd, f"path: {path}")
        if robot is not None:
            _check_robot(path, origin, robot, allow_other_robot)
        skill.to(sd["ptp.weight"])  # dtype and device of the saved weights, before copying them in
        try:
            skill.load_state_dict(sd)
        except ValueError as exc:  # a configuration field that differs from the parts' (check_before_load)
            raise ValueError(f"path: {path}: {exc}") from None
        skill.origin = origin if isinstance(origin, dict) else None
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
        ptp = self.ptp
        pb, fb = ptp._factors(osc.phase, osc.omega)
        shared = pb if self._shared_phase_basis else None
        dmp_state, pd, pdd = self.dmp._step(state.dmp, osc.phase, osc.omega, dt, goal, 1.0, dmp_weight, shared)
        tau_f = ptp.evaluate_factors(pb, fb, ptp_weight)
        return PCMPState(osc, dmp_state), PCMPOutput(dmp_state.y, pd, pdd, tau_f, osc.phase, osc.omega, pb, fb)


SKILL_FORMAT = "pcmp_torch-skill"
"""The ``format`` entry of a :meth:`PCMP.save` file."""

SKILL_VERSION = 2
"""The ``version`` entry of a :meth:`PCMP.save` file (2: with ``origin`` and ``sha256``)."""


def skill_checksum(blob: dict) -> str:
    """The ``sha256`` entry of a skill file: SHA-256 over its ``format``, ``version``, ``parts`` and
    ``origin`` (JSON, sorted keys) and every ``state_dict`` entry (name, dtype, shape, bytes; sorted by
    name), so that a changed bit anywhere is refused at load."""
    digest = hashlib.sha256()
    head = {k: blob.get(k) for k in ("format", "version", "parts", "origin")}
    digest.update(json.dumps(head, sort_keys=True, default=repr).encode())
    for key in sorted(blob["state_dict"]):
        value = blob["state_dict"][key]
        digest.update(key.encode())
        if isinstance(value, torch.Tensor):
            t = value.detach().cpu().contiguous()
            digest.update(f"{t.dtype}{tuple(t.shape)}".encode() + t.view(-1).view(torch.uint8).numpy().tobytes())
        else:
            digest.update(json.dumps(value, sort_keys=True, default=repr).encode())
    return digest.hexdigest()

MAX_WEIGHT = 1e6
"""Largest admissible magnitude of any tensor entry of a skill (weights, goal, centres): a P-TP weight is
a torque in Nm (a 7-DOF arm's joints command at most a few hundred), a P-DMP weight an acceleration
term (rad/s^2 scale); a value beyond 1e6 is a fault (diverged learning, a corrupted file), not a skill."""


def check_weights(state_dict: dict, where: str) -> None:
    """``ValueError`` naming ``where`` and the entry unless every floating tensor of ``state_dict`` is finite
    with magnitude <= :data:`MAX_WEIGHT`."""
    for key, value in state_dict.items():
        if isinstance(value, torch.Tensor) and value.is_floating_point() and value.numel():
            if not bool(torch.isfinite(value).all()):
                raise ValueError(f"{where}: state_dict[{key!r}] holds non-finite values")
            big = float(value.detach().abs().max())
            if big > MAX_WEIGHT:
                raise ValueError(f"{where}: state_dict[{key!r}] holds |value| {big:.3g} > {MAX_WEIGHT:g} (MAX_WEIGHT)")


def _part(path: str | Path, parts: object, name: str) -> nn.Module:
    """The part ``name`` of a skill file rebuilt from its class and configuration."""
    entry = parts.get(name) if isinstance(parts, dict) else None
    classes = _OSCILLATORS if name == "oscillator" else {"PDMP": PDMP} if name == "dmp" else {"PTP": PTP}
    if not isinstance(entry, dict) or entry.get("class") not in classes or not isinstance(entry.get("config"), dict):
        raise ValueError(f"path: {path}: field 'parts.{name}' is not one of {sorted(classes)} with its configuration")
    try:
        return classes[entry["class"]](**entry["config"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"path: {path}: field 'parts.{name}.config' does not build a {entry['class']} ({exc})") from None


def _check_shapes(path: str | Path, expected: dict, saved: dict) -> None:
    for key, value in expected.items():
        if key not in saved:
            raise ValueError(f"path: {path}: state_dict[{key!r}] is missing")
        if isinstance(value, torch.Tensor) and (not isinstance(saved[key], torch.Tensor) or saved[key].shape != value.shape):
            got = tuple(saved[key].shape) if isinstance(saved[key], torch.Tensor) else type(saved[key]).__name__
            raise ValueError(f"path: {path}: state_dict[{key!r}] has shape {got}, its configuration gives {tuple(value.shape)}")
    extra = sorted(set(saved) - set(expected))
    if extra:
        raise ValueError(f"path: {path}: state_dict has entries this skill's configuration does not know: {extra}")


def _check_robot(path: str | Path, origin: object, robot: str, allow_other_robot: bool) -> None:
    """``ValueError`` unless the file's ``origin`` is ``robot`` (name, joint names, model hash), or the expert override."""
    from .robots import identity

    want = identity(robot)
    got = origin if isinstance(origin, dict) else {}
    if got.get("robot") is None:
        problem = "records no robot (saved without robot=)"
    elif got.get("robot") != robot:
        problem = f"was learned on {got.get('robot')!r}, not {robot!r}"
    elif list(got.get("joints") or []) != want["joints"]:
        problem = f"has the joints {got.get('joints')}, {robot!r} has {want['joints']}"
    elif got.get("model_sha256") != want["model_sha256"]:
        problem = (f"was learned on another version of the {robot!r} model (model_sha256 "
                   f"{str(got.get('model_sha256'))[:12]}..., this one {want['model_sha256'][:12]}...)")
    else:
        return
    if not allow_other_robot:
        raise ValueError(f"path: {path} {problem}; allow_other_robot=True loads it for {robot!r} anyway")

_OSCILLATORS = {"PAFO": PAFO, "AFO": AFO}

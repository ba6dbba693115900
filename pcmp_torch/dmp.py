"""Periodic dynamic movement primitive, P-DMP (eqs 8-12).

For each DOF::

    z_dot = Omega (alpha_z (beta_z (g - y) - z) + r f(phi))       (8)
    y_dot = Omega z                                                 (9)
    f(phi) = sum_i w_i psi_i(phi) / sum_i psi_i(phi)                (10)
    psi_i(phi) = exp(h (cos(phi - c_i) - 1))                        (11)

``g`` (the *goal*) is the centre of oscillation; ``r`` is an optional amplitude scale (1 by default,
Gams et al. 2009). The target of learning is (12)::

    f_d = ydd_d / Omega^2 - alpha_z (beta_z (g - y_d) - yd_d / Omega)

Numerical choices the paper leaves open
---------------------------------------
* Kernel width ``h = 2.5 N`` by default (docs/design.md, section 'P-DMP kernel widths'), centres ``c_i = 2 pi i / N``.
* Integration: semi-implicit Euler, ``z`` first and ``y`` with the new ``z``; it is stable for the
  stiff ``alpha_z Omega`` at ``dt = 1e-3``.
* Reported velocity and acceleration are ``yd = Omega z`` and ``ydd = Omega z_dot`` (eqs 8-9 with
  ``Omega`` treated as constant over a step, i.e. the ``Omega_dot z`` term is dropped).
* :meth:`PDMP.fit` sets ``g`` to the demonstration's mean (the centre of a periodic motion) unless
  ``goal`` is given, then solves the ridge-regularised least-squares problem for ``w``
  (regularisation ``ridge``, default 1e-8 times the mean squared activation).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn

from ._checks import as_tensor, check_count, check_dt, check_finite, check_last_dim, check_positive
from ._config import Configurable
from .kernels import check_width, default_phase_width, phase_basis, phase_centres


class DMPState(NamedTuple):
    """P-DMP integrator state: ``y`` (position) and ``z`` (scaled velocity, ``y_dot = Omega z``), ``[..., n_dof]``."""

    y: torch.Tensor
    z: torch.Tensor


class DMPTrace(NamedTuple):
    """Result of :meth:`PDMP.rollout`: time-first ``[T, ..., n_dof]`` tensors and the final state."""

    y: torch.Tensor
    yd: torch.Tensor
    ydd: torch.Tensor
    state: DMPState


class PDMP(Configurable, nn.Module):
    """Periodic DMP for ``n_dof`` degrees of freedom sharing one phase (eqs 8-11).

    Parameters
    ----------
    n_dof : int
        Number of degrees of freedom.
    n_kernels : int
        N, the number of von Mises phase kernels (eq 11).
    alpha_z, beta_z : float
        Positive gains of eq 8 (defaults 8 and 2, i.e. ``beta_z = alpha_z / 4``, critically damped).
    width : float, optional
        Kernel width h (eq 11); default ``2.5 N``.

    Attributes
    ----------
    weight : Parameter ``[n_dof, n_kernels]``
        w of eq 10.
    goal : Parameter ``[n_dof]``
        g of eq 8, the centre of oscillation.
    """

    def __init__(
        self,
        n_dof: int,
        n_kernels: int = 25,
        alpha_z: float = 8.0,
        beta_z: float = 2.0,
        width: float | None = None,
    ) -> None:
        super().__init__()
        check_count("n_dof", n_dof)
        check_count("n_kernels", n_kernels)
        check_positive("alpha_z", alpha_z)
        check_positive("beta_z", beta_z)
        self.n_dof = n_dof
        self.n_kernels = n_kernels
        self.alpha_z = float(alpha_z)
        self.beta_z = float(beta_z)
        self.width = check_width("width", default_phase_width(n_kernels) if width is None else width)
        self.weight = nn.Parameter(torch.zeros(n_dof, n_kernels))
        self.goal = nn.Parameter(torch.zeros(n_dof))
        self.register_buffer("centres", phase_centres(n_kernels))

    def config(self) -> dict:
        """Constructor arguments (width resolved); saved in the ``state_dict`` and checked on load."""
        return {"n_dof": self.n_dof, "n_kernels": self.n_kernels, "alpha_z": self.alpha_z, "beta_z": self.beta_z,
                "width": self.width}

    def extra_repr(self) -> str:
        return f"n_dof={self.n_dof}, n_kernels={self.n_kernels}, alpha_z={self.alpha_z}, beta_z={self.beta_z}, width={self.width}"

    # --- eq 10 ---------------------------------------------------------------------------------
    def basis(self, phase: torch.Tensor) -> torch.Tensor:
        """Normalised activations ``psi_i / sum psi``, ``[..., n_kernels]`` (eq 10)."""
        return phase_basis(phase, self.centres, self.width)

    def forcing(self, phase: torch.Tensor | float) -> torch.Tensor:
        """Forcing term f(phi) of eq 10, ``[..., n_dof]`` for a phase of shape ``[...]``."""
        phase = as_tensor("phase", phase, self.weight)
        return self.basis(phase) @ self.weight.T

    # --- eq 12 ---------------------------------------------------------------------------------
    def forcing_target(
        self, omega: torch.Tensor, y: torch.Tensor, yd: torch.Tensor, ydd: torch.Tensor, goal: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Desired forcing term f_d of eq 12, ``[..., n_dof]``.

        ``omega`` has the batch shape ``[...]``; ``y, yd, ydd`` are ``[..., n_dof]``.
        """
        g = self.goal if goal is None else goal
        om = omega.unsqueeze(-1)
        return ydd / om**2 - self.alpha_z * (self.beta_z * (g - y) - yd / om)

    # --- eqs 8-9 -------------------------------------------------------------------------------
    def initial_state(self, y0: torch.Tensor | float | None = None, z0: torch.Tensor | float | None = None) -> DMPState:
        """State at ``y0`` (default: the goal) with ``z0`` (default 0); shapes ``[..., n_dof]``."""
        like = self.weight.detach()
        y = like.new_zeros(self.n_dof) + self.goal.detach() if y0 is None else as_tensor("y0", y0, like)
        if y.dim() == 0:
            y = y.expand(self.n_dof)
        check_last_dim("y0", y, self.n_dof)
        z = torch.zeros_like(y) if z0 is None else as_tensor("z0", z0, like).expand_as(y)
        return DMPState(y.clone(), z.clone())

    def derivatives(
        self,
        state: DMPState,
        phase: torch.Tensor,
        omega: torch.Tensor,
        goal: torch.Tensor | None = None,
        amplitude: torch.Tensor | float = 1.0,
        weight: torch.Tensor | None = None,
        basis: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(y_dot, z_dot)`` of eqs 8-9 at ``state``; ``phase, omega`` are ``[...]``; ``weight``
        ``[n_dof, N]`` replaces ``self.weight`` (functional use); ``basis`` is :meth:`basis` ``(phase)``
        when already computed."""
        om = omega.unsqueeze(-1)
        return om * state.z, self._z_dot(state, phase, om, goal, amplitude, weight, basis)

    def _z_dot(self, state: DMPState, phase: torch.Tensor, om: torch.Tensor, goal: torch.Tensor | None,
               amplitude: torch.Tensor | float, weight: torch.Tensor | None, basis: torch.Tensor | None) -> torch.Tensor:
        """``z_dot`` of eq 8 (``om``: Omega with a trailing unit dimension)."""
        g = self.goal if goal is None else goal
        f = (self.basis(phase) if basis is None else basis) @ (self.weight if weight is None else weight).T
        if not (isinstance(amplitude, float) and amplitude == 1.0):
            f = amplitude * f
        # (not torch.add(f, ..., alpha=...): Inductor's matmul-epilogue fusion of torch 2.13 drops that alpha)
        return om * (self.alpha_z * (self.beta_z * (g - state.y) - state.z) + f)

    def step(
        self,
        state: DMPState,
        phase: torch.Tensor | float,
        omega: torch.Tensor | float,
        dt: float,
        goal: torch.Tensor | None = None,
        amplitude: torch.Tensor | float = 1.0,
    ) -> DMPState:
        """One semi-implicit Euler step of eqs 8-9.

        Parameters
        ----------
        state : DMPState
            ``y, z`` of shape ``[..., n_dof]``.
        phase, omega : Tensor ``[...]``
            Phase phi and frequency Omega (rad/s) driving the primitive.
        dt : float
            Step, seconds, > 0.
        goal : Tensor ``[n_dof]`` or ``[..., n_dof]``, optional
            Goal modulation: replaces ``self.goal`` (shifts the centre, keeps the shape).
        amplitude : float or Tensor broadcastable to ``[..., n_dof]``
            Amplitude modulation ``r`` multiplying f (1 = as learned).
        """
        check_dt(dt)
        phase = as_tensor("phase", phase, self.weight)
        omega = as_tensor("omega", omega, self.weight)
        check_last_dim("state.y", state.y, self.n_dof)
        if goal is not None:
            goal = as_tensor("goal", goal, self.weight)
        return self._step(state, phase, omega, dt, goal, amplitude)[0]

    def _step(
        self,
        state: DMPState,
        phase: torch.Tensor,
        omega: torch.Tensor,
        dt: float,
        goal: torch.Tensor | None,
        amplitude: torch.Tensor | float,
        weight: torch.Tensor | None = None,
        basis: torch.Tensor | None = None,
    ) -> tuple[DMPState, torch.Tensor, torch.Tensor]:
        """Step and also return ``(yd, ydd)`` at the new state (used by :meth:`rollout` and PCMP)."""
        om = omega.unsqueeze(-1)
        zd = self._z_dot(state, phase, om, goal, amplitude, weight, basis)
        z = state.z + dt * zd
        y = torch.addcmul(state.y, om, z, value=dt)  # semi-implicit: y moves with the new z
        return DMPState(y, z), om * z, zd * om

    def rollout(
        self,
        phase_seq: torch.Tensor,
        omega_seq: torch.Tensor | float,
        dt: float,
        state: DMPState | None = None,
        goal: torch.Tensor | None = None,
        amplitude: torch.Tensor | float = 1.0,
    ) -> DMPTrace:
        """Integrate over a phase sequence ``[T, ...]`` (``omega_seq`` ``[T, ...]`` or a scalar).

        Differentiable with respect to ``weight`` and ``goal`` (back-propagation through time).
        Returns ``y, yd, ydd`` after each step, ``[T, ..., n_dof]``.
        """
        check_dt(dt)
        phase_seq = as_tensor("phase_seq", phase_seq, self.weight)
        if phase_seq.dim() < 1:
            raise ValueError("phase_seq: expected shape [T, ...]")
        omega_seq = as_tensor("omega_seq", omega_seq, self.weight).expand_as(phase_seq)
        if state is None:
            state = self.initial_state()
            state = DMPState(state.y.expand(*phase_seq.shape[1:], self.n_dof), state.z.expand(*phase_seq.shape[1:], self.n_dof))
        ys, yds, ydds = [], [], []
        for ph, om in zip(phase_seq, omega_seq, strict=True):
            state, yd, ydd = self._step(state, ph, om, dt, goal, amplitude)
            ys.append(state.y)
            yds.append(yd)
            ydds.append(ydd)
        return DMPTrace(torch.stack(ys), torch.stack(yds), torch.stack(ydds), state)

    def forward(
        self,
        phase_seq: torch.Tensor,
        omega_seq: torch.Tensor | float,
        dt: float,
        state: DMPState | None = None,
        goal: torch.Tensor | None = None,
        amplitude: torch.Tensor | float = 1.0,
    ) -> DMPTrace:
        """Same as :meth:`rollout` (so ``torch.func.functional_call`` can differentiate a rollout)."""
        return self.rollout(phase_seq, omega_seq, dt, state, goal, amplitude)

    # --- batch regression ------------------------------------------------------------------------
    @torch.no_grad()
    def fit(
        self,
        phase: torch.Tensor,
        omega: torch.Tensor | float,
        y: torch.Tensor,
        yd: torch.Tensor,
        ydd: torch.Tensor,
        goal: torch.Tensor | None = None,
        ridge: float = 1e-8,
    ) -> torch.Tensor:
        """Batch least-squares regression of ``weight`` (and ``goal``) to a demonstration.

        Parameters
        ----------
        phase : Tensor ``[T]``
            Phase of each sample.
        omega : Tensor ``[T]`` or float
            Frequency (rad/s) of each sample.
        y, yd, ydd : Tensor ``[T, n_dof]``
            Demonstrated position, velocity, acceleration.
        goal : Tensor ``[n_dof]``, optional
            Centre of oscillation; default ``y.mean(0)``.
        ridge : float
            Relative Tikhonov regularisation (times the mean squared activation).

        Returns
        -------
        Tensor ``[n_dof]``
            RMS residual of the forcing-term fit per DOF.
        """
        like = self.weight
        phase = as_tensor("phase", phase, like)
        if phase.dim() != 1:
            raise ValueError(f"phase: expected shape [T], got {tuple(phase.shape)}")
        T = phase.shape[0]
        omega = as_tensor("omega", omega, like).expand(T)
        for name, v in (("y", y), ("yd", yd), ("ydd", ydd)):
            check_finite(name, as_tensor(name, v))
            if tuple(v.shape) != (T, self.n_dof):
                raise ValueError(f"{name}: expected shape [{T}, {self.n_dof}], got {tuple(v.shape)}")
        if bool((omega == 0).any()):
            raise ValueError("omega: must be non-zero (eq 12 divides by Omega)")
        check_positive("ridge", ridge, allow_zero=True)
        y, yd, ydd = (v.to(like) for v in (y, yd, ydd))
        g = y.mean(0) if goal is None else as_tensor("goal", goal, like)
        fd = self.forcing_target(omega, y, yd, ydd, g)
        X = self.basis(phase)
        A = X.T @ X
        lam = ridge * A.diagonal().mean()
        w = torch.linalg.solve(A + lam * torch.eye(self.n_kernels, dtype=A.dtype, device=A.device), X.T @ fd)
        self.weight.copy_(w.T)
        self.goal.copy_(g)
        return ((X @ w - fd) ** 2).mean(0).sqrt()

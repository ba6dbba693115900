"""The compliant controller of eqs 19-20 and torque limits.

``tau_u = tau_b + tau_f`` (19) with the feedback part ``tau_b = Kp e + Kd e_dot + Ki e_ddot`` (20),
``e = p_d - p``. Note that, as in the paper, ``Ki`` multiplies the *acceleration* error (it is not an
integral gain). The paper gives Kp (50 Nm/rad LWR-4, 20 Nm/rad Panda) but not Kd or Ki; we default
``ki = 0`` and leave ``kd`` to the caller (the experiments use ``kd = 2 * 0.7 * sqrt(kp * I)``-style
values documented there).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from ._checks import as_tensor, check_finite, check_positive

Gain = float | Sequence[float] | torch.Tensor


class CompliantController(nn.Module):
    """Low-gain feedback ``tau_b`` of eq 20.

    Parameters
    ----------
    kp, kd, ki : float, sequence or Tensor ``[n_dof]``
        Stiffness (Nm/rad), damping (Nms/rad) and acceleration-error gain (Nms^2/rad), all >= 0.
    """

    METADATA = ("_ki_seen",)
    """Attributes that are no part of the controller's configuration (the package cache's key leaves them out):
    the memo of :meth:`_uses_acceleration` (the ``ki`` tensor it looked at and that tensor's version counter)."""

    def __init__(self, kp: Gain, kd: Gain, ki: Gain = 0.0) -> None:
        super().__init__()
        for name, g in (("kp", kp), ("kd", kd), ("ki", ki)):
            t = as_tensor(name, g)
            if t.dim() > 1:
                raise ValueError(f"{name}: expected a scalar or a [n_dof] vector, got shape {tuple(t.shape)}")
            check_positive(name, t, allow_zero=True)
            self.register_buffer(name, t.clone())
        self._ki_seen: tuple[torch.Tensor, int, bool] | None = None  # (ki, its version, any) when last looked at

    def forward(
        self,
        p_d: torch.Tensor,
        pd_d: torch.Tensor,
        pdd_d: torch.Tensor,
        p: torch.Tensor,
        pd: torch.Tensor,
        pdd: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``tau_b = Kp (p_d - p) + Kd (pd_d - pd) + Ki (pdd_d - pdd)``, shape ``[..., n_dof]``.

        ``pdd`` may be omitted when ``ki == 0`` (no acceleration measurement needed). A non-finite
        measurement (``p``, ``pd``, ``pdd``) raises ``ValueError`` naming it; the real-time path that
        must not raise is the safe fused step (:mod:`pcmp_torch.safety`).
        """
        for name, value in (("p", p), ("pd", pd), ("pdd", pdd)):
            if value is not None:
                check_finite(name, value)
        tau = self.feedback(p_d, pd_d, p, pd)
        if pdd is not None:
            tau = tau + self.ki * (pdd_d - pdd)
        elif self._uses_acceleration():
            raise ValueError("pdd: the measured acceleration is required when ki != 0")
        return tau

    def _uses_acceleration(self) -> bool:
        """Whether some ``ki`` is non-zero. Looked at again only when ``ki`` is another tensor or was changed in
        place since the last look (its version counter): no reduction and no host read on the steps between."""
        ki = self.ki
        try:
            version = ki._version
        except RuntimeError:  # an inference tensor (the controller built in inference mode) keeps no version
            return bool(ki.any())
        seen = self._ki_seen
        if seen is None or seen[0] is not ki or seen[1] != version:
            seen = self._ki_seen = (ki, version, bool(ki.any()))
        return seen[2]

    def feedback(self, p_d: torch.Tensor, pd_d: torch.Tensor, p: torch.Tensor, pd: torch.Tensor) -> torch.Tensor:
        """The stiffness and damping part ``Kp (p_d - p) + Kd (pd_d - pd)`` of eq 20 (no checks)."""
        return torch.addcmul(self.kp * (p_d - p), self.kd, pd_d - pd)

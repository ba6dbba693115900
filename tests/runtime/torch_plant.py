"""A plant written in torch alone, for the runtime tests: ``n`` independent joints, each a mass with
viscous friction and a constant load, torque-limited (no MuJoCo anywhere).

``m qdd = clip(tau) - b qd - g`` per joint, semi-implicit Euler (``qd`` first, then ``q``), so the torque
that tracks a motion ``(q_d, qd_d, qdd_d)`` is ``m qdd_d + b qd_d + g`` (what a P-TP should learn)."""

from __future__ import annotations

import math

import torch

from pcmp_torch.tasks import Task


class TorchPlant:
    """The protocol's members only (``pcmp_torch.runtime.Plant``) plus ``own_mass_matrix``; any dtype/device."""

    def __init__(self, mass, friction, load, tau_max, dt: float = 1e-3, dtype=torch.float64, device="cpu") -> None:
        like = {"dtype": dtype, "device": device}
        self.m, self.b, self.g = (torch.as_tensor(v, **like) for v in (mass, friction, load))
        self.tau_max = torch.as_tensor(tau_max, **like)
        self._dt, self.like = dt, like
        self._q = torch.zeros(self.n, **like)
        self._qd = torch.zeros(self.n, **like)
        self._saturated = torch.zeros(self.n, dtype=torch.bool, device=device)
        self._count = torch.zeros(self.n, dtype=torch.int64, device=device)

    @property
    def n(self) -> int:
        return self.m.shape[0]

    @property
    def dt(self) -> float:
        return self._dt

    @property
    def saturated(self) -> torch.Tensor:
        return self._saturated

    @property
    def saturations(self) -> torch.Tensor:
        return self._count

    def reset(self, q=None, qd=None):
        self._q = torch.zeros(self.n, **self.like) if q is None else q.to(**self.like).clone()
        self._qd = torch.zeros(self.n, **self.like) if qd is None else qd.to(**self.like).clone()
        self._saturated.zero_()
        self._count.zero_()
        return self.state()

    def torque(self, qd: torch.Tensor, qdd: torch.Tensor) -> torch.Tensor:
        """The (unclipped) torque that gives ``qdd`` at velocity ``qd``."""
        return self.m * qdd + self.b * qd + self.g

    def step(self, tau: torch.Tensor):
        tau = tau.to(**self.like)
        clipped = torch.clamp(tau, -self.tau_max, self.tau_max)
        self._saturated = clipped != tau
        self._count += self._saturated
        self._qd = self._qd + self._dt * (clipped - self.b * self._qd - self.g) / self.m
        self._q = self._q + self._dt * self._qd  # updates in place would be fine too: the runner copies
        return self.state()

    def state(self):
        return self._q, self._qd

    def own_mass_matrix(self, q: torch.Tensor) -> torch.Tensor:
        return torch.diag(self.m)

    def state_dict(self) -> dict:
        return {"q": self._q.clone(), "qd": self._qd.clone(), "saturated": self._saturated.clone(),
                "count": self._count.clone()}

    def load_state_dict(self, sd: dict) -> None:
        if set(sd) != {"q", "qd", "saturated", "count"} or sd["q"].shape != (self.n,):
            raise ValueError("state_dict: not a TorchPlant state of this size")
        self._q, self._qd = sd["q"].clone(), sd["qd"].clone()
        self._saturated, self._count = sd["saturated"].clone(), sd["count"].clone()


MASS, FRICTION, LOAD = (0.8, 0.5), (1.5, 0.8), (2.0, -1.0)


def point_task(samples: int = 100) -> Task:
    """Two joints: ``0.5 sin(phi) + 0.2``, ``0.3 cos(phi) + 0.1 sin(2 phi)``; Kp = 30. A plain :class:`Task`
    (no model): the damping from the plant's mass, ``kd = 2 * 0.7 * sqrt(kp m)`` (as ``Task.kd``'s default)."""
    phi = torch.arange(samples, dtype=torch.float64) * (2 * math.pi / samples)
    path = torch.stack([0.5 * torch.sin(phi) + 0.2, 0.3 * torch.cos(phi) + 0.1 * torch.sin(2 * phi)], -1)
    kp = 30.0
    damping = 2 * 0.7 * torch.sqrt(kp * torch.tensor(MASS, dtype=torch.float64))
    return Task("point2", "none", kp, path, (0.0, 4 * math.pi), damping=damping)


def torch_plant(tau_max=(200.0, 200.0), **kwargs) -> TorchPlant:
    return TorchPlant(MASS, FRICTION, LOAD, tau_max, **kwargs)


class BatchedTorchPlant:
    """``B`` :class:`TorchPlant` robots in one tensor (the ``runtime.BatchedPlant`` protocol's members only),
    each with its own masses ``mass [B, n]``: the same dynamics and integration as :class:`TorchPlant`."""

    def __init__(self, mass, friction, load, tau_max, dt: float = 1e-3) -> None:
        f64 = torch.float64
        self.m = torch.as_tensor(mass, dtype=f64)
        self.b, self.g, self.tau_max = (torch.as_tensor(v, dtype=f64).expand_as(self.m) for v in (friction, load, tau_max))
        self.dt = dt
        self.reset()

    @property
    def batch(self) -> int:
        return self.m.shape[0]

    @property
    def n(self) -> int:
        return self.m.shape[1]

    def reset(self, q=None, qd=None):
        zeros = torch.zeros_like(self.m)
        self._q = zeros.clone() if q is None else q.to(zeros).clone()
        self._qd = zeros.clone() if qd is None else qd.to(zeros).clone()
        self.saturated = torch.zeros_like(self.m, dtype=torch.bool)
        self.saturations = torch.zeros_like(self.m, dtype=torch.int64)
        return self._q, self._qd

    def step(self, tau):
        clipped = torch.clamp(tau, -self.tau_max, self.tau_max)
        self.saturated = clipped != tau
        self.saturations = self.saturations + self.saturated
        self._qd = self._qd + self.dt * (clipped - self.b * self._qd - self.g) / self.m
        self._q = self._q + self.dt * self._qd
        return self._q, self._qd

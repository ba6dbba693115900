"""Periodic tasks: a robot, its compliant gains and a desired joint motion as a function of phase.

A task's motion is given as samples of one period over the phase, ``q(phi_k)``, ``k = 0..K-1``;
velocities and accelerations at frequency Omega follow from periodic (spectral) differentiation in
phase: ``qd = Omega dq/dphi``, ``qdd = Omega^2 d2q/dphi2``. The P-DMP is fitted to these samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import torch

from . import robots
from .dmp import PDMP


@dataclass
class Task:
    """A periodic joint-space task on a named robot.

    Attributes
    ----------
    robot : str
        Model name (:func:`~pcmp_torch.robots.load_model`) of the default plant and of the damping's inertia;
        with a plant of one's own and ``damping`` given, any name (it labels the runner's state).
    compensation : str
        The default plant's own-model compensation ("full" for the KUKA, "gravity" for the Franka).
    kp : float
        Feedback stiffness, Nm/rad (paper: 50 LWR-4, 20 Panda).
    path : Tensor ``[K, n]``
        Joint positions at phases ``2 pi k / K``.
    freq_range : (float, float)
        Frequency-kernel range of the task's P-TP, rad/s.
    n_phase, n_freq : int
        P-TP kernel counts (``n_freq``: the Gaussian frequency kernels of eq 18).
    preset : str
        The learning configuration the library runs the task with when none is given (a key of
        :data:`~pcmp_torch.presets.PRESETS`; :func:`~pcmp_torch.presets.for_task` refuses another name):
        ``"recommended"`` (default)
        for motions whose frequencies are visited one after another, ``"swept"`` for a continuous frequency
        sweep (the elbow task).
    damping : Tensor ``[n]``, optional
        Feedback damping Kd, Nms/rad. Default (``None``): from the robot model (:meth:`kd`). Give it for a
        plant that is not one of the models (a user's own torch or NumPy plant): the task then needs no model.
    """

    robot: str
    compensation: str
    kp: float
    path: torch.Tensor
    freq_range: tuple[float, float]
    n_phase: int = 25
    n_freq: int = 6
    preset: str = "recommended"
    damping: torch.Tensor | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.preset, str):
            raise TypeError(f"preset: expected a preset's name (str), got {type(self.preset).__name__}")
        if self.damping is not None:
            damping = torch.as_tensor(self.damping, dtype=torch.float64)
            if damping.shape != (self.n,) or not bool(torch.isfinite(damping).all()) or bool((damping < 0).any()):
                raise ValueError(f"damping: expected {self.n} finite values >= 0 (Nms/rad), got {self.damping!r}")
            self.damping = damping

    @property
    def n(self) -> int:
        return self.path.shape[1]

    def phase_samples(self) -> torch.Tensor:
        K = self.path.shape[0]
        return torch.arange(K, dtype=torch.float64) * (2 * math.pi / K)

    def derivatives(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``dq/dphi`` and ``d2q/dphi2`` at the samples (FFT differentiation of the periodic path)."""
        K = self.path.shape[0]
        k = torch.fft.fftfreq(K, d=1.0 / K, dtype=torch.float64)
        F = torch.fft.fft(self.path, dim=0)
        d1 = torch.fft.ifft(F * (1j * k)[:, None], dim=0).real
        d2 = torch.fft.ifft(F * (-(k**2))[:, None], dim=0).real
        return d1, d2

    def fit_dmp(self, omega: float, n_kernels: int = 25) -> PDMP:
        """A P-DMP fitted (batch regression, eq 12) to the task's path at frequency ``omega``."""
        d1, d2 = self.derivatives()
        dmp = PDMP(self.n, n_kernels=n_kernels).double()
        dmp.fit(self.phase_samples(), omega, self.path, omega * d1, omega**2 * d2)
        return dmp

    def kd(self) -> torch.Tensor:
        """Damping Kd ``[n]``: ``damping`` where given, else ``kd_j = 2 * 0.7 * sqrt(kp * M_jj(q_c))`` (damping
        ratio 0.7 about the mean pose; the paper gives no Kd), with ``M`` the robot model's joint-space inertia."""
        if self.damping is not None:
            return self.damping.clone()
        m = robots.load_model("panda" if self.robot == "panda_elbow" else self.robot)
        d = mujoco.MjData(m)
        d.qpos[:] = self.path.mean(0).numpy()
        mujoco.mj_forward(m, d)
        M = torch.zeros(m.nv, m.nv, dtype=torch.float64)
        mujoco.mj_fullM(m, d, M.numpy())
        return 2 * 0.7 * torch.sqrt(self.kp * M.diagonal())


def _swing_path(samples: int, centre: list[float], amp: list[float]) -> torch.Tensor:
    """A swing about ``centre``: joint ``j`` follows ``amp_j sin(phi + j / 2)``, with a 0.1 rad second
    harmonic on joints 2 and 4 (shoulder and elbow), ``[samples, 7]``."""
    phi = torch.arange(samples, dtype=torch.float64) * (2 * math.pi / samples)
    lag = 0.5 * torch.arange(len(centre), dtype=torch.float64)
    path = torch.tensor(centre, dtype=torch.float64) + torch.tensor(amp, dtype=torch.float64) * torch.sin(phi[:, None] + lag)
    path[:, 1] += 0.1 * torch.sin(2 * phi)
    path[:, 3] += 0.1 * torch.cos(2 * phi)
    return path


def swing_task(samples: int = 200) -> Task:
    """LWR-4 swinging: every joint oscillates about a bent pose, with a second harmonic on the
    shoulder and elbow; amplitudes stay well inside the joint limits (docs/robots.md, KUKA LWR-4, 'Limits')."""
    path = _swing_path(samples, [0.0, 0.6, 0.0, -0.9, 0.0, 0.6, 0.0], [0.5, 0.35, 0.3, 0.45, 0.4, 0.35, 0.5])
    return Task("lwr4", "full", 50.0, path, (0.0, 4 * math.pi))


def panda_task(samples: int = 200) -> Task:
    """Franka Panda swinging: the same kind of rhythmic motion as :func:`swing_task` about the Panda's
    home pose, with the Panda's own interface (gravity compensation only, as the Franka controller adds
    ``g(q)``; inertial torques and friction are left to learn) and the gains of the paper's Panda
    experiment (Kp = 20 Nm/rad, section 4.3). Amplitudes keep every joint more than 1 rad inside its
    limits (``models/README.md``); frequency kernels on ``[0, 4 pi]`` rad/s (motions up to 2 Hz)."""
    home = list(robots.robot_spec("panda").home)
    path = _swing_path(samples, home, [0.4, 0.3, 0.3, 0.35, 0.4, 0.35, 0.5])
    return Task("panda", "gravity", 20.0, path, (0.0, 4 * math.pi))


def elbow_task(samples: int = 120, flex_centre: float = 1.05, flex_amp: float = 0.5) -> Task:
    """Panda elbow stretching: the wrist follows the elbow arc ``theta = c + a sin(phi)`` (a
    kinesthetic-like demonstration obtained by IK with pytorch-kinematics); Kp = 20, M = 25, K = 6,
    frequency kernels on ``[0, pi]`` (paper, section 4.3); its frequency is swept continuously, so it runs
    with the :data:`~pcmp_torch.presets.SWEPT` preset."""
    model = robots.load_model("panda_elbow")
    elbow, radius = robots.elbow_geometry(model)
    chain = robots.kinematic_chain("panda_elbow")
    phi = torch.arange(samples, dtype=torch.float64) * (2 * math.pi / samples)
    angles = flex_centre + flex_amp * torch.sin(phi)
    q0 = torch.tensor(robots.robot_spec("panda_elbow").home, dtype=torch.float64)
    path = robots.elbow_arc_ik(chain, elbow, radius, angles, q0)
    return Task("panda_elbow", "gravity", 20.0, path, (0.0, math.pi), preset="swept")


TASKS = {"lwr4": swing_task, "panda": panda_task, "panda_elbow": elbow_task}

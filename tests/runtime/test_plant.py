"""The Plant protocol: MujocoPlant satisfies it (with its extras), a torch-only plant satisfies it, the
runner's port copies at the boundary and takes MuJoCo's NumPy fast path without changing a bit."""

import math

import numpy as np
import pytest
import torch

from pcmp_torch.presets import make_skill
from pcmp_torch.runtime import ArrayPlant, OwnModel, Plant, PlantPort, Runner, check_plant
from pcmp_torch.sim import MujocoPlant
from pcmp_torch.tasks import swing_task

from .torch_plant import torch_plant


def test_mujoco_plant_is_a_plant_with_both_extras():
    plant = MujocoPlant("lwr4", compensation="full")
    assert isinstance(plant, Plant) and isinstance(plant, OwnModel) and isinstance(plant, ArrayPlant)
    q0 = torch.full((7,), 0.3)
    q, qd = plant.reset(q0)
    assert torch.equal(q, q0) and torch.equal(plant.state()[0], q) and torch.equal(plant.state()[1], qd)
    tau = torch.zeros(7)
    tau[[0, 4]] = torch.tensor([1e4, -1e4])  # far beyond the limits of joints 0 and 4
    q1, qd1 = plant.step(tau)
    assert torch.equal(plant.state()[0], q1) and torch.equal(plant.state()[1], qd1)
    assert plant.saturated.dtype == torch.bool and plant.saturated.tolist() == plant.last_saturated.tolist()
    assert plant.saturated.tolist() == [True, False, False, False, True, False, False]
    assert plant.saturations.dtype == torch.int64 and plant.saturations.tolist() == plant.saturation_count.tolist()
    plant.reset()
    assert not plant.saturated.any() and int(plant.saturations.sum()) == 0


def test_mujoco_own_mass_matrix_is_a_symmetric_positive_definite_tensor():
    plant = MujocoPlant("lwr4", compensation="full")
    plant.reset()
    M = plant.own_mass_matrix(torch.zeros(7))
    assert isinstance(M, torch.Tensor) and M.shape == (7, 7) and M.dtype == torch.float64
    torch.testing.assert_close(M, M.T, rtol=0, atol=1e-12)
    assert float(torch.linalg.eigvalsh(M).min()) > 0
    assert not torch.equal(M, plant.own_mass_matrix(torch.full((7,), 0.5)))  # it depends on q
    torch.testing.assert_close(plant.own_mass_matrix(), plant.own_mass_matrix(plant.q), rtol=0, atol=0)
    with pytest.raises(ValueError, match="q"):
        plant.own_mass_matrix(torch.zeros(6))


def test_a_torch_only_plant_is_a_plant_but_has_no_numpy_fast_path():
    plant = torch_plant()
    assert isinstance(plant, Plant) and isinstance(plant, OwnModel) and not isinstance(plant, ArrayPlant)
    assert not PlantPort(plant).fast and PlantPort(MujocoPlant("lwr4")).fast


def test_check_plant_names_the_argument():
    with pytest.raises(TypeError, match=r"plant: .*missing \['n', 'dt', 'saturated'"):
        check_plant(object(), 2, 1e-3)
    with pytest.raises(ValueError, match="plant: has 2 joints, the task 7"):
        check_plant(torch_plant(), 7, 1e-3)
    with pytest.raises(ValueError, match="plant: steps 0.002 s"):
        check_plant(torch_plant(dt=2e-3), 2, 1e-3)
    check_plant(torch_plant(), 2, 1e-3)


def test_port_copies_both_ways_and_converts_to_cpu_float64():
    plant = torch_plant(dtype=torch.float32)
    port = PlantPort(plant)
    q, qd = port.reset(torch.tensor([0.1, 0.2]), torch.zeros(2))
    assert q.dtype == qd.dtype == torch.float64
    tau = np.array([1.0, -1.0])
    q1, qd1 = port.step(tau)
    assert q1.dtype == np.float64 and isinstance(q1, np.ndarray)
    kept = q1.copy()
    plant.state()[0].add_(5.0)  # the plant changes its own tensors in place: what the port returned stays
    tau[:] = 1e3  # and what the runner passed was copied
    assert np.array_equal(q1, kept)
    assert port.saturated().dtype == bool and not port.saturated().any()
    port.step(np.array([1e3, 0.0]))
    assert port.saturated().tolist() == [True, False] and port.saturations() == 1
    assert np.array_equal(port.own_mass_matrix(q1), np.diag(np.float32([0.8, 0.5])).astype(np.float64))


class _ProtocolOnly:
    """A MujocoPlant seen through the protocol's members alone (no ``step_array``)."""

    def __init__(self, plant: MujocoPlant) -> None:
        self.inner = plant

    n = property(lambda self: self.inner.n)
    dt = property(lambda self: self.inner.dt)
    saturated = property(lambda self: self.inner.saturated)
    saturations = property(lambda self: self.inner.saturations)

    def reset(self, q=None, qd=None):
        return self.inner.reset(q, qd)

    def step(self, tau):
        return self.inner.step(tau)

    def state(self):
        return self.inner.state()

    def state_dict(self):
        return self.inner.state_dict()

    def load_state_dict(self, sd):
        self.inner.load_state_dict(sd)

    def own_mass_matrix(self, q):
        return self.inner.own_mass_matrix(q)


@pytest.mark.parametrize("backend", ["reference", "eager"])
def test_mujoco_fast_path_equals_the_protocol_path_bit_for_bit(backend):
    task = swing_task()
    runs = []
    for plant in (MujocoPlant("lwr4", compensation="full"), _ProtocolOnly(MujocoPlant("lwr4", compensation="full"))):
        assert PlantPort(plant).fast == isinstance(plant, MujocoPlant)
        r = Runner(task, make_skill(task, 4 * math.pi), backend=backend, plant=plant)
        recs = r.execute(2.0, periods=2, baseline_periods=1, log_every=1)
        runs.append((recs, torch.stack(r.log.q), r.skill.ptp.weight.detach().clone()))
    (rec_a, q_a, w_a), (rec_b, q_b, w_b) = runs
    assert rec_a == rec_b and torch.equal(q_a, q_b) and torch.equal(w_a, w_b)
    assert rec_a[1]["learning"] and not torch.equal(w_a, torch.zeros_like(w_a))

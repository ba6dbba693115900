import torch

from pcmp_torch.sim import DifferentiableStep, MujocoPlant

Q = torch.tensor([0.3, 0.5, 0.2, -1.2, 0.1, 1.0, 0.2])


def test_forward_equals_plant_step():
    plant = MujocoPlant("lwr4", "full")
    step = DifferentiableStep(plant)
    qd = torch.linspace(-0.5, 0.5, 7)
    tau = torch.linspace(-3, 3, 7)
    q1, qd1 = step(Q, qd, tau)
    plant.reset(Q, qd)
    q2, qd2 = plant.step(tau)
    assert torch.equal(q1, q2) and torch.equal(qd1, qd2)


def test_gradient_matches_finite_differences_of_the_simulator():
    """gradcheck differentiates the real simulator (forward = mj_step) numerically and compares with
    the backward built from mjd_transitionFD and the compensation Jacobian."""
    for comp in ("none", "full"):
        step = DifferentiableStep(MujocoPlant("lwr4", comp))
        inputs = (Q.clone().requires_grad_(), torch.linspace(-0.5, 0.5, 7).requires_grad_(),
                  torch.linspace(-3, 3, 7).requires_grad_())
        assert torch.autograd.gradcheck(step, inputs, eps=1e-6, atol=1e-6, rtol=1e-4)


def test_saturated_joint_passes_no_torque_gradient():
    plant = MujocoPlant("panda", "none")
    step = DifferentiableStep(plant)
    tau = torch.tensor([200.0, 0, 0, 0, 0, 0, 0], requires_grad=True)
    q, qd = step(torch.tensor([0.0, 0, 0, -1.5, 0, 1.5, 0.7]), torch.zeros(7), tau)
    qd.sum().backward()
    assert tau.grad[0] == 0 and bool((tau.grad[1:] != 0).all())

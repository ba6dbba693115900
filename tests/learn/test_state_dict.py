"""Learner state dicts (OnlineLearner): every refusal branch, nothing changed by a refused load."""

import pytest
import torch

import pcmp_torch as pc


def _learners():
    rls = pc.learn.RLS(pc.PDMP(2, 6), mode="global")
    rls.step(torch.tensor([0.1, 0.2]), 3.0, torch.ones(2, 2), torch.zeros(2, 2), torch.zeros(2, 2))
    fel = pc.learn.FEL(pc.PTP(2, 5, 3))
    fel.step(0.3, 4.0, torch.tensor([1.0, -2.0]), 1e-3)
    return rls, fel


@pytest.mark.parametrize(("which", "name"), [(0, "P"), (1, "updates")])
def test_refused_state_dicts_change_nothing(which, name):
    learner = _learners()[which]
    good = learner.state_dict()
    before = getattr(learner, name).clone()
    bad_shape = {"config": good["config"], "state": {**good["state"], name: torch.zeros(3)}}
    not_tensor = {"config": good["config"], "state": {**good["state"], name: before.tolist()}}
    missing = {"config": good["config"], "state": {k: v for k, v in good["state"].items() if k != name}}
    non_finite = {"config": good["config"], "state": {**good["state"], name: torch.full_like(before, float("nan"))
                                                      if before.is_floating_point() else before}}
    cases = [(bad_shape, "wrong shape"), (not_tensor, "wrong shape"), (missing, "missing"),
             ({"config": good["config"]}, "keys"), ([], "keys")]
    if before.is_floating_point():
        cases.append((non_finite, "NaN"))
    for sd, msg in cases:
        with pytest.raises(ValueError, match=msg):
            learner.load_state_dict(sd)
        assert torch.equal(getattr(learner, name), before)
    learner.load_state_dict(good)
    assert torch.equal(getattr(learner, name), before)
    # the loaded state is a copy, not the dict's tensor
    good["state"][name].add_(1)
    assert torch.equal(getattr(learner, name), before)

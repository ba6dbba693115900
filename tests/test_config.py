"""The configuration a module's state carries (pcmp_torch/_config.py): each refusal, and a refused load changes nothing."""

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch._config import VERSION, check_config


def test_the_format_version_is_one():
    """States written since the first release say format version 1; a change of format must change the readers too."""
    assert VERSION == 1
    assert pc.PTP(2).get_extra_state()["version"] == 1


@pytest.mark.parametrize("saved, match", [
    ("not a dict", "is not a pcmp_torch configuration"),
    ({"version": 1, "class": "PTP"}, "is not a pcmp_torch configuration"),  # no "config"
    ({"version": 2, "class": "PTP", "config": {}}, "format version 2, this version reads 1"),
    ({"version": 1, "class": "PDMP", "config": {}}, "the saved state is of a PDMP"),
    ({"version": 1, "class": "PTP", "config": {"a": 1}}, r"PTP\.b: missing from the saved configuration"),
    ({"version": 1, "class": "PTP", "config": {"a": 1, "b": 2, "c": 3}}, r"PTP\.c: the saved configuration has a field"),
    ({"version": 1, "class": "PTP", "config": {"a": 1, "b": 3}}, r"PTP\.b: the saved state has 3, this module 2"),
])
def test_check_config_refuses_each_mismatch_naming_it(saved, match):
    with pytest.raises(ValueError, match=match):
        check_config("PTP", saved, {"a": 1, "b": 2})
    check_config("PTP", {"version": 1, "class": "PTP", "config": {"a": 1, "b": 2}}, {"a": 1, "b": 2})


def test_a_nested_state_of_another_configuration_is_refused_before_anything_is_copied():
    src = pc.PCMP(pc.PAFO(), pc.PDMP(2, n_kernels=10), pc.PTP(2, n_phase=8))
    dst = pc.PCMP(pc.PAFO(), pc.PDMP(2, n_kernels=10), pc.PTP(2, n_phase=9))
    with torch.no_grad():
        src.dmp.weight.fill_(1.0)
    before = {k: v.clone() for k, v in dst.state_dict().items() if isinstance(v, torch.Tensor)}
    with pytest.raises(ValueError, match=r"PTP\.n_phase: the saved state has 8, this module 9"):
        dst.load_state_dict(src.state_dict())
    after = dst.state_dict()
    assert all(torch.equal(after[k], v) for k, v in before.items())  # the DMP's weights were not copied either


def test_a_state_without_configurations_loads_its_tensors():
    """A state dict holding only tensors (no extra state: written by hand or filtered) loads with ``strict=False``."""
    src, dst = pc.PDMP(2, n_kernels=6), pc.PDMP(2, n_kernels=6)
    with torch.no_grad():
        src.weight.normal_()
    tensors = {k: v for k, v in src.state_dict().items() if isinstance(v, torch.Tensor)}
    dst.load_state_dict(tensors, strict=False)
    assert torch.equal(dst.weight, src.weight)

"""The argument checks every module uses (pcmp_torch/_checks.py): conversion, refusals, and no data read while traced."""

import pytest
import torch

from pcmp_torch._checks import as_tensor, check_finite, check_positive, is_traced


def test_as_tensor_converts_to_the_reference_dtype_and_keeps_a_matching_tensor():
    like = torch.zeros(2, dtype=torch.float64)
    x32 = torch.tensor([1.5, 2.0], dtype=torch.float32)
    out = as_tensor("x", x32, like=like)
    assert out.dtype == torch.float64 and torch.equal(out, x32.double())
    x64 = torch.tensor([1.5, 2.0], dtype=torch.float64)
    assert as_tensor("x", x64, like=like) is x64  # nothing to convert: the same tensor, no copy
    assert as_tensor("x", torch.tensor([1, 2]), like=None).dtype == torch.get_default_dtype()  # an int tensor: floating
    assert as_tensor("x", 3, like=torch.zeros((), dtype=torch.float32)).dtype == torch.float32
    with pytest.raises(TypeError, match="x: expected a number or tensor, got bool"):
        as_tensor("x", True)


@pytest.mark.parametrize("value", [torch.tensor(0.0), torch.tensor([-1.0, 1.0]), 0.0, -2])
def test_check_positive_refuses_zero_and_negatives_as_numbers_and_as_tensors(value):
    with pytest.raises(ValueError, match="w: must be"):
        check_positive("w", value)


@pytest.mark.parametrize("value", [torch.tensor(0.5), torch.tensor([1e-9, 0.25, 3.0]), 0.5, 2])
def test_check_positive_accepts_small_positive_values_as_numbers_and_as_tensors(value):
    check_positive("w", value)


def test_check_positive_allow_zero_and_non_finite_tensors():
    check_positive("w", torch.tensor([0.0, 0.5]), allow_zero=True)
    check_positive("w", 0.0, allow_zero=True)
    with pytest.raises(ValueError, match="w: must be >= 0"):
        check_positive("w", torch.tensor([0.0, -0.5]), allow_zero=True)
    with pytest.raises(ValueError, match="w: must be finite"):
        check_positive("w", torch.tensor([1.0, float("nan")]))


def _checked(x: torch.Tensor) -> torch.Tensor:
    assert is_traced(x)
    check_finite("x", x)
    check_positive("x", x)
    return 2.0 * x


def test_checks_read_no_data_under_vmap_and_grad():
    """Under torch.func the checks skip their data-dependent tests (which would raise there) and is_traced says so."""
    x = torch.rand(4, 3) + 0.5
    assert not is_traced(x)
    assert torch.equal(torch.func.vmap(_checked)(x), 2.0 * x)
    g = torch.func.grad(lambda v: _checked(v).sum())(x)
    assert torch.equal(g, torch.full_like(x, 2.0))

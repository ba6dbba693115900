import io
import math

import pytest
import torch

import pcmp_torch as pc

from .helpers import OMEGA, demo_3dof


def _skill(dtype=torch.float64):
    dmp = pc.PDMP(3, n_kernels=15)
    ph = torch.linspace(0, 2 * math.pi, 400)[:-1]
    dmp.fit(ph, OMEGA, *demo_3dof(ph))
    ptp = pc.PTP(3, 10, 4)
    with torch.no_grad():
        ptp.weight.copy_(torch.randn(3, 10, 4, generator=torch.Generator().manual_seed(0)))
    return pc.PCMP(pc.PAFO(), dmp, ptp).to(dtype)


def _drive(cmp, shape, n=200, dtype=torch.float64):
    s = cmp.initial_state(shape, coef=0.5)
    outs = []
    for k in range(n):
        q = torch.full(shape, math.cos(OMEGA * k * 1e-3), dtype=dtype)
        s, h = cmp.step(s, q, 1e-3)
        outs.append(h)
    return s, outs


@pytest.mark.parametrize("shape", [(), (1,), (3,), (2, 5)])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_batch_shapes_and_dtypes_consistent(shape, dtype):
    cmp = _skill(dtype)
    _, ref = _drive(_skill(torch.float64), (), n=100)
    _, outs = _drive(cmp, shape, n=100, dtype=dtype)
    h = outs[-1]
    for name in ("p", "pd", "pdd", "tau_f"):
        v = getattr(h, name)
        assert v.shape == (*shape, 3) and v.dtype == dtype
        r = getattr(ref[-1], name).to(dtype).expand_as(v)
        tol = 1e-4 if dtype == torch.float32 else 1e-12
        assert torch.allclose(v, r, rtol=tol, atol=tol * 10), name
    assert h.phase.shape == shape


def test_commanded_frequency_mode():
    cmp = _skill()
    s = cmp.initial_state((), phase=0.0, omega=OMEGA)
    for _ in range(250):
        s, h = cmp.step(s, None, 1e-3, omega=OMEGA)
    assert math.isclose(float(h.phase), (OMEGA * 0.25) % (2 * math.pi), rel_tol=1e-9)
    assert torch.allclose(h.tau_f, cmp.ptp(h.phase, h.omega))
    with pytest.raises(ValueError, match="q/omega"):
        cmp.step(s, 0.0, 1e-3, omega=OMEGA)


def test_state_dict_round_trip_reproduces_outputs():
    cmp = _skill()
    buf = io.BytesIO()
    torch.save(cmp.state_dict(), buf)
    buf.seek(0)
    fresh = pc.PCMP(pc.PAFO(), pc.PDMP(3, n_kernels=15), pc.PTP(3, 10, 4))
    fresh.load_state_dict(torch.load(buf))
    _, a = _drive(cmp, (2,))
    _, b = _drive(fresh, (2,))
    for x, y in zip(a, b, strict=True):
        assert torch.equal(x.p, y.p) and torch.equal(x.tau_f, y.tau_f)


def test_to_moves_every_buffer():
    cmp = _skill().to(torch.float32)
    assert all(t.dtype == torch.float32 for t in cmp.state_dict().values())


def test_mismatched_parts_refused():
    with pytest.raises(ValueError, match="n_dof"):
        pc.PCMP(pc.PAFO(), pc.PDMP(3), pc.PTP(2))
    with pytest.raises(TypeError, match="oscillator"):
        pc.PCMP(pc.PDMP(3), pc.PDMP(3), pc.PTP(3))

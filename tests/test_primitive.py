import io
import math
import subprocess
import sys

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


def test_forward_is_step_through_module_call():
    """``skill(state, q, dt)`` equals ``skill.step`` bit for bit (both drives), runs the module's forward hooks,
    and ``torch.func.functional_call`` with other P-TP weights changes ``tau_f`` only."""
    cmp = _skill()
    s0 = cmp.initial_state((2,), coef=0.5)
    q = torch.tensor([0.3, -0.2], dtype=torch.float64)
    calls = []
    handle = cmp.register_forward_hook(lambda _m, _args, _out: calls.append(1))
    (s1, h1), (s2, h2) = cmp(s0, q, 1e-3), cmp.step(s0, q, 1e-3)
    (_, h3), (_, h4) = cmp(s0, None, 1e-3, omega=OMEGA), cmp.step(s0, None, 1e-3, omega=OMEGA)
    handle.remove()
    assert calls == [1, 1]
    for a, b in ((h1, h2), (h3, h4)):
        assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    assert all(torch.equal(x, y) for x, y in zip(s1.dmp, s2.dmp, strict=True))
    doubled = {"ptp.weight": 2 * cmp.ptp.weight.detach()}
    _, h5 = torch.func.functional_call(cmp, doubled, (s0, q, 1e-3))
    torch.testing.assert_close(h5.tau_f, 2 * h1.tau_f, rtol=1e-12, atol=1e-12)
    assert torch.equal(h5.p, h1.p)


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
    assert all(t.dtype == torch.float32 for t in cmp.state_dict().values() if isinstance(t, torch.Tensor))


def test_mismatched_parts_refused():
    with pytest.raises(ValueError, match="n_dof"):
        pc.PCMP(pc.PAFO(), pc.PDMP(3), pc.PTP(2))
    with pytest.raises(TypeError, match="oscillator"):
        pc.PCMP(pc.PDMP(3), pc.PDMP(3), pc.PTP(3))


def test_save_load_rebuilds_the_skill_bit_identically_in_a_new_process(tmp_path):
    """PCMP.save -> PCMP.load in a fresh interpreter (nothing but the file) gives the same outputs bit for bit."""
    cmp = pc.PCMP(pc.AFO(order=3, kappa=15.0, normalize=False), pc.PDMP(3, n_kernels=15, alpha_z=6.0), pc.PTP(3, 10, 4, (0.5, 7.0)))
    cmp = cmp.double()
    ph = torch.linspace(0, 2 * math.pi, 400, dtype=torch.float64)[:-1]
    cmp.dmp.fit(ph, OMEGA, *demo_3dof(ph))
    with torch.no_grad():
        cmp.ptp.weight.normal_(generator=torch.Generator().manual_seed(3))
    path = cmp.save(tmp_path / "skill.pt")
    blob = torch.load(path, weights_only=True)
    assert blob["format"] == "pcmp_torch-skill" and blob["version"] == 1 and blob["parts"]["oscillator"]["class"] == "AFO"
    code = (
        "import math, sys, torch; import pcmp_torch as pc\n"
        "cmp = pc.PCMP.load(sys.argv[1]); s = cmp.initial_state((2,), coef=0.5, omega=torch.tensor(6.0, dtype=torch.float64))\n"
        "outs = []\n"
        "for k in range(200):\n"
        "    s, h = cmp.step(s, torch.full((2,), math.cos(6.0 * k * 1e-3), dtype=torch.float64), 1e-3)\n"
        "    outs.append(torch.cat([h.p, h.tau_f], -1))\n"
        "torch.save(torch.stack(outs), sys.argv[2])\n"
    )
    subprocess.run([sys.executable, "-c", code, str(path), str(tmp_path / "out.pt")], check=True)
    s = cmp.initial_state((2,), coef=0.5, omega=torch.tensor(6.0, dtype=torch.float64))
    outs = []
    for k in range(200):
        s, h = cmp.step(s, torch.full((2,), math.cos(6.0 * k * 1e-3), dtype=torch.float64), 1e-3)
        outs.append(torch.cat([h.p, h.tau_f], -1))
    assert torch.equal(torch.load(tmp_path / "out.pt", weights_only=True), torch.stack(outs))


@pytest.mark.parametrize(("part", "other", "field"), [
    ("ptp", lambda: pc.PTP(3, 10, 4, freq_range=(0.0, 6.0)), "PTP.freq_range"),
    ("ptp", lambda: pc.PTP(3, 10, 4, phase_width=3.0), "PTP.phase_width"),
    ("ptp", lambda: pc.PTP(3, 12, 4), "PTP.n_phase"),
    ("dmp", lambda: pc.PDMP(3, n_kernels=15, alpha_z=9.0), "PDMP.alpha_z"),
    ("oscillator", lambda: pc.PAFO(kappa=5.0), "PAFO.kappa"),
    ("oscillator", lambda: pc.AFO(), "AFO: the saved state is of a PAFO"),
])
def test_load_state_dict_names_the_mismatching_field_and_changes_nothing(part, other, field):
    saved = _skill().state_dict()
    parts = {"oscillator": pc.PAFO(), "dmp": pc.PDMP(3, n_kernels=15), "ptp": pc.PTP(3, 10, 4)}
    parts[part] = other()
    target = pc.PCMP(parts["oscillator"], parts["dmp"], parts["ptp"]).double()
    before = {k: v.clone() for k, v in target.state_dict().items() if isinstance(v, torch.Tensor)}
    with pytest.raises(ValueError, match=field):
        target.load_state_dict(saved)
    with pytest.raises(ValueError, match=field.split(":")[0]):
        getattr(target, part).load_state_dict({k.split(".", 1)[1]: v for k, v in saved.items() if k.startswith(part + ".")})
    assert all(torch.equal(v, target.state_dict()[k]) for k, v in before.items())


def test_load_refuses_other_files(tmp_path):
    torch.save(_skill().state_dict(), tmp_path / "plain.pt")
    with pytest.raises(ValueError, match="not a pcmp_torch-skill file"):
        pc.PCMP.load(tmp_path / "plain.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="not a readable skill file"):
        pc.PCMP.load(tmp_path / "junk.pt")
    blob = torch.load(_skill().save(tmp_path / "s.pt"), weights_only=True)
    blob["version"] = 99
    torch.save(blob, tmp_path / "future.pt")
    with pytest.raises(ValueError, match="format version 99"):
        pc.PCMP.load(tmp_path / "future.pt")

import io
import math
import re
import subprocess
import sys

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch import robots
from pcmp_torch.primitive import skill_checksum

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
    assert blob["format"] == "pcmp_torch-skill" and blob["version"] == 2 and blob["parts"]["oscillator"]["class"] == "AFO"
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


def _arm_skill() -> pc.PCMP:
    """A 7-DOF skill (the LWR-4's and the Panda's joint count) with non-trivial weights."""
    skill = pc.PCMP(pc.PAFO(), pc.PDMP(7, n_kernels=15), pc.PTP(7, 10, 4)).double()
    with torch.no_grad():
        skill.ptp.weight.normal_(generator=torch.Generator().manual_seed(1))
        skill.dmp.weight.normal_(generator=torch.Generator().manual_seed(2))
    return skill


def _resealed(blob: dict, path):
    """``blob`` written with a valid checksum: a crafted file, so that the checks behind the checksum are tested."""
    blob["sha256"] = skill_checksum(blob)
    torch.save(blob, path)
    return path


def test_skill_file_records_its_robot_and_refuses_another(tmp_path):
    """The file names the robot, its joints and model hash; loading it for another robot (or a skill saved
    without one) is refused naming both, unless the expert asks."""
    path = _arm_skill().save(tmp_path / "s.pt", robot="lwr4", dt=1e-3, compensation="full", config={"learner": "fel"})
    skill = pc.PCMP.load(path, robot="lwr4")
    assert skill.origin["robot"] == "lwr4" and skill.origin["joints"][0] == "a1" and skill.origin["dt"] == 1e-3
    assert skill.origin["model_sha256"] == robots.identity("lwr4")["model_sha256"]
    assert skill.origin["config"] == {"learner": "fel"} and skill.origin["compensation"] == "full"
    with pytest.raises(ValueError, match=r"learned on 'lwr4', not 'panda'.*allow_other_robot"):
        pc.PCMP.load(path, robot="panda")
    assert pc.PCMP.load(path, robot="panda", allow_other_robot=True).origin["robot"] == "lwr4"
    anonymous = _arm_skill().save(tmp_path / "a.pt")
    with pytest.raises(ValueError, match="records no robot"):
        pc.PCMP.load(anonymous, robot="lwr4")
    blob = torch.load(path, weights_only=True)
    blob["origin"]["model_sha256"] = "0" * 64  # learned on an earlier version of the model file
    with pytest.raises(ValueError, match="another version of the 'lwr4' model"):
        pc.PCMP.load(_resealed(blob, tmp_path / "old.pt"), robot="lwr4")
    with pytest.raises(ValueError, match="^robot: 'lwr4' has 7 joints, the skill 3"):
        _skill().save(tmp_path / "three.pt", robot="lwr4")


@pytest.mark.parametrize("value", [math.nan, math.inf, 1e9])
def test_save_and_load_refuse_non_finite_or_absurd_weights(tmp_path, value):
    skill = _arm_skill()
    path = skill.save(tmp_path / "good.pt")
    with torch.no_grad():
        skill.ptp.weight[3, 2, 1] = value
    with pytest.raises(ValueError, match=r"state_dict\['ptp.weight'\] holds"):
        skill.save(tmp_path / "bad.pt")
    assert not (tmp_path / "bad.pt").exists()
    blob = torch.load(path, weights_only=True)
    blob["state_dict"]["dmp.weight"][0, 0] = value
    with pytest.raises(ValueError, match=r"bad.pt: state_dict\['dmp.weight'\] holds"):
        pc.PCMP.load(_resealed(blob, tmp_path / "bad.pt"))


def test_skill_file_fuzz_no_silent_acceptance(tmp_path):
    """Bit flips, truncations, crafted wrong shapes and fields, other versions and a pickle payload: every
    one is refused with a ValueError naming the file (never torch's advice to disable weights_only), and
    nothing corrupted loads."""
    path = _arm_skill().save(tmp_path / "s.pt", robot="panda")
    data = path.read_bytes()
    gen = torch.Generator().manual_seed(0)
    cases = []
    for k in range(60):  # single bit flips anywhere in the file
        i = int(torch.randint(len(data), (1,), generator=gen))
        flipped = bytearray(data)
        flipped[i] ^= 1 << (k % 8)
        cases.append(bytes(flipped))
    cases += [data[: int(len(data) * f)] for f in (0.0, 0.1, 0.5, 0.9, 0.999)]  # truncations
    refused = 0
    for k, raw in enumerate(cases):
        bad = tmp_path / f"case{k}.pt"
        bad.write_bytes(raw)
        try:
            pc.PCMP.load(bad, robot="panda")
        except ValueError as exc:
            assert str(bad) in str(exc) and "weights_only=False" not in str(exc)
            refused += 1
        else:  # a flip torch's reader tolerates (e.g. in a zip comment or padding) may load: then the same skill
            assert pc.PCMP.load(bad).state_dict().keys() == pc.PCMP.load(path).state_dict().keys()
            assert all(torch.equal(a, b) for a, b in zip(pc.PCMP.load(bad).state_dict().values(),
                                                          pc.PCMP.load(path).state_dict().values(), strict=True)
                       if isinstance(a, torch.Tensor))
    assert refused >= len(cases) // 2  # measured over 2000 flips: 79% refused, the rest in bytes torch's reader ignores
    crafted = {
        "state_dict['ptp.weight'] has shape": lambda b: b["state_dict"].update({"ptp.weight": torch.zeros(7, 9, 4)}),
        "state_dict['dmp.goal'] is missing": lambda b: b["state_dict"].pop("dmp.goal"),
        "entries this skill's configuration does not know": lambda b: b["state_dict"].update({"x": torch.zeros(1)}),
        "parts.ptp' is not one of": lambda b: b["parts"].update({"ptp": {"class": "Evil", "config": {}}}),
        "parts.dmp.config' does not build": lambda b: b["parts"]["dmp"]["config"].update({"n_kernels": -3}),
        "format version 1": lambda b: b.update({"version": 1}),
    }
    for k, (message, change) in enumerate(crafted.items()):
        blob = torch.load(path, weights_only=True)
        change(blob)
        with pytest.raises(ValueError, match=re.escape(message)):
            pc.PCMP.load(_resealed(blob, tmp_path / f"crafted{k}.pt"))
    blob = torch.load(path, weights_only=True)
    blob["state_dict"]["ptp.weight"][0, 0, 0] += 1.0  # a changed weight without a new checksum
    torch.save(blob, tmp_path / "edited.pt")
    with pytest.raises(ValueError, match="'sha256' does not match"):
        pc.PCMP.load(tmp_path / "edited.pt")

    class Payload:  # what a malicious pickle holds
        def __reduce__(self):
            return (print, ("pwned",))

    torch.save({"format": "pcmp_torch-skill", "x": Payload()}, tmp_path / "pickle.pt")
    with pytest.raises(ValueError, match="not a readable skill file") as info:
        pc.PCMP.load(tmp_path / "pickle.pt")
    assert "weights_only=False" not in str(info.value)


def test_ramped_output_is_the_documented_blend_and_exactly_the_output_at_full_weight():
    """``hold + r e`` (``e = p - anchor``), ``r pd + r' e``, ``r pdd + 2 r' pd + r'' e``, ``r tau_f``, per sample."""
    g = torch.Generator().manual_seed(7)
    rnd = lambda *s: torch.randn(*s, generator=g, dtype=torch.float64)  # noqa: E731
    out = pc.PCMPOutput(rnd(3, 2), rnd(3, 2), rnd(3, 2), rnd(3, 2), rnd(3), rnd(3), rnd(3, 4), rnd(3, 2))
    hold, anchor = rnd(3, 2), rnd(3, 2)
    r = torch.tensor([[0.25], [1.0], [0.0]], dtype=torch.float64)
    rd, rdd = rnd(3, 1), rnd(3, 1)
    h = out.ramped(hold, anchor, r, rd, rdd)
    e = out.p - anchor
    for i in (0, 2):  # partial weight and none: the blend
        torch.testing.assert_close(h.p[i], hold[i] + r[i] * e[i], rtol=0, atol=1e-15)
        torch.testing.assert_close(h.pd[i], r[i] * out.pd[i] + rd[i] * e[i], rtol=0, atol=1e-15)
        torch.testing.assert_close(h.pdd[i], r[i] * out.pdd[i] + 2.0 * rd[i] * out.pd[i] + rdd[i] * e[i], rtol=0, atol=1e-15)
        torch.testing.assert_close(h.tau_f[i], r[i] * out.tau_f[i], rtol=0, atol=1e-15)
    for name in ("p", "pd", "pdd", "tau_f"):  # at r == 1, bit for bit the output (whatever r' and r'' say)
        assert torch.equal(getattr(h, name)[1], getattr(out, name)[1]), name
    assert torch.equal(h.phase, out.phase) and torch.equal(h.phase_basis, out.phase_basis)

"""The fused control step equals the reference modules (PCMP.step + CompliantController + FEL.step)."""

import math
import time

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.fast import FusedStep, layout, make_step
from pcmp_torch.learn import FEL

from .helpers import fused_system

N = 7


def _system(gate=None, seed=0):
    return fused_system(N, gate=gate, seed=seed)


def _inputs(k, batch=()):
    t = k * 1e-3
    g = torch.Generator().manual_seed(k)
    u = torch.full(batch, math.cos(2 * math.pi * t)) + 0.05 * torch.randn(batch, generator=g)
    q = 0.3 * torch.randn(*batch, N, generator=g)
    qd = torch.randn(*batch, N, generator=g)
    active = torch.rand(N, generator=g) > 0.2
    return u, q, qd, active, k % 7 != 3  # some steps without learning


def _reference(skill, ctrl, fel, state, k, batch, drive):
    u, q, qd, active, learning = _inputs(k, batch)
    if drive == "input":
        state, h = skill.step(state, u, 1e-3)
    else:
        state, h = skill.step(state, None, 1e-3, omega=4.0 + u)
    tau_b = ctrl(h.p, h.pd, h.pdd, q, qd)
    if learning:
        fel.step(h.phase, h.omega, tau_b, 1e-3, basis=h.factors, active=active)
    return state, tau_b + h.tau_f


@pytest.mark.parametrize("backend", ["eager", pytest.param("compile", marks=pytest.mark.slow),
                                     pytest.param("aoti", marks=pytest.mark.slow)])
@pytest.mark.parametrize("batch", [(), (3,)])
def test_fused_equals_reference(backend, batch, tmp_path):
    """200 steps with learning, anti-windup masks and learning pauses: state, P-TP weights, torques
    and FEL counters agree to 1e-12 (float64)."""
    drive = "input" if batch == () else "omega"
    gate = 90.0 if batch == () else 115.0  # near the median |tau_b|: some samples rejected, some learned
    ref = _system(gate=gate)
    fast = _system(gate=gate)
    s_ref = ref[0].initial_state(batch, phase=0.3, omega=5.0, coef=0.1)
    fs = FusedStep(fast[0], fast[1], 1e-3, fast[2], drive=drive, backend=backend, package_path=tmp_path / "step.pt2")
    fs.reset(fast[0].initial_state(batch, phase=0.3, omega=5.0, coef=0.1))
    for k in range(200):
        s_ref, tau_ref = _reference(*ref, s_ref, k, batch, drive)
        u, q, qd, active, learning = _inputs(k, batch)
        out = fs(4.0 + u if drive == "omega" else u, q, qd, learning, active)
        torch.testing.assert_close(out.tau_u, tau_ref, rtol=0, atol=1e-12)
    s_fast = fs.state
    for a, b in zip(list(s_ref.osc) + list(s_ref.dmp), list(s_fast.osc) + list(s_fast.dmp), strict=True):
        torch.testing.assert_close(b, a, rtol=0, atol=1e-12)
    torch.testing.assert_close(fast[0].ptp.weight, ref[0].ptp.weight, rtol=0, atol=1e-12)
    assert int(fast[2].updates) == int(ref[2].updates) > 0
    if backend == "aoti":
        assert fs.package == tmp_path / "step.pt2" and fs.package.is_file()
    assert int(fast[2].gated) == int(ref[2].gated) > 0


def _memory_system(seed=0, gain=2.0):
    """The fused-step system with MemoryFEL (frequency memory 5 periods, resolution 1e-2, gate 90 Nm) on its
    poly P-TP of 6 frequency terms, instead of FEL."""
    skill, ctrl, _ = fused_system(N, seed=seed)
    return skill, ctrl, pc.learn.MemoryFEL(skill.ptp, gain=gain, memory=5.0, resolution=1e-2, gate=90.0)


@pytest.mark.parametrize("backend", ["eager", pytest.param("aoti", marks=pytest.mark.slow)])
def test_fused_memory_fel_equals_reference(backend, tmp_path):
    """MemoryFEL in the fused step (its covariance C packed state): 300 steps with learning, masks and pauses
    agree with ``MemoryFEL.step`` to 1e-12 (torques, weights, C, counters); an invalid sample changes neither
    C nor the weights; a batched state is refused (C sees one sample at a time)."""
    ref, fast = _memory_system(), _memory_system()
    s_ref = ref[0].initial_state((), phase=0.3, omega=5.0, coef=0.1)
    fs = FusedStep(fast[0], fast[1], 1e-3, fast[2], backend=backend, package_path=tmp_path / "step.pt2")
    fs.reset(fast[0].initial_state((), phase=0.3, omega=5.0, coef=0.1))
    assert fs.layout.n_learn == 36
    for k in range(300):
        s_ref, tau_ref = _reference(*ref, s_ref, k, (), "input")
        u, q, qd, active, learning = _inputs(k)
        out = fs(u, q, qd, learning, active)
        torch.testing.assert_close(out.tau_u, tau_ref, rtol=0, atol=1e-12)
    torch.testing.assert_close(fast[0].ptp.weight, ref[0].ptp.weight, rtol=0, atol=1e-12)
    torch.testing.assert_close(fast[2].C, ref[2].C, rtol=0, atol=1e-12)
    assert not torch.allclose(ref[2].C, torch.eye(6))  # C learned
    assert int(fast[2].updates) == int(ref[2].updates) > 0 and int(fast[2].gated) == int(ref[2].gated) > 0
    c, w = fast[2].C.clone(), fast[0].ptp.weight.detach().clone()
    u, q, qd, _, _ = _inputs(300)
    fs(u, q * float("nan"), qd)
    assert torch.equal(fast[2].C, c) and torch.equal(fast[0].ptp.weight.detach(), w) and fs.events["invalid"] == 1
    with pytest.raises(ValueError, match="one sample"):
        fs.reset(fast[0].initial_state((3,)))
    with pytest.raises(ValueError, match="leak"):
        make_step(fast[0], fast[1], 1e-3, pc.learn.MemoryFEL(fast[0].ptp, leak=0.1))


def test_fused_memory_fel_per_run_equals_separate_single_steps():
    """``runs=3`` with MemoryFEL: each run its own C and gain (``rate``); 150 steps equal three one-run steps."""
    systems = [_memory_system(seed=s, gain=g) for s, g in enumerate((2.0, 0.5, 4.0))]
    singles = [FusedStep(sk, ctrl, 1e-3, fel) for sk, ctrl, fel in systems]
    for k, fs in enumerate(singles):
        fs.reset(systems[k][0].initial_state((), phase=0.3 + k, omega=5.0, coef=0.1))
    skill, ctrl, fel = _memory_system(seed=3)
    batched = FusedStep(skill, ctrl, 1e-3, fel, runs=3)
    for r, (sk, _, _) in enumerate(systems):
        batched.ptp_weight[r], batched.dmp_weight[r], batched.goal[r] = (p.detach() for p in (sk.ptp.weight, sk.dmp.weight,
                                                                                               sk.dmp.goal))
    assert batched.rate.tolist() == [2.0] * 3  # the learner's gain, then per run
    batched.rate.copy_(torch.tensor([2.0, 0.5, 4.0]))
    batched.reset(skill.initial_state((3,)))
    for r, fs in enumerate(singles):
        batched.packed_state[r] = fs.packed_state
    lay = batched.layout
    for k in range(150):
        u, q, qd, active, learning = _inputs(k, (3,))
        batched.meas[:, lay.u], batched.meas[:, lay.q], batched.meas[:, lay.qd] = u, q, qd
        batched.flags[:, lay.learn], batched.flags[:, lay.active] = learning, active
        out = batched.run()
        for r, fs in enumerate(singles):
            torch.testing.assert_close(out[r, lay.tau_u], fs(u[r], q[r], qd[r], learning, active).tau_u, rtol=0, atol=1e-12)
    for r, (sk, _, fel_r) in enumerate(systems):
        torch.testing.assert_close(batched.ptp_weight[r], sk.ptp.weight.detach(), rtol=0, atol=1e-12)
        torch.testing.assert_close(batched.packed_state[r, lay.learner].reshape(6, 6), fel_r.C, rtol=0, atol=1e-12)
    assert not torch.allclose(systems[0][2].C, systems[1][2].C)


def test_fused_sees_weight_changes():
    """Weights changed in place between calls (as RLS or load_state_dict do) are used by the next step."""
    skill, ctrl, _ = _system()
    fs = FusedStep(skill, ctrl, 1e-3)
    state = skill.initial_state()
    fs.reset(state)
    u, q, qd, _, _ = _inputs(0)
    a = fs(u, q, qd).tau_f
    with torch.no_grad():
        skill.ptp.weight.mul_(2.0)
    fs.reset(state)
    torch.testing.assert_close(fs(u, q, qd).tau_f, 2 * a)


@pytest.mark.parametrize("oscillator", [{}, pc.oscillator.PER_PERIOD_OSCILLATOR], ids=["default", "per_period"])
def test_layout_round_trip(oscillator):
    """Pack and unpack give the state back, also the frequency-locked loop's (``n_fll``) of the per-period one."""
    skill, _, _ = _system()
    skill.oscillator = pc.PAFO(**oscillator)
    lay = layout(skill)
    assert lay.n_fll == (4 if oscillator else 0)
    s = skill.initial_state((2, 3), phase=torch.rand(2, 3), coef=0.2)
    if oscillator:
        s = s._replace(osc=s.osc._replace(fll=torch.rand(2, 3, 4)))
    x = lay.pack(s, 1.0)
    assert x.shape == (2, 3, lay.state)
    back = lay.unpack(x)
    for a, b in zip(list(s.osc) + list(s.dmp), list(back.osc) + list(back.dmp), strict=True):
        assert (a is None and b is None) or torch.equal(a, b)


def test_fused_rejects_bad_configuration():
    skill, ctrl, fel = _system()
    with pytest.raises(ValueError, match="ki"):
        make_step(skill, pc.CompliantController(1.0, 1.0, 0.5), 1e-3)
    with pytest.raises(ValueError, match="drive"):
        make_step(skill, ctrl, 1e-3, drive="phase")
    with pytest.raises(ValueError, match="fel"):
        make_step(skill, ctrl, 1e-3, FEL(pc.PTP(N, 25, 6)))
    with pytest.raises(ValueError, match="backend"):
        FusedStep(skill, ctrl, 1e-3, backend="jit")
    with pytest.raises(RuntimeError, match="reset"):
        FusedStep(skill, ctrl, 1e-3).run()


def test_keep_freed_memory_applies_on_glibc():
    import platform

    from pcmp_torch.fast import keep_freed_memory

    applied = keep_freed_memory()
    if platform.system() == "Linux" and platform.libc_ver()[0] == "glibc":
        assert applied is True
    else:
        assert applied is False


@pytest.mark.parametrize("backend", ["eager", pytest.param("compile", marks=pytest.mark.slow),
                                     pytest.param("aoti", marks=pytest.mark.slow)])
def test_per_run_step_equals_separate_single_steps(backend, tmp_path):
    """``runs=3``: every run has its own weights, goal, learning rate, gate outcome and flags; 150 steps
    equal three separate one-run fused steps (the modules' own math per run), counters included."""
    R = 3
    systems = [_system(gate=90.0, seed=s) for s in range(R)]
    rates = [10.0, 3.0, 25.0]
    for (_, _, fel), rate in zip(systems, rates, strict=True):
        fel.rate = rate
    singles = [FusedStep(sk, ctrl, 1e-3, fel) for sk, ctrl, fel in systems]
    for k, fs in enumerate(singles):
        fs.reset(systems[k][0].initial_state((), phase=0.3 + k, omega=5.0, coef=0.1))
    skill, ctrl, fel = _system(gate=90.0, seed=R)  # structure only: the per-run buffers get the runs' values
    batched = FusedStep(skill, ctrl, 1e-3, fel, backend=backend, runs=R, package_path=tmp_path / "step.pt2")
    for r, (sk, _, _) in enumerate(systems):
        batched.ptp_weight[r] = sk.ptp.weight.detach()
        batched.dmp_weight[r] = sk.dmp.weight.detach()
        batched.goal[r] = sk.dmp.goal.detach()
    batched.rate.copy_(torch.tensor(rates))
    batched.reset(skill.initial_state((R,)))
    for r, fs in enumerate(singles):
        batched.packed_state[r] = fs.packed_state  # each run's start (its y0 is its own goal)
    lay = batched.layout
    for k in range(150):
        u, q, qd, active, learning = _inputs(k, (R,))
        batched.meas[:, lay.u], batched.meas[:, lay.q], batched.meas[:, lay.qd] = u, q, qd
        batched.flags[:, lay.learn] = torch.tensor([learning, True, k % 2 == 0])
        batched.flags[:, lay.active] = active
        out = batched.run()
        for r, fs in enumerate(singles):
            o = fs(u[r], q[r], qd[r], bool(batched.flags[r, lay.learn]), active)
            torch.testing.assert_close(out[r, lay.tau_u], o.tau_u, rtol=0, atol=1e-12)
            torch.testing.assert_close(out[r, lay.p_d], o.p_d, rtol=0, atol=1e-12)
    for r, (sk, _, fel_r) in enumerate(systems):
        torch.testing.assert_close(batched.ptp_weight[r], sk.ptp.weight.detach(), rtol=0, atol=1e-12)
        assert batched.counters[r].tolist() == [int(fel_r.updates), int(fel_r.gated), *singles[r].events.values()]
    assert len({int(fel_r.updates) for _, _, fel_r in systems}) == R  # the runs learned differently
    assert int(systems[0][2].gated) > 0
    with pytest.raises(ValueError, match="batch shape"):
        batched.reset(skill.initial_state((2,)))
    with pytest.raises(ValueError, match="runs"):
        FusedStep(skill, ctrl, 1e-3, fel, runs=0)


def test_layout_views_name_the_packed_columns():
    skill, ctrl, fel = _system()
    lay = layout(skill)
    n = lay.n_dof
    assert (lay.q, lay.qd, lay.u) == (slice(1, 1 + n), slice(1 + n, 1 + 2 * n), 0) and lay.meas == 1 + 2 * n
    assert [lay.tau_u, lay.tau_b, lay.tau_f, lay.p_d] == [slice(i * n, (i + 1) * n) for i in range(4)]
    assert (lay.learn, lay.active, lay.flags) == (0, slice(1, 1 + n), 1 + n) and lay.out == 4 * n
    state = skill.initial_state((), phase=1.0, omega=3.0, y0=torch.arange(float(n)))
    x = lay.pack(state, 1.0)
    assert (x[lay.phase], x[lay.omega]) == (1.0, 3.0) and torch.equal(x[lay.y], torch.arange(float(n)))


def test_select_keeps_runs_and_resize_starts_over():
    """select([2, 0]) keeps those runs in that order: the next step of each equals its step in the full
    batch; resize gives fresh per-run buffers; bad rows are refused."""
    R = 3
    skill, ctrl, fel = _system(gate=None, seed=5)
    full = FusedStep(skill, ctrl, 1e-3, fel, runs=R)
    part = FusedStep(skill, ctrl, 1e-3, fel, runs=R)
    for fs in (full, part):
        fs.rate.copy_(torch.tensor([10.0, 3.0, 25.0]))
        fs.reset(skill.initial_state((R,), phase=torch.tensor([0.1, 0.7, 1.9]), omega=5.0, coef=0.1))
    u, q, qd, active, _ = _inputs(3, (R,))
    part.select([2, 0])
    assert part.runs == 2 and part.ptp_weight.shape[0] == 2 and part.rate.tolist() == [25.0, 10.0]
    lay = full.layout
    for fs, rows in ((full, [0, 1, 2]), (part, [2, 0])):
        fs.meas[:, lay.u], fs.meas[:, lay.q], fs.meas[:, lay.qd] = u[rows], q[rows], qd[rows]
        fs.flags[:, lay.active] = active
        fs.run()
    torch.testing.assert_close(part.out, full.out[[2, 0]], rtol=0, atol=0)
    torch.testing.assert_close(part.ptp_weight, full.ptp_weight[[2, 0]], rtol=0, atol=0)
    for bad in ([], [3], [0, 0], [-1]):
        with pytest.raises(ValueError, match="rows"):
            part.select(bad)
    part.resize(4)
    assert part.runs == 4 and int(part.counters.sum()) == 0
    torch.testing.assert_close(part.ptp_weight[3], skill.ptp.weight.detach(), rtol=0, atol=0)
    with pytest.raises(RuntimeError, match="reset"):
        part.run()  # no state for 4 runs yet
    one = FusedStep(skill, ctrl, 1e-3, fel)
    with pytest.raises(RuntimeError, match="per-run"):
        one.select([0])
    with pytest.raises(RuntimeError, match="per-run"):
        one.resize(2)


def test_background_needs_the_cached_aoti_step_of_one_run():
    skill, ctrl, fel = _system()
    for options in ({"backend": "eager"}, {"backend": "aoti", "cache": False}, {"backend": "aoti", "runs": 2}):
        with pytest.raises(ValueError, match="background"):
            FusedStep(skill, ctrl, 1e-3, fel, background=True, **options)


@pytest.mark.slow
def test_background_build_runs_eager_until_its_package_is_cached_then_the_same_step(tmp_path, monkeypatch):
    """background=True with an empty cache: the step runs eager (no package) while a separate process builds
    the aoti package, switches to it once it is in the cache (loaded, checked, ``cached``), and every output
    before and after the switch equals the eager step's to 1e-12."""
    monkeypatch.setenv("PCMP_TORCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr("pcmp_torch.fused.stepper.POLL_EVERY", 20)
    ref, fast = _system(), _system()
    state = ref[0].initial_state((), phase=0.3, omega=5.0, coef=0.1)
    eager = FusedStep(*ref[:2], 1e-3, ref[2], backend="eager")
    fs = FusedStep(*fast[:2], 1e-3, fast[2], backend="aoti", background=True)
    eager.reset(state)
    fs.reset(state)
    assert fs.pending and fs.package is None
    k, switched, deadline = 0, None, time.monotonic() + 300
    while switched is None or k < switched + 100:
        u, q, qd, active, learning = _inputs(k)
        torch.testing.assert_close(fs(u, q, qd, learning, active).tau_u, eager(u, q, qd, learning, active).tau_u,
                                   rtol=0, atol=1e-12)
        if switched is None and not fs.pending:
            switched = k
        k += 1
        assert time.monotonic() < deadline, "the background build did not finish within 300 s"
    assert fs.package is not None and fs.cached and list((tmp_path / "cache" / "aoti").glob("*.pt2"))
    torch.testing.assert_close(fast[0].ptp.weight, ref[0].ptp.weight, rtol=0, atol=1e-12)


def test_ramped_step_equals_the_reference_output_ramped_before_the_controller():
    """``ramped=True``: the step takes a leader's ramp ``[r, r', r'', hold, anchor]`` after ``[u, q, qd]`` and equals
    ``PCMP.step`` -> ``PCMPOutput.ramped`` -> controller -> FEL to 1e-12 over 200 steps of ramp-in, full weight and
    ramp-out (``r = 1`` exactly the plain step); ``reset`` starts at ``r = 1``."""
    ref, fast = _system(), _system()
    state = ref[0].initial_state((), phase=0.3, omega=5.0, coef=0.1)
    fs = FusedStep(*fast[:2], 1e-3, fast[2], backend="eager", ramped=True, unsafe=True)
    fs.reset(state)
    lay = fs.layout
    assert lay.meas == 1 + 2 * N + 3 + 2 * N and fs.meas[lay.ramp].tolist() == [1.0, 0.0, 0.0]
    g = torch.Generator().manual_seed(5)
    hold, anchor = 0.2 * torch.randn(N, generator=g), 0.2 * torch.randn(N, generator=g)
    for k in range(200):
        r = min(1.0, k / 80) if k < 140 else 1.0 - (k - 140) / 60  # ramp in, full, ramp out
        ramp = torch.tensor([r, 0.3 * (k < 80), -0.2 * (k >= 140)])
        u, q, qd, active, learning = _inputs(k)
        state, h = ref[0].step(state, u, 1e-3)
        h = h.ramped(hold, anchor, *ramp.unsqueeze(-1))
        tau_b = ref[1](h.p, h.pd, h.pdd, q, qd)
        if learning:
            ref[2].step(h.phase, h.omega, tau_b, 1e-3, basis=h.factors, active=active)
        fs.meas[lay.ramp], fs.meas[lay.hold], fs.meas[lay.anchor] = ramp, hold, anchor
        out = fs(u, q, qd, learning, active)
        torch.testing.assert_close(out.tau_u, tau_b + h.tau_f, rtol=0, atol=1e-12)
        torch.testing.assert_close(out.p_d, h.p, rtol=0, atol=1e-12)
    torch.testing.assert_close(fast[0].ptp.weight, ref[0].ptp.weight, rtol=0, atol=1e-12)

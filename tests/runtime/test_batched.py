"""BatchedRunner: B learning runs in one loop equal B single runs of the public single-run API."""

import math

import mujoco
import pytest
import torch

from pcmp_torch import presets
from pcmp_torch.runtime import Runner
from pcmp_torch.runtime.batched import BatchedRunner
from pcmp_torch.tasks import TASKS


def _single(task, freq, rate, periods, baseline, edit=None):
    """A single FEL run (the learner of these tests' iotas) of the skill the batch tests start from."""
    skill = presets.make_skill(task, 2 * math.pi * freq)
    runner = Runner(task, skill, rate=rate, backend="eager", learner="fel")
    if edit is not None:
        edit(runner.plant.model)
        mujoco.mj_setConst(runner.plant.model, runner.plant.data)
    recs = runner.execute(freq, periods=periods, baseline_periods=baseline)
    return recs, skill.ptp.weight.detach()


def _assert_equal_runs(batched_recs, skills, singles):
    for recs, skill, (ref, w_ref) in zip(batched_recs, skills, singles, strict=True):
        assert len(recs) == len(ref)
        for a, b in zip(recs, ref, strict=True):
            assert {k: a[k] for k in ("period", "learning", "saturations", "gated", "freq_hz")} == \
                {k: b[k] for k in ("period", "learning", "saturations", "gated", "freq_hz")}
            assert a["t"] == pytest.approx(b["t"], abs=1e-12)
            assert a["sse"] == pytest.approx(b["sse"], rel=1e-9, abs=1e-12)
        torch.testing.assert_close(skill.ptp.weight.detach(), w_ref, rtol=0, atol=1e-9)


@pytest.mark.slow
def test_batched_runs_equal_single_runs():
    """Three LWR-4 runs with different frequencies (so different period lengths and numbers of steps),
    learning rates and numbers of periods: each run's per-period SSE, saturations and learned P-TP
    weights equal a single Runner's (backend "eager") to 1e-9."""
    task = TASKS["lwr4"]()
    freqs, rates, periods = [1.0, 1.25, 2.0], [10.0, 4.0, 25.0], [3, 3, 4]
    skills = [presets.make_skill(task, 2 * math.pi * f) for f in freqs]
    runner = BatchedRunner(task, skills, rates=rates, learner="fel")
    recs = runner.execute(freqs, periods=periods, baseline_periods=1)
    singles = [_single(task, f, r, p, 1) for f, r, p in zip(freqs, rates, periods, strict=True)]
    _assert_equal_runs(recs, skills, singles)
    assert recs[0][-1]["sse"] != recs[1][-1]["sse"] and sum(len(r) for r in runner.records) == 10
    assert all(not r[0]["learning"] and r[-1]["learning"] for r in recs)


@pytest.mark.slow
def test_batched_patients_equal_single_runs_with_edited_models():
    """panda_elbow with the forearm's mass and inertia and the elbow's stiffness per run (+-30%): equal to
    single runs whose plant models are edited the same way."""
    task = TASKS["panda_elbow"]()
    scales = [0.7, 1.3]
    skills = [presets.make_skill(task, 2 * math.pi * 0.5) for _ in scales]
    runner = BatchedRunner(task, skills, rates=10.0, learner="fel")
    m = runner.plant.model
    fid, jid = m.body("forearm").id, m.joint("elbow").id
    mass, inertia, stiffness = m.body_mass[fid], m.body_inertia[fid].copy(), m.jnt_stiffness[jid]
    s = torch.tensor(scales)
    runner.plant.set_body("forearm", mass=mass * s, inertia=inertia * s[:, None].numpy())
    runner.plant.set_joint("elbow", stiffness=stiffness * s.flip(0))
    recs = runner.execute(0.5, periods=3, baseline_periods=1)

    def edit(i):
        def apply(model):
            model.body_mass[fid] = mass * scales[i]
            model.body_inertia[fid] = inertia * scales[i]
            model.jnt_stiffness[jid] = stiffness * scales[::-1][i]
        return apply

    singles = [_single(task, 0.5, 10.0, 3, 1, edit(i)) for i in range(2)]
    _assert_equal_runs(recs, skills, singles)
    assert abs(recs[0][-1]["sse"] - recs[1][-1]["sse"]) > 1e-6 * recs[0][-1]["sse"]


def test_batched_memory_runs_equal_single_runs_and_keep_their_covariances():
    """MemoryFEL (the recommended learner) per run, two LWR-4 runs at 1 and 0.5 Hz (2 s each, so that both leaders
    start the second call where a single run's does) with gains 2 and 1, executed twice: each run's records and
    weights equal a single reference Runner's (which keeps its learner between calls) to 1e-9, so each run's
    covariance is its own and is kept between executes."""
    task = TASKS["lwr4"]()
    freqs, gains, periods = [1.0, 0.5], [2.0, 1.0], [2, 1]
    skills = [presets.make_skill(task, 2 * math.pi * f, freq_basis="poly") for f in freqs]
    batched = BatchedRunner(task, skills, rates=gains, learner="memory")
    assert BatchedRunner(task, skills, learner="memory").rates == [2.0, 2.0]  # MemoryFEL's default gain
    for _ in range(2):
        recs = batched.execute(freqs, periods=periods)
    for r, (f, g, n) in enumerate(zip(freqs, gains, periods, strict=True)):
        single = Runner(task, presets.make_skill(task, 2 * math.pi * f, freq_basis="poly"), rate=g, learner="memory")
        for _ in range(2):
            ref = single.execute(f, periods=n)
        _assert_equal_runs([recs[r]], [skills[r]], [(ref, single.skill.ptp.weight.detach())])
        torch.testing.assert_close(batched.covariances[r], single.fel.C, rtol=0, atol=1e-9)
    assert not torch.allclose(batched.covariances[0], batched.covariances[1])
    with pytest.raises(ValueError, match="^learner: 'memory' learns one skill per run"):
        BatchedRunner(task, skills[0], runs=2, learner="memory")


def test_batched_runner_refuses_bad_arguments():
    task = TASKS["lwr4"]()
    skill = presets.make_skill(task, 2 * math.pi)
    with pytest.raises(ValueError, match="rates"):
        BatchedRunner(task, [skill, skill], rates=[1.0])
    with pytest.raises(ValueError, match="rates"):
        BatchedRunner(task, [skill], rates=-1.0)
    with pytest.raises(TypeError, match="skills"):
        BatchedRunner(task, [])
    other = presets.make_skill(task, 2 * math.pi, freq_basis="gaussian")
    with pytest.raises(ValueError, match="skill 1"):
        BatchedRunner(task, [skill, other])
    runner = BatchedRunner(task, [skill])
    with pytest.raises(ValueError, match="freq_hz"):
        runner.execute(-1.0, periods=2)
    with pytest.raises(ValueError, match="periods"):
        runner.execute(1.0, periods=0)


def test_one_skill_learned_across_identical_runs_equals_a_single_run():
    """A shared skill over two identical simulations learns what a single run learns (the average of two
    equal updates is that update): SSE per period and the learned weights to 1e-9."""
    task = TASKS["lwr4"]()
    skill = presets.make_skill(task, 2 * math.pi)
    runner = BatchedRunner(task, skill, rates=10.0, runs=2)
    recs = runner.execute(1.0, periods=3, baseline_periods=1)
    ref, w_ref = _single(task, 1.0, 10.0, 3, 1)
    for run in recs:
        assert [r["sse"] for r in run] == pytest.approx([r["sse"] for r in ref], rel=1e-9)
    torch.testing.assert_close(skill.ptp.weight.detach(), w_ref, rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="one length"):
        BatchedRunner(task, skill, runs=2).execute([1.0, 2.0], periods=3)
    with pytest.raises(ValueError, match="runs"):
        BatchedRunner(task, skill)
    assert BatchedRunner(task, skill, runs=1).runs == 1  # one run of a shared skill is a run


@pytest.mark.slow
def test_aoti_batch_leaves_finished_runs_and_serves_every_batch_size():
    """The AOTInductor per-run step takes any number of runs: runs of unequal lengths leave the step as
    they finish (records equal the eager batch's to 1e-12), a second execute starts the whole batch
    again, and a batch of another size loads the same package from the cache."""
    task = TASKS["lwr4"]()
    freqs, rates, periods = [1.0, 2.0, 1.25], [10.0, 25.0, 4.0], [2, 3, 2]  # finish at 2 s, 1.5 s, 1.6 s

    def batch(backend, n=3):
        skills = [presets.make_skill(task, 2 * math.pi * f) for f in freqs[:n]]
        return BatchedRunner(task, skills, rates=rates[:n], backend=backend, learner="fel"), skills

    (ref, ref_skills), (fast, fast_skills) = batch("eager"), batch("aoti")
    for _ in range(2):  # the second execute: all runs again from a fresh start, the step resized back
        a = fast.execute(freqs, periods=periods, baseline_periods=1)
        b = ref.execute(freqs, periods=periods, baseline_periods=1)
        assert fast.fused.runs == 1  # the longest run alone at the end
        for ra, rb in zip(a, b, strict=True):
            assert [x["sse"] for x in ra] == pytest.approx([x["sse"] for x in rb], rel=1e-12, abs=1e-15)
            assert [x["gated"] for x in ra] == [x["gated"] for x in rb]
        for sa, sb in zip(fast_skills, ref_skills, strict=True):
            torch.testing.assert_close(sa.ptp.weight, sb.ptp.weight, rtol=0, atol=1e-12)
    two, _ = batch("aoti", 2)
    two.execute(freqs[:2], periods=1)
    assert two.fused.cached and not fast.fused.cached


@pytest.mark.slow
def test_aoti_batch_of_a_pinned_configuration_keeps_its_rows():
    """The default P-AFO (its harmonic-lock detector) pins the number of runs of the exported step: the
    package is built for this batch, the batch does not shrink (select refuses) and still equals eager."""
    from pcmp_torch import PAFO

    task = TASKS["lwr4"]()
    freqs, periods = [1.0, 2.0], [2, 3]

    def batch(backend):
        skills = [presets.make_skill(task, 2 * math.pi * f, oscillator=PAFO()) for f in freqs]
        return BatchedRunner(task, skills, rates=[10.0, 25.0], backend=backend, learner="fel")

    fast, ref = batch("aoti"), batch("eager")
    a = fast.execute(freqs, periods=periods, baseline_periods=1)
    b = ref.execute(freqs, periods=periods, baseline_periods=1)
    assert not fast.fused.flexible_runs and fast.fused.runs == 2 and ref.fused.runs == 1
    for ra, rb in zip(a, b, strict=True):
        assert [x["sse"] for x in ra] == pytest.approx([x["sse"] for x in rb], rel=1e-12, abs=1e-15)
    with pytest.raises(RuntimeError, match="built for 2 runs"):
        fast.fused.select([0])


def test_batched_runs_on_a_users_batched_torch_plant_equal_single_runs():
    """A batched plant of one's own (no MuJoCo; tests/runtime/torch_plant.py): two runs of the point task with
    other masses, frequencies and rates equal single Runner runs on the single torch plant (eager) to 1e-9."""
    from .torch_plant import FRICTION, LOAD, BatchedTorchPlant, TorchPlant, point_task

    task = point_task()
    masses, freqs, rates = [(0.8, 0.5), (1.2, 0.7)], [1.0, 1.25], [10.0, 20.0]
    skills = [presets.make_skill(task, 2 * math.pi * f) for f in freqs]
    plant = BatchedTorchPlant(masses, FRICTION, LOAD, 200.0)
    recs = BatchedRunner(task, skills, rates=rates, plant=plant, learner="fel").execute(freqs, periods=3, baseline_periods=1)
    singles = []
    for mass, f, r in zip(masses, freqs, rates, strict=True):
        skill = presets.make_skill(task, 2 * math.pi * f)
        single = Runner(task, skill, rate=r, backend="eager", learner="fel", plant=TorchPlant(mass, FRICTION, LOAD, (200.0, 200.0)))
        singles.append((single.execute(f, periods=3, baseline_periods=1), skill.ptp.weight.detach()))
    _assert_equal_runs(recs, skills, singles)
    assert recs[0][-1]["sse"] < recs[0][0]["sse"]  # it learned
    with pytest.raises(ValueError, match="^plant: has 2 robots"):
        BatchedRunner(task, skills[:1], plant=plant)
    with pytest.raises(TypeError, match="^plant: expected a runtime.BatchedPlant"):
        BatchedRunner(task, skills, plant=object())


def test_the_default_batched_step_is_safe_per_run():
    """Safe by default, per run: a faulty sensor in run 1 (NaN, inf and 1e6 spikes in its measured positions on
    one step in ten, and stuck for 0.4 s) gives run 1 the hold torque on those steps only, counted, with finite torques, weights and
    states throughout; run 0, whose sensor is sound, runs exactly as it does alone."""
    from .torch_plant import FRICTION, LOAD, BatchedTorchPlant, point_task

    class FaultySensor(BatchedTorchPlant):
        """The torch plant's run 1 seen through a broken sensor (the plant itself is unaffected)."""

        steps = 0

        def step(self, tau):
            assert bool(torch.isfinite(tau).all())  # no bad value reaches the robots
            q, qd = super().step(tau)
            FaultySensor.steps += 1
            if 1000 < FaultySensor.steps <= 1400:  # then stuck for 0.4 s: it repeats one reading
                if FaultySensor.steps == 1001:
                    FaultySensor.stuck = q[1].clone(), qd[1].clone()
                q, qd = q.clone(), qd.clone()
                q[1], qd[1] = FaultySensor.stuck
            elif FaultySensor.steps % 10 == 0:
                q = q.clone()
                q[1, 0] = (math.nan, math.inf, 1e6)[FaultySensor.steps // 10 % 3]
            return q, qd

    task = point_task()
    masses, freq = [(0.8, 0.5), (1.2, 0.7)], 1.0
    skills = [presets.make_skill(task, 2 * math.pi * freq) for _ in masses]
    runner = BatchedRunner(task, skills, rates=10.0, learner="fel", plant=FaultySensor(masses, FRICTION, LOAD, 200.0))
    recs = runner.execute(freq, periods=3, baseline_periods=1)
    steps = FaultySensor.steps
    # each corrupted sample the step read, held (not the last), and the stuck stretch from its 0.1 s on (the
    # first reading is fresh; 100 repeats while p_d moves: at most 300 stuck samples, fewer where p_d turns)
    corrupted = (steps - 1) // 10 - 40
    e = runner.events
    assert e["invalid"] - e["stuck"] == corrupted and 250 <= e["stuck"] <= 300, e
    assert all(math.isfinite(r["sse"]) for r in recs[0])
    assert not all(math.isfinite(r["sse"]) for r in recs[1])  # its SSE, of its broken measurement, says so
    assert all(bool(torch.isfinite(s.ptp.weight).all()) for s in skills)
    alone = [presets.make_skill(task, 2 * math.pi * freq)]
    ref = BatchedRunner(task, alone, rates=10.0, learner="fel", plant=BatchedTorchPlant(masses[:1], FRICTION, LOAD, 200.0))
    ref_recs = ref.execute(freq, periods=3, baseline_periods=1)
    assert [r["sse"] for r in recs[0]] == pytest.approx([r["sse"] for r in ref_recs[0]], rel=1e-12, abs=1e-15)
    torch.testing.assert_close(skills[0].ptp.weight, alone[0].ptp.weight, rtol=0, atol=1e-12)

"""The measured leader in the robot loop (runtime/leader.py): the signal it feeds the oscillator, the
sync gate's hold and ramp, the Runner's unsynchronised start, and the frozen reuse of a skill from random
oscillator starts and through frequency changes (swing.py)."""

import math

import pytest
import torch

from pcmp_torch.experiments import swing
from pcmp_torch.oscillator import AFO, PAFO
from pcmp_torch.presets import make_skill
from pcmp_torch.primitive import PCMPOutput
from pcmp_torch.runtime import Runner
from pcmp_torch.runtime.leader import MeasuredLeader
from pcmp_torch.signals import SyncMonitor, fundamental_phase, leader_signal
from pcmp_torch.tasks import swing_task

FAST = {"window": 1.0, "freq_tol": 0.05, "error_tol": 0.6}  # a quick criterion for short test runs


def test_leader_is_the_signals_module_leader_across_chunks():
    """Phase and frequency are those of ``leader_signal`` with the drawn gain, offset and start phase, also
    across the 10 s generation chunks; the noise has the requested RMS; the same seed gives the same run."""
    ld = MeasuredLeader((5.0, 15.0), (0.8, 1.2), seed=3)
    ts = [0.0, 4.2, 9.998, 9.999, 10.0, 10.001, 17.5]
    ref = leader_signal(torch.tensor(ts, dtype=torch.float64), knots=(5.0, 15.0), freqs_hz=(0.8, 1.2), gain=ld.gain,
                        offset=ld.offset, theta0=ld.theta0, noise_deg=0.0)
    for k, t in enumerate(ts):
        assert ld.theta(t) == pytest.approx(float(ref.theta[k]), abs=1e-12)
        assert ld.phase(t) == pytest.approx((float(ref.theta[k]) - fundamental_phase()) % (2 * math.pi), abs=1e-12)
        assert ld.freq_hz(t) == pytest.approx(float(ref.omega[k]) / (2 * math.pi), rel=1e-12)
    grid = torch.arange(20_000, dtype=torch.float64) * 1e-3
    clean = leader_signal(grid, knots=(5.0, 15.0), freqs_hz=(0.8, 1.2), gain=ld.gain, offset=ld.offset,
                          theta0=ld.theta0, noise_deg=0.0).q
    noise = torch.tensor([ld.measure(float(t)) for t in grid]) - clean
    assert math.degrees(float(noise.pow(2).mean().sqrt())) == pytest.approx(0.5, rel=0.05)
    again = MeasuredLeader((5.0, 15.0), (0.8, 1.2), seed=3)
    assert [again.measure(t) for t in ts] == [ld.measure(t) for t in ts]


def _output(t: float) -> PCMPOutput:
    """A P-CMP output moving as ``p = sin(t) c``, its exact derivatives and a constant tau_f."""
    c = torch.tensor([0.3, -0.2], dtype=torch.float64)
    z = torch.zeros((), dtype=torch.float64)
    return PCMPOutput(math.sin(t) * c, math.cos(t) * c, -math.sin(t) * c, torch.ones(2, dtype=torch.float64), z,
                      z + 2 * math.pi, z, z)


def test_gate_holds_before_sync_and_ramps_in_smoothly():
    """Before synchronisation the controller's reference is the held pose at rest with no feed-forward and no
    learning; after it, the quintic ramp's position, velocity and acceleration are consistent (finite
    differences), ``tau_f`` is scaled in, learning starts once the ramp is complete."""
    dt, hold = 1e-3, torch.tensor([0.1, 0.2], dtype=torch.float64)
    never = MeasuredLeader(monitor=SyncMonitor(window=1e9))
    never.start(PAFO().double(), 0.0, hold)
    for k in range(50):
        h, learn = never.gate(k * dt, _output(k * dt), torch.zeros((), dtype=torch.float64), 0.3, True)
        assert torch.equal(h.p, hold) and not h.pd.any() and not h.pdd.any() and not h.tau_f.any() and not learn
    ld = MeasuredLeader(monitor=SyncMonitor(window=2 * dt, freq_tol=10.0, error_tol=1e3), ramp_seconds=0.5)
    ld.start(PAFO().double(), 0.0, hold)
    ps, vs, accs, learns = [], [], [], []
    for k in range(1, 700):
        u = math.sin(50 * k * dt)  # a varying input the oscillator reproduces exactly: passes at once
        h, learn = ld.gate(k * dt, _output(k * dt), torch.tensor(u, dtype=torch.float64), u, True)
        ps.append(h.p)
        vs.append(h.pd)
        accs.append(h.pdd)
        learns.append(learn)
    assert ld.sync_time == pytest.approx(2 * dt)
    p, v, a = torch.stack(ps), torch.stack(vs), torch.stack(accs)
    torch.testing.assert_close((p[2:] - p[:-2]) / (2 * dt), v[1:-1], atol=1e-4, rtol=0)  # O(dt^2) at the jerk steps
    torch.testing.assert_close((v[2:] - v[:-2]) / (2 * dt), a[1:-1], atol=0.05, rtol=0)  # the quintic has jerk steps at its ends
    torch.testing.assert_close(p[1], hold, atol=1e-8, rtol=0)
    assert not any(learns[:499]) and all(learns[503:]) and ld.engaged
    torch.testing.assert_close(p[-1], _output(699 * dt).p)


def test_bad_arguments():
    with pytest.raises(ValueError, match="omega_error"):
        MeasuredLeader(omega_error=1.0)
    with pytest.raises(ValueError, match="ramp_seconds"):
        MeasuredLeader(ramp_seconds=0.0)
    with pytest.raises(ValueError, match="t/phase"):
        MeasuredLeader().offset_to([], [])
    task = swing_task()
    with pytest.raises(ValueError, match="leader: a measured leader drives the oscillator's input"):
        Runner(task, make_skill(task, 2 * math.pi), backend="eager", commanded=True, leader=MeasuredLeader())


@pytest.mark.slow
def test_runner_holds_until_synchronised_then_moves_and_learns():
    """Unsynchronised start under a measured leader: the robot holds its start pose and the P-TP stays
    empty until the criterion passes (within 14 s here); then the robot moves and the P-TP learns."""
    task = swing_task()
    ld = MeasuredLeader((0.0,), (1.0,), seed=1, start_seed=5, monitor=SyncMonitor(**FAST))
    runner = Runner(task, make_skill(task, 2 * math.pi, PAFO(**swing.LEADER_OSCILLATOR), "poly"), learner="memory",
                    signal="deficit", leader=ld)
    recs = runner.execute(ld.freq_hz, seconds=16.0, window=1.0)
    assert ld.sync_time is not None and ld.sync_time < 14.0
    lg = runner.log
    q = torch.stack(lg.q)
    before = torch.tensor(lg.t) < ld.sync_time
    assert float((q[before] - q[0]).abs().max()) < 2e-3
    assert float((q[~before] - q[0]).abs().max()) > 0.2
    for rec, w in zip(recs, lg.weights, strict=True):
        if rec["t"] <= ld.sync_time + ld.ramp_seconds:
            assert not w.any()
    assert lg.weights[-1].abs().max() > 0 and recs[-1]["engaged"]


@pytest.fixture(scope="module")
def leader_skill():
    """The swing skill learned in one leader-driven run at 1 Hz (unsynchronised start, quick criterion):
    the motion ramped in, then 8 s of learning (recommended configuration)."""
    task = swing_task()
    ld = MeasuredLeader((0.0,), (1.0,), seed=7, start_seed=8, monitor=SyncMonitor(**FAST))
    skill = make_skill(task, 2 * math.pi, PAFO(**swing.LEADER_OSCILLATOR), "poly")
    runner = Runner(task, skill, learner="memory", signal="deficit", leader=ld)
    runner.execute(ld.freq_hz, seconds=1.0)
    while not ld.engaged:
        runner.execute(ld.freq_hz, seconds=1.0, reset=False)
    runner.execute(ld.freq_hz, seconds=8.0, reset=False)
    return skill


@pytest.mark.slow
def test_fig6_pafo_reuse_is_the_same_from_every_start_the_afo_is_not(leader_skill):
    """Fig 6 reduced: the frozen skill, reused under a measured leader from 3 random oscillator starts
    with the P-DMP anchored to the demonstrated motion. P-AFO: synchronised from every start, the same SSE
    (within 25 %) and a unique phase offset (within 0.015 rad). AFO: not the same from every start (a start
    it never synchronises from within 30 s counts as an infinite SSE): SSEs more than a factor 3 apart,
    offsets of the synchronised starts more than 0.7 rad apart, every start's SSE 150 times the P-AFO's worst
    or more (none better)."""
    sse, offsets = {}, {}
    for cls in (PAFO, AFO):
        rows = [swing.reuse_with_leader(swing.with_oscillator(leader_skill, cls(**swing.FIG6_OSCILLATOR).double()),
                                        MeasuredLeader((0.0,), (1.0,), seed=1000 + i, start_seed=2000 + i,
                                                       monitor=SyncMonitor(**swing.FIG6_MONITOR)),
                                        rls=True, max_sync_seconds=30.0)
                for i in range(3)]
        print(cls.__name__, rows)
        sse[cls.__name__] = [math.inf if r["sse"] is None else r["sse"] for r in rows]
        offsets[cls.__name__] = [r["phase_offset_rad"] for r in rows if r["sse"] is not None]
    # measured: P-AFO SSE 0.365 / 0.386 / 0.445, offsets 0.0018 / 0.0039 / 0.0068 rad (spread 0.005); AFO SSE
    # 224.9 / never synchronised / 216.9, offsets -1.155 / 0.989 rad (spread 2.14); bounds within ~3x of those
    assert math.isfinite(max(sse["PAFO"])) and max(sse["PAFO"]) < 1.25 * min(sse["PAFO"])
    assert max(offsets["PAFO"]) - min(offsets["PAFO"]) < 0.015
    assert len(offsets["AFO"]) >= 2 and max(offsets["AFO"]) - min(offsets["AFO"]) > 0.7
    assert max(sse["AFO"]) > 3 * min(sse["AFO"]) and min(sse["AFO"]) > 150 * max(sse["PAFO"])  # none better


@pytest.fixture(scope="module")
def frequency_change(leader_skill):
    """The leader-learned skill, frozen, under a 0.5 -> 1 Hz step and a 20 s chirp (both started
    unsynchronised at 0.5 Hz, change at 16 s, scored from 10 s after the change's end for 6 s), and its
    stationary frozen SSE at 1 Hz."""
    m = swing.run_frequency_change(leader_skill, t_change=16.0, chirp_seconds=20.0, monitor=FAST, hold=16.0)
    print(m)
    return m


@pytest.mark.slow
def test_frozen_skill_follows_a_chirp_from_half_to_full_frequency(frequency_change):
    """The leader sweeps 0.5 -> 1 Hz in 20 s: the P-AFO follows (frequency within 0.5 %, its phase offset
    within 0.1 rad) and the frozen skill's SSE after the sweep is within 2x of its stationary frozen SSE at
    1 Hz (during the sweep it is much larger: this skill was learned at 1 Hz only)."""
    c = frequency_change["chirp"]
    assert c["engaged_before_change"] and c["final_freq_hz"] == pytest.approx(1.0, rel=5e-3)
    assert abs(c["phase_offset_rad"]) < 0.1
    assert c["sse_after_max"] < 2 * frequency_change["stationary_sse"]


@pytest.mark.slow
def test_frozen_skill_follows_a_step_from_half_to_full_frequency(frequency_change):
    """The leader steps 0.5 -> 1 Hz: the P-AFO first reproduces the 1 Hz input with its 2nd harmonic at
    0.5 Hz, then the harmonic-lock detector doubles it (within 10 s), and from 10 s after the step the
    frozen SSE stays within 2x of the stationary frozen SSE at 1 Hz."""
    s = frequency_change["step"]
    assert s["engaged_before_change"]
    assert s["final_freq_hz"] == pytest.approx(1.0, rel=5e-3)
    assert 0 < s["relock_s"] < 10.0
    assert s["sse_after_max"] < 2 * frequency_change["stationary_sse"]

"""Leader sources (runtime/sources.py) and a leader following one (runtime/leader.py's SourceLeader): recorded
samples reproduce the signal they sample to interpolation error, a CSV round trip, bad inputs refused by name,
the oscillator's estimate standing in for the phase a recording lacks, and a Runner driven by a recording."""

import csv
import math

import numpy as np
import pytest
import torch

from pcmp_torch.experiments import swing
from pcmp_torch.oscillator import PAFO
from pcmp_torch.presets import make_skill
from pcmp_torch.primitive import PCMPOutput
from pcmp_torch.runtime import LeaderSource, LiveSource, MeasuredLeader, PhaseSource, RecordedSource, Runner, SourceLeader
from pcmp_torch.runtime.sources import SyntheticSource
from pcmp_torch.signals import SyncMonitor, leader_signal
from pcmp_torch.tasks import swing_task

from ..helpers import defaults

QUICK = {"window": 0.5, "freq_tol": 0.05, "error_tol": 0.6}  # passes within ~2.5 s here: a gate test, not a lock


def _uneven(seconds: float, low: float, high: float, seed: int = 0) -> np.ndarray:
    """Timestamps from 0 with spacings uniform on ``[low, high]``, up to ``seconds``."""
    steps = np.random.default_rng(seed).uniform(low, high, round(seconds / low))
    t = np.concatenate([[0.0], np.cumsum(steps)])
    return t[t <= seconds]


def _clean(t: np.ndarray, freq_hz: float = 0.8) -> np.ndarray:
    return leader_signal(torch.from_numpy(t), freqs_hz=(freq_hz,), seed=3, noise_deg=0.0).q.numpy()


@pytest.mark.parametrize("spacing", [(1e-3, 1e-3), (2e-3, 8e-3)], ids=["even", "uneven"])
def test_recording_reproduces_the_signal_to_interpolation_error(spacing):
    """Sampled ``leader_signal``, read between the samples: exact at the samples, and within the linear
    interpolation bound ``max |q''| h^2 / 8`` (``h`` the largest spacing) everywhere."""
    tk = _uneven(6.0, *spacing)
    src = RecordedSource(tk, _clean(tk))
    fine = np.arange(0.0, tk[-1], 1e-4)
    q = _clean(fine)
    bound = np.abs(np.gradient(np.gradient(q, fine), fine)).max() * np.diff(tk).max() ** 2 / 8
    err = max(abs(src.measure(float(t)) - float(v)) for t, v in zip(fine, q, strict=True))
    assert 0 < err <= 1.05 * bound and bound < 1e-3
    assert all(src.measure(float(t)) == float(v) for t, v in zip(tk[::97], src.q[::97], strict=True))


def test_recording_plays_from_zero_and_holds_its_ends():
    """Timestamps are shifted to start at 0; before the start and past the end the end values are held."""
    src = RecordedSource([100.0, 100.5, 102.0], [0.1, 0.3, -0.2], freq_hz=1.0)
    assert src.duration == 2.0 and src.t.tolist() == [0.0, 0.5, 2.0]
    assert src.measure(0.25) == pytest.approx(0.2) and src.measure(1.25) == pytest.approx(0.05)
    assert src.measure(-1.0) == 0.1 and src.measure(2.0) == -0.2 and src.measure(1e6) == -0.2


@pytest.mark.parametrize("freq_hz", [0.5, 0.8, 1.3])
def test_frequency_is_estimated_from_the_recording(freq_hz):
    """Without a hint, the nominal frequency of a noisy, unevenly sampled knee recording of three or more
    periods is within 3 % of the leader's; a given hint is kept."""
    tk = _uneven(6.0, 2e-3, 6e-3)
    q = leader_signal(torch.from_numpy(tk), freqs_hz=(freq_hz,), seed=5).q.numpy()
    assert RecordedSource(tk, q).freq_hz(0.0) == pytest.approx(freq_hz, rel=0.03)
    assert RecordedSource(tk, q, freq_hz=0.9).freq_hz(3.0) == 0.9


def test_csv_round_trip(tmp_path):
    """A CSV with a header naming ``t`` and ``q`` (spaces and other columns allowed) reads back exactly."""
    tk = _uneven(3.0, 2e-3, 6e-3)
    q = _clean(tk)
    path = tmp_path / "knee.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["q", " t", "other"])
        w.writerows([repr(float(b)), repr(float(a)), "x"] for a, b in zip(tk, q, strict=True))
    src = RecordedSource.from_csv(path)
    assert np.array_equal(src.t, tk) and np.array_equal(src.q, q)
    assert src.freq_hz(0.0) == RecordedSource(tk, q).freq_hz(0.0)
    assert RecordedSource.from_csv(str(path), freq_hz=2.0).freq_hz(0.0) == 2.0


@pytest.mark.parametrize(("t", "q", "freq_hz", "name"), [
    ([0.0, 1.0, 1.0], [0.0, 1.0, 0.0], 1.0, "t"),
    ([0.0, 2.0, 1.0], [0.0, 1.0, 0.0], 1.0, "t"),
    ([0.0, math.nan, 1.0], [0.0, 1.0, 0.0], 1.0, "t"),
    ([0.0, 0.5, math.inf], [0.0, 1.0, 0.0], 1.0, "t"),
    ([0.0, 0.5, 1.0], [0.0, math.inf, 0.0], 1.0, "q"),
    ([0.0, 0.5, 1.0], [0.0, 1.0, math.nan], 1.0, "q"),
    ([0.0], [0.0], 1.0, "t"),
    ([0.0, 0.5, 1.0], [0.0, 1.0], 1.0, "t/q"),
    ([[0.0, 0.5], [1.0, 1.5]], [0.0, 1.0, 0.0, 1.0], 1.0, "t"),
    ([0.0, 0.5, 1.0], ["a", "b", "c"], 1.0, "q"),
    ([0.0, 0.5, 1.0], [0.0, 1.0, 0.0], 0.0, "freq_hz"),
    ([0.0, 0.5, 1.0], [0.0, 1.0, 0.0], math.nan, "freq_hz"),
    ([0.0, 0.5, 1.0], [0.2, 0.2, 0.2], None, "q"),  # no period to estimate a frequency from
])
def test_bad_recordings_are_refused_by_name(t, q, freq_hz, name):
    with pytest.raises(ValueError, match=f"^{name}:"):
        RecordedSource(t, q, freq_hz=freq_hz)


@pytest.mark.parametrize(("text", "match"), [
    ("time,q\n0,0\n1,1\n", "columns"),
    ("t;q\n0;0\n1;1\n", "columns"),
    ("", "columns"),
    ("t,q\n0,0\n1,x\n", "line 3"),
    ("t,q\n0,0\n1\n", "line 3"),
])
def test_bad_csv_files_are_refused(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=f"^path: .*{match}"):
        RecordedSource.from_csv(path)


def test_live_source_reads_the_callable_and_refuses_bad_input():
    times = []
    src = LiveSource(lambda t: times.append(t) or 2 * t, freq_hz=1.5)
    assert src.measure(0.25) == 0.5 and times == [0.25] and src.freq_hz(7.0) == 1.5
    with pytest.raises(TypeError, match="^read:"):
        LiveSource(0.3, freq_hz=1.0)
    with pytest.raises(ValueError, match="^freq_hz:"):
        LiveSource(math.sin, freq_hz=-1.0)
    with pytest.raises(ValueError, match="^read:"):
        LiveSource(lambda t: math.nan, freq_hz=1.0).measure(0.0)


def test_sources_implement_the_protocols():
    """Every source is a LeaderSource; only the simulated one knows its phase; a leader refuses a non-source.
    The MeasuredLeader is a SourceLeader reading its SyntheticSource."""
    recorded, live, synthetic = RecordedSource([0.0, 1.0], [0.0, 1.0], freq_hz=1.0), LiveSource(math.sin, 1.0), SyntheticSource()
    assert all(isinstance(s, LeaderSource) for s in (recorded, live, synthetic))
    assert isinstance(synthetic, PhaseSource) and not isinstance(recorded, PhaseSource) and not isinstance(live, PhaseSource)
    with pytest.raises(TypeError, match="^source:"):
        SourceLeader(lambda t: 0.0)
    ld = MeasuredLeader((5.0,), (0.8,), seed=3)
    ts = [0.0, 4.2, 12.5]
    again = SourceLeader(SyntheticSource((5.0,), (0.8,), seed=3))
    assert [ld.measure(t) for t in ts] == [again.measure(t) for t in ts]
    assert [ld.phase(t) for t in ts] == [again.phase(t) for t in ts] and ld.theta(3.0) == again.theta(3.0)
    assert ld.offset_to([1.0], [ld.phase(1.0) + 0.1]) == pytest.approx(0.1)


def _output(phase: float, omega: float) -> PCMPOutput:
    z = torch.zeros(2, dtype=torch.float64)
    s = torch.zeros((), dtype=torch.float64)
    return PCMPOutput(z, z, z, z, s + phase, s + omega, s, s)


def test_without_a_phase_the_oscillator_estimate_stands_in():
    """A recorded leader: phase 0 and the nominal frequency before the first start; then the oscillator's
    phase and frequency (its start, then each gated step's), extrapolated at ``Omega`` between steps; no
    true phase, so ``theta`` and ``offset_to`` are None. ``Omega(0)`` is drawn around the nominal frequency."""
    tk = _uneven(6.0, 2e-3, 6e-3)
    ld = SourceLeader(RecordedSource(tk, _clean(tk), freq_hz=0.8), start_seed=4, omega_error=0.2)
    assert ld.phase(1.0) == 0.0 and ld.freq_hz(1.0) == 0.8
    osc = PAFO().double()
    state = ld.start(osc, 1.0, torch.zeros(2, dtype=torch.float64))
    assert ld.phase(1.0) == pytest.approx(float(state.phase))
    assert ld.freq_hz(1.0) == pytest.approx(float(state.omega) / (2 * math.pi))
    assert 0.64 <= ld.freq_hz(1.0) <= 0.96 and ld.freq_hz(1.0) != 0.8
    ld.gate(1.5, _output(6.0, 2.0), torch.zeros((), dtype=torch.float64), ld.measure(1.5), True)
    assert ld.phase(1.5) == 6.0 and ld.freq_hz(3.0) == pytest.approx(1 / math.pi)
    assert ld.phase(1.75) == pytest.approx(6.5 - 2 * math.pi)
    assert ld.theta(1.5) is None and ld.offset_to([1.5], [6.0]) is None
    with pytest.raises(ValueError, match="t/phase"):
        ld.offset_to([1.5], [])


@pytest.fixture(scope="module")
def recorded_run():
    """A 4 s Runner run (LWR-4 swing, P-AFO started unsynchronised, the quick criterion) driven by a
    recording of a simulated knee leader at 1 Hz, sampled unevenly every 2-6 ms, its frequency estimated."""
    synthetic = MeasuredLeader((0.0,), (1.0,), seed=1)
    tk = _uneven(6.0, 2e-3, 6e-3)
    source = RecordedSource(tk, [synthetic.measure(float(t)) for t in tk])
    leader = SourceLeader(source, start_seed=0, omega_error=0.1, monitor=SyncMonitor(**QUICK))
    task = swing_task()
    runner = Runner(task, make_skill(task, 2 * math.pi, PAFO(**swing.LEADER_OSCILLATOR), "poly"), leader=leader)
    recs = runner.execute(leader.freq_hz, seconds=4.0, window=0.5, learn=False)
    return runner, recs


def test_runner_follows_a_recorded_leader(recorded_run):
    """The Runner runs with a recorded leader unchanged: the robot holds its start pose (the task path at
    phase 0) until the gate opens (within 3 s), then moves; the records' frequency is the oscillator's."""
    runner, recs = recorded_run
    ld, lg = runner.leader, runner.log
    assert ld.sync_time is not None and ld.sync_time < 3.0
    q, t = torch.stack(lg.q), torch.tensor(lg.t)
    torch.testing.assert_close(q[0], runner.demo.at(0.0, 2 * math.pi)[0], atol=1e-3, rtol=0)
    assert float((q[t < ld.sync_time] - q[0]).abs().max()) < 2e-3
    assert float((q[t > ld.sync_time + 0.5] - q[0]).abs().max()) > 0.05
    assert recs[-1]["freq_hz"] == pytest.approx(lg.omega[-1] / (2 * math.pi), rel=1e-3)
    assert abs(recs[-1]["freq_hz"] - 1.0) < 0.3


@pytest.mark.slow
def test_recorded_leader_synchronises_the_oscillator_as_the_synthetic_one_does(recorded_run):
    """The same leader as a MeasuredLeader (its true phase and frequency known) and as its recording: the
    gate opens at the same time (within 50 ms) and the oscillator's phase follows the same path (within
    0.1 rad over the run)."""
    runner, _ = recorded_run
    synthetic = MeasuredLeader((0.0,), (1.0,), seed=1, start_seed=0, omega_error=0.1, monitor=SyncMonitor(**QUICK))
    task = swing_task()
    reference = Runner(task, make_skill(task, 2 * math.pi, PAFO(**swing.LEADER_OSCILLATOR), "poly"), leader=synthetic)
    reference.execute(synthetic.freq_hz, seconds=4.0, window=0.5, learn=False)
    assert synthetic.sync_time == pytest.approx(runner.leader.sync_time, abs=0.05)
    assert reference.log.t == pytest.approx(runner.log.t)
    d = torch.tensor(runner.log.phase) - torch.tensor(reference.log.phase)
    assert float(torch.remainder(d + math.pi, 2 * math.pi).sub(math.pi).abs().max()) < 0.1


def test_a_leader_driven_run_resumes_bit_identically():
    """``Runner.state_dict`` of a run with a measured leader keeps the gate's state (the oscillator's estimate,
    hold pose, sync time, criterion): 3 s straight equals 1.5 s, checkpoint, 1.5 s in a new runner, bit for bit,
    across the gate opening (the quick criterion opens it within ~2.5 s); a gate of other options is refused."""
    import copy

    def runner(**options):
        leader = MeasuredLeader((0.0,), (1.0,), seed=1, start_seed=0, omega_error=0.1, monitor=SyncMonitor(**QUICK),
                                **options)
        task = swing_task()
        return Runner(task, make_skill(task, 2 * math.pi, PAFO(**swing.LEADER_OSCILLATOR), "poly"), leader=leader)

    straight = runner()
    straight.execute(straight.leader.freq_hz, seconds=1.5, window=0.5)
    straight.execute(straight.leader.freq_hz, seconds=1.5, window=0.5, reset=False)
    first = runner()
    first.execute(first.leader.freq_hz, seconds=1.5, window=0.5)
    assert first.leader.sync_time is None  # the checkpoint is taken before the gate opens
    resumed = runner()
    resumed.load_state_dict(copy.deepcopy(first.state_dict()))
    resumed.execute(resumed.leader.freq_hz, seconds=1.5, window=0.5, reset=False)
    assert straight.leader.sync_time is not None and resumed.leader.sync_time == straight.leader.sync_time
    assert resumed.log.periods == straight.log.periods
    assert torch.equal(resumed.q, straight.q) and torch.equal(resumed.skill.ptp.weight, straight.skill.ptp.weight)
    torch.testing.assert_close(resumed.control.guard, straight.control.guard, rtol=0, atol=0)  # the stuck rule's too
    with pytest.raises(ValueError, match="the gate's options"):
        runner(ramp_seconds=1.0).load_state_dict(first.state_dict())
    task = swing_task()
    with pytest.raises(ValueError, match="a measured leader on/off differs"):
        Runner(task, make_skill(task, 2 * math.pi)).load_state_dict(first.state_dict())


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["eager", "aoti"])
def test_a_leader_driven_run_on_the_fused_step_equals_the_reference(backend):
    """A measured leader on a fused back end (its ramp part of the step's measurement): 6.5 s across the gate
    opening (a loose criterion that stays passed), the 2 s ramp-in and the first second of learning: the same sync
    time, joint positions and P-TP weights as on the reference path to 1e-9 (float64)."""
    def run(backend):
        leader = MeasuredLeader((0.0,), (1.0,), seed=1, start_seed=0, omega_error=0.1,
                                monitor=SyncMonitor(window=0.5, freq_tol=0.1, error_tol=1.0))
        task = swing_task()
        runner = Runner(task, make_skill(task, 2 * math.pi, PAFO(**swing.LEADER_OSCILLATOR), "poly"), leader=leader,
                        backend=backend)
        runner.execute(leader.freq_hz, seconds=6.5, window=0.5)
        return runner

    ref, fused = run("reference"), run(backend)
    assert ref.leader.sync_time is not None and fused.leader.sync_time == ref.leader.sync_time
    assert fused.leader.engaged == ref.leader.engaged
    torch.testing.assert_close(torch.stack(fused.log.q), torch.stack(ref.log.q), rtol=0, atol=1e-9)
    torch.testing.assert_close(fused.skill.ptp.weight, ref.skill.ptp.weight, rtol=0, atol=1e-9)
    assert float(ref.skill.ptp.weight.detach().abs().max()) > 0  # it learned after the ramp-in


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["reference", "aoti"])
def test_the_robot_disengages_when_the_leader_stops_and_reengages_when_it_goes_again(backend):
    """Stop and go (docs/leader.md, "Stop and go"): a knee leader walks at 1 Hz, stands still 6 s at whatever angle
    it reached, then walks on at 0.9 Hz. While it walks the stop rule never fires (engaged without a break from the
    ramp-in to the stop); within 0.5 s of the stop the robot ramps out to a hold at its pose (weight 0 by 1.5 s),
    the P-TP stops learning, and from 1.5 s after the stop until the leader moves again the joint speeds' RMS is
    below 0.05 rad/s (measured: 0.046) with no saturation; after the restart the gate re-synchronises and ramps
    the motion in again within 8 periods (measured: engaged again 2.75 s, 2.5 periods, after the restart with the
    oscillator held through the stand; 5.5 s without the hold; with this test's quick criterion)."""
    t_stop, t_go, t_end = 12.0, 18.0, 30.0
    leader = MeasuredLeader((t_stop, t_stop, t_go, t_go), (1.0, 0.0, 0.0, 0.9), seed=1, start_seed=1, omega_error=0.1,
                            monitor=SyncMonitor(**QUICK))
    task = swing_task()
    runner = Runner(task, make_skill(task, 2 * math.pi, PAFO(**swing.LEADER_OSCILLATOR), "poly"), leader=leader,
                    backend=backend)
    runner.execute(leader.freq_hz, seconds=t_end, window=0.25)
    lg = runner.log
    ends = torch.tensor([r["t"] for r in lg.periods])
    engaged = torch.tensor([bool(r["engaged"]) for r in lg.periods])
    first = int(engaged.nonzero()[0])
    walking = ends <= t_stop
    print("engaged", [(float(t), bool(e)) for t, e in zip(ends, engaged, strict=True)])
    assert float(ends[first]) < 8.0 and bool(engaged[first:][walking[first:]].all())
    assert not bool(engaged[(ends > t_stop + 0.5) & (ends <= t_go)].any())
    assert leader.weight(t_go) == 0.0 or bool(engaged[-1])
    t, q = torch.tensor(lg.t), torch.stack(lg.q)
    speed = (q[1:] - q[:-1]) / (t[1:] - t[:-1]).unsqueeze(-1)
    still = (t[1:] >= t_stop + 1.5) & (t[1:] < t_go)
    rms = float(speed[still].square().mean().sqrt())
    print("speed RMS while the leader stands", rms)
    assert rms < 0.05
    stopped = (ends > t_stop) & (ends <= t_go)
    assert sum(r["saturations"] for r, s in zip(lg.periods, stopped, strict=True) if s) == 0
    w = torch.stack(lg.weights)
    held = stopped.nonzero().flatten()
    assert torch.equal(w[held[1]], w[held[-1]])  # no learning while disengaged
    again = (ends > t_go) & engaged
    assert bool(again.any()), "re-engaged after the restart"
    print("re-engaged", float(ends[again][0]) - t_go, "s after the restart")
    assert float(ends[again][0]) - t_go <= 8 / 0.9  # within 8 periods of the 0.9 Hz walk


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["reference", "aoti"])
def test_a_run_resumes_bit_identically_across_a_stop(backend):
    """The gate's stop state (the running variances, the oscillator's history, the ramp-out's start and weight, its
    anchor) travels in ``Runner.state_dict()``: 13.4 s straight equals 12.6 s (inside the ramp-out after a stop at 12 s),
    checkpoint, 0.8 s in a new runner, bit for bit."""
    import copy

    def runner():
        leader = MeasuredLeader((12.0, 12.0, 18.0, 18.0), (1.0, 0.0, 0.0, 0.9), seed=1, start_seed=1, omega_error=0.1,
                                monitor=SyncMonitor(**QUICK))
        task = swing_task()
        return Runner(task, make_skill(task, 2 * math.pi, PAFO(**swing.LEADER_OSCILLATOR), "poly"), leader=leader,
                      backend=backend)

    straight = runner()
    straight.execute(straight.leader.freq_hz, seconds=12.6, window=0.2)
    checkpoint = copy.deepcopy(straight.state_dict())
    assert straight.leader.stopped and 0.0 < straight.leader.weight(straight.t) < 1.0  # inside the ramp-out
    straight.execute(straight.leader.freq_hz, seconds=0.8, window=0.2, reset=False)
    resumed = runner()
    resumed.load_state_dict(checkpoint)
    resumed.execute(resumed.leader.freq_hz, seconds=0.8, window=0.2, reset=False)
    assert resumed.log.periods == straight.log.periods[-len(resumed.log.periods):]
    assert torch.equal(resumed.q, straight.q) and torch.equal(resumed.skill.ptp.weight, straight.skill.ptp.weight)
    a, b = resumed.leader.state_dict()["stop"], straight.leader.state_dict()["stop"]
    assert torch.equal(a.pop("anchor"), b.pop("anchor"))
    ra, rb = a.pop("rule"), b.pop("rule")  # the stop rule's variances and the oscillator's history
    assert a == b and ra.keys() == rb.keys()
    assert all(torch.equal(ra[k], rb[k]) if isinstance(ra[k], torch.Tensor) else ra[k] == rb[k] for k in ra)


def _gate_run(leader: SourceLeader, stop_at: float, go_at: float, seconds: float, dt: float = 1e-3) -> list[tuple]:
    """Drive the gate alone (no robot) with a 1 Hz cosine that stands still from ``stop_at`` to ``go_at``: the
    oscillator's estimate taken as exact, ``Omega = 2 pi``. Returns ``(t, stopped, weight)`` every 10 ms."""
    leader.start(PAFO().double(), 0.0, torch.zeros(2, dtype=torch.float64))
    out = []
    for k in range(round(seconds / dt)):
        t = k * dt
        x = 2 * math.pi * (min(t, stop_at) + max(t - go_at, 0.0))  # the leader's phase stops while it stands
        u = math.cos(x)
        leader.ramp(t, True)
        leader.observe(t, x % (2 * math.pi), 2 * math.pi, torch.tensor(u, dtype=torch.float64),
                       torch.full((2,), math.sin(x), dtype=torch.float64), u)
        if k % 10 == 0:
            out.append((t, leader.stopped, leader.weight(t)))
    return out


def test_the_stop_rule_fires_on_a_stop_and_releases_on_the_restart():
    """The gate alone on a clean 1 Hz cosine that stands still (at its peak) from 10 s to 13 s: engaged before
    the stop, stopped 0.57 s after it and ramped out to weight 0 over ``release_seconds`` (1 s), moving again
    0.14 s after the restart and ramped in again over ``ramp_seconds``; never stopped while it moves. ``stop_ratio=None``
    never stops. A checkpoint taken during the ramp-out restores the same gate."""
    monitor = SyncMonitor(window=0.5, freq_tol=0.05, error_tol=0.5)
    source = LiveSource(lambda t: 0.0, freq_hz=1.0)  # only its frequency is read: the test feeds the input
    trace = _gate_run(SourceLeader(source, monitor=monitor), 10.0, 13.0, 18.0)
    # measured: engaged at 3.67 s, stopped at 10.57 s, weight 0 at 11.57 s, moving at 13.14 s, weight 1 at 15.14 s
    assert not any(s for t, s, _ in trace if t < 10.5 or 13.2 <= t)
    assert all(s for t, s, _ in trace if 10.6 <= t < 13.0)
    assert all(w == 1.0 for t, _, w in trace if 3.7 <= t < 10.55)  # engaged until the stop is seen
    assert all(w == 0.0 for t, _, w in trace if 11.6 <= t < 13.1)  # ramped out over release_seconds
    assert all(0.0 < w < 1.0 for t, _, w in trace if 13.2 <= t < 15.1) and trace[-1][2] == 1.0  # ramped in (2 s)
    assert not any(s for _, s, _ in _gate_run(SourceLeader(source, monitor=monitor, stop_ratio=None), 10.0, 13.0, 14.0))
    a = SourceLeader(source, monitor=monitor)
    _gate_run(a, 10.0, 13.0, 10.8)  # inside the ramp-out
    b = SourceLeader(source, monitor=monitor)
    b.load_state_dict(a.state_dict())
    assert b.state_dict()["stop"]["release"] == a.state_dict()["stop"]["release"] is not None
    assert [b.weight(t) for t in (10.9, 11.2)] == [a.weight(t) for t in (10.9, 11.2)]
    for bad in (0.0, 1.0):  # a ratio in (0, 1)
        with pytest.raises(ValueError, match="stop_ratio"):
            SourceLeader(source, stop_ratio=bad)


def test_measured_leader_defaults_are_the_source_leaders():
    """MeasuredLeader repeats SourceLeader's gate options; both carry the documented defaults (module docstring:
    30 % start error, a 2 s ramp-in, stop below 0.15 of the slow RMS over 0.15 periods, a 1 s ramp-out, the
    oscillator held while stopped)."""
    src = defaults(SourceLeader)
    assert defaults(MeasuredLeader, list(src)) == src
    assert {p: v for p, v in src.items() if p != "monitor"} == {
        "start_seed": 0, "omega_error": 0.3, "ramp_seconds": 2.0, "dt": 1e-3, "stop_ratio": 0.15, "stop_periods": 0.15,
        "release_seconds": 1.0, "hold_oscillator": True}


def test_a_synthetic_source_past_its_first_chunk_keeps_the_leaders_phase():
    """Past ``CHUNK_SECONDS`` (a new chunk, its own noise) the phase is still the leader's: ``theta0 + 2 pi f t``
    at the nearest sample; and a live source's nominal frequency must be > 0."""
    from pcmp_torch.runtime.sources import CHUNK_SECONDS

    src = SyntheticSource((0.0,), (0.8,), seed=4)
    for t in (3.2, CHUNK_SECONDS + 2.3456, 3 * CHUNK_SECONDS + 0.5):
        expected = (src.theta0 + 2 * math.pi * 0.8 * round(t / 1e-3) * 1e-3) % (2 * math.pi)
        assert src.theta(t) == pytest.approx(expected, abs=1e-9)
    with pytest.raises(ValueError, match="freq_hz"):
        LiveSource(lambda t: 0.0, freq_hz=0.0)

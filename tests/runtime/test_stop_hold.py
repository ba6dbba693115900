"""The leader's stop rule and the oscillator's hold (pcmp_torch.runtime.stop_hold)."""

import math

import numpy as np
import pytest
import torch

from pcmp_torch.runtime.stop_hold import HISTORY_PERIODS, StopHold

DT = 1e-3


def _stand(rule: StopHold, stop_at: float, go_at: float, seconds: float, noise: float = 0.0, lag: float = 0.0):
    """Feed ``rule`` a 1 Hz cosine that stands still from ``stop_at`` to ``go_at`` (its phase stops) with white noise,
    and an oscillator phase ``lag`` rad behind the leader's phase that runs on at ``2 pi`` while the leader stands
    (as a free-running oscillator's); returns the times of the stops and of the restarts, and the restart values."""
    g = np.random.default_rng(0)
    stops, goes, values = [], [], []
    for k in range(round(seconds / DT)):
        t = (k + 1) * DT
        x = 2 * math.pi * (min(t, stop_at) + max(t - go_at, 0.0))
        was = bool(rule.stopped[0])
        went = rule.update([math.cos(x) + noise * g.standard_normal()], [(2 * math.pi * t - lag) % (2 * math.pi)],
                           [2 * math.pi])
        if rule.stopped[0] and not was:
            stops.append(t)
        if went[0]:
            goes.append(t)
            values.append(tuple(float(v[0]) for v in rule.restart()))
    return stops, goes, values


@pytest.mark.parametrize(("stop_at", "bound"), [(10.0, 0.65), (10.1, 0.2), (10.25, 0.1), (10.4, 0.15)])
def test_the_restart_takes_the_phase_and_omega_of_the_stop(stop_at, bound):
    """A 1 Hz cosine that stands still for 3 s at four points of its period (a peak, half way down, the zero
    crossing, near the trough), 0.5 % noise: one stop, fired within a period; one restart, shortly after the real
    one; ``Omega`` 2 pi (the oscillator's before the stop) and the phase that of the stop advanced by the time
    since the restart, behind by the time the input lay inside the stop band while moving (measured 0.57 rad at the
    peak, 0.14, 0.07 and 0.11 rad at the other points)."""
    rule = StopHold(1, DT)
    stops, goes, values = _stand(rule, stop_at, stop_at + 3.0, stop_at + 4.0, noise=0.005, lag=0.1)
    assert len(stops) == 1 and 0.0 < stops[0] - stop_at < 1.0
    assert len(goes) == 1 and 0.0 < goes[0] - (stop_at + 3.0) < 0.3
    phase, omega = values[0]
    assert omega == pytest.approx(2 * math.pi)
    # the oscillator (lag 0.1 behind) was at 2 pi stop_at - 0.1 at the stop; then the time since the restart at 2 pi
    want = (2 * math.pi * (stop_at + goes[0] - (stop_at + 3.0)) - 0.1) % (2 * math.pi)
    err = (phase - want + math.pi) % (2 * math.pi) - math.pi
    print("restart phase error", err, "stop fired", stops[0] - stop_at, "s after, restart", goes[0] - stop_at - 3.0)
    assert -bound < err <= 0.0


def test_no_hold_no_history_and_the_same_rule():
    """``hold=False`` keeps no history and the same stop decisions."""
    held, bare = StopHold(1, DT), StopHold(1, DT, hold=False)
    a, b = _stand(held, 10.0, 13.0, 14.0), _stand(bare, 10.0, 13.0, 14.0)
    assert a[:2] == b[:2] and bare.capacity == 0 and held.capacity == math.ceil(HISTORY_PERIODS * 5.0 / DT)


def test_a_batch_is_each_leader_alone():
    """Two leaders in one rule decide as each alone (a stand-still and a walker)."""
    both, one = StopHold(2, DT), StopHold(1, DT)
    for k in range(12000):
        t = (k + 1) * DT
        x = 2 * math.pi * min(t, 10.0)
        both.update([math.cos(x), math.cos(2 * math.pi * t)], [0.0, 0.0], [2 * math.pi] * 2)
        one.update([math.cos(x)], [0.0], [2 * math.pi])
        assert both.stopped[0] == one.stopped[0] and not both.stopped[1]
    assert one.stopped[0]


def test_state_dict_round_trip_and_refusals():
    """The state resumes bit for bit (tensors, what a weights-only checkpoint reads); a state of other options or not a
    state is refused with nothing changed; bad arguments are named."""
    a = StopHold(1, DT)
    _stand(a, 10.0, 30.0, 10.5)
    sd = a.state_dict()
    assert all(isinstance(v, torch.Tensor) for k, v in sd.items() if k not in ("options", "count"))
    b = StopHold(1, DT)
    b.load_state_dict(sd)
    for rule in (a, b):
        _stand(rule, 0.0, 0.5, 1.0)
    assert all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("fast", "slow", "u", "phase", "omega", "stopped"))
    with pytest.raises(ValueError, match="options"):
        StopHold(1, DT, stop_ratio=0.2).load_state_dict(sd)
    with pytest.raises(ValueError, match="not a StopHold state"):
        b.load_state_dict({"fast": 0})
    before = {f: getattr(b, f).copy() for f in ("fast", "u", "phase")}
    with pytest.raises(ValueError, match="since has shape"):  # the last field off: nothing set before it either
        b.load_state_dict({**sd, "since": torch.zeros(2, dtype=torch.int64)})
    assert all(np.array_equal(getattr(b, f), v) for f, v in before.items())
    for kw, name in (({"n": 0}, "n"), ({"dt": 0.0}, "dt"), ({"stop_ratio": 1.0}, "stop_ratio"),
                     ({"omega_low": -1.0}, "omega_low")):
        with pytest.raises(ValueError, match=name):
            StopHold(**{"n": 1, "dt": DT, **kw})

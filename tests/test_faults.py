"""The measurement faults of the fuzzing (pcmp_torch/faults.py): the schedule's documented law and each fault's effect."""

import math

import numpy as np
import pytest

from pcmp_torch.faults import FAULTS, SPIKE, Injector, schedule


def _segments(codes: np.ndarray) -> list[tuple[int, int, int]]:
    """(code, first step, length) of each run of equal non-zero codes: each fault."""
    out, k = [], 0
    while k < len(codes):
        if codes[k]:
            j = k
            while j < len(codes) and codes[j] == codes[k]:
                j += 1
            out.append((int(codes[k]), k, j - k))
            k = j
        else:
            k += 1
    return out


def test_the_schedule_follows_its_documented_law():
    s = schedule(200_000, 3, seed=4, start=50, gap=100.0)
    assert s.shape == (200_000, 2) and s.dtype == np.int64
    assert not s[:50, 0].any() and s[50, 0] != 0  # clean until start, the first fault at start
    assert s[:, 1].min() == 0 and s[:, 1].max() == 6  # entries 0..2 n_dof, every one drawn
    segs = _segments(s[:, 0])[:-1]  # (the last one may be cut by the end)
    kinds = {c for c, _, _ in segs}
    assert kinds == set(range(1, len(FAULTS)))  # every fault kind
    lengths = {c: [n for cc, _, n in segs if cc == c] for c in kinds}
    for c in (1, 2, 3, 5):  # one step each (faults never touch: a clean stretch is >= 1 step)
        assert set(lengths[c]) == {1}
    assert 10 <= min(lengths[4]) and max(lengths[4]) <= 299 and max(lengths[4]) > 250
    assert min(lengths[6]) == 1 and max(lengths[6]) == 24
    gaps = np.diff([k for _, k, _ in segs]) - np.array([n for _, _, n in segs[:-1]])
    assert gaps.min() >= 1 and 92 < gaps.mean() < 108  # geometric, mean gap 100 (~1500 of them: sd 2.6)
    assert np.array_equal(s, schedule(200_000, 3, seed=4, start=50, gap=100.0))  # the same seed, the same schedule
    assert not np.array_equal(s, schedule(200_000, 3, seed=5, start=50, gap=100.0))
    denser = _segments(schedule(200_000, 3, seed=4, start=0, gap=10.0)[:, 0])
    assert len(denser) > 3 * len(segs)


def test_a_schedule_shorter_than_its_start_is_clean_and_bad_arguments_are_refused():
    assert not schedule(40, 2, start=50)[:, 0].any()
    for kwargs, name in (({"steps": 0}, "steps"), ({"n_dof": 0}, "n_dof"), ({"start": -1}, "start"), ({"gap": 0.5}, "gap")):
        args = {"steps": 10, "n_dof": 2, **kwargs}
        with pytest.raises(ValueError, match=name):
            schedule(**args)
    schedule(10, 1, start=0, gap=1.0)  # the smallest accepted values


def _meas() -> np.ndarray:
    return np.array([0.5, 1.0, 2.0, 3.0, 4.0])  # u, q (2), qd (2)


@pytest.mark.parametrize("code, entry, expect", [
    (1, 0, [math.nan, 1, 2, 3, 4]), (2, 3, [0.5, 1, 2, math.inf, 4]), (3, 4, [0.5, 1, 2, 3, SPIKE]),
    (5, 2, [math.nan, 1, 2, 3, 4]), (6, 1, [0.5, math.nan, math.nan, math.nan, math.nan]), (0, 2, [0.5, 1, 2, 3, 4]),
])
def test_each_fault_changes_what_it_says(code, entry, expect):
    meas = _meas()
    assert Injector(np.array([[code, entry]]))(0, meas) == code
    np.testing.assert_array_equal(meas, np.array(expect, dtype=float))


def test_a_stuck_sensor_repeats_its_first_reading_until_the_fault_ends():
    inj = Injector(np.array([[4, 0], [4, 0], [4, 0], [0, 0], [4, 0]]))
    first = _meas()
    inj(0, first)
    for k, u in ((1, 9.0), (2, 8.0)):
        meas = _meas() + 1.0
        meas[0] = u
        inj(k, meas)
        np.testing.assert_array_equal(meas, [u, *first[1:]])  # u passes; q, qd repeat step 0's
    clean = _meas() + 2.0
    inj(3, clean)
    np.testing.assert_array_equal(clean, _meas() + 2.0)
    again = _meas() + 3.0
    inj(4, again)  # a new stuck segment holds its own first reading, not the old one
    np.testing.assert_array_equal(again, _meas() + 3.0)


@pytest.mark.parametrize("bad", [np.zeros((3, 3), dtype=np.int64), np.zeros(3, dtype=np.int64), np.zeros((3, 2)),
                                 np.array([[7, 0]]), np.array([[-1, 0]]), np.array([[1, -1]])])
def test_a_bad_schedule_is_refused(bad):
    with pytest.raises(ValueError, match="faults"):
        Injector(bad)
    Injector(np.array([[6, 0], [0, 9]]))  # the largest code; an entry's upper bound depends on the measurement
    Injector(np.zeros((0, 2), dtype=np.int64))  # an empty schedule

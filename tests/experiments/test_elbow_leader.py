"""The leader-driven elbow experiment's schedule and summary (the run itself: tests/experiments/test_reproduce.py)."""

import pytest
import torch

from pcmp_torch.experiments import elbow_leader as el
from pcmp_torch.signals import frequency_phase


def test_the_schedule_holds_every_pace_for_its_periods_and_steps_between_them():
    knots, freqs, plateaus = el.schedule(3, 10.0, paces=(0.5, 0.25), passes=2)
    assert plateaus == [(10.0, 16.0), (16.0, 28.0), (28.0, 34.0), (34.0, 46.0)]
    t = torch.tensor([5.0, 15.9, 16.1, 27.9, 28.1, 45.9], dtype=torch.float64)
    f, _ = frequency_phase(t, knots, freqs)
    assert f.tolist() == [0.5, 0.5, 0.25, 0.25, 0.5, 0.25]  # steps at the plateaus' starts
    with pytest.raises(ValueError, match="periods"):
        el.schedule(0, 10.0)
    with pytest.raises(ValueError, match="lead_in"):
        el.schedule(3, 0.0)


def test_the_summary_compares_the_frozen_pass_with_no_feedforward_per_pace():
    rows = [{"pass": p, "stage": st, "pace_hz": f, "sse": sse, "synced_share": 0.5, "offset_rad": off, "saturations": 1}
            for p, st, mult in ((0, "no feed-forward", 100.0), (1, "learning", 10.0), (2, "learning", 2.0),
                                (3, "frozen", 1.0))
            for f, sse, off in ((0.3, mult * 3.0, 0.1), (0.2, mult * 1.0, 0.12))]
    m = el.summarise(rows)
    assert m["per_pace"]["0.3"]["validation_over_no_feedforward"] == pytest.approx(0.01)
    assert m["per_pace"]["0.2"]["validation_over_end_of_learning"] == pytest.approx(0.5)  # over the last learning pass
    assert m["validation_over_no_feedforward"] == pytest.approx(0.01)
    assert m["synced_share_learning"] == 0.5 and m["saturations"] == 8
    assert m["offset_spread_rad"] == pytest.approx(0.02)

"""The packed layout of the fused step (pcmp_torch/fused/layout.py): named columns that tile their tensors exactly."""

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.fused.layout import COUNTERS, EVENTS, N_COUNTERS, N_LEARNER_COUNTERS, Layout, layout
from pcmp_torch.oscillator import rest_level


def _cover(n: int, parts: list) -> None:
    """``parts`` (indices and slices) cover ``range(n)``, each position once."""
    seen = []
    for p in parts:
        seen.extend(range(n)[p] if isinstance(p, slice) else [p])
    assert sorted(seen) == list(range(n)) and len(seen) == n


def test_the_counter_columns_are_distinct_in_the_documented_order():
    assert tuple(COUNTERS) == tuple(range(N_COUNTERS)) and N_COUNTERS == 6 and N_LEARNER_COUNTERS == 2
    assert EVENTS == ("invalid", "rate_limited", "torque_limited", "stuck")
    _cover(N_COUNTERS, [COUNTERS.learner, COUNTERS.events])


@pytest.mark.parametrize("ramped", [False, True])
def test_the_measurement_and_output_columns_tile_their_tensors(ramped):
    n = 3
    lay = Layout(n, 5, 4, ramped=ramped)
    parts = [lay.u, lay.q, lay.qd] + ([lay.ramp, lay.hold, lay.anchor] if ramped else [])
    _cover(lay.meas, parts)
    assert lay.meas == (4 + 4 * n if ramped else 1 + 2 * n)
    if ramped:
        assert (lay.ramp.stop - lay.ramp.start, lay.hold.stop - lay.hold.start) == (3, n)
    assert (lay.out, lay.invalid, lay.limited) == (4 * n, 4 * n, 4 * n + 1)  # the safe step's two columns follow


def test_a_state_without_the_filters_states_packs_them_at_rest():
    """A state that has no detector, loop or level yet (``None``) packs as the oscillator's own fresh state would."""
    skill = pc.PCMP(pc.PAFO(**pc.oscillator.PER_PERIOD_OSCILLATOR), pc.PDMP(2, n_kernels=6), pc.PTP(2))
    lay = layout(skill)
    assert lay.n_sub and lay.n_fll
    state = skill.initial_state(omega=3.0)
    state = state._replace(osc=state.osc._replace(phase=torch.tensor(1.3)))
    full = lay.pack(state._replace(osc=state.osc._replace(
        sub=pc.harmonic_lock.fresh(state.osc.phase), fll=pc.frequency_loop.fresh(state.osc.phase),
        level=rest_level(state.osc.scale))), 1.0)
    bare = lay.pack(state._replace(osc=state.osc._replace(sub=None, fll=None, level=None, scale=None)), 1.0)
    torch.testing.assert_close(bare, full, rtol=0, atol=0)
    assert full.shape == (lay.state,) and float(full[lay.phase]) == pytest.approx(1.3)

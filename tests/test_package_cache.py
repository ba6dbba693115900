"""The on-disk cache of AOTInductor packages: keys that follow the step's configuration and nothing else,
hits that compute the step, stale entries rebuilt."""

import subprocess
import sys

import pytest
import torch

from pcmp_torch import package_cache
from pcmp_torch.fast import FusedStep
from pcmp_torch.fused import aoti

from .helpers import fused_system

N = 3


def _system(seed=0, kp=30.0, rate=10.0):
    return fused_system(N, 10, 10, 4, kp=kp, kd=2.0, rate=rate, seed=seed)


def _used_system():
    """:func:`_system` after one step of the controller, as after a user's own loop (the Quick start's)."""
    skill, ctrl, fel = _system()
    ctrl(*[torch.zeros(N)] * 5)
    return skill, ctrl, fel


def _key(skill, ctrl, fel, runs=None, configs=None):
    fs = FusedStep(skill, ctrl, 1e-3, fel, runs=runs)
    fs.reset(skill.initial_state(() if runs is None else (runs,), phase=0.2, omega=5.0, coef=0.1))
    inputs = [skill.ptp.weight, skill.dmp.weight, skill.dmp.goal, fel.updates, fel.gated]
    # what FusedStep's aoti build keys: its configuration (the default limits included) and its Inductor options
    return package_cache.key((skill, ctrl, fel, 1e-3, "input", fs.limits, runs is not None), inputs, fs.arguments(),
                             aoti.CONFIGS if configs is None else configs, runs is not None)


def test_key_follows_the_configuration_not_the_weights():
    base = _key(*_system(seed=0))
    assert base == _key(*_system(seed=1))  # other weights, goal and state: inputs of the step
    assert base != _key(*_system(kp=31.0))  # a controller gain is a constant of the compiled step
    assert base != _key(*_system(rate=5.0))  # FEL's iota
    assert base != _key(*_system(), runs=2)  # the per-run step: other arguments
    assert _key(*_system(), runs=2) == _key(*_system(), runs=5)  # whose package takes any number of runs
    assert base != _key(*_system(), configs={"cpp.simdlen": 1})
    skill, ctrl, fel = _system()
    skill.dmp.alpha_z = skill.dmp.alpha_z + 1.0  # a setting of a module
    assert base != _key(skill, ctrl, fel)
    skill, ctrl, fel = _system()
    with torch.no_grad():
        skill.ptp.phase_centres[0] += 1e-9  # a kernel centre (a buffer), by value
    assert base != _key(skill, ctrl, fel)
    skill, ctrl, fel = _system()
    skill.origin = {"robot": "lwr4", "config": {"rate": 10.0}}  # what the skill was learned on: metadata, not math
    assert base == _key(skill, ctrl, fel)
    assert base == _key(*_used_system())  # the controller's memo of its ki: not its configuration
    skill, ctrl, fel = _system()
    skill.oscillator.note = lambda: None  # a configuration that cannot be pickled is not cached
    assert _key(skill, ctrl, fel) is None


def test_key_is_the_same_in_another_process():
    code = ("import torch; torch.set_default_dtype(torch.float64); import tests.test_package_cache as t; "
            "print(t._key(*t._used_system()))")
    keys = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
            for _ in range(2)}
    assert keys == {_key(*_used_system())}


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("PCMP_TORCH_CACHE", str(tmp_path / "c"))
    assert package_cache.cache_dir() == tmp_path / "c" / "aoti"
    monkeypatch.delenv("PCMP_TORCH_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert package_cache.cache_dir() == tmp_path / "x" / "pcmp_torch" / "aoti"


def _run(fs, skill, steps=50):
    fs.reset(skill.initial_state((), phase=0.2, omega=5.0, coef=0.1))
    lay = fs.layout
    outs = []
    for k in range(steps):
        fs.meas[lay.u] = torch.cos(torch.tensor(5e-3 * k))
        fs.meas[lay.q] = 0.01 * k
        outs.append(fs.run().clone())
    return torch.stack(outs)


@pytest.mark.slow
def test_hit_computes_the_step_and_a_stale_entry_is_rebuilt(monkeypatch, tmp_path):
    """A second step of one configuration (other weights) loads the cached package and computes what the
    eager step computes; an entry holding another configuration's package is detected and rebuilt."""
    monkeypatch.setenv("PCMP_TORCH_CACHE", str(tmp_path / "cache"))
    a = _system(seed=0)
    first = FusedStep(*a[:2], 1e-3, a[2], backend="aoti")
    _run(first, a[0])
    (entry_a,) = _entries()
    assert not first.cached and entry_a == package_cache.entry(_key(*_system(seed=0)))
    b = _system(seed=1)  # same configuration, other weights
    hit = FusedStep(*b[:2], 1e-3, b[2], backend="aoti", package_path=tmp_path / "copy.pt2")
    eager_sys = _system(seed=1)
    out_hit = _run(hit, b[0])
    out_ref = _run(FusedStep(*eager_sys[:2], 1e-3, eager_sys[2]), eager_sys[0])
    assert hit.cached and hit.package == tmp_path / "copy.pt2" and hit.package.is_file()
    torch.testing.assert_close(out_hit, out_ref, rtol=0, atol=1e-12)
    torch.testing.assert_close(b[0].ptp.weight, eager_sys[0].ptp.weight, rtol=0, atol=1e-12)

    other = _system(kp=45.0)  # another configuration: its own entry
    FusedStep(*other[:2], 1e-3, other[2], backend="aoti").reset(other[0].initial_state((), phase=0.2, omega=5.0))
    (entry_other,) = _entries() - {entry_a}
    entry_a.write_bytes(entry_other.read_bytes())  # a stale or foreign file under a's key
    c = _system(seed=2)
    with pytest.warns(RuntimeWarning, match="does not compute this step"):
        rebuilt = FusedStep(*c[:2], 1e-3, c[2], backend="aoti")
        out_c = _run(rebuilt, c[0])
    ref_c = _system(seed=2)
    torch.testing.assert_close(out_c, _run(FusedStep(*ref_c[:2], 1e-3, ref_c[2]), ref_c[0]), rtol=0, atol=1e-12)
    assert not rebuilt.cached
    d = _system(seed=3)
    again = FusedStep(*d[:2], 1e-3, d[2], backend="aoti")
    again.reset(d[0].initial_state((), phase=0.2, omega=5.0))
    assert again.cached  # the entry was replaced by the rebuilt package
    e = _system(seed=4)
    off = FusedStep(*e[:2], 1e-3, e[2], backend="aoti", cache=False)  # built, the cache neither read nor written
    before = entry_a.stat().st_mtime_ns
    off.reset(e[0].initial_state((), phase=0.2, omega=5.0))
    assert not off.cached and entry_a.stat().st_mtime_ns == before and _entries() == {entry_a, entry_other}


def _entries() -> set:
    return set(package_cache.cache_dir().glob("*.pt2"))


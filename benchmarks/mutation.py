"""Mutation testing of the library against its fast test selections, in one run.

Each mutant is one small change to one module, made on the abstract syntax tree: an arithmetic
operator swapped (``+ -``, ``* /``, ``** -> *``, ``// -> /``, ``% -> //``), a comparison moved across
its boundary or negated (``< <=``, ``> >=``, ``== !=``, ``is``/``is not``, ``in``/``not in``), ``and``/``or``
swapped, a unary ``-`` or ``not`` dropped, a number changed (``0 -> 1``, integer ``n -> n + 1``, float
``x -> 2 x``) or a boolean flipped. Not mutated: strings, annotations, decorators, ``raise``
statements (their messages), docstrings, and ``extra_repr`` (display only).

Every module has a test selection (:data:`TESTS`: its own test files, the independent reference tests
first), run with ``pytest -x -q -p no:cacheprovider -m "not slow"`` (compile/AOTI back ends and the long
convergence runs of :data:`DESELECT` left out). The package and tests are copied to one work directory per
job (``--jobs``, default the cores). First each module's selection runs once on the unmodified module under
``coverage``, one coverage context per test and phase (set-up, call, tear-down): it must pass, and it tells
which tests execute each line. A mutant is then judged by the tests of the selection that execute its node's
lines, in the selection's order, together with every test that shares a fixture (class, module or session
scope) set up while executing them and every test that starts a subprocess (whose lines coverage does not
see); a node executed at import or between tests is judged by the whole selection. A test that never executes
the mutated code runs the unmutated program, so it cannot tell the mutant apart (a mutant no test executes
survives without a run: stage ``uncovered``); with ``--confirm`` a survivor is judged again by all the other
tests of the selection (which checks that claim; it costs the whole selection per survivor). Each selection
runs in a child forked from a parent that has already imported torch, NumPy, MuJoCo, pytest and every other
module the coverage runs imported outside this package, so a mutant costs its tests' run time, not the
imports. A mutant is *killed* when the selection fails, errors or exceeds the per-mutant timeout, and
*survives* when it passes.

A full run enumerates every mutant of every module of :data:`TESTS` but :data:`SLOW_MODULES`;
``--sample N --seed S`` runs a uniform random sample of ``N`` (``random.Random(S).sample`` over the
enumeration order: module by module, in source order).

Usage::

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/mutation.py --out docs/mutation.json
    .venv/bin/python benchmarks/mutation.py --list            # count the mutants per module
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import random
import shutil
import signal
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# module (relative to the repository) -> the test files that exercise it, fastest-failing first
_VALIDATION, _DEFAULTS = "tests/test_validation.py", "tests/test_defaults.py"
TESTS: dict[str, list[str]] = {
    "pcmp_torch/oscillator.py": ["tests/test_oscillator_reference.py", _DEFAULTS, "tests/test_primitive.py",
                                 "tests/test_oscillator.py", _VALIDATION],
    "pcmp_torch/dmp.py": ["tests/test_dmp_reference.py", "tests/test_fast_reference.py", "tests/learn/test_reference.py",
                          _DEFAULTS, "tests/test_dmp.py", _VALIDATION],
    "pcmp_torch/kernels.py": ["tests/test_kernels_reference.py", _DEFAULTS, "tests/test_kernels.py", _VALIDATION],
    "pcmp_torch/torque.py": ["tests/test_kernels_reference.py", _DEFAULTS, "tests/test_torque.py",
                             "tests/learn/test_reference.py", _VALIDATION],
    "pcmp_torch/control.py": ["tests/test_control_reference.py", "tests/test_fast_reference.py", _VALIDATION],
    "pcmp_torch/primitive.py": ["tests/test_fast_reference.py", _DEFAULTS, "tests/test_primitive.py", _VALIDATION],
    "pcmp_torch/learn/rls.py": ["tests/learn/test_reference.py", _DEFAULTS, "tests/learn/test_rls.py", _VALIDATION],
    "pcmp_torch/learn/fel.py": ["tests/learn/test_reference.py", "tests/test_fast_reference.py", _DEFAULTS,
                                "tests/learn/test_fel.py", _VALIDATION],
    "pcmp_torch/learn/fit.py": ["tests/learn/test_fit_reference.py", "tests/learn/test_fit.py", _VALIDATION],
    "pcmp_torch/learn/_base.py": ["tests/learn/test_state_dict.py", "tests/learn/test_rls.py", "tests/learn/test_fel.py"],
    "pcmp_torch/fused/layout.py": ["tests/fused/test_layout.py", "tests/test_fast_reference.py", "tests/test_fast.py"],
    **{f"pcmp_torch/fused/{m}.py": ["tests/test_fast_reference.py", "tests/test_fast.py"] for m in ("step", "stepper")},
    "pcmp_torch/harmonic_lock.py": ["tests/test_harmonic_lock.py", "tests/test_oscillator_reference.py", _DEFAULTS,
                                    "tests/test_oscillator.py"],
    "pcmp_torch/runtime/controller.py": ["tests/runtime/test_controller.py", "tests/runtime/test_runner.py"],
    "pcmp_torch/runtime/backends.py": ["tests/runtime/test_controller.py"],
    "pcmp_torch/runtime/loop.py": ["tests/runtime/test_runner.py", "tests/runtime/test_batched.py"],
    "pcmp_torch/checkpoint.py": ["tests/test_checkpoint.py"],
    "pcmp_torch/learn/memory_fel.py": ["tests/learn/test_memory_fel.py", "tests/learn/test_state_dict.py"],
    "pcmp_torch/safety.py": ["tests/test_safety.py", "tests/test_fuzz.py"],
    "pcmp_torch/signals.py": ["tests/test_signals.py", "tests/runtime/test_sources.py"],
    "pcmp_torch/runtime/leader.py": ["tests/runtime/test_sources.py", "tests/experiments/test_leader.py"],
    "pcmp_torch/runtime/sources.py": ["tests/runtime/test_sources.py"],
    "pcmp_torch/runtime/sensors.py": ["tests/runtime/test_sensors.py"],
    "pcmp_torch/runtime/records.py": ["tests/runtime/test_records.py", "tests/runtime/test_runner.py"],
    "pcmp_torch/runtime/deficit.py": ["tests/runtime/test_deficit.py"],
    "pcmp_torch/runtime/runner.py": ["tests/runtime/test_runner.py", "tests/runtime/test_records.py",
                                    "tests/runtime/test_controller.py"],
    "pcmp_torch/runtime/batched.py": ["tests/runtime/test_batched.py", "tests/runtime/test_sweep.py"],
    "pcmp_torch/sim/plant.py": ["tests/sim/test_plant_reference.py", _DEFAULTS, "tests/sim/test_plant.py"],
    "pcmp_torch/sim/diff.py": ["tests/sim/test_diff_checks.py", "tests/sim/test_diff.py"],
    "pcmp_torch/sim/batch.py": ["tests/sim/test_batch.py", "tests/runtime/test_batched.py"],
    "pcmp_torch/sim/log.py": ["tests/test_cli.py"],
    "pcmp_torch/__init__.py": ["tests/test_cli.py", "tests/test_layering.py"],
    "pcmp_torch/_checks.py": ["tests/test_checks.py", _VALIDATION, "tests/test_primitive.py", "tests/runtime/test_controller.py",
                              "tests/test_checkpoint.py", "tests/learn/test_ilc.py"],
    "pcmp_torch/_config.py": ["tests/test_config.py", "tests/test_presets.py", "tests/test_oscillator.py",
                              "tests/runtime/test_batched.py"],
    "pcmp_torch/_progress.py": ["tests/test_progress.py", "tests/learn/test_fit.py"],
    "pcmp_torch/_cli_choices.py": ["tests/test_cli.py"],
    "pcmp_torch/cli.py": ["tests/test_cli.py"],
    "pcmp_torch/deploy.py": ["tests/test_deploy.py"],
    "pcmp_torch/faults.py": ["tests/test_faults.py", "tests/test_fuzz.py", "tests/runtime/test_sensors.py",
                             "tests/runtime/test_sources.py"],
    "pcmp_torch/frequency_loop.py": ["tests/test_frequency_loop.py"],
    "pcmp_torch/fused/memory.py": ["tests/test_fast.py", "tests/runtime/test_batched.py"],
    "pcmp_torch/learn/demo.py": ["tests/learn/test_demo.py"],
    "pcmp_torch/learn/ilc.py": ["tests/learn/test_ilc.py"],
    "pcmp_torch/package_cache.py": ["tests/test_package_cache.py"],
    "pcmp_torch/presets.py": ["tests/test_presets.py", "tests/runtime/test_controller.py"],
    "pcmp_torch/robots.py": ["tests/test_robots.py", "tests/sim/test_plant.py", "tests/sim/test_batch.py"],
    "pcmp_torch/tasks.py": ["tests/test_tasks.py", "tests/runtime/test_plant.py"],
    "pcmp_torch/runtime/demo.py": ["tests/runtime/test_demo.py"],
    "pcmp_torch/runtime/plant.py": ["tests/runtime/test_plant.py", "tests/runtime/test_runner.py"],
    "pcmp_torch/runtime/sweep.py": ["tests/runtime/test_sweep.py"],
    "pcmp_torch/runtime/timing.py": ["tests/runtime/test_runner.py"],
}

# modules whose every selection is end-to-end runs: cli.py (each test of tests/test_cli.py runs a command; the
# selection takes ~40 s, 176 mutants ~1 core-hour); judged only when named with --modules
SLOW_MODULES = ("pcmp_torch/cli.py",)

# long convergence runs left out of the fast selection (each > 4 s; their properties are covered by
# the reference tests in the selection): mutants are judged without them
DESELECT = [
    "tests/test_oscillator.py::test_pafo_phase_is_unambiguous",
    "tests/test_oscillator.py::test_pafo_frequency_converges",
    "tests/test_oscillator.py::test_afo_phase_depends_on_initial_conditions",
    "tests/test_oscillator.py::test_afo_invariant_predicts_locked_offset",
    "tests/learn/test_rls.py::test_global_rls_reaches_fit_accuracy_within_10_periods",
    "tests/learn/test_rls.py::test_local_rls_paper_rule_converges",
    "tests/learn/test_fel.py::test_literal_rule_does_worse",
    "tests/learn/test_fel.py::test_weighted_fel_reduces_tracking_error[0.5]",
    "tests/learn/test_fit.py::test_fit_dmp_rollout_recovers_known_weights",
    "tests/sim/test_plant.py::test_elbow_follows_robot_along_arc",
]

PYTEST_ARGS = ["-x", "-q", "-p", "no:cacheprovider", "-o", "addopts=", "-m", "not slow", "-k", "not compile and not aoti",
               *(a for d in DESELECT for a in ("--deselect", d))]

_BINOP = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult, ast.Pow: ast.Mult,
          ast.FloorDiv: ast.Div, ast.Mod: ast.FloorDiv}
_CMP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq, ast.NotEq: ast.Eq,
        ast.Is: ast.IsNot, ast.IsNot: ast.Is, ast.In: ast.NotIn, ast.NotIn: ast.In}
_BOOL = {ast.And: ast.Or, ast.Or: ast.And}
_SYMBOL = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**", ast.FloorDiv: "//", ast.Mod: "%",
           ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!=", ast.Is: "is",
           ast.IsNot: "is not", ast.In: "in", ast.NotIn: "not in", ast.And: "and", ast.Or: "or"}


@dataclass
class Mutant:
    module: str
    index: int  # position among the module's mutation sites, in traversal order
    line: int
    description: str
    end_line: int = 0  # the last line of the mutated node
    outcome: str = ""  # "killed", "survived", "timeout" (counted as killed)
    seconds: float = 0.0
    rerun: bool = False  # judged again by --resume after tests were added
    covering: int = -1  # tests of the selection that execute the mutated node (-1: all, it runs outside a test)
    # what judged it: "covering" (those tests), "rest" (the whole selection for a node executed at import, covering -1;
    # with --confirm, a survivor's other tests too), "uncovered" (no test executes it: survived without a run)
    stage: str = ""


def _skipped_nodes(tree: ast.AST) -> set[int]:
    """ids of the nodes no mutation touches (see the module docstring)."""
    skip: set[int] = set()

    def cover(node: ast.AST | None) -> None:
        if node is not None:
            skip.update(id(n) for n in ast.walk(node))

    for node in ast.walk(tree):
        if isinstance(node, ast.Raise | ast.JoinedStr):
            cover(node)
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            if node.name == "extra_repr":
                cover(node)
            cover(node.returns)
            for d in node.decorator_list:
                cover(d)
            for a in [*node.args.args, *node.args.kwonlyargs, *node.args.posonlyargs, node.args.vararg, node.args.kwarg]:
                if a is not None:
                    cover(a.annotation)
        elif isinstance(node, ast.AnnAssign):
            cover(node.annotation)
        elif isinstance(node, ast.ClassDef):
            for d in node.decorator_list:
                cover(d)
    return skip


def _sites(tree: ast.AST) -> list[tuple[ast.AST, str, int]]:
    """Every (node, kind, line) a mutation applies to, in ``ast.walk`` order."""
    skip = _skipped_nodes(tree)
    out = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        line = getattr(node, "lineno", 0)
        if isinstance(node, ast.BinOp | ast.AugAssign) and type(node.op) in _BINOP:
            out.append((node, "binop", line))
        elif isinstance(node, ast.Compare):
            out.extend((node, f"cmp{i}", line) for i, op in enumerate(node.ops) if type(op) in _CMP)
        elif isinstance(node, ast.BoolOp):
            out.append((node, "boolop", line))
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.Not):
            out.append((node, "unary", line))
        elif isinstance(node, ast.Constant) and type(node.value) in (bool, int, float):
            out.append((node, "const", line))
    return out


def _new_constant(v: bool | int | float) -> bool | int | float:
    if isinstance(v, bool):
        return not v
    if isinstance(v, int):
        return v + 1
    return 1.0 if v == 0 else 2.0 * v


class _Apply(ast.NodeTransformer):
    """Apply the mutation of one site (by identity) and describe it."""

    def __init__(self, target: ast.AST, kind: str) -> None:
        self.target, self.kind, self.description = target, kind, ""

    def visit(self, node: ast.AST) -> ast.AST:
        if node is not self.target:
            return self.generic_visit(node)
        k = self.kind
        if k == "binop":
            new = _BINOP[type(node.op)]
            self.description = f"{_SYMBOL[type(node.op)]} -> {_SYMBOL[new]}"
            node.op = new()
        elif k.startswith("cmp"):
            i = int(k[3:])
            new = _CMP[type(node.ops[i])]
            self.description = f"{_SYMBOL[type(node.ops[i])]} -> {_SYMBOL[new]}"
            node.ops[i] = new()
        elif k == "boolop":
            new = _BOOL[type(node.op)]
            self.description = f"{_SYMBOL[type(node.op)]} -> {_SYMBOL[new]}"
            node.op = new()
        elif k == "unary":
            self.description = f"drop unary {'-' if isinstance(node.op, ast.USub) else 'not'}"
            return node.operand
        else:
            new_value = _new_constant(node.value)
            self.description = f"{node.value!r} -> {new_value!r}"
            return ast.copy_location(ast.Constant(new_value), node)
        return node


def enumerate_mutants(modules: list[str]) -> list[Mutant]:
    out = []
    for mod in modules:
        tree = ast.parse((ROOT / mod).read_text())
        out.extend(Mutant(mod, i, line, kind, getattr(node, "end_lineno", None) or line)
                   for i, (node, kind, line) in enumerate(_sites(tree)))
    return out


def mutated_source(source: str, index: int) -> tuple[str, str]:
    """``source`` (a module's text) with mutation ``index`` applied, and its description."""
    tree = ast.parse(source)
    node, kind, line = _sites(tree)[index]
    t = _Apply(node, kind)
    tree = ast.fix_missing_locations(t.visit(tree))
    return ast.unparse(tree), f"line {line}: {t.description}"


_SHARED_SCOPES = ("class", "module", "package", "session")


class _Probe:
    """pytest plugin of the coverage run: one coverage context per test phase, and each test's shared fixtures."""

    def __init__(self, cov) -> None:
        self.cov, self.order, self.shared, self.spawns = cov, [], {}, []

    def pytest_collection_modifyitems(self, items) -> None:
        import inspect

        for item in items:
            defs = getattr(getattr(item, "_fixtureinfo", None), "name2fixturedefs", {})
            self.shared[item.nodeid] = sorted(n for n, d in defs.items() if d and d[-1].scope in _SHARED_SCOPES)
            fn = getattr(item, "function", None)
            try:
                src = inspect.getsource(fn) if fn is not None else ""
            except (OSError, TypeError):
                src = ""
            if "subprocess" in src or "sys.executable" in src:
                self.spawns.append(item.nodeid)

    def _phase(self, item, phase: str):
        self.cov.switch_context(f"{item.nodeid}|{phase}")
        try:
            return (yield)
        finally:
            self.cov.switch_context("between tests")

    @pytest.hookimpl(wrapper=True)
    def pytest_runtest_setup(self, item):
        return (yield from self._phase(item, "setup"))

    @pytest.hookimpl(wrapper=True)
    def pytest_runtest_call(self, item):
        self.order.append(item.nodeid)
        return (yield from self._phase(item, "call"))

    @pytest.hookimpl(wrapper=True)
    def pytest_runtest_teardown(self, item):
        return (yield from self._phase(item, "teardown"))


def _child(workdir: Path, tests: list[str], probe: tuple[str, Path] | None) -> None:
    """Body of a forked child: run ``tests`` on the copy in ``workdir``; with ``probe = (module, out)`` record,
    per test phase, the lines of ``module`` executed, and write them to ``out`` (with the modules imported)."""
    rc = 99
    try:
        os.chdir(workdir)
        sys.path.insert(0, str(workdir))
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        before, plugins, cov = set(sys.modules), [], None
        if probe is not None:
            import coverage

            cov = coverage.Coverage(data_file=None, include=[str(workdir / probe[0])], config_file=False)
            cov.start()
            plugins.append(_Probe(cov))
        import pcmp_torch

        if not pcmp_torch.__file__.startswith(str(workdir)):  # the copy, not the installed package
            os._exit(98)
        rc = int(pytest.main([*tests, *PYTEST_ARGS], plugins=plugins))
        if probe is not None:
            cov.stop()
            lines = cov.get_data().contexts_by_lineno(str(workdir / probe[0]))
            ours = ("pcmp_torch", "tests", "conftest")
            imported = [m for m in sys.modules if m not in before and m.split(".")[0] not in ours]
            probe[1].write_text(json.dumps({"rc": rc, "order": plugins[0].order, "shared": plugins[0].shared,
                                            "spawns": plugins[0].spawns, "imported": imported,
                                            "lines": {str(k): sorted(v) for k, v in lines.items()}}))
    except BaseException:
        rc = 99
    os._exit(rc)


@dataclass
class _Job:
    """One forked child in flight: the mutant it judges (None for a coverage run) and its stage."""

    pid: int
    worker: int
    t0: float
    deadline: float
    mutant: Mutant | None = None
    stage: str = "covering"  # "covering" (the tests that execute the site), "rest" (the others), "probe"
    module: str = ""


class _Coverage:
    """The coverage run of one module's selection: which tests execute each line, and in which order they ran."""

    def __init__(self, report: dict) -> None:
        self.order: list[str] = report["order"]
        self.lines = {int(k): v for k, v in report["lines"].items()}
        users: dict[str, set[str]] = {}
        for test, names in report["shared"].items():
            for n in names:
                users.setdefault(n, set()).add(test)
        self.shared = {t: set().union(*(users[n] for n in names)) if names else set() for t, names in report["shared"].items()}
        self.spawns = set(report["spawns"])

    def covering(self, first: int, last: int) -> list[str] | None:
        """The tests whose run executes a line of ``first..last`` (None: every test - the line runs outside a test,
        at import or between tests), with every test that shares a fixture set up while executing it, and the
        tests that start a subprocess (whose lines coverage does not see)."""
        chosen = set(self.spawns)
        for line in range(first, last + 1):
            for ctx in self.lines.get(line, ()):
                test, _, phase = ctx.rpartition("|")
                if not test:
                    return None
                chosen.add(test)
                if phase == "setup":
                    chosen |= self.shared.get(test, set())
        return [t for t in self.order if t in chosen]


class _Pool:
    """Forked children, one per work directory at most, each judging one selection on that directory's copy."""

    def __init__(self, workers: list[Path]) -> None:
        self.workers, self.free, self.jobs = workers, list(range(len(workers))), []

    def start(self, worker: int, tests: list[str], timeout: float, probe: tuple[str, Path] | None = None, **kw) -> None:
        t0 = time.perf_counter()
        pid = os.fork()
        if pid == 0:
            _child(self.workers[worker], tests, probe)
        self.jobs.append(_Job(pid, worker, t0, t0 + timeout, **kw))

    def finished(self) -> list[tuple[_Job, str, float]]:
        """Wait for at least one child; each finished one as (job, "killed" | "survived" | "timeout", seconds)."""
        while True:
            out = []
            for job in list(self.jobs):
                done, status = os.waitpid(job.pid, os.WNOHANG)
                now = time.perf_counter()
                if done:
                    rc = os.waitstatus_to_exitcode(status)
                    if rc == 98:
                        raise RuntimeError("the forked child imported pcmp_torch from outside the mutated copy")
                    if rc == 5:
                        raise RuntimeError(f"no tests collected ({job})")
                    out.append((job, "survived" if rc == 0 else "killed", now - job.t0))
                elif now > job.deadline:
                    os.kill(job.pid, signal.SIGKILL)
                    os.waitpid(job.pid, 0)
                    out.append((job, "timeout", now - job.t0))
                else:
                    continue
                self.jobs.remove(job)
            if out:
                return out
            time.sleep(0.02)


def _report_path(workdir: Path, mod: str) -> Path:
    """Where the coverage run of ``mod`` in ``workdir`` writes its report."""
    return workdir / f".coverage_{mod.replace('/', '_')}.json"


def _coverage_runs(modules: list[str], workers: list[Path], source: dict[str, str], cover: dict, baseline: dict) -> None:
    """Run each module's selection once on the unmutated module under coverage (line numbers of the source, as the
    mutants'); fill ``cover`` and ``baseline``; import in this process what the tests imported, for every later child."""
    for mod in modules:  # a mutant is written unparsed: the unparsed module must be the same program
        tree = ast.parse(source[mod])
        if ast.dump(ast.parse(ast.unparse(tree))) != ast.dump(tree):
            raise RuntimeError(f"{mod}: ast.unparse does not round-trip")
    pool, queue = _Pool(workers), list(modules)
    while queue or pool.jobs:
        while queue and pool.free:
            mod, w = queue.pop(0), pool.free.pop(0)
            pool.start(w, TESTS[mod], 1800.0, probe=(mod, _report_path(workers[w], mod)), stage="probe", module=mod)
        for job, outcome, secs in pool.finished():
            w, mod = job.worker, job.module
            pool.free.append(w)
            if outcome != "survived":
                raise RuntimeError(f"baseline: the test selection of {mod} fails on the unmutated module ({outcome})")
            report = json.loads(_report_path(workers[w], mod).read_text())
            cover[mod], baseline[mod] = _Coverage(report), secs
            for name in report["imported"]:
                try:
                    __import__(name)
                except Exception:  # noqa: BLE001 - a module that imports only in its own context: the child imports it
                    pass
            print(f"baseline {mod}: {secs:.1f} s under coverage, {len(cover[mod].order)} tests", flush=True)


def _judge(todo: list[Mutant], workers: list[Path], source: dict[str, str], cover: dict, baseline: dict,
           timeout: float, confirm: bool, checkpoint) -> None:
    """Judge every mutant of ``todo`` by the tests that execute it; with ``confirm``, a survivor then by all the others."""
    pool, queue, done = _Pool(workers), list(todo), 0
    while queue or pool.jobs:
        while queue and pool.free:
            m = queue.pop(0)
            src, m.description = mutated_source(source[m.module], m.index)
            c = cover[m.module]
            tests = c.covering(m.line, m.end_line)
            m.covering, m.seconds = (-1 if tests is None else len(tests)), 0.0
            if tests == [] and not confirm:  # no test executes it: the selection runs the unmutated program
                m.outcome, m.stage = "survived", "uncovered"
                done += 1
                print(f"[{done}/{len(todo)}] {m.module} {m.description}: survived (no test executes it)", flush=True)
                continue
            w = pool.free.pop(0)
            (workers[w] / m.module).write_text(src)
            stage = "covering" if tests else "rest"
            pool.start(w, tests or c.order, timeout or 3.0 * baseline[m.module] + 10.0, mutant=m, stage=stage)
        for job, outcome, secs in pool.finished():
            m, w = job.mutant, job.worker
            m.seconds += secs
            c = cover[m.module]
            if confirm and outcome == "survived" and job.stage == "covering":
                chosen = set(c.covering(m.line, m.end_line))
                rest = [t for t in c.order if t not in chosen]
                if rest:
                    pool.start(w, rest, timeout or 3.0 * baseline[m.module] + 10.0, mutant=m, stage="rest")
                    continue
            m.outcome, m.stage = outcome, job.stage
            (workers[w] / m.module).write_text(source[m.module])
            pool.free.append(w)
            done += 1
            print(f"[{done}/{len(todo)}] {m.module} {m.description}: {m.outcome} ({m.seconds:.1f} s, {m.stage}, "
                  f"{m.covering} covering tests)", flush=True)
            checkpoint()


def _summary(mutants: list[Mutant]) -> dict:
    per: dict[str, dict[str, int]] = {}
    for m in mutants:
        if not m.outcome:
            continue
        d = per.setdefault(m.module, {"killed": 0, "survived": 0, "timeout": 0})
        d[m.outcome] += 1
    for d in per.values():
        n = d["killed"] + d["survived"] + d["timeout"]
        d["score"] = round((d["killed"] + d["timeout"]) / n, 4) if n else None
    total_k = sum(d["killed"] + d["timeout"] for d in per.values())
    total = sum(d["killed"] + d["survived"] + d["timeout"] for d in per.values())
    return {"per_module": per, "killed": total_k, "run": total, "score": round(total_k / total, 4) if total else None}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--modules", nargs="*", default=[m for m in TESTS if m not in SLOW_MODULES],
                    help="modules to mutate (default: every module of TESTS but SLOW_MODULES)")
    ap.add_argument("--sample", type=int, default=0, help="run a random sample of this many mutants (0: all)")
    ap.add_argument("--seed", type=int, default=16)
    ap.add_argument("--timeout", type=float, default=0.0, help="per-mutant timeout in s (default: 3x the module's baseline + 10 s)")
    ap.add_argument("--out", type=Path, default=None, help="write the results JSON here (rewritten after every mutant)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="mutants judged at once (default: the cores)")
    ap.add_argument("--confirm", action="store_true",
                    help="judge a survivor again by the tests that do not execute it (the whole selection in all)")
    ap.add_argument("--list", action="store_true", help="only count the mutants per module")
    ap.add_argument("--resume", action="store_true",
                    help="keep the killed mutants recorded in --out and run the rest (unrun or survived) again")
    args = ap.parse_args(argv)
    os.environ["OMP_NUM_THREADS"] = "1"

    mutants = enumerate_mutants(args.modules)
    counts = {m: sum(1 for x in mutants if x.module == m) for m in args.modules}
    library = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "pcmp_torch").rglob("*.py"))
    not_mutated = {m: n for m in library if m not in args.modules and (n := len(enumerate_mutants([m])))}
    if args.list:
        print(json.dumps(counts, indent=1), "total", len(mutants))
        return 0
    chosen = random.Random(args.seed).sample(mutants, args.sample) if 0 < args.sample < len(mutants) else mutants
    chosen.sort(key=lambda m: (m.module, m.index))
    todo, elapsed0 = chosen, 0.0
    if args.resume:
        prior = json.loads(args.out.read_text())
        old = {(m["module"], m["index"]): m for m in prior["mutants"]}
        for m in chosen:
            o = old.get((m.module, m.index))
            if o is not None:
                m.outcome, m.seconds, m.description, m.rerun = o["outcome"], o["seconds"], o["description"], o["rerun"]
        todo = [m for m in chosen if m.outcome in ("", "survived")]
        for m in todo:
            m.rerun = m.rerun or bool(m.outcome)
        elapsed0 = prior["elapsed_seconds"]
        print(f"resume: {len(chosen) - len(todo)} kept, {len(todo)} to run", flush=True)

    import mujoco  # noqa: F401  (imported once here, inherited by every forked child)
    import numpy  # noqa: F401
    import torch

    torch.set_num_threads(1)
    source = {mod: (ROOT / mod).read_text() for mod in args.modules}  # as at the start: edits meanwhile do not count
    workers = [Path(tempfile.mkdtemp(prefix=f"pcmp_mutation_{k}_")) for k in range(args.jobs)]
    cover: dict[str, _Coverage] = {}
    baseline: dict[str, float] = {}
    t_start = time.perf_counter()
    try:
        for w in workers:
            for part in ("pcmp_torch", "tests", "docs", "models", "deploy"):
                shutil.copytree(ROOT / part, w / part, ignore=shutil.ignore_patterns("__pycache__", "build*"))
            shutil.copy(ROOT / "pyproject.toml", w / "pyproject.toml")
        _coverage_runs(sorted({m.module for m in todo}), workers, source, cover, baseline)
        _judge(todo, workers, source, cover, baseline, args.timeout, args.confirm,
               lambda: args.out and _write(args, counts, not_mutated, baseline, chosen, elapsed0 + time.perf_counter() - t_start))
    finally:
        for w in workers:
            shutil.rmtree(w, ignore_errors=True)
    if args.out:
        _write(args, counts, not_mutated, baseline, chosen, elapsed0 + time.perf_counter() - t_start)
    s = _summary(chosen)
    for mod, d in s["per_module"].items():
        print(f"{mod}: {d}")
    print(f"total: {s['killed']}/{s['run']} killed ({s['score']})")
    for m in chosen:
        if m.outcome == "survived":
            print(f"SURVIVED {m.module} {m.description}")
    return 0


def _write(args, counts, not_mutated, baseline, chosen, elapsed) -> None:
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cmd = ("OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/mutation.py "
           + (f"--sample {args.sample} --seed {args.seed} " if args.sample else "") + ("--confirm " if args.confirm else "")
           + f"--out {args.out}")
    res = {
        "command": cmd + (" (then, after tests were added, again with --resume)" if args.resume else ""),
        "jobs": args.jobs,
        "not_mutated": not_mutated,
        "pytest_args": PYTEST_ARGS,
        "tests": {m: TESTS[m] for m in args.modules},
        "mutants_per_module": counts,
        "baseline_seconds": {k: round(v, 2) for k, v in baseline.items()},
        "elapsed_seconds": round(elapsed, 1),
        **_summary(chosen),
        "mutants": [asdict(m) for m in chosen if m.outcome],
    }
    args.out.write_text(json.dumps(res, indent=1) + "\n")


if __name__ == "__main__":
    sys.exit(main())

"""Mutation testing of the core modules against a fast test selection.

Each mutant is one small change to one module, made on the abstract syntax tree: an arithmetic
operator swapped (``+ -``, ``* /``, ``** -> *``, ``// -> /``, ``% -> //``), a comparison moved across
its boundary or negated (``< <=``, ``> >=``, ``== !=``, ``is``/``is not``, ``in``/``not in``), ``and``/``or``
swapped, a unary ``-`` or ``not`` dropped, a number changed (``0 -> 1``, integer ``n -> n + 1``, float
``x -> 2 x``) or a boolean flipped. Not mutated: strings, annotations, decorators, ``raise``
statements (their messages), docstrings, and ``extra_repr`` (display only).

The package and tests are copied to a temporary directory; for every mutant the mutated module is
written there and the module's own test files (:data:`TESTS`) run with
``pytest -x -q -p no:cacheprovider -m "not slow"`` (compile/AOTI back ends and the long convergence
runs of :data:`DESELECT` left out) in a child
forked from a parent that has already imported torch, NumPy, MuJoCo and pytest, so a mutant costs
its tests' run time, not the imports. A mutant is *killed* when the selection fails, errors or
exceeds the per-mutant timeout, and *survives* when it passes.

A full run enumerates every mutant; ``--sample N --seed S`` runs a uniform random sample of ``N``
(``random.Random(S).sample`` over the enumeration order: module by module, in source order).

Usage::

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/mutation.py --sample 320 --seed 16 \\
        --out docs/mutation.json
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
    **{f"pcmp_torch/fused/{m}.py": ["tests/test_fast_reference.py", "tests/test_fast.py"] for m in ("layout", "step", "stepper")},
    "pcmp_torch/harmonic_lock.py": ["tests/test_oscillator_reference.py", _DEFAULTS, "tests/test_oscillator.py"],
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
}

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
    outcome: str = ""  # "killed", "survived", "timeout" (counted as killed)
    seconds: float = 0.0
    rerun: bool = False  # judged again by --resume after tests were added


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
        out.extend(Mutant(mod, i, line, kind) for i, (_, kind, line) in enumerate(_sites(tree)))
    return out


def mutated_source(mod: str, index: int) -> tuple[str, str]:
    """The source of ``mod`` with mutation ``index`` applied, and its description."""
    tree = ast.parse((ROOT / mod).read_text())
    node, kind, line = _sites(tree)[index]
    t = _Apply(node, kind)
    tree = ast.fix_missing_locations(t.visit(tree))
    return ast.unparse(tree), f"line {line}: {t.description}"


def _run_tests(workdir: Path, tests: list[str], timeout: float) -> tuple[str, float]:
    """Fork, run the selection in the child, return ("killed" | "survived" | "timeout", seconds)."""
    t0 = time.perf_counter()
    pid = os.fork()
    if pid == 0:  # child: fresh import of the (mutated) package from workdir
        try:
            os.chdir(workdir)
            sys.path.insert(0, str(workdir))
            fd = os.open(os.devnull, os.O_WRONLY)
            os.dup2(fd, 1)
            os.dup2(fd, 2)
            import pytest

            import pcmp_torch

            if not pcmp_torch.__file__.startswith(str(workdir)):  # the copy, not the installed package
                os._exit(98)
            rc = pytest.main([*tests, *PYTEST_ARGS])
        except BaseException:
            rc = 99
        os._exit(int(rc))
    deadline = t0 + timeout
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.perf_counter() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return "timeout", time.perf_counter() - t0
        time.sleep(0.05)
    rc = os.waitstatus_to_exitcode(status)
    if rc == 98:
        raise RuntimeError("the forked child imported pcmp_torch from outside the mutated copy")
    if rc == 5:
        raise RuntimeError(f"no tests collected from {tests}")
    return ("survived" if rc == 0 else "killed"), time.perf_counter() - t0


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
    ap.add_argument("--modules", nargs="*", default=list(TESTS), help="modules to mutate (default: all core modules)")
    ap.add_argument("--sample", type=int, default=0, help="run a random sample of this many mutants (0: all)")
    ap.add_argument("--seed", type=int, default=16)
    ap.add_argument("--timeout", type=float, default=0.0, help="per-mutant timeout in s (default: 3x the module's baseline + 10 s)")
    ap.add_argument("--out", type=Path, default=None, help="write the results JSON here (rewritten after every mutant)")
    ap.add_argument("--list", action="store_true", help="only count the mutants per module")
    ap.add_argument("--resume", action="store_true",
                    help="keep the killed mutants recorded in --out and run the rest (unrun or survived) again")
    args = ap.parse_args(argv)
    os.environ["OMP_NUM_THREADS"] = "1"

    mutants = enumerate_mutants(args.modules)
    counts = {m: sum(1 for x in mutants if x.module == m) for m in args.modules}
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
    import pytest  # noqa: F401
    import torch

    torch.set_num_threads(1)

    work = Path(tempfile.mkdtemp(prefix="pcmp_mutation_"))
    try:
        for part in ("pcmp_torch", "tests", "docs", "models"):
            shutil.copytree(ROOT / part, work / part, ignore=shutil.ignore_patterns("__pycache__"))
        shutil.copy(ROOT / "pyproject.toml", work / "pyproject.toml")
        baseline: dict[str, float] = {}
        for mod in sorted({m.module for m in todo}):
            # the unparsed, unmutated module must pass its selection (checks the round trip too)
            (work / mod).write_text(ast.unparse(ast.parse((ROOT / mod).read_text())))
            outcome, secs = _run_tests(work, TESTS[mod], 600.0)
            (work / mod).write_text((ROOT / mod).read_text())
            if outcome != "survived":
                raise RuntimeError(f"baseline: the test selection of {mod} fails on the unmutated module ({outcome})")
            baseline[mod] = secs
            print(f"baseline {mod}: {secs:.1f} s", flush=True)
        t_start = time.perf_counter()
        for k, m in enumerate(todo):
            src, m.description = mutated_source(m.module, m.index)
            (work / m.module).write_text(src)
            try:
                timeout = args.timeout or 3.0 * baseline[m.module] + 10.0
                m.outcome, m.seconds = _run_tests(work, TESTS[m.module], timeout)
            finally:
                (work / m.module).write_text((ROOT / m.module).read_text())
            print(f"[{k + 1}/{len(todo)}] {m.module} {m.description}: {m.outcome} ({m.seconds:.1f} s)", flush=True)
            if args.out:
                _write(args, counts, baseline, chosen, elapsed0 + time.perf_counter() - t_start)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if args.out:
        _write(args, counts, baseline, chosen, elapsed0 + time.perf_counter() - t_start)
    s = _summary(chosen)
    for mod, d in s["per_module"].items():
        print(f"{mod}: {d}")
    print(f"total: {s['killed']}/{s['run']} killed ({s['score']})")
    for m in chosen:
        if m.outcome == "survived":
            print(f"SURVIVED {m.module} {m.description}")
    return 0


def _write(args, counts, baseline, chosen, elapsed) -> None:
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cmd = ("OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/mutation.py "
           + (f"--sample {args.sample} --seed {args.seed} " if args.sample else "") + f"--out {args.out}")
    res = {
        "command": cmd + (" (then, after tests were added, again with --resume)" if args.resume else ""),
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

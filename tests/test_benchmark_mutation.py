"""The mutation tool (benchmarks/mutation.py): which tests judge a mutant, and the mutants it makes."""

import ast
import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("mutation_tool", ROOT / "benchmarks" / "mutation.py")
mutation = importlib.util.module_from_spec(_spec)
sys.modules["mutation_tool"] = mutation
_spec.loader.exec_module(mutation)

# a coverage run's report: 4 tests in run order; t2 set up a module fixture (shared with t3); t4 starts a subprocess
REPORT = {
    "order": ["f::t1", "f::t2", "f::t3", "g::t4"],
    "shared": {"f::t1": [], "f::t2": ["sim"], "f::t3": ["sim"], "g::t4": []},
    "spawns": ["g::t4"],
    "lines": {"10": ["f::t1|call"], "11": ["f::t2|setup"], "12": ["f::t3|call", "f::t1|teardown"], "13": [""],
              "14": ["between tests"]},
}


def test_a_mutant_is_judged_by_the_tests_that_execute_it_and_those_coverage_cannot_see():
    c = mutation._Coverage(REPORT)
    assert c.covering(10, 10) == ["f::t1", "g::t4"]  # the test that runs the line, and the subprocess test
    assert c.covering(11, 11) == ["f::t2", "f::t3", "g::t4"]  # run while setting up a fixture: all its users
    assert c.covering(12, 12) == ["f::t1", "f::t3", "g::t4"]  # any phase counts, in the order the tests ran
    assert c.covering(10, 12) == ["f::t1", "f::t2", "f::t3", "g::t4"]  # a node over several lines: all of them
    assert c.covering(13, 13) is None and c.covering(12, 14) is None  # run at import or between tests: every test
    assert c.covering(20, 20) == ["g::t4"]  # no test runs it in-process


def test_every_site_gives_one_mutant_that_changes_the_program_and_keeps_it_parseable():
    source = (ROOT / "pcmp_torch" / "runtime" / "deficit.py").read_text()
    tree = ast.dump(ast.parse(source))
    mutants = mutation.enumerate_mutants(["pcmp_torch/runtime/deficit.py"])
    assert len(mutants) > 10 and all(m.line <= m.end_line for m in mutants)
    seen = set()
    for m in mutants:
        text, description = mutation.mutated_source(source, m.index)
        dumped = ast.dump(ast.parse(text))
        assert dumped != tree and description.startswith(f"line {m.line}: ")
        seen.add(dumped)
    assert len(seen) == len(mutants)  # no two sites give the same program

"""The API pages render cleanly: every public class and function of the package parses as a numpydoc
docstring, and no paragraph is read as a parameter (a prose paragraph left under ``Parameters`` renders on
the API page as a bold fake parameter; it belongs under ``Notes``)."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import warnings

import pytest

import pcmp_torch

docscrape = pytest.importorskip("numpydoc.docscrape")  # in the test extra: skipped only outside .ci/setup's venv

MODULES = [m.name for m in pkgutil.walk_packages(pcmp_torch.__path__, "pcmp_torch.") if not m.name.endswith("__main__")]


def _public(module):
    for name, obj in vars(module).items():
        if not name.startswith("_") and getattr(obj, "__module__", None) == module.__name__ and (
                inspect.isclass(obj) or inspect.isfunction(obj)):
            yield name, obj


@pytest.mark.parametrize("name", MODULES)
def test_no_paragraph_reads_as_a_parameter(name):
    module = importlib.import_module(name)
    bad = []
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpydoc warns on an unknown section: a malformed docstring
        for obj_name, obj in _public(module):
            doc = (docscrape.ClassDoc(obj, config={"show_class_members": False}) if inspect.isclass(obj)
                   else docscrape.FunctionDoc(obj))
            for section in ("Parameters", "Returns", "Attributes", "Other Parameters", "Yields"):
                # a parameter entry is a name, or names separated by commas ("dtype, device")
                bad += [f"{obj_name}: {p.name[:60]!r}" for p in doc[section]
                        if any(len(part.split()) > 1 for part in p.name.replace("*", "").split(","))]
    assert not bad, bad

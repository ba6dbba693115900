"""Sphinx configuration of the pcmp_torch documentation (built by ``bash .ci/docs``)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pcmp_torch

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent

os.environ.setdefault("OMP_NUM_THREADS", "1")

project = "pcmp_torch"
author = "pcmp_torch developers"
copyright = "pcmp_torch developers"
version = release = pcmp_torch.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "myst_nb",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "**.ipynb_checkpoints", "auto_examples/*.ipynb", "auto_examples/*.py",
                    "auto_examples/*.zip", "auto_examples/*.json", "auto_examples/*.md5"]
templates_path = ["_templates"]

html_theme = "furo"
html_title = f"pcmp_torch {release}"

# API reference: one page per public object, generated at build time.
autosummary_generate = True
autosummary_imported_members = False
autosummary_ignore_module_all = False  # a package with __all__ (learn, sim) lists exactly those names
autodoc_default_options = {"members": True, "show-inheritance": False}
autodoc_typehints = "none"  # numpydoc's parameter lists carry the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# Notebooks: rendered as committed, never executed (the test suite executes them).
nb_execution_mode = "off"
myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3

sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "image_scrapers": ("matplotlib",),
    "matplotlib_animations": False,
    "show_memory": False,
    "write_computation_times": False,
}


def _copy_notebooks() -> None:
    """The notebooks live in ``notebooks/`` (the tests run them); the docs render copies of them."""
    dst = DOCS / "_notebooks"
    dst.mkdir(exist_ok=True)
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        target = dst / nb.name
        if not target.exists() or target.read_bytes() != nb.read_bytes():
            shutil.copyfile(nb, target)


_copy_notebooks()

"""Sphinx configuration of the helixfem documentation.

Build: ``pip install -e ".[docs]"`` then ``sphinx-build -W -b html docs docs/_build/html``
(what .ci/run does after the tests). Pages are Markdown (MyST); the case-file and
command-line references are generated from the code at build time (_ext/helixfem_docs.py);
the gallery is examples/ run by sphinx-gallery, its figures scraped from matplotlib and
pyvista.
"""

import os
import sys
from pathlib import Path

import pyvista

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))

from helixfem import __version__  # noqa: E402

# off-screen rendering for the gallery's pyvista figures (no display on CI)
pyvista.OFF_SCREEN = True
pyvista.BUILDING_GALLERY = True
os.environ.setdefault("MPLBACKEND", "Agg")
# where the examples put their case directories; .ci/run points the test suite's
# end-to-end run here too, so that the gallery reads that run instead of solving again
os.environ.setdefault("HELIXFEM_EXAMPLES_DIR", str(DOCS / "_build" / "examples-runs"))

project = "helixfem"
author = "the helixfem developers"
copyright = "the helixfem developers"
release = version = __version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
    "helixfem_docs",
]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
myst_enable_extensions = ["dollarmath", "deflist"]
myst_heading_anchors = 3
exclude_patterns = ["_build", "_generated", "Thumbs.db", ".DS_Store",
                    "gallery/*.py", "gallery/*.ipynb", "gallery/*.zip"]

sphinx_gallery_conf = {
    "examples_dirs": "../examples",
    "gallery_dirs": "gallery",
    "filename_pattern": r"/plot_",
    "within_subsection_order": "FileNameSortKey",
    "image_scrapers": ("matplotlib", "pyvista"),
    "download_all_examples": False,
    "backreferences_dir": None,
    "remove_config_comments": True,
    "abort_on_example_error": True,
}

# the API page renders the code's numpydoc docstrings
napoleon_google_docstring = False
napoleon_numpy_docstring = True
autodoc_typehints = "none"
autodoc_member_order = "bysource"

html_theme = "furo"
html_title = f"helixfem {release}"
html_static_path = ["_static"]

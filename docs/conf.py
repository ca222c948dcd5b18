"""Sphinx configuration: the README as the user guide, an API reference from the numpydoc
docstrings. Build with ``python -m sphinx -W --keep-going -b html docs docs/_build/html``."""

import pkgutil
from pathlib import Path

from sphinx.ext import autosummary
from sphinx.util import logging

import leap_opt

project = "leap-opt"
author = "leap-opt contributors"
release = leap_opt.__version__
version = release

extensions = [
    "myst_parser",
    "numpydoc",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]

# myst: the README's [Engines](#engines) links
myst_heading_anchors = 3

# autodoc, numpydoc: ordinary docstrings as they are, no cross-reference guessing in types
autodoc_member_order = "bysource"
autodoc_typehints = "none"
autodoc_default_options = {"members": True, "show-inheritance": True}
autosummary_generate = False
# the summaries' first sentences go on past the paper's references ("the shipped Fig. 4 sweep")
autosummary.WELL_KNOWN_ABBREVIATIONS = (*autosummary.WELL_KNOWN_ABBREVIATIONS, "Fig.", "Sec.",
                                        "Eq.")
numpydoc_show_class_members = False
numpydoc_xref_param_type = False
nitpicky = False

html_theme = "alabaster"
html_theme_options = {"description": "voice-coil hopping legs", "fixed_sidebar": True}
html_sidebars = {"**": ["about.html", "navigation.html", "searchbox.html"]}
html_static_path = []
html_show_copyright = False


def _check_api_pages(app, config):
    """Warn (an error under ``-W``) for a public module without its page in ``api/``."""
    pages = {p.stem for p in Path(app.srcdir, "api").glob("leap_opt*.rst")}
    modules = {"leap_opt"} | {
        m.name for m in pkgutil.walk_packages(leap_opt.__path__, "leap_opt.")
        if not any(part.startswith("_") for part in m.name.split("."))
    }
    for name in sorted(modules - pages):
        logging.getLogger(__name__).warning("module %s has no page docs/api/%s.rst", name, name)


def setup(app):
    app.connect("config-inited", _check_api_pages)

"""
Sphinx configuration: the markdown pages of docs/ (and README.md, the index page) through MyST, an API reference
by autodoc, SB3's theme. Build: ``make docs`` (warnings are errors), the HTML lands in docs/_build/html.
"""

import importlib
import inspect
import os
import shutil
import sys
from pathlib import Path
from typing import Any

from docutils import nodes
from sphinx import addnodes
from sphinx.application import Sphinx
from sphinx.environment import BuildEnvironment
from sphinx.transforms import SphinxTransform
from sphinx.util import logging

DOCS_DIR = Path(__file__).resolve().parent
REPO_ROOT = DOCS_DIR.parent
sys.path.insert(0, str(REPO_ROOT))

import sb3_moorl  # noqa: E402  (after the path: autodoc documents this checkout)

logger = logging.getLogger(__name__)

project = "sb3_moorl"
author = "sb3_moorl contributors"
copyright = "sb3_moorl contributors"
release = sb3_moorl.__version__
version = release

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.viewcode"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]

# The pages link headings GitHub-style (`datasets.md#the-same-recipe-on-another-machine`): MyST makes the same
# slugs for headings down to this level
myst_heading_anchors = 4

# API reference: SB3's layout (members in source order, the constructor's arguments in the class docstring)
autodoc_member_order = "bysource"
autoclass_content = "class"
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented"
autodoc_default_options = {"show-inheritance": True}

html_theme = "sphinx_rtd_theme"
html_title = f"sb3_moorl {release}"
html_show_sourcelink = False
html_static_path = ["_static"]
html_css_files = ["custom.css"]

# Links to repository files outside docs/ (benchmark results and figures, zoo_hyperparams/moorl.yml): on GitHub
# the relative paths work as written; in the HTML they point to this URL + the path from the repository root
# when it is set (e.g. https://github.com/OWNER/sb3_moorl/blob/main), else to a copy of the file inside the build
# (docs/_build/html/_repo/<path>), so that the HTML is complete on its own.
REPO_FILES_URL = os.environ.get("SB3_MOORL_DOCS_REPO_URL", "").rstrip("/")
REPO_FILES_DIR = "_repo"

# Markdown files outside docs/ that a page includes whole: a link to one goes to that page
INCLUDED_PAGES = {REPO_ROOT / "README.md": "index"}

# Public names of these packages must each have an entry in the API reference
DOCUMENTED_PACKAGES = ["sb3_moorl", "sb3_moorl.moorl", "sb3_moorl.offline", "sb3_moorl.datasets"]


class RepositoryLinks(SphinxTransform):
    """
    Resolve MyST's links to files as GitHub does: relative to the markdown file that holds them (README.md,
    included by index.md, links ``docs/moorl.md``), to a page when the file is a document, else to the file.
    """

    default_priority = 870  # before DoctreeReadEvent (880): the download collector must not see the links it replaces

    def apply(self, **kwargs: Any) -> None:
        env = self.env
        for node in list(self.document.findall(_is_myst_file_link)):
            file, anchor = self._linked_file(node)
            if file is None:
                continue  # a page of the project, or not a file (MyST's own warning says so)
            if file in INCLUDED_PAGES or file.is_relative_to(DOCS_DIR):
                docname = INCLUDED_PAGES.get(file) or env.path2doc(str(file))
                if docname is None:
                    continue
                new: nodes.Element = addnodes.pending_xref(
                    "",
                    *node.children,
                    refdomain="doc",
                    reftarget=docname,
                    reftargetid=anchor or None,
                    refdoc=env.docname,
                    reftype="myst",
                    refexplicit=node.get("refexplicit", True),
                )
            elif file.is_relative_to(REPO_ROOT):
                rel = file.relative_to(REPO_ROOT).as_posix()
                if REPO_FILES_URL:
                    uri = f"{REPO_FILES_URL}/{rel}"
                else:
                    env_files = _repo_files(env)
                    env_files.setdefault(env.docname, set()).add(rel)
                    depth = env.docname.count("/")
                    uri = "../" * depth + f"{REPO_FILES_DIR}/{rel}"
                if anchor:
                    uri += f"#{anchor}"
                text = node.children if node.astext() else [nodes.literal(rel, rel)]
                new = nodes.reference("", "", *text, refuri=uri, internal=not REPO_FILES_URL)
            else:
                continue
            new.source, new.line = node.source, node.line
            node.replace_self(new)

    def _linked_file(self, node: nodes.Element) -> tuple[Path | None, str]:
        """The repository file a link points to, when MyST did not resolve it to a page, and its anchor."""
        env = self.env
        doc_dir = Path(env.doc2path(env.docname)).resolve().parent
        if isinstance(node, addnodes.download_reference):
            # MyST found the file relative to the page: a file outside the project's pages
            path, _, anchor = node["reftarget"].partition("#")
            return (doc_dir / path).resolve(), anchor
        if node.get("refdomain") == "doc":
            if node["reftarget"] in env.found_docs:
                return None, ""
            # a markdown file outside docs/: MyST took it for a page, named by its path without the suffix
            stem = Path(node["reftarget"])
            stem = stem if stem.is_absolute() else Path(env.srcdir, stem)
            suffixes = [suffix for suffix in env.config.source_suffix if Path(f"{stem}{suffix}").is_file()]
            return (Path(f"{stem}{suffixes[0]}").resolve() if suffixes else None), node.get("reftargetid") or ""
        # not found relative to the page: relative to the file that holds the link (an included file), as GitHub
        path, _, anchor = node["reftarget"].partition("#")
        source_dir = Path(node.source).resolve().parent if node.source else doc_dir
        file = (source_dir / path).resolve()
        return (file if path and file.is_file() else None), anchor


def _is_myst_file_link(node: nodes.Node) -> bool:
    return isinstance(node, addnodes.pending_xref | addnodes.download_reference) and node.get("reftype") == "myst"


def _repo_files(env: BuildEnvironment) -> dict[str, set[str]]:
    if not hasattr(env, "sb3_moorl_repo_files"):
        env.sb3_moorl_repo_files = {}  # type: ignore[attr-defined]
    return env.sb3_moorl_repo_files  # type: ignore[attr-defined]


def _purge_doc(app: Sphinx, env: BuildEnvironment, docname: str) -> None:
    _repo_files(env).pop(docname, None)


def _copy_repo_files(app: Sphinx, exception: Exception | None) -> None:
    if exception is not None or app.builder.format != "html":
        return
    for rel in sorted(set().union(*_repo_files(app.env).values())):
        destination = Path(app.outdir, REPO_FILES_DIR, rel)
        destination.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(REPO_ROOT / rel, destination)


def _drop_type_docstring(app: Sphinx, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    """A constant without a doc-comment gets its type's docstring (``dict``'s, ``int``'s): drop it."""
    type_doc = type(obj).__doc__
    if what == "data" and type_doc and lines and inspect.cleandoc(type_doc).splitlines()[0] == lines[0]:
        lines.clear()


def _check_params(app: Sphinx, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    """A class docstring that documents its constructor (``:param``) documents every argument, in order."""
    if what != "class" or not name.startswith("sb3_moorl.") or obj.__init__ is object.__init__:
        return
    documented = [line.split()[1].rstrip(":") for line in lines if line.startswith(":param ")]
    if not documented or "__init__" not in vars(obj):
        return
    arguments = [
        param.name
        for param in list(inspect.signature(obj.__init__).parameters.values())[1:]
        if param.kind not in (param.VAR_POSITIONAL, param.VAR_KEYWORD)
    ]
    if documented != arguments:
        missing = [arg for arg in arguments if arg not in documented]
        extra = [param for param in documented if param not in arguments]
        logger.warning(
            f"{name}: the docstring's :param: list is not the constructor's arguments in order "
            f"(missing {missing}, not arguments {extra})",
            type="sb3_moorl",
            subtype="params",
        )


def _check_api_complete(app: Sphinx, env: BuildEnvironment) -> None:
    """Every public name of the documented packages that is a class or a function has an entry."""
    documented = {id(obj) for name in env.domains["py"].objects if (obj := _lookup(name)) is not None}
    for package in DOCUMENTED_PACKAGES:
        module = importlib.import_module(package)
        for public in module.__all__:
            obj = getattr(module, public)
            if (inspect.isclass(obj) or inspect.isfunction(obj)) and id(obj) not in documented:
                logger.warning(
                    f"{package}.{public} is public (in __all__) but has no entry in the API reference (docs/api/)",
                    type="sb3_moorl",
                    subtype="api",
                )


def _lookup(name: str) -> Any:
    """The object a documented dotted name stands for (None for a name that is not importable)."""
    parts = name.split(".")
    for split in range(len(parts), 0, -1):
        try:
            obj: Any = importlib.import_module(".".join(parts[:split]))
        except ImportError:
            continue
        for attribute in parts[split:]:
            obj = getattr(obj, attribute, None)
        return obj
    return None


def setup(app: Sphinx) -> dict[str, Any]:
    app.add_transform(RepositoryLinks)
    app.connect("env-purge-doc", _purge_doc)
    app.connect("build-finished", _copy_repo_files)
    app.connect("autodoc-process-docstring", _drop_type_docstring)
    app.connect("autodoc-process-docstring", _check_params)
    app.connect("env-check-consistency", _check_api_complete)
    return {"parallel_read_safe": False}

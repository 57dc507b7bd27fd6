"""Run Stable-Baselines3's own tests that build SAC, with MOORL in SAC's place (issue #36).

What it measures: how far `MOORL` is a drop-in replacement for `stable_baselines3.SAC`, as a new user would try it.
The script downloads the sdist of the installed stable-baselines3 version from PyPI (it holds SB3's `tests/`),
extracts its tests into a temporary folder (never into this repository), and runs them with pytest in one process
with this file loaded as a pytest plugin (`-p sb3_compatibility`). The plugin replaces `stable_baselines3.SAC` and
`stable_baselines3.sac.SAC` with `MOORL` before the test modules import, then keeps only the tests that build SAC:

* a test with an algorithm class among its parameters (searched inside tuples, lists and dicts, and through a
  module-level dict that a parameter is a key of, as `test_tensorboard`'s "sac") is kept when `MOORL` is one of them
  (its node id then shows `MOORL`, as pytest names class parameters by `__name__`);
* a test with no algorithm class among its parameters is kept when its code (nested functions included) names `SAC`.

Only the test files that name `SAC` are collected (the others cannot build it; `test_utils.py` needs `ale_py`).
The count is passed / (passed + failed): a skipped test neither passes nor fails. On a machine without CUDA, 4 of
the 108 tests selected from SB3 2.9.2 skip (2 `cuda` ones, and 2 that SAC skips: "SAC can only use squashed
output"), which leaves the 104 of issue #36. The report, `benchmarks/results/sb3_compatibility.md`, has the command,
the versions, the count, every failed test with the first line of its error and every skip with its reason; the
script prints a summary.

Run it from the repository root, in the project's virtual environment (it needs pip to reach PyPI):

    OMP_NUM_THREADS=1 python scripts/sb3_compatibility.py            # all selected tests (3 to 6 minutes here)
    python scripts/sb3_compatibility.py -k test_save_load --keep     # a subset; keep the temporary folder
    python scripts/sb3_compatibility.py --list                       # only list the selected tests
    python scripts/sb3_compatibility.py --source /tmp/stable_baselines3-2.9.2   # an extracted sdist, no download
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
import types
from collections.abc import Iterator
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_REPORT = REPO_ROOT / "benchmarks" / "results" / "sb3_compatibility.md"
# Set by the script for the pytest process that loads this file as a plugin: where the plugin writes its results
RESULTS_ENV = "SB3_COMPAT_RESULTS"
PLUGIN = Path(__file__).stem

# ---------------------------------------------------------------------------------------------------------------------
# The pytest plugin (active only in the pytest process, where RESULTS_ENV is set)
# ---------------------------------------------------------------------------------------------------------------------

_results: dict[str, dict[str, Any]] = {}
_deselected: list[str] = []


def _plugin_active() -> bool:
    return RESULTS_ENV in os.environ


def pytest_configure(config: Any) -> None:
    if not _plugin_active():
        return
    import stable_baselines3
    import stable_baselines3.sac

    from sb3_moorl import MOORL

    stable_baselines3.SAC = MOORL  # type: ignore[misc,assignment]
    stable_baselines3.sac.SAC = MOORL  # type: ignore[misc,assignment]


def _algorithm_classes(value: Any, depth: int = 0) -> Iterator[type]:
    """Algorithm classes in a test parameter, searched inside tuples, lists, sets and dicts."""
    from stable_baselines3.common.base_class import BaseAlgorithm

    if depth > 3:
        return
    if isinstance(value, type) and issubclass(value, BaseAlgorithm):
        yield value
    elif isinstance(value, (tuple, list, set, frozenset)):
        for element in value:
            yield from _algorithm_classes(element, depth + 1)
    elif isinstance(value, dict):
        for element in value.values():
            yield from _algorithm_classes(element, depth + 1)


def _parameter_classes(item: Any) -> set[type]:
    """Algorithm classes a test is parametrised with, directly or through a module-level dict keyed by a parameter."""
    callspec = getattr(item, "callspec", None)
    if callspec is None:
        return set()
    classes: set[type] = set()
    tables = [value for value in vars(item.module).values() if isinstance(value, dict)]
    for value in callspec.params.values():
        classes.update(_algorithm_classes(value))
        try:
            hash(value)
        except TypeError:
            continue
        for table in tables:
            if value in table:
                classes.update(_algorithm_classes(table[value]))
    return classes


def _names_in_code(code: types.CodeType) -> set[str]:
    names = set(code.co_names)
    for constant in code.co_consts:
        if isinstance(constant, types.CodeType):
            names |= _names_in_code(constant)
    return names


def builds_sac(item: Any) -> bool:
    """The selection rule (see the module docstring)."""
    from sb3_moorl import MOORL

    classes = _parameter_classes(item)
    if classes:
        return MOORL in classes
    function = getattr(item, "function", None)
    code = getattr(function, "__code__", None)
    return code is not None and "SAC" in _names_in_code(code)


def pytest_collection_modifyitems(session: Any, config: Any, items: list[Any]) -> None:
    if not _plugin_active():
        return
    selected = {id(item): builds_sac(item) for item in items}
    kept = [item for item in items if selected[id(item)]]
    deselected = [item for item in items if not selected[id(item)]]
    _deselected.extend(item.nodeid for item in deselected)
    if deselected:
        config.hook.pytest_deselected(items=deselected)
    items[:] = kept


def _first_line(report: Any) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple):  # a skip: (path, line, reason)
        return str(longrepr[2]).removeprefix("Skipped: ")
    crash = getattr(longrepr, "reprcrash", None)
    text = crash.message if crash is not None else str(longrepr)
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    errors = [line.removeprefix("E").strip() for line in lines if line.startswith("E   ")]  # a collection error's
    first = (errors or lines or [""])[0]
    # Where in the test it failed: the test function's frame, the first of the traceback
    entries = getattr(getattr(longrepr, "reprtraceback", None), "reprentries", None) or []
    location = getattr(entries[0], "reprfileloc", None) if entries else None
    return f"{first} (at {location.path}:{location.lineno})" if location is not None else first


def pytest_runtest_logreport(report: Any) -> None:
    if not _plugin_active():
        return
    entry = _results.setdefault(report.nodeid, {"outcome": "passed", "phase": "", "error": "", "duration": 0.0})
    entry["duration"] += report.duration
    # The first phase that did not pass decides (a failing teardown after a passing call is a failure)
    if entry["outcome"] == "passed" and (report.failed or report.skipped):
        entry["outcome"] = "failed" if report.failed else "skipped"
        entry["phase"] = report.when
        entry["error"] = _first_line(report)


def pytest_collectreport(report: Any) -> None:
    if _plugin_active() and report.failed:  # a test file that does not import: every test in it is lost
        _results[report.nodeid] = {"outcome": "failed", "phase": "collect", "error": _first_line(report), "duration": 0.0}


def pytest_sessionfinish(session: Any, exitstatus: int) -> None:
    if not _plugin_active():
        return
    payload = {"tests": _results, "deselected": len(_deselected), "exitstatus": int(exitstatus)}
    Path(os.environ[RESULTS_ENV]).write_text(json.dumps(payload, indent=1))


# ---------------------------------------------------------------------------------------------------------------------
# The script
# ---------------------------------------------------------------------------------------------------------------------


def download_tests(version: str, workdir: Path) -> Path:
    """SB3's sdist from PyPI, its `tests/` and `pyproject.toml` (pytest's settings) extracted under `workdir`."""
    download = workdir / "sdist"
    # No build isolation: with --no-binary :all:, an isolated build would build setuptools from source too, to read
    # the sdist's metadata; the environment's setuptools does
    command = [sys.executable, "-m", "pip", "download", "--no-binary", ":all:", "--no-deps", "--no-build-isolation"]
    subprocess.run([*command, f"stable-baselines3=={version}", "-d", str(download)], check=True)
    (archive,) = download.glob("*.tar.gz")
    with tarfile.open(archive) as tar:
        # Only the tests and pytest's settings: SB3's own package must not shadow the installed one
        members = [m for m in tar.getmembers() if m.name.split("/")[1:2] in (["tests"], ["pyproject.toml"])]
        if hasattr(tarfile, "data_filter"):
            tar.extractall(workdir, members=members, filter="data")
        else:  # Python < 3.10.12 / 3.11.4
            tar.extractall(workdir, members=members)
    (source,) = (path for path in workdir.iterdir() if path.name.lower().startswith("stable_baselines3-"))
    return source


def copy_tests(source: Path, workdir: Path) -> Path:
    """An already extracted sdist (`--source`): its tests and settings copied under `workdir`."""
    target = workdir / source.name
    shutil.copytree(source / "tests", target / "tests")
    shutil.copy2(source / "pyproject.toml", target / "pyproject.toml")
    return target


def git_commit() -> str:
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=REPO_ROOT, capture_output=True, text=True).stdout.strip()

    commit = git("rev-parse", "--short", "HEAD") or "unknown"
    dirty = git("status", "--porcelain", "--", "sb3_moorl")
    return f"{commit} (with uncommitted changes under sb3_moorl/)" if dirty else commit


def write_report(path: Path, command: str, versions: dict[str, str], payload: dict[str, Any], wall_s: float) -> str:
    tests: dict[str, dict[str, Any]] = payload["tests"]
    by_outcome = {
        outcome: sorted(node for node, entry in tests.items() if entry["outcome"] == outcome)
        for outcome in ("passed", "failed", "skipped")
    }
    passed, failed, skipped = by_outcome["passed"], by_outcome["failed"], by_outcome["skipped"]
    summary = (
        f"{len(passed)} of {len(passed) + len(failed)} SB3 tests that build SAC pass with MOORL in SAC's place"
        f" ({len(failed)} failed, {len(skipped)} skipped, {len(tests)} selected)"
    )

    def table(nodes: list[str], header: str) -> list[str]:
        rows = [f"| test | {header} |", "| --- | --- |"]
        for node in nodes:
            entry = tests[node]
            phase = f" (in {entry['phase']})" if entry["phase"] not in ("call", "setup") else ""
            rows.append(f"| `{node}` | {entry['error'].replace('|', chr(92) + '|')}{phase} |")
        return [*rows, ""]

    lines = [
        "# SB3 compatibility: Stable-Baselines3's SAC tests with MOORL in SAC's place",
        "",
        "Written by `scripts/sb3_compatibility.py` (its docstring has the selection rule). Issue #36.",
        "",
        f"Command: `{command}`",
        "",
        *(f"- {name}: {value}" for name, value in versions.items()),
        f"- selected: {len(tests)} tests ({payload['deselected']} other tests of the same files deselected)",
        f"- wall time: {wall_s:.0f} s (one process)",
        "",
        f"**{summary}.**",
        "",
    ]
    if failed:
        lines += ["## Failed", "", *table(failed, "first line of the error")]
    if skipped:
        lines += ["## Skipped (neither passed nor failed)", "", *table(skipped, "reason")]
    slowest = sorted(tests, key=lambda node: -tests[node]["duration"])[:10]
    lines += ["## Slowest tests", "", "| test | seconds |", "| --- | --- |"]
    lines += [f"| `{node}` | {tests[node]['duration']:.1f} |" for node in slowest]
    lines += ["", "## Passed", "", *(f"- `{node}`" for node in passed), ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))
    return summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-k", dest="keyword", help="pytest -k expression, applied after the selection")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder (its path is printed)")
    parser.add_argument("--source", type=Path, help="an extracted SB3 sdist to use instead of downloading one")
    parser.add_argument("--list", action="store_true", help="only list the selected tests (pytest --collect-only)")
    parser.add_argument("--report", type=Path, default=DEFAULT_REPORT, help="markdown report (default: %(default)s)")
    parser.add_argument("pytest_args", nargs="*", help="more pytest arguments (after --)")
    args = parser.parse_args()
    if (args.keyword or args.pytest_args) and args.report == DEFAULT_REPORT:
        # the committed report is of the whole selection: a subset writes elsewhere
        parser.error("-k or extra pytest arguments run a subset: give --report PATH for its report")

    version = importlib.metadata.version("stable-baselines3")
    workdir = Path(tempfile.mkdtemp(prefix="sb3_compatibility_"))
    try:
        source = copy_tests(args.source, workdir) if args.source else download_tests(version, workdir)
        results = workdir / "results.json"
        # Only the files that name SAC (the others cannot build it, and some need extras such as ale_py)
        files = sorted(
            str(path.relative_to(source)) for path in (source / "tests").glob("test_*.py") if "SAC" in path.read_text()
        )
        pytest_command = [sys.executable, "-m", "pytest", "-p", PLUGIN, "-p", "no:cacheprovider", "-rfEs", *files]
        pytest_command += ["--continue-on-collection-errors"]
        if args.keyword:
            pytest_command += ["-k", args.keyword]
        pytest_command += ["--collect-only", "-q"] if args.list else []
        pytest_command += args.pytest_args
        env = dict(os.environ, **{RESULTS_ENV: str(results)})
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(Path(__file__).resolve().parent), env.get("PYTHONPATH")]))
        env.setdefault("OMP_NUM_THREADS", "1")
        start = time.monotonic()
        subprocess.run(pytest_command, cwd=source, env=env)
        wall_s = time.monotonic() - start
        if args.list:
            return 0
        if not results.exists():
            print("pytest wrote no results (see its output above)", file=sys.stderr)
            return 2
        payload = json.loads(results.read_text())
        command = " ".join(["python", "scripts/sb3_compatibility.py", *sys.argv[1:]])
        versions = {
            "stable-baselines3": version,
            "sb3_moorl": f"{importlib.metadata.version('sb3_moorl')}, commit {git_commit()}",
            "torch": importlib.metadata.version("torch"),
            "gymnasium": importlib.metadata.version("gymnasium"),
            "Python": sys.version.split()[0],
        }
        summary = write_report(args.report, command, versions, payload, wall_s)
        print(f"\n{summary}.")
        for node, entry in sorted(payload["tests"].items()):
            if entry["outcome"] != "passed":
                print(f"  {entry['outcome'].upper():7} {node}: {entry['error']}")
        print(f"Report: {args.report}")
        return 1 if any(entry["outcome"] == "failed" for entry in payload["tests"].values()) else 0
    finally:
        if args.keep:
            print(f"Kept {workdir}")
        else:
            shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())

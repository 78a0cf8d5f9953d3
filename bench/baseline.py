"""The benches' "before": a ``git worktree`` of another revision, timed against this tree
alternately, each measurement in a process of its own with the tree's package imported as
``flutterscope``, laid out as pyproject.toml lays it out (``service/``'s modules with
``adapters/`` and ``schemas/`` in it; a package folder per tree on ``PYTHONPATH``, ahead of
the installed one) and one BLAS thread.

::

    with Trees(baseline_revision(None)) as trees:
        for name in trees.names:  # ("baseline", "this tree")
            figures = trees.run_json(name, code)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def _git(*args: str) -> str:
    done = subprocess.run(["git", "-C", str(HERE), *args], check=True, capture_output=True,
                          text=True)
    return done.stdout.strip()


def baseline_revision(revision: str | None) -> str:
    """``revision`` as an abbreviated commit; None: the merge-base of HEAD and ``main``
    (where this branch left it), or ``HEAD~`` when that is HEAD itself (on ``main``).

    Raises
    ------
    ValueError
        ``revision`` names no commit.
    """
    if revision is None:
        head = _git("rev-parse", "HEAD")
        base = _git("merge-base", "HEAD", "main")
        revision = "HEAD~" if base == head else base
    try:
        return _git("rev-parse", "--short", "--verify", f"{revision}^{{commit}}")
    except subprocess.CalledProcessError:
        raise ValueError(f"--baseline: expected a git revision; found {revision!r}") from None


def parse_baseline(prog: str, description: str) -> str:
    """The command line's ``--baseline REV`` (:func:`baseline_revision`); a revision that
    names no commit: one line, exit 2."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("--baseline", metavar="REV",
                        help="the revision to compare with, in a git worktree of it "
                        "(default: the merge-base of HEAD and main, or HEAD~ on main itself)")
    try:
        return baseline_revision(parser.parse_args().baseline)
    except ValueError as error:
        parser.error(str(error))


def _package_dirs(tree: Path) -> dict[str, str]:
    """``[tool.setuptools] package-dir`` of the tree's pyproject.toml: each package of
    ``flutterscope`` and its folder in the tree."""
    import tomllib

    with open(tree / "pyproject.toml", "rb") as file:
        return dict(tomllib.load(file)["tool"]["setuptools"]["package-dir"])


class Trees:
    """This tree and a worktree of ``revision`` (removed on exit), each with its package
    folder. ``names``: ``("baseline", "this tree")``, the order to alternate in.

    Parameters
    ----------
    revision : str
        A commit (:func:`baseline_revision`).
    """

    names = ("baseline", "this tree")

    def __init__(self, revision: str):
        self.revision = revision

    def __enter__(self) -> Trees:
        self._folder = tempfile.TemporaryDirectory()
        folder = Path(self._folder.name)
        self.trees = {"baseline": folder / "baseline", "this tree": HERE}
        _git("worktree", "add", "--detach", str(self.trees["baseline"]), self.revision)
        self.packages = {}
        for name, tree in self.trees.items():
            self.packages[name] = folder / f"package-{len(self.packages)}"
            package = self.packages[name] / "flutterscope"
            package.mkdir(parents=True)
            # The package as the tree's pyproject.toml lays it out: service/'s entries, with
            # adapters/ and schemas/ inside it. With service/ alone, flutterscope.adapters
            # fell through to the installed package's, this tree's: one adapters/ for both.
            folders = _package_dirs(tree)
            for entry in (tree / folders.pop("flutterscope")).iterdir():
                (package / entry.name).symlink_to(entry)
            for subpackage, source in folders.items():
                (package / subpackage.removeprefix("flutterscope.")).symlink_to(tree / source)
        return self

    def __exit__(self, *exc_info) -> None:
        subprocess.run(["git", "-C", str(HERE), "worktree", "remove", "--force",
                        str(self.trees["baseline"])], check=False, capture_output=True)
        self._folder.cleanup()

    def run_json(self, name: str, code: str, environment: dict[str, str] | None = None,
                 bench_tree: str | None = None):
        """Run the Python ``code`` with the package of the tree ``name`` and return the
        JSON its last line of output holds; in the folder of ``bench_tree`` (default
        ``name``: its ``bench`` its own), e.g. ``"this tree"`` for a bench newer than the
        baseline."""
        folder = self.trees[bench_tree or name]
        environment = {**os.environ, **(environment or {}), "OPENBLAS_NUM_THREADS": "1",
                       "PYTHONPATH": f"{self.packages[name]}{os.pathsep}{folder}"}
        done = subprocess.run([sys.executable, "-c", code], cwd=folder,
                              env=environment, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"{name} ({self.trees[name]}) failed ({done.returncode}): "
                               f"{done.stderr[-2000:]}")
        return json.loads(done.stdout.strip().splitlines()[-1])

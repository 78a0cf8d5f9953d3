"""Session-wide test set-up: built-in cases cache their expensive tables in a temporary
folder of the session, never in the user's own cache (a test must not depend on, or leave,
what an earlier run built); one BLAS thread, as the command line sets
(``service/cli/__init__.py``), so that in-process services run as the commands do."""

import os

import pytest

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")  # before any test module imports numpy


@pytest.fixture(scope="session", autouse=True)
def session_cache_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("flutterscope-cache")
    previous = os.environ.get("FLUTTERSCOPE_CACHE_DIR")
    os.environ["FLUTTERSCOPE_CACHE_DIR"] = str(folder)  # subprocesses inherit it
    yield folder
    if previous is None:
        os.environ.pop("FLUTTERSCOPE_CACHE_DIR", None)
    else:
        os.environ["FLUTTERSCOPE_CACHE_DIR"] = previous

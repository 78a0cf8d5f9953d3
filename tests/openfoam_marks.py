"""When the OpenFOAM tests run.

Where OpenFOAM is not installed they are skipped, except under CI (``CI`` set, as `.ci/run`
runs), which installs it: there a missing solver must fail the run, not hide behind a skip.
"""

import os
import shutil

import pytest

requires_openfoam = pytest.mark.skipif(
    shutil.which("pimpleFoam") is None and not os.environ.get("CI"),
    reason="OpenFOAM is not installed (.ci/run installs it)",
)

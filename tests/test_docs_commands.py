"""The documentation runs: the shell commands in README.md and docs/*.md work as written, and
every relative link points to a file (and heading) that exists.

Commands are the lines of the ``sh`` code blocks. Each page's commands run in order in one
fresh temporary folder (a later one may read what an earlier one wrote, as a reader would),
with the venv's ``flutterscope`` first on PATH; each must exit with status 0 and show
something: the usage line for ``--help``, the file it writes for ``-o``, ``--plot`` and
``--record``, and, where the page prints a command's output in the ``text`` block right
after a block whose last line it is, that output line for line (run ids and UTC stamps
masked). Commands that run long, serve until interrupted, or need what this machine does not
have (OpenFOAM, Docker, sudo, a display) are in ``NOT_RUN`` with the reason; a command there
that no page shows any more fails the test, so the list stays the docs' own.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", flags=re.DOTALL | re.MULTILINE)

#: Commands the test does not run, each with the reason.
NOT_RUN = {
    "make demo": "the main job: installs the venv and runs the demo (tests/test_service_demo.py)",
    "make test": "the whole test suite",
    "flutterscope demo --case agard-445.6 --model mimo-ar --max-steps 60000":
        "the four-mode wing paced at 1,000 steps/s, about a minute (tests/test_demo_agard.py "
        "runs it at Mach 0.499)",
    "python -m bench.figure_agard -o agard_vg.png":
        "four sim runs and eight analyses of the four-mode wing: minutes",
    "flutterscope watch": "the online service: serves until interrupted",
    "flutterscope watch &": "the online service, in the background: serves until interrupted",
    "flutterscope sim typical-section --dynamic-pressure 0.045 --excitation multisine "
    "--noise 0.02 --cubic pitch_theta:50 --publish --record lco.mcap":
        "publishes 10,000 steps over zenoh, waiting for a service first",
    "flutterscope sim typical-section --dynamic-pressure 0.03 --publish --pace 1000":
        "publishes 10,000 steps at 1,000 steps/s: 10 s and more",
    "flutterscope record --zenoh-role router -o all.mcap": "records until interrupted",
    "flutterscope replay run.mcap --fast": "publishes 100,000 steps over zenoh",
    "rerun run.mcap": "opens the rerun viewer (needs a display)",
    "apt-get install --no-install-recommends openfoam openfoam-examples": "installs OpenFOAM",
    "flutterscope openfoam prepare wing --stiffness-scale 30 --end-time 0.3":
        "needs OpenFOAM; meshes and solves the steady start (~15 s)",
    "flutterscope attach openfoam wing --run --publish --record wing.mcap":
        "needs OpenFOAM; a 2.5-minute CFD run",
    "WM_PROJECT_DIR=/usr/share/openfoam pimpleFoam -case wing": "needs OpenFOAM",
    "flutterscope openfoam prepare wing-tutorial-forced --stiffness-scale 30 --motion multisine "
    "--end-time 0.3   # ~20 s": "needs OpenFOAM",
    "flutterscope attach openfoam wing-tutorial-forced --run --publish --record "
    "wing-tutorial-forced.mcap": "needs OpenFOAM and a service",
    "flutterscope analyze wing-tutorial-forced.mcap --dynamic-pressures 5000,12500,20000":
        "analyses the OpenFOAM run above",
    "flutterscope attach openfoam wing-forced --run --publish --record wing-forced.mcap":
        "needs OpenFOAM and a service",
    "flutterscope openfoam prepare wing-flutter --rotation-centre 0.45 --mass-scale 0.5 "
    "--stiffness 60000,7130": "needs OpenFOAM",
    "flutterscope openfoam prepare wing-ropes --rotation-centre 0.45 --mass-scale 0.5 "
    "--stiffness 60000,7130 --excitation ropes": "needs OpenFOAM; meshes and solves (~20 s)",
    "flutterscope attach openfoam wing-ropes --run --publish --record wing-ropes.mcap":
        "needs OpenFOAM and a service; a 3- to 10-minute CFD run",
    "flutterscope analyze wing-ropes.mcap --dynamic-pressures 5000,12500,17500,20000,30000":
        "analyses the OpenFOAM run above",
    "flutterscope openfoam prepare wing-forced --rotation-centre 0.45 --mass-scale 0.5 "
    "--stiffness 60000,7130 --motion multisine": "needs OpenFOAM; meshes and solves (~20 s)",
    "flutterscope analyze wing-forced.mcap --dynamic-pressures 5000,12500,17500,20000,30000":
        "analyses the OpenFOAM run above",
    "mkdir -p docker/runs && sudo chown 1000 docker/runs": "needs sudo; writes into the repository",
    "docker compose -f docker/compose.yaml up --build": "needs a Docker engine",
    "flutterscope case nastran bah_plane_qhh.bdf --mach 0.2 -o bah.json":
        "needs the BAH Nastran run's files (tests/test_nastran.py runs it on them)",
    "flutterscope flutter bah.json --compare-f06 bah_plane_qhh.f06 --plot compare.png":
        "needs the BAH Nastran run's files (tests/test_nastran.py runs it on them)",
}

#: Varying parts of an output: run ids with their UTC stamp and random suffix.
VARYING = re.compile(r"(sim|demo)-\d{8}T\d{6}Z-[0-9a-f]{6}")


def blocks(page: Path) -> list[tuple[str, str]]:
    """The fenced code blocks of ``page`` in order: (language, text)."""
    return [(match[1], match[2]) for match in FENCE.finditer(page.read_text())]


def commands(page: Path) -> list[tuple[str, str | None]]:
    """The ``sh`` lines of ``page`` in order, each with the output the page shows for it (the
    ``text`` block right after the block it ends), once each."""
    found: dict[str, str | None] = {}
    fenced = blocks(page)
    for index, (language, text) in enumerate(fenced):
        if language != "sh":
            continue
        lines = [line for line in text.splitlines() if line.strip() and not line.startswith("#")]
        following = fenced[index + 1] if index + 1 < len(fenced) else None
        shown = following[1] if following and following[0] == "text" else None
        for position, line in enumerate(lines):
            output = shown if position == len(lines) - 1 else None
            if found.get(line) is None:
                found[line] = output
    return list(found.items())


def run_id_masked(text: str) -> list[str]:
    return [VARYING.sub("RUN_ID", line.rstrip()) for line in text.strip().splitlines()]


NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def same_output(printed: list[str], shown: list[str]) -> bool:
    """Line for line the same text, numbers within two units of their last printed digit
    (and 1e-4 relative): another CPU's floating-point kernel may move a last digit."""
    if len(printed) != len(shown):
        return False
    for line, expected in zip(printed, shown, strict=True):
        if NUMBER.split(line) != NUMBER.split(expected):
            return False
        for found, wanted in zip(NUMBER.findall(line), NUMBER.findall(expected), strict=True):
            mantissa = wanted.lower().split("e")[0]
            decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
            exponent = int(wanted.lower().split("e")[1]) if "e" in wanted.lower() else 0
            unit = 10.0 ** (exponent - decimals)
            if abs(float(found) - float(wanted)) > 2 * unit + 1e-4 * abs(float(wanted)):
                return False
    return True


def written_file(command: str) -> str | None:
    """The file a command says it writes (``-o``, ``--plot``, ``--record``), if any."""
    match = re.search(r"(?:-o|--output|--plot|--record) (\S+)", command)
    return match[1] if match else None


def environment() -> dict[str, str]:
    venv_bin = str(Path(sys.executable).parent)
    return {**os.environ, "PATH": venv_bin + os.pathsep + os.environ.get("PATH", ""),
            "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


def check(command: str, shown: str | None, folder: Path) -> None:
    result = subprocess.run(["bash", "-c", command], cwd=folder, env=environment(),
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, f"{command!r} exited {result.returncode}:\n{result.stderr}"
    if command.endswith("--help"):
        name = command.removesuffix(" --help")
        assert result.stdout.startswith(f"usage: {name}"), result.stdout[:200]
    elif shown is not None:
        assert same_output(run_id_masked(result.stdout), run_id_masked(shown)), result.stdout
    elif (target := written_file(command)) is not None:
        assert (folder / target).stat().st_size > 0, f"{command!r} wrote no {target}"
    else:
        assert result.stdout.strip(), f"{command!r} printed nothing"


@pytest.mark.parametrize("page", PAGES, ids=lambda page: page.name)
def test_the_commands_of_the_page_run_as_written(page, tmp_path):
    to_run = [(command, shown) for command, shown in commands(page) if command not in NOT_RUN]
    # The --help pages depend on nothing: two at a time; the others in the page's order.
    helps = [command for command, _ in to_run if command.endswith("--help")]
    with ThreadPoolExecutor(max_workers=2) as pool:
        list(pool.map(lambda command: check(command, None, tmp_path), helps))
    for command, shown in to_run:
        if command not in helps:
            check(command, shown, tmp_path)


def test_printed_numbers_may_move_in_their_last_digit_and_no_more():
    assert same_output(["flutter at 0.038661 Pa, +0.049 %"], ["flutter at 0.038662 Pa, +0.048 %"])
    assert not same_output(["flutter at 0.038671 Pa"], ["flutter at 0.038661 Pa"])
    assert not same_output(["flutter at 0.038661 Pa"], ["flutter near 0.038661 Pa"])
    assert same_output(["1.2e-05"], ["1.3e-05"]) and not same_output(["1.9e-05"], ["1.3e-05"])


def test_every_command_not_run_is_still_in_the_docs():
    shown = {command for page in PAGES for command, _ in commands(page)}
    assert sorted(set(NOT_RUN) - shown) == []


def test_every_sh_block_line_is_a_whole_command():
    # No continuation lines: a reader copies one line and runs it.
    for page in PAGES:
        for language, text in blocks(page):
            if language == "sh":
                assert not re.search(r"\\$", text, flags=re.MULTILINE), (page.name, text)


def heading_anchor(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    text = FENCE.sub("", page.read_text())
    return {heading_anchor(line.lstrip("#")) for line in text.splitlines() if line.startswith("#")}


def test_every_relative_link_points_to_an_existing_file_and_heading():
    broken = []
    for page in PAGES:
        text = FENCE.sub("", page.read_text())
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"[a-z]+:", target):
                continue  # http:, https:, mailto:
            path, _, anchor = target.partition("#")
            linked = (page.parent / path).resolve() if path else page
            if not linked.exists():
                broken.append(f"{page.name}: {target} (no such file)")
            elif anchor and linked.suffix == ".md" and anchor not in anchors(linked):
                broken.append(f"{page.name}: {target} (no such heading)")
    assert broken == []

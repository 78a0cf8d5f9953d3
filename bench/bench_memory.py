"""Memory and time of ``flutterscope analyze``, ``flutterscope watch`` and ``flutterscope
record`` against the run's length: the peak resident memory of each command (its own
process, ``wait4``'s ``ru_maxrss``) beyond the same command's on a run of
``BASELINE_STEPS`` samples, measured in the same run, and the time per sample, with the
ratio of each command's times at the longest and the shortest of the lengths, against the
ratio of their samples (linear time: the two equal).

The run: the Jones typical section at half its flutter dynamic pressure, random forcing,
``flutterscope sim --record`` (analyze) or ``sim --publish`` as fast as the service takes
it (watch, ``--stop-when never --exit-after-runs 1``; record, ended by SIGTERM once its
file stops growing, every sample checked to be in it), the service's default settings.
Recordings are written once into ``FLUTTERSCOPE_BENCH_DIR`` (default a temporary folder)
and reused. ``python -m bench.bench_memory [--command NAME ...] [STEPS ...]`` (default: all
three commands; 100000 1000000).
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from flutterscope.wire.session import free_port

BASELINE_STEPS = 1_000
LENGTHS = (100_000, 1_000_000)
GOAL_MB = 50.0
CLI = "import sys; from flutterscope.cli import main; sys.exit(main())"
SIM = ["sim", "typical-section", "--set", "theodorsen=jones", "--lags", "0.0455,0.3",
       "--dynamic-pressure", "0.01933"]


def _command(*args: str, **popen) -> subprocess.Popen:
    environment = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    popen = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, **popen}
    return subprocess.Popen([sys.executable, "-c", CLI, *args], env=environment, **popen)


def _wait(process: subprocess.Popen) -> tuple[int, float]:
    """(exit status, peak resident memory [MB]) of a child, by ``wait4``."""
    _, status, usage = os.wait4(process.pid, 0)
    process.returncode = os.waitstatus_to_exitcode(status)
    return process.returncode, usage.ru_maxrss / 1024.0  # KB on Linux


def _wait_for_line(process: subprocess.Popen, text: str) -> None:
    """Until ``process`` writes a line holding ``text`` on its stderr (its subscribers
    declared: a fixed sleep was too short on a loaded machine, and a run published before
    the command listened was never seen, so ``watch`` waited for it forever); the rest is
    read and dropped, so that no amount of logging can block the command."""
    for line in process.stderr:
        if text in line:
            threading.Thread(target=process.stderr.read, daemon=True).start()
            return
    raise RuntimeError(f"{process.args[3]} ended before it said {text!r}")


def _publish_to(listener: subprocess.Popen, port: str, steps: int) -> None:
    """``sim --publish`` of ``steps`` samples to its end, a client of ``listener``'s router
    on ``port`` (``listener`` killed when it fails)."""
    status, _ = _wait(_command(*SIM, "--steps", str(steps), "--publish", "--zenoh-role",
                               "client", "--zenoh-port", port))
    if status != 0:
        listener.kill()
        raise RuntimeError(f"sim --publish of {steps} steps failed ({status})")


def recording(folder: Path, steps: int) -> Path:
    path = folder / f"jones_{steps}.mcap"
    if not path.exists():
        partial = path.with_suffix(".partial.mcap")
        status, _ = _wait(_command(*SIM, "--steps", str(steps), "--record", str(partial)))
        if status != 0:
            raise RuntimeError(f"sim --record of {steps} steps failed ({status})")
        partial.rename(path)
    return path


def analyze(path: Path) -> tuple[float, float]:
    """(peak resident memory [MB], wall time [s]) of ``flutterscope analyze path``."""
    started = time.perf_counter()
    status, peak = _wait(_command("analyze", str(path)))
    if status != 0:
        raise RuntimeError(f"analyze {path} failed ({status})")
    return peak, time.perf_counter() - started


def watch(steps: int) -> tuple[float, float]:
    """(peak resident memory [MB], wall time [s]) of ``flutterscope watch`` following one
    published run of ``steps`` samples to its end."""
    port = str(free_port())
    started = time.perf_counter()
    service = _command("watch", "--stop-when", "never", "--exit-after-runs", "1",
                       "--viewer", "none", "--zenoh-role", "router", "--zenoh-port", port,
                       stderr=subprocess.PIPE, text=True)
    _wait_for_line(service, "following")  # the router up before the run looks for it
    _publish_to(service, port, steps)
    status, peak = _wait(service)
    if status != 0:
        raise RuntimeError(f"watch failed ({status})")
    return peak, time.perf_counter() - started


def record(folder: Path, steps: int) -> tuple[float, float]:
    """(peak resident memory [MB], wall time [s]) of ``flutterscope record`` of one run of
    ``steps`` samples published as fast as it takes them, ended by SIGTERM once the sim has
    ended and the file has stopped growing (it flushes every second); RuntimeError unless
    it recorded every sample (and the RunInfo)."""
    port = str(free_port())
    output = folder / f"recorded_{steps}.mcap"
    started = time.perf_counter()
    recorder = _command("record", "-o", str(output), "--zenoh-role", "router", "--zenoh-port",
                        port, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_line(recorder, "recording to")
    _publish_to(recorder, port, steps)
    size = -1
    while size != output.stat().st_size:  # more than a flush interval apart
        size = output.stat().st_size
        time.sleep(1.5)
    recorder.send_signal(signal.SIGTERM)
    said = recorder.stdout.read()
    status, peak = _wait(recorder)
    written = re.search(r"recorded (\d+) messages", said)
    if status != 0 or written is None or int(written.group(1)) < steps + 1:
        raise RuntimeError(f"record of {steps} samples: exit {status}, said {said!r}")
    output.unlink()
    return peak, time.perf_counter() - started


COMMANDS = ("watch", "analyze", "record")


def main(lengths: tuple[int, ...] = LENGTHS, commands: tuple[str, ...] = COMMANDS) -> None:
    folder = Path(os.environ.get("FLUTTERSCOPE_BENCH_DIR") or tempfile.mkdtemp())
    measures = {"watch": watch, "analyze": lambda n: analyze(recording(folder, n)),
                "record": lambda n: record(folder, n)}
    print(f"load average {os.getloadavg()[0]:.1f} at the start")
    print(f"| command | samples | peak RSS [MB] | beyond {BASELINE_STEPS:,} samples [MB] | "
          f"goal {GOAL_MB:.0f} MB | wall [s] | per sample [us] |")
    print("|---|---|---|---|---|---|---|")
    walls: dict[str, dict[int, float]] = {}
    for name in commands:
        measure = measures[name]
        base, _ = measure(BASELINE_STEPS)
        print(f"| {name} | {BASELINE_STEPS:,} | {base:.0f} | - | - | - | - |", flush=True)
        for steps in lengths:
            peak, wall = measure(steps)
            walls.setdefault(name, {})[steps] = wall
            beyond = peak - base
            print(f"| {name} | {steps:,} | {peak:.0f} | {beyond:+.0f} | "
                  f"{'met' if beyond <= GOAL_MB else 'not met'} | {wall:.1f} | "
                  f"{1e6 * wall / steps:.0f} |", flush=True)
    if len(lengths) > 1:
        shortest, longest = min(lengths), max(lengths)
        for name, wall in walls.items():
            print(f"{name}: time {longest:,} / {shortest:,} samples = "
                  f"{wall[longest] / wall[shortest]:.2f} (samples: {longest / shortest:.0f})")
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m bench.bench_memory",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("steps", nargs="*", type=int, default=list(LENGTHS),
                        help="run lengths [samples] (default: %(default)s)")
    parser.add_argument("--command", action="append", choices=COMMANDS,
                        help="a command to measure (repeatable; default: all)")
    arguments = parser.parse_args()
    main(tuple(arguments.steps), tuple(arguments.command or COMMANDS))

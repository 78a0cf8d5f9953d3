"""What the tracker's own checks of a block cost beside its identification.

The service's codec validates every Sample (``StreamValidator.accept_samples``); the
tracker, the public core, checks again what a caller hands it: steps increasing strictly
from the last one taken, every signal finite of shape (n_samples, n_modes)
(``RunTracker._checked_steps``, ``RunTracker._checked_block``). Both timed here on the
blocks the codec builds from the 4-mode bench case's payloads (``bench_service``'s
``four_mode_run``), in the same run: identification only (``IDENTIFICATION_ONLY``) in
blocks of ``BATCH_MESSAGES`` and of 25, estimated and fixed lag roots; and the default
schedule fed as the service feeds a run whose stop is due (up to its next prediction,
then ``BATCH_MESSAGES``). The figure is the checks' share of ``add_block``'s time.

``python -m bench.bench_tracker_checks``
"""

from __future__ import annotations

import os
import time

import numpy as np

N_SAMPLES = 20_000
N_DEFAULT_SCHEDULE = 5_000
REPEATS = 5


def checks(tracker, block) -> None:
    """The tracker's checks of ``block`` as :meth:`RunTracker.add_samples` runs them."""
    step = tracker._checked_steps(block.step)
    tracker._checked_block(step, block.time, block.q, block.qdot, block.force, block.qddot,
                           block.excitation)


def checks_time(info, blocks) -> float:
    """Seconds the checks take over ``blocks`` (the best of :data:`REPEATS`)."""
    from flutterscope.online.tracker import RunTracker
    from flutterscope.wire.convert import run_description

    fresh = RunTracker(run_description(info))  # checks only: its last step stays None
    best = float("inf")
    for _ in range(REPEATS):
        started = time.perf_counter()
        for block in blocks:
            checks(fresh, block)
        best = min(best, time.perf_counter() - started)
    return best


def codec_blocks(info, arrays, size: int) -> list:
    """The SampleBlocks the service builds of the run's payloads, ``size`` at a time."""
    from flutterscope.online.records import SampleBlock
    from flutterscope.wire.codec import StreamValidator
    from flutterscope.wire.keys import run_key

    from bench.bench_service import four_mode_payloads

    payloads = four_mode_payloads(info, arrays)
    validator = StreamValidator(identification=True)
    validator.accept(run_key(info.run_id, "info"), info.SerializeToString())
    return [SampleBlock(**validator.accept_samples(info.run_id, payloads[s:s + size])[1])
            for s in range(0, len(payloads), size)]


def identification_only(info, arrays) -> list[tuple[str, int, float, float]]:
    """(lag roots, block size, add_block [us a sample], checks [us a sample])."""
    from flutterscope.live.service import BATCH_MESSAGES
    from flutterscope.online.settings import TrackerSettings
    from flutterscope.online.tracker import RunTracker
    from flutterscope.wire.convert import run_description

    from bench.bench_service import IDENTIFICATION_ONLY, LAG_SETTINGS

    rows = []
    n = len(arrays[0])
    for size in (BATCH_MESSAGES, 25):
        blocks = codec_blocks(info, arrays, size)
        checked = checks_time(info, blocks)
        for name, options in LAG_SETTINGS:
            tracker = RunTracker(run_description(info),
                                 TrackerSettings(**IDENTIFICATION_ONLY, **options))
            started = time.perf_counter()
            for block in blocks:
                tracker.add_block(block)
            assert tracker.estimator_ is not None  # (reading it identifies every sample)
            whole = time.perf_counter() - started
            rows.append((name, size, whole / n * 1e6, checked / n * 1e6))
    return rows


def default_schedule(info, arrays) -> tuple[int, int | None, float, float]:
    """(blocks, decision step, add_block [us a sample], checks [us a sample]) of the
    default schedule fed as the service feeds it."""
    from flutterscope.live.service import BATCH_MESSAGES
    from flutterscope.online.records import SampleBlock
    from flutterscope.online.tracker import RunTracker
    from flutterscope.wire.convert import run_description

    q, qdot, qddot, force = (values[:N_DEFAULT_SCHEDULE] for values in arrays)
    n = len(q)
    step = np.arange(n)
    run = SampleBlock(step=step, time=step * info.dt, q=q, qdot=qdot, force=force, qddot=qddot)
    tracker = RunTracker(run_description(info))
    blocks, spent, start = [], 0.0, 0
    while start < n:
        count = (BATCH_MESSAGES if tracker.monitor_.converged_
                 else tracker.samples_to_next_prediction())
        block = run.part(start, min(n, start + count))
        started = time.perf_counter()
        tracker.add_block(block)
        spent += time.perf_counter() - started
        blocks.append(block)
        start += len(block)
    return (len(blocks), tracker.monitor_.converged_at_step_, spent / n * 1e6,
            checks_time(info, blocks) / n * 1e6)


def main() -> None:
    from flutterscope.online.estimator_setup import import_numerics

    from bench.bench_service import four_mode_run

    print(f"load: {os.getloadavg()[0]:.2f}; OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}\n")
    import_numerics()
    info, arrays = four_mode_run(N_SAMPLES)
    print("| schedule | lag roots | block [samples] | add_block [us/sample] | its checks "
          "[us/sample] | share |")
    print("|---|---|---|---|---|---|")
    for name, size, whole, checked in identification_only(info, arrays):
        print(f"| identification only | {name} | {size:,} | {whole:.3f} | {checked:.4f} | "
              f"{100 * checked / whole:.2f} % |")
    n_blocks, decided, whole, checked = default_schedule(info, arrays)
    print(f"| default, as the service feeds it ({n_blocks} blocks, decided at step "
          f"{decided}) | estimated (default) | up to the next prediction | {whole:.2f} | "
          f"{checked:.4f} | {100 * checked / whole:.2f} % |")


if __name__ == "__main__":
    main()

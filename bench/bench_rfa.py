"""Rational fits of a Nastran QHH (the table of BENCHMARKS.md): BAH at Mach 0.2, and the typical
section.

For each fit: its aerodynamic states; its largest element error over the flutter range
``k <= 1`` on the elements that matter for the flutter root (influence at least
``MATTERS`` of the largest, :func:`flutterscope.model.pk.flutter_influence`, each error
relative to the element's own RMS there) and on every element (relative to
``max(element, 0.1 x its modes' diagonal scale)``, ``rfa``'s first table); its largest
relative error over the whole table (``rfa``'s second table); the state-space flutter speed
of a velocity sweep against p-k's on the same table, and the fit's CPU time (the
flutter-matched fits include their refits and state-space sweeps). Run with
``python -m bench.bench_rfa``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace

import numpy as np
from flutterscope.files.cases import build_case
from flutterscope.model.pk import flutter_influence
from flutterscope.model.rfa import default_lags, fit_roger
from flutterscope.model.sweep import (
    DEFAULT_FIT,
    _statespace_diagram,
    flutter_analysis,
    rational_fit,
)

#: Nastran's flutter speed of BAH at Mach 0.2 (its f06) [m/s].
NASTRAN_BAH = 394.03
#: An element matters when its influence on the flutter root is at least this fraction of
#: the largest element's (docs/accuracy.md, the rational fit).
MATTERS = 1e-3

VARIANTS = (
    ("roger, unweighted, 4 lags k_max/50..k_max/2 (before)", None),
    ("roger, element weights, 4 fixed lags over k <= 1", replace(
        DEFAULT_FIT, lags=(0.05, 0.136, 0.368, 1.0), match=None)),
    ("roger, element weights, 4 optimized lags", replace(DEFAULT_FIT, match=None)),
    ("roger, 4 optimized lags, flutter-matched, high-k weight (1/k)^4 (before)",
     replace(DEFAULT_FIT, high_k_power=4.0)),
    ("roger, 6 optimized lags, flutter-matched, (1/k)^4", replace(DEFAULT_FIT, n_lags=6,
                                                                 high_k_power=4.0)),
    ("roger, 4 optimized lags, flutter-matched (default, (1/k)^16)", DEFAULT_FIT),
    ("roger, 6 optimized lags, flutter-matched", replace(DEFAULT_FIT, n_lags=6)),
    ("minimum-state, 4 states", replace(DEFAULT_FIT, fit="minimum-state", n_lags=4,
                                       match=None)),
    ("minimum-state, 4 states, flutter-matched", replace(DEFAULT_FIT, fit="minimum-state",
                                                        n_lags=4)),
    ("minimum-state, 10 states, flutter-matched", replace(DEFAULT_FIT, fit="minimum-state",
                                                         n_lags=10)),
    ("minimum-state, 16 states, flutter-matched", replace(DEFAULT_FIT, fit="minimum-state",
                                                         n_lags=16)),
    ("pade n = 2 (per element)", replace(DEFAULT_FIT, fit="pade")),
)


def own_relative_error(fit, inside: np.ndarray) -> np.ndarray:
    """Each element's error over the points ``inside``, relative to its own norm there."""
    norm = np.linalg.norm(fit.tabulated[inside], axis=0)
    error = np.linalg.norm((fit.fitted - fit.tabulated)[inside], axis=0)
    return np.divide(error, norm, out=np.zeros_like(error), where=norm > 0)


def main() -> None:
    logging.disable(logging.WARNING)
    for case in ("bah", "typical-section"):
        model = build_case(case)
        pk = flutter_analysis(model, method="pk").flutter
        influence = flutter_influence(model, pk)
        matters = influence >= MATTERS * influence.max()
        inside = model.gaf.reduced_frequencies <= DEFAULT_FIT.flutter_range
        print(f"\n{case}: p-k {pk.velocity:.6g} m/s, {pk.frequency / 2 / np.pi:.5g} Hz"
              + (f" (Nastran {NASTRAN_BAH} m/s)" if case == "bah" else "")
              + f"; {matters.sum()} of {np.count_nonzero(influence)} elements matter")
        print("| fit | states | error k <= 1, elements that matter | error k <= 1, all "
              "| error, table | state-space flutter | vs p-k | fit CPU time |")
        print("|---|---|---|---|---|---|---|---|")
        for name, options in VARIANTS:
            if case == "typical-section" and options is not None and options.fit == "pade":
                continue
            started = time.process_time()
            if options is None:
                fit = fit_roger(model.gaf, lags=default_lags(model.gaf.reduced_frequencies),
                                weighting="none", static=False)
            else:
                fit, _ = rational_fit(model, options, sweep="velocity")
            elapsed = time.process_time() - started
            flutter = _statespace_diagram(model, fit.aerodynamics, "velocity", 100).flutter
            speed = "none" if flutter is None else (
                f"{flutter.velocity:.5g} m/s, {flutter.frequency / 2 / np.pi:.4g} Hz")
            versus = "" if flutter is None else (
                f"{100 * (flutter.velocity / pk.velocity - 1):+.2f} %")
            mattering = own_relative_error(fit, inside)[matters].max()
            print(f"| {name} | {fit.aerodynamics.n_states} | {100 * mattering:.2f} % | "
                  f"{100 * fit.flutter_range_error.max():.2f} % | "
                  f"{100 * fit.relative_error.max():.0f} % | {speed} | {versus} | "
                  f"{elapsed:.2f} s |", flush=True)


if __name__ == "__main__":
    main()

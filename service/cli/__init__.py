"""The ``flutterscope`` command line: one module per command, each thin.

Every command module defines ``register(subparsers)``, which adds its sub-parser and sets
``func`` to a function that takes the parsed arguments and returns the exit status. Heavy
imports (scipy, zenoh, rerun) happen inside those functions, so ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import re
import sys

from flutterscope import __version__

# The numerics are many small matrices (tens of states), on which BLAS threads only spin: on a
# loaded machine OpenBLAS's threads made one small product of a prediction cost 7 ms of CPU
# instead of 0.1 ms (bench/HISTORY.md, the `sweep` branch). One thread each, before numpy is
# first imported (the commands import it lazily); a user's own setting wins.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

# The order in which `flutterscope --help` lists the commands.
COMMAND_MODULES = (
    "demo", "watch", "analyze",  # the product: online identification and prediction
    "sim", "record", "replay", "info",  # runs: simulate, record, replay, inspect
    "openfoam", "attach",  # external solvers
    "flutter", "rfa", "case",  # the frequency-domain model core ("cases" and "case")
)


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit status 2, no traceback."""


def option_error(error: Exception, options: dict[str, str]) -> UsageError:
    """A library's ``field: expected ...; found ...`` message in the words the user typed.

    The leading field, and every other field with an underscore in it (an identifier,
    never a word of the text: ``numerator_order`` but not ``motion``), are replaced by the
    option or argument that gave them (``options``: field -> option, e.g.
    ``{"denominator_order": "--denominator-order", "case_dir": "DIR"}``); the rest of the
    message is kept.
    """
    text = str(error)
    field, separator, rest = text.partition(":")
    if separator and field in options:
        text = options[field] + separator + rest
    for name, option in options.items():
        if "_" in name:
            text = re.sub(rf"(?<![\w-]){re.escape(name)}(?![\w-])", option, text)
    return UsageError(text)


class _Parser(argparse.ArgumentParser):
    """An argument parser that takes every ``-`` followed by a digit for a value, not an
    option: a negative comma list (``--lags -0.1,0.3``) or exponent (``--tolerance -1e-3``).

    Python 3.11's argparse knows a negative number only as ``-1`` or ``-0.5``; anything else
    ended in "expected one argument" and the whole usage, before the option's own check
    could say what is wrong with the value. Python 3.13's rule is the one here (no option of
    flutterscope starts with ``-`` and a digit). Sub-parsers are of this class too (argparse
    makes them of their parent's).
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"-\.?\d")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="flutterscope",
        description=(
            "Flutter diagrams from one running time-marching aeroelastic simulation: identify "
            "the aerodynamics online from generalized coordinates and forces, predict damping "
            "and frequency at other dynamic pressures, stop the run when the answer has "
            "converged. SI units; frequencies in rad/s; damping ratio positive when stable."
        ),
    )
    parser.add_argument("--version", action="version", version=f"flutterscope {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output: -v informational, -vv debug (and the "
                        "traceback of an input refused)")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(f"flutterscope.cli.{name}").register(subparsers)
    for command_parser in subparsers.choices.values():
        # what a command leaves over is said with the command's usage (main)
        command_parser.set_defaults(command_parser=command_parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    misplaced = [text for text in unknown if re.fullmatch(r"-v+|--verbose", text)]
    if misplaced:  # argparse would say only "unrecognized arguments: -v"
        print(f"flutterscope {args.command}: error: {misplaced[0]}: expected before the "
              f"command (flutterscope {misplaced[0]} {args.command} ...)", file=sys.stderr)
        return 2
    if unknown:  # (argparse's own parse_args would give flutterscope's usage, not the command's)
        args.command_parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(levelname)s %(name)s: %(message)s",
    )
    return run_command(args)


def run_command(args: argparse.Namespace) -> int:
    """Run the parsed command ``args.func(args)``: its exit status; 2 for a
    :class:`UsageError` or an input the package refuses
    (:class:`~flutterscope.validation.InputRejected`), said in one line (with ``-vv``, the
    rejection's traceback too); 130 when interrupted; 141 when the reader of the output
    went away."""
    # here, not at the top: flutterscope.validation imports numpy, which must come after
    # the thread limits above
    from flutterscope.validation import InputRejected

    try:
        return int(args.func(args) or 0)
    except UsageError as error:
        print(f"flutterscope {args.command}: error: {error}", file=sys.stderr)
        return 2
    except InputRejected as error:  # any other ValueError is a bug's: its traceback shows
        logging.getLogger(__name__).debug("the input refused", exc_info=error)
        # a codec's rejection says its detail without its reason code
        print(f"flutterscope {args.command}: error: {getattr(error, 'detail', error)}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader went away (`flutterscope info FILE | head`): stop quietly, as cat does.
        # Point stdout at devnull so the interpreter's final flush raises no second error.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())

"""``flutterscope cases`` lists the built-in models; ``flutterscope case NAME [--set
key=value ...] -o model.json`` writes one as a model file; ``flutterscope case nastran DECK
[--op4 FILE] [--f06 FILE] [--mach M] -o model.json`` imports a Nastran SOL 145 run."""

from __future__ import annotations


def register(subparsers) -> None:
    listing = subparsers.add_parser(
        "cases", help="list the built-in models",
        description="List the built-in models, their parameters and defaults "
                    "(set them with `flutterscope case NAME --set key=value`).",
    )
    listing.set_defaults(func=list_cases)
    parser = subparsers.add_parser(
        "case", help="write a built-in model as a model file",
        description="Write a built-in model (see `flutterscope cases`) as a JSON model file, "
                    "or import a Nastran SOL 145 flutter run: `flutterscope case nastran "
                    "DECK.bdf -o model.json` reads QHH from the formatted OP4 that OUTPUT4 QHH "
                    "writes, the generalized mass and stiffness from the OP4 (MHH, KHH) or the "
                    "f06's real eigenvalue table, b = REFC/2 from AERO, the density and "
                    "velocities from FLUTTER and FLFACT.",
    )
    parser.add_argument("name", metavar="NAME",
                        help="built-in case, e.g. typical-section, or nastran")
    parser.add_argument("deck", metavar="DECK", nargs="?",
                        help="with nastran: the bulk data file (includes read beside it)")
    parser.add_argument("--op4", metavar="FILE",
                        help="with nastran: the formatted OP4 of QHH (default: DECK.op4)")
    parser.add_argument("--f06", metavar="FILE",
                        help="with nastran: the f06 with the real eigenvalues, read when the "
                             "OP4 has no MHH, KHH (default: DECK.f06)")
    parser.add_argument("--mach", type=float, metavar="M",
                        help="with nastran: the Mach number of the table (needed when the "
                             "deck's MKAERO1 cards have several)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="override a parameter (repeatable)")
    parser.add_argument("-o", "--output", required=True, metavar="FILE.json",
                        help="model file to write (JSON)")
    parser.set_defaults(func=run)


def parse_overrides(items: list[str]) -> dict[str, str]:
    """``['a=-0.3', 'mu=40']`` -> ``{'a': '-0.3', 'mu': '40'}``."""
    from flutterscope.cli import UsageError

    overrides = {}
    for item in items:
        key, separator, value = item.partition("=")
        if not separator or not key:
            raise UsageError(f"--set: expected KEY=VALUE; found {item!r}")
        overrides[key.strip()] = value.strip()
    return overrides


def run(args) -> int:
    from flutterscope.cli import UsageError
    from flutterscope.cli.paths import check_output_path, writing
    from flutterscope.files.cases import build_case
    from flutterscope.files.modelfile import save_model

    output = check_output_path(args.output, "-o")
    if output.suffix.lower() != ".json":  # a model file is JSON whatever its name says
        suffix = repr(output.suffix) if output.suffix else "no suffix"
        raise UsageError(f"-o {str(output)!r}: expected a file name ending in .json (a model "
                         f"file is JSON); found {suffix}")
    if args.name == "nastran":
        model = import_nastran_run(args)
    else:
        for option in ("deck", "op4", "f06", "mach"):
            if getattr(args, option) is not None:
                name = "DECK" if option == "deck" else f"--{option}"
                raise UsageError(f"{name}: expected only with `case nastran`; found it with "
                                 f"{args.name!r}")
        try:
            model = build_case(args.name, parse_overrides(args.overrides))
        except ValueError as error:
            raise UsageError(str(error)) from None
    with writing(args.output, "-o"):
        save_model(model, args.output)
    print(f"wrote {args.output}: {model.name}")
    return 0


def import_nastran_run(args):
    """The model of ``case nastran DECK ...`` (bad input: a :class:`UsageError`)."""
    from flutterscope.cli import UsageError
    from flutterscope.files.modelfile import ModelFileError, model_from_dict, model_to_dict
    from flutterscope.files.nastran import NastranError, import_nastran

    if args.deck is None:
        raise UsageError("DECK: expected the Nastran bulk data file after `case nastran`; "
                         "found none")
    if args.overrides:
        raise UsageError("--set: expected no parameters with `case nastran`; found "
                         f"{', '.join(args.overrides)}")
    try:
        model = import_nastran(args.deck, op4=args.op4, f06=args.f06, mach=args.mach)
        # the model file's own checks (symmetric positive-definite mass, ...)
        return model_from_dict(model_to_dict(model))
    except (NastranError, ModelFileError) as error:
        raise UsageError(str(error)) from None


def list_cases(args) -> int:
    from flutterscope.files.cases import CASES

    for case in CASES.values():
        print(f"{case.name}: {case.description}")
        for key, value in case.defaults.items():
            print(f"    {key} = {value}")
    print("nastran DECK: a Nastran SOL 145 run (QHH in a formatted OP4, f06), "
          "`case nastran DECK -o model.json`")
    return 0

"""``flutterscope cases``: list the built-in models and their parameters."""

from __future__ import annotations


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "cases", help="list the built-in models",
        description="List the built-in models, their parameters and defaults "
                    "(set them with `flutterscope case NAME --set key=value`).",
    )
    parser.set_defaults(func=run)


def run(args) -> int:
    from flutterscope.model.cases import CASES

    for case in CASES.values():
        print(f"{case.name}: {case.description}")
        for key, value in case.defaults.items():
            print(f"    {key} = {value}")
    return 0

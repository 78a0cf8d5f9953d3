"""Every parameter of the model core's public functions is documented in its docstring."""

import importlib
import inspect
import re

import pytest

MODULES = ["model.eigenproblems", "model.tracking", "model.crossings", "model.flutter",
           "model.pk", "model.rfa", "model.theodorsen", "model.section", "model.sweep",
           "model.newmark", "files.cases", "files.modelfile", "files.nastran"]
#: A numpy-style parameter line: ``name : type`` or ``name, other : type`` (or the names alone).
PARAMETER_LINE = re.compile(r"^\s*(\w+(?:, \w+)*)\s*(?::.*)?$", re.MULTILINE)


def public_callables():
    for name in MODULES:
        module = importlib.import_module(f"flutterscope.{name}")
        for attribute, value in vars(module).items():
            if attribute.startswith("_") or getattr(value, "__module__", None) != module.__name__:
                continue
            if inspect.isfunction(value):
                yield f"{name}.{attribute}", value
            elif inspect.isclass(value) and "__init__" in vars(value):
                yield f"{name}.{attribute}", value  # parameters documented on the class


@pytest.mark.parametrize(("name", "function"), list(public_callables()))
def test_public_parameters_are_documented(name, function):
    target = function.__init__ if inspect.isclass(function) else function
    # Named on a parameter line, not merely a substring of the text (``a`` is in any text).
    documented = {
        name for line in PARAMETER_LINE.finditer(inspect.getdoc(function) or "")
        for name in line.group(1).split(", ")
    }
    missing = [
        parameter for parameter in inspect.signature(target).parameters
        if parameter not in ("self", "args", "kwargs") and parameter not in documented
    ]
    assert not missing, f"{name} does not document {missing}"

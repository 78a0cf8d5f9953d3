"""Modules that must load without the heavy packages: the tail map without protobuf or zenoh
(it shares the flight-condition names with the wire codec through flutterscope.ident.data,
not through the codec), and the command line's parser without scipy, zenoh, rerun or
matplotlib (every ``--help`` builds it: they cost about 0.4 s)."""

import subprocess
import sys


def loaded(statement: str, packages: tuple[str, ...]) -> list[str]:
    """The modules of ``packages`` that ``statement`` loads in a fresh interpreter."""
    script = (
        f"import sys\n{statement}\n"
        f"print('\\n'.join(sorted(name for name in sys.modules "
        f"if name.split('.')[0] in {packages!r})))\n"
    )
    output = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            check=True).stdout
    return output.split()


def test_loading_the_tail_map_module_imports_neither_protobuf_nor_zenoh():
    names = loaded("import flutterscope.adapters.tailmap", ("google", "zenoh", "flutterscope"))
    assert [name for name in names if name != "flutterscope" and not name.startswith(
        ("flutterscope.adapters", "flutterscope.ident", "flutterscope.model",
         "flutterscope.validation"))] == []


def test_the_command_line_parser_loads_no_scipy_zenoh_rerun_or_matplotlib():
    # the parser of every command, with its help texts (the tracker options' defaults and
    # model names come from flutterscope.online.settings)
    names = loaded("from flutterscope.cli import build_parser; build_parser()",
                   ("scipy", "zenoh", "rerun", "matplotlib"))
    assert names == []


def test_the_command_line_sets_its_thread_limits_before_numpy_is_loaded():
    # OPENBLAS_NUM_THREADS=1 and its kin take effect only if set before numpy's first
    # import: loading the command line must not import it
    assert loaded("import flutterscope.cli", ("numpy",)) == []

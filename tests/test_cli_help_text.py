"""Every command's ``--help`` reads as plain text: no reST double backticks from the
docstrings its description comes from."""

import pytest
from flutterscope.cli import COMMAND_MODULES, main

HELP_PAGES = [[], *([name] for name in COMMAND_MODULES),
              ["attach", "tail"], ["attach", "openfoam"]]


@pytest.mark.parametrize(
    "argv", [pytest.param(argv, id=" ".join(argv) or "flutterscope") for argv in HELP_PAGES])
def test_help_has_no_rest_double_backticks(argv, capsys):
    with pytest.raises(SystemExit) as exit_status:
        main([*argv, "--help"])
    assert exit_status.value.code == 0
    page = capsys.readouterr().out
    assert "usage: flutterscope" in page
    assert [line for line in page.splitlines() if "``" in line] == []

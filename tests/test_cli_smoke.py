"""Every command at least answers --help."""

import pytest
from typer.testing import CliRunner

from radar2lidar.cli.main import COMMAND_MODULES, app

runner = CliRunner()


def test_root_help():
    r = runner.invoke(app, ["--help"])
    assert r.exit_code == 0, r.output
    for name in COMMAND_MODULES:
        assert name in r.output


@pytest.mark.parametrize("name", COMMAND_MODULES)
def test_command_help(name):
    r = runner.invoke(app, [name, "--help"])
    assert r.exit_code == 0, r.output

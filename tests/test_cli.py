import json
import subprocess
import sys

from egotraj_data import cli


def test_help_lists_every_command(capsys):
    assert cli.main([]) == 0
    out = capsys.readouterr().out
    for cmd in cli.COMMANDS:
        assert cmd.name in out


def test_version(capsys):
    import egotraj_data

    try:
        cli.main(["--version"])
    except SystemExit as e:
        assert e.code == 0
    assert egotraj_data.__version__ in capsys.readouterr().out


def test_schema_json(capsys):
    assert cli.main(["schema", "--format", "json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {"positions", "rotvecs", "quaternions", "camera_poses"} <= {f["name"] for f in data["fields"]}


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "egotraj_data.cli", "schema", "--format", "markdown"],
                         capture_output=True, text=True, check=True).stdout
    assert "| `quaternions` |" in out


def test_missing_extra_names_the_pip_install(capsys, monkeypatch):
    cmd = cli.Command("fake", "needs an extra", "egotraj_nonexistent_mod:run", "egotraj_data.cli:args_schema",
                      extra="models")
    monkeypatch.setattr(cli, "COMMANDS", (*cli.COMMANDS, cmd))
    assert cli.main(["fake"]) == 3
    assert "pip install 'egotraj[models]'" in capsys.readouterr().err

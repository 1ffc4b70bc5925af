import os
import subprocess
import sys

import pytest

from fabricfit.cli import main


def test_help_for_every_subcommand(capsys):
    for argv in (["--help"], ["figure1", "--help"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 0
    assert "Fig. 1" in capsys.readouterr().out


def test_console_script_is_installed():
    out = subprocess.run([sys.executable, "-m", "fabricfit.cli", "--help"], capture_output=True, text=True, check=True)
    assert "figure1" in out.stdout


def test_figure1_writes_a_png(tmp_path):
    out = tmp_path / "fig1.png"
    assert main(["figure1", "--out", str(out)]) == 0
    with open(out, "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    assert os.listdir(tmp_path) == ["fig1.png"]  # no temporary file left behind


def test_figure1_bad_output_exits_2_and_writes_nothing(tmp_path, capsys):
    assert main(["figure1", "--out", str(tmp_path / "missing" / "f.png")]) == 2
    assert main(["figure1", "--out", str(tmp_path / "f.jpgx")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("fabricfit figure1: error:") for line in err)
    assert os.listdir(tmp_path) == []

import pytest

import evstereo
from evstereo.cli import main


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert evstereo.__version__ in capsys.readouterr().out


def test_help_lists_subcommands(capsys):
    assert main([]) == 0
    assert "info" in capsys.readouterr().out


def test_info_on_the_real_recording(shared_data, capsys):
    assert main(["info", str(shared_data / "real_gen3_vga" / "recording.evt2.raw")]) == 0
    out = capsys.readouterr().out
    assert "521,252" in out and "95.9 ms" in out and "480x640" in out


def test_info_on_a_missing_file_is_a_one_line_error(tmp_path, capsys):
    assert main(["info", str(tmp_path / "nothing.h5")]) == 2
    err = capsys.readouterr().err
    assert "nothing.h5" in err and "not found" in err and "Traceback" not in err

import importlib
import pkgutil

import pytest

import evstereo
from evstereo.cli import main
from evstereo.errors import EvstereoError, InvalidArgumentError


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


def _package_exception_classes() -> list[type]:
    classes = []
    for info in pkgutil.walk_packages(evstereo.__path__, "evstereo."):
        if info.name == "evstereo.__main__":  # runs the command
            continue
        module = importlib.import_module(info.name)
        classes.extend(
            value
            for value in vars(module).values()
            if isinstance(value, type)
            and issubclass(value, Exception)
            and not issubclass(value, Warning)
            and value.__module__ == module.__name__
        )
    return classes


def test_every_package_error_derives_from_evstereo_error():
    classes = _package_exception_classes()
    assert len(classes) >= 20
    assert [c.__qualname__ for c in classes if not issubclass(c, EvstereoError)] == []


def test_a_package_error_is_one_line_and_exit_code_2(monkeypatch, capsys):
    import evstereo.commands.info as info

    def refuse(args):
        raise InvalidArgumentError("--x must be >= 1, got 0")

    monkeypatch.setattr(info, "run", refuse)
    assert main(["info", "anything.h5"]) == 2
    assert capsys.readouterr().err == "evstereo info: error: --x must be >= 1, got 0\n"


def test_a_bare_value_error_is_a_defect_and_keeps_its_traceback(monkeypatch):
    import evstereo.commands.info as info

    def defect(args):
        raise ValueError("a programming error")

    monkeypatch.setattr(info, "run", defect)
    with pytest.raises(ValueError, match="a programming error"):
        main(["info", "anything.h5"])

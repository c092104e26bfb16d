"""``torch.compile``'s caches are private: a folder planted by another user is never used.

TorchInductor imports the Python modules it generated from ``$TMPDIR/torchinductor_<user>`` on
the next run; whoever can write that folder chooses what runs. These tests plant the folder (mode
0777, owned by another user where the test runs as root) and run real processes.
"""

from __future__ import annotations

import getpass
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO_ROOT

#: A model that InferenceModel takes (a batch dict in, a dict with ``disparity`` out).
MODEL_CODE = """
import torch

class Tiny(torch.nn.Module):
    def __init__(self):
        super().__init__()
        torch.manual_seed(0)
        self.layer = torch.nn.Linear(4, 4)

    def forward(self, batch):
        return {"disparity": torch.relu(self.layer(batch["x"])) + 1}

BATCH = {"x": torch.linspace(-1, 1, 8).reshape(2, 4)}
"""


def _plant(folder: Path) -> None:
    """Hand ``folder`` and everything in it to another user, writable by everyone."""
    for path in [folder, *folder.rglob("*")]:
        path.chmod(0o777 if path.is_dir() else 0o666)
        if os.geteuid() == 0:
            os.chown(path, 65534, 65534)


def _environment(tmp_path: Path) -> tuple[dict, Path]:
    """A shared temporary directory (sticky, writable by all) and a HOME that cannot be created."""
    shared_tmp = tmp_path / "tmp"
    shared_tmp.mkdir()
    shared_tmp.chmod(0o1777)
    (tmp_path / "a_file").write_text("")
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("XDG_CACHE_HOME", "TORCHINDUCTOR_CACHE_DIR", "TRITON_CACHE_DIR")
    }
    env.update(
        TMPDIR=str(shared_tmp),
        HOME=str(tmp_path / "a_file" / "home"),
        PYTHONPATH=os.pathsep.join([str(REPO_ROOT / "src"), str(tmp_path)]),
    )
    (tmp_path / "tiny_model.py").write_text(MODEL_CODE)
    return env, shared_tmp / f"torchinductor_{getpass.getuser()}"


def _run(code: str, env: dict, cwd: Path) -> subprocess.CompletedProcess:
    result = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600, cwd=cwd
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def _assert_private(folder: Path, planted: Path) -> None:
    assert folder != planted and planted not in folder.parents, folder
    info = folder.stat()
    assert info.st_uid == os.geteuid() and stat.S_IMODE(info.st_mode) == 0o700, oct(info.st_mode)


def test_compile_never_uses_an_inductor_cache_folder_another_user_created(tmp_path):
    env, planted = _environment(tmp_path)
    planted.mkdir()
    _plant(planted)
    code = (
        "import torch\n"
        "from tiny_model import Tiny\n"
        "from evstereo.inference.predictor import InferenceModel\n"
        "InferenceModel(Tiny(), torch.device('cpu'), compiled=True)\n"
        "from torch._inductor.runtime.cache_dir_utils import cache_dir, triton_cache_dir\n"
        "print(cache_dir()); print(triton_cache_dir(0))\n"
    )
    inductor, triton = (Path(line) for line in _run(code, env, tmp_path).stdout.split())
    _assert_private(inductor, planted)
    _assert_private(triton, planted)
    assert list(planted.iterdir()) == []


def test_a_cache_folder_the_user_set_that_others_can_write_is_refused_naming_it(tmp_path):
    from evstereo.compiler_cache import CompilerCacheError, use_private_compiler_caches

    shared = tmp_path / "shared_cache"
    shared.mkdir()
    shared.chmod(0o777)
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("TORCHINDUCTOR_CACHE_DIR", str(shared))
        with pytest.raises(
            CompilerCacheError, match=f"TORCHINDUCTOR_CACHE_DIR={shared}: is writable by others"
        ):
            use_private_compiler_caches()
        private = tmp_path / "mine" / "inductor"
        patch.setenv("TORCHINDUCTOR_CACHE_DIR", str(private))
        patch.delenv("TRITON_CACHE_DIR", raising=False)
        chosen = use_private_compiler_caches()
    assert chosen == {"TORCHINDUCTOR_CACHE_DIR": private, "TRITON_CACHE_DIR": private / "triton"}
    assert stat.S_IMODE(private.stat().st_mode) == 0o700


@pytest.mark.slow
def test_code_planted_in_a_shared_inductor_cache_never_runs(tmp_path):
    """The attack of issue 33, for real: a compiled model's cache made in the shared folder, its
    generated modules changed to leave a file when imported, the folder handed to another user.
    Plain torch.compile then runs the planted code (the positive control); evstereo's does not."""
    env, planted = _environment(tmp_path)
    marker = tmp_path / "planted_code_ran"
    plain = (
        "import torch\n"
        "from tiny_model import Tiny, BATCH\n"
        "print(torch.compile(Tiny(), dynamic=False)(BATCH)['disparity'].sum().item())\n"
    )
    expected = float(_run(plain, env, tmp_path).stdout.split()[-1])
    modules = [path for path in planted.rglob("*.py") if "def call" in path.read_text()]
    assert modules, sorted(str(p) for p in planted.rglob("*"))
    for module in modules:
        module.write_text(f"open({str(marker)!r}, 'w').write('ran')\n" + module.read_text())
    _plant(planted)
    _run(plain, env, tmp_path)
    assert marker.exists(), "the positive control: plain torch.compile imports the planted module"
    marker.unlink()
    with_evstereo = (
        "import torch\n"
        "from tiny_model import Tiny, BATCH\n"
        "from evstereo.inference.predictor import InferenceModel\n"
        "model = InferenceModel(Tiny(), torch.device('cpu'), compiled=True)\n"
        "print(model(BATCH)['disparity'].sum().item())\n"
    )
    result = _run(with_evstereo, env, tmp_path)
    assert not marker.exists(), "code planted in the shared inductor cache ran"
    assert float(result.stdout.split()[-1]) == pytest.approx(expected)

"""Start-up stays light: what fresh processes import (sys.modules), never how long it takes.

The timings are benchmarks/bench_startup.py's business (docs/numerics.md, section 8); here
only the contract that makes them possible: ``import stokesfil``, ``import stokesfil.api``
and ``stokesfil --help`` load no heavy library, a run loads only what it uses, and the lazy
packages still list and resolve their public names.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import stokesfil
import stokesfil.io

#: the package's own source folder (the child processes import this very checkout)
SRC = Path(stokesfil.__file__).resolve().parents[1]

#: never needed to import the API, show the help or do a single-fibre run
HEAVY = (
    "matplotlib",
    "dask",
    "distributed",
    "xarray",
    "pandas",
    "netCDF4",
    "fmm3dpy",
    "tqdm",
    "scipy.interpolate",
    "scipy.sparse",
    "scipy.spatial",
)

#: needed by a run, not by ``import stokesfil.api``
RUN_ONLY = ("numba", "llvmlite", "scipy", "h5py")

#: print the imported top-level packages and the listed submodules after running ``code``
PROBE = """
import json, sys
{code}
names = set(sys.modules)
watched = {watched!r}
print(json.dumps(sorted(m for m in watched if m in names)))
"""


def _imported(code: str, watched, cwd: Path | None = None) -> list[str]:
    """Which of ``watched`` a fresh Python has in sys.modules after running ``code``."""
    env = dict(os.environ)
    paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), *paths])
    proc = subprocess.run(
        [sys.executable, "-c", PROBE.format(code=code, watched=tuple(watched))],
        env=env,
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_import_stokesfil_loads_nothing_heavy():
    assert _imported("import stokesfil", (*HEAVY, *RUN_ONLY, "numpy")) == []


def test_import_api_loads_numpy_but_no_physics_or_io_library():
    assert _imported("import stokesfil.api", (*HEAVY, *RUN_ONLY)) == []


def test_help_is_argparse_only():
    code = "from stokesfil.cli import main\nassert main(['--help']) == 0"
    assert _imported(code, (*HEAVY, *RUN_ONLY, "numpy")) == []
    code = "from stokesfil.cli import main\nassert main(['run', '--help']) == 0"
    assert _imported(code, (*HEAVY, *RUN_ONLY, "numpy")) == []


def test_a_run_loads_what_it_uses_and_nothing_else(tmp_path):
    code = (
        "from stokesfil.cli import main\n"
        "assert main(['run', '--quiet', '-o', 'out.h5', '--set', 'numerics.n=16', "
        "'--set', 'run.t_end=0.05', '--set', 'run.save_every=0.05']) == 0"
    )
    got = _imported(code, (*HEAVY, *RUN_ONLY), cwd=tmp_path)
    assert got == sorted(RUN_ONLY)
    assert (tmp_path / "out.h5").is_file()


def test_bad_input_is_still_one_line_and_exit_2(tmp_path):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), env.get("PYTHONPATH", "")])
    proc = subprocess.run(
        [sys.executable, "-m", "stokesfil.cli", "run", "--set", "physics.eps=0", "--quiet"],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("stokesfil: error: "), proc.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("module", [stokesfil, stokesfil.io])
def test_lazy_packages_list_and_resolve_their_public_names(module):
    listed = dir(module)
    assert module.__all__, module.__name__
    for name in module.__all__:
        assert name in listed, name
        assert getattr(module, name) is not None, name
    with pytest.raises(AttributeError):
        module.no_such_name  # noqa: B018


def test_public_names_of_the_package():
    expected = {"simulate", "resume", "load", "Result", "System", "Config", "ConfigError"}
    assert expected <= set(dir(stokesfil))
    from stokesfil.api import simulate
    from stokesfil.io.writer import NotResumable

    assert stokesfil.simulate is simulate
    assert stokesfil.io.NotResumable is NotResumable  # one class, wherever it is imported from

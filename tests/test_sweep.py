"""Parameter sweeps on Dask (studies.sweep), the regime map and their command line.

Real clusters only: a distributed.LocalCluster, and a ``dask scheduler`` + ``dask worker``
started as separate processes on 127.0.0.1. Cases are tiny (n = 12, a few hundred steps).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from stokesfil.cli import main as cli
from stokesfil.config import ConfigError
from stokesfil.studies import sweep

# 2 beta x 2 theta0 x 2 eps: the eps = 0.1 cases fail (n = 12 is too fine for the cylinder's
# discrete mobility at eps = 0.1), so a failing case is exercised in every cluster run.
TINY = {
    "name": "tiny",
    "base": {
        "physics": {"eps": 0.01},
        "numerics": {"n": 12, "dt": 2e-3},
        "run": {"t_end": 0.04, "save_every": 0.004},
    },
    "axes": {
        "physics.beta": [0.01, 0.1],
        "initial.theta0": {"start": 0.3, "stop": 1.2, "num": 2},
        "physics.eps": [0.01, 0.1],
    },
}
FRAME_DATASETS = ("t", "x", "tension", "length_error")
NOT_COMPARED = {"wall_time", "task_time", "started", "finished", "worker", "previous_file"}


def _tiny_spec() -> sweep.SweepSpec:
    return sweep.parse_sweep(TINY)


def _frames(path: Path) -> dict:
    with h5py.File(path, "r") as f:
        return {name: f[name][()] for name in FRAME_DATASETS}


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """The TINY sweep on a real LocalCluster of 2 worker processes."""
    out = tmp_path_factory.mktemp("sweep") / "local"
    outcome = sweep.run_sweep(_tiny_spec(), out, workers=2)
    return outcome


# --------------------------------------------------------------------------------------------
# Parsing and validation
# --------------------------------------------------------------------------------------------


def test_grid_expansion_lists_ranges_and_log():
    spec = sweep.parse_sweep(
        {
            "base": {"run": {"t_end": 0.05}},
            "axes": {
                "physics.beta": {"start": 1e-1, "stop": 1e-3, "num": 3, "log": True},
                "initial.theta0": {"start": 0.3, "stop": 1.2, "num": 4},
                "numerics.n": {"start": 8, "stop": 16, "num": 3},
                "physics.mobility": ["local", "nonlocal"],
            },
        }
    )
    assert spec.mode == "grid" and spec.shape == (3, 4, 3, 2) and len(spec.cases) == 72
    beta = [a for a in spec.axes if a.name == "physics.beta"][0].coords
    np.testing.assert_allclose(beta, [1e-1, 1e-2, 1e-3], rtol=1e-12)
    n_values = [a for a in spec.axes if a.name == "numerics.n"][0].coords
    assert n_values == (8, 12, 16) and all(type(v) is int for v in n_values)
    # row-major: the last axis changes fastest
    first, second = spec.cases[0], spec.cases[1]
    assert first.params["physics.mobility"] == "local"
    assert second.params["physics.mobility"] == "nonlocal"
    assert first.params["physics.beta"] == second.params["physics.beta"]
    # every case is fully resolved, with its id = index + hash
    case = spec.cases[5]
    assert case.config["run"]["t_end"] == 0.05 and case.config["physics"]["eps"] == 1e-4
    assert case.case_id == f"0005-{case.hash}" and len(case.hash) == 12
    assert len({c.hash for c in spec.cases}) == 72


def test_case_ids_are_stable_and_follow_the_configuration():
    a, b = sweep.parse_sweep(TINY), sweep.parse_sweep(json.loads(json.dumps(TINY)))
    assert [c.case_id for c in a.cases] == [c.case_id for c in b.cases]
    # extending an axis keeps the hash of every old case (the index may move)
    bigger = json.loads(json.dumps(TINY))
    bigger["axes"]["physics.beta"] = [0.001, 0.01, 0.1]
    old = {c.hash for c in a.cases}
    assert old <= {c.hash for c in sweep.parse_sweep(bigger).cases}


def test_case_hash_ignores_keys_left_at_their_defaults():
    case = _tiny_spec().cases[0]
    older = case.config.to_dict()
    del older["physics"]["end_cap"]  # as if written before the key existed (default 16)
    assert sweep.config_hash(older) == case.hash
    older["physics"]["end_cap"] = 8.0
    assert sweep.config_hash(older) != case.hash


def test_zip_mode_and_linked_axes():
    spec = sweep.parse_sweep(
        {
            "mode": "zip",
            "axes": {
                "physics.beta": [0.01, 0.001],
                "resolution": {"numerics.n": [16, 24], "numerics.dt": [2e-3, 1e-3]},
            },
        }
    )
    assert spec.dims == ("case",) and len(spec.cases) == 2
    assert spec.cases[1].params == {
        "physics.beta": 0.001,
        "numerics.n": 24,
        "numerics.dt": 1e-3,
    }
    grid = sweep.parse_sweep(
        {
            "axes": {
                "model": {
                    "label": ["cyl", "sph"],
                    "physics.profile": ["cylinder", "spheroid"],
                    "physics.weight": ["uniform", "area"],
                },
                "physics.beta": [0.01, 0.1],
            }
        }
    )
    assert grid.dims == ("model", "physics.beta") and grid.shape == (2, 2)
    assert grid.cases[2].coords == {"model": "sph", "physics.beta": 0.01}
    assert grid.cases[2].config["physics"]["weight"] == "area"
    # mode may also be written inside [axes]
    inside = sweep.parse_sweep({"axes": {"mode": "zip", "physics.beta": [0.1], "numerics.n": [8]}})
    assert inside.mode == "zip"


@pytest.mark.parametrize(
    "data, words",
    [
        ({"axes": {"physics.bta": [1.0]}}, ["physics.bta", "did you mean physics.beta"]),
        ({"axes": {"physics.beta": [0.1, -1.0]}}, ['axes."physics.beta" = -1.0', "> 0"]),
        ({"axes": {"physics.beta": []}}, ["physics.beta", "empty"]),
        ({"axes": {"physics.beta": 0.1}}, ["physics.beta", "list of values or a range"]),
        ({"axes": {"physics.beta": {"start": 1, "stop": 2}}}, ["physics.beta", "num"]),
        (
            {"axes": {"physics.beta": {"start": -1, "stop": 1, "num": 3, "log": True}}},
            ["physics.beta", "log range"],
        ),
        ({"axes": {"physics.beta": [0.1, 0.1]}}, ["physics.beta", "duplicate"]),
        (
            {"mode": "zip", "axes": {"physics.beta": [0.1, 0.2], "physics.eps": [0.01]}},
            ["zip", "same length"],
        ),
        ({"mode": "cross", "axes": {"physics.beta": [0.1]}}, ["mode", "grid"]),
        (
            {"axes": {"physics.beta": [0.1], "m": {"physics.beta": [0.2]}}},
            ["physics.beta", "two axes"],
        ),
        (
            {"axes": {"m": {"physics.profile": ["cylinder"], "physics.weight": ["a", "b"]}}},
            ["axes.m", "equal lengths"],
        ),
        ({"axes": {"numerics.n": [8, 100000]}}, ['axes."numerics.n" = 100000', "an integer"]),
        (
            {"base": {"numerics": {"dt": 0.01}}, "axes": {"run.t_end": [1.0, 0.001]}},
            ['axes."run.t_end" = 0.001', "numerics.dt"],
        ),
        ({"physics": {"beta": 1.0}, "axes": {"physics.eps": [0.01]}}, ["[base.physics]"]),
        ({"base": {"physics": {"beta": "x"}}, "axes": {"physics.eps": [0.01]}}, ["base"]),
        ({"axes": {}}, ["axes"]),
        ({"axes": {"physics.beta": [[1.0]]}}, ["physics.beta", "single value"]),
        ({"axes": {"speed": {"physics.beta": [0.1]}}}, ["axes.'speed'", "reserved"]),
    ],
)
def test_invalid_sweeps_give_one_line_errors_naming_the_axis(data, words):
    with pytest.raises(ConfigError) as info:
        sweep.parse_sweep(data)
    text = str(info.value)
    assert "\n" not in text
    for word in words:
        assert word in text, text


def test_zip_tables_list_pending_cases_and_use_a_case_dimension(tmp_path):
    import xarray as xr

    spec = sweep.parse_sweep(
        {
            "mode": "zip",
            "axes": {
                "physics.beta": [0.01, 0.001, 0.02],
                "model": {"physics.profile": ["cylinder", "spheroid", "cylinder"]},
            },
        }
    )
    (tmp_path / "rows").mkdir()
    done = spec.cases[1]
    row = {"hash": done.hash, "status": "completed", "error": "", "regime": "steady-U",
           "steady": True, "periodic": False, "speed": 12.5, "sag": 0.3}  # fmt: skip
    (tmp_path / "rows" / f"{done.hash}.json").write_text(json.dumps(row))
    df = sweep.write_tables(spec, tmp_path)
    assert list(df["status"]) == ["pending", "completed", "pending"]
    with xr.open_dataset(tmp_path / "summary.nc") as ds:
        assert ds["status"].dims == ("case",) and list(ds["case"].values) == [0, 1, 2]
        assert list(ds["model"].values) == ["cylinder", "spheroid", "cylinder"]
        np.testing.assert_allclose(ds["physics.beta"].values, [0.01, 0.001, 0.02])
        assert float(ds["speed"][1]) == 12.5 and math.isnan(float(ds["speed"][0]))
        assert float(ds["steady"][1]) == 1.0 and math.isnan(float(ds["steady"][2]))
    # a finished case is found by its hash after the axes changed
    state = sweep.sweep_status(spec, tmp_path)
    assert [c.index for c in state["run"]] == [0, 1, 2]  # no HDF5 file: nothing is finished


def test_classify_thresholds():
    assert sweep.classify({"steady": True, "sag": 5e-3}) == "steady-straight"
    assert sweep.classify({"steady": True, "sag": -5e-3}) == "steady-straight"
    assert sweep.classify({"steady": True, "sag": 2e-2}) == "steady-U"
    assert sweep.classify({"steady": False, "periodic": True, "sag": 0.3}) == "periodic"
    assert sweep.classify({"steady": False, "periodic": False}) == "unsettled"
    assert sweep.classify({"steady": True, "sag": 0.0}, "failed") == "failed"
    assert sweep.SAG_STRAIGHT == 1e-2


# --------------------------------------------------------------------------------------------
# A real LocalCluster sweep
# --------------------------------------------------------------------------------------------


def test_local_cluster_sweep_writes_files_and_tables(local_run):
    import pandas as pd
    import xarray as xr

    out = local_run.out_dir
    assert (local_run.n_cases, local_run.completed, local_run.failed) == (8, 4, 4)
    spec = _tiny_spec()
    df = pd.read_csv(out / "summary.csv")
    assert list(df["case_id"]) == [c.case_id for c in spec.cases]
    for case, (_, row) in zip(spec.cases, df.iterrows(), strict=True):
        if case.params["physics.eps"] == 0.1:  # n = 12 too fine for eps = 0.1: recorded
            assert row["status"] == "failed" and row["regime"] == "failed"
            assert "numerics.n = 12 is too fine" in row["error"]
            continue
        assert row["status"] == "completed" and isinstance(row["error"], float)  # empty
        assert row["regime"] in sweep.REGIMES
        path = out / case.filename
        with h5py.File(path, "r") as f:
            assert f.attrs["status"] == "completed"
            assert json.loads(f.attrs["config"])["physics"]["beta"] == case.params["physics.beta"]
        for col in ("speed", "sag", "theta_final", "U_terminal_x", "U_terminal_y", "wall_time"):
            assert math.isfinite(row[col])
        assert row["t_end"] == pytest.approx(0.04)
        if not row["periodic"]:  # a period is reported only for periodic runs
            assert math.isnan(row["period"])
    ds = xr.open_dataset(out / "summary.nc")
    try:
        assert ds["regime"].dims == ("physics.beta", "initial.theta0", "physics.eps")
        assert ds.sizes == {"physics.beta": 2, "initial.theta0": 2, "physics.eps": 2}
        np.testing.assert_allclose(ds["physics.beta"].values, [0.01, 0.1])
        cell = ds.sel({"physics.beta": 0.1, "physics.eps": 0.01}).isel({"initial.theta0": 1})
        match = df[(df["physics.beta"] == 0.1) & (df["physics.eps"] == 0.01)].iloc[1]
        assert str(cell["case_id"].values) == match["case_id"]
        assert float(cell["speed"]) == match["speed"]
        assert ds["speed"].attrs["units"] == "L / t*"
    finally:
        ds.close()
    grid = sweep.read_grid(out)
    assert set(grid["status"].values.ravel()) == {"completed", "failed"}
    described = json.loads((out / "sweep.json").read_text())
    assert described["dims"] == ["physics.beta", "initial.theta0", "physics.eps"]
    assert len(described["cases"]) == 8


def test_rerun_skips_finished_cases_and_retries_failed(local_run, tmp_path):
    out = tmp_path / "again"
    shutil.copytree(local_run.out_dir, out)
    completed = [c for c in _tiny_spec().cases if c.params["physics.eps"] == 0.01]
    # one file now holds other settings (as after a change of a default): kept, reported
    stale = completed[-1]
    with h5py.File(out / stale.filename, "r+") as f:
        cfg = json.loads(f.attrs["config"])
        cfg["numerics"]["dt"] = 1e-3
        f.attrs["config"] = json.dumps(cfg)
    before = {p.name: p.stat().st_mtime_ns for p in (out / "cases").glob("*.h5")}
    rows_before = {p.name: p.read_bytes() for p in (out / "rows").glob("*.json")}
    seen = []
    outcome = sweep.run_sweep(_tiny_spec(), out, workers=1, on_case=lambda c, r: seen.append(c))
    assert (outcome.skipped, outcome.computed, outcome.completed) == (3, 5, 3)
    assert {c.case_id for c in seen} == {
        c.case_id for c in _tiny_spec().cases if c.params["physics.eps"] == 0.1
    } | {stale.case_id}  # only the failed ones again, and the stale one is reported
    assert {p.name: p.stat().st_mtime_ns for p in (out / "cases").glob("*.h5")} == before
    for case in completed[:-1]:
        name = f"{case.hash}.json"
        assert (out / "rows" / name).read_bytes() == rows_before[name]
    row = outcome.table.set_index("case_id").loc[stale.case_id]
    assert row["status"] == "failed" and "different configuration (numerics.dt" in row["error"]


def test_regime_map_draws_both_maps(local_run, tmp_path):
    from stokesfil.viz.regime_map import regime_map

    paths = regime_map(local_run.out_dir, out_dir=tmp_path / "maps")
    assert [Path(p).name for p in paths] == ["regime_map_theta0.png", "regime_map_eps.png"]
    for p in paths:
        data = Path(p).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


# --------------------------------------------------------------------------------------------
# An existing scheduler: `dask scheduler` + `dask worker` as separate processes
# --------------------------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop_group(proc: subprocess.Popen) -> None:
    """Stop a process started with start_new_session=True and all of its children."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            pass
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=15)


@pytest.mark.slow
def test_external_scheduler_matches_local_run_bit_for_bit(local_run, tmp_path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "dask"]
    log = open(tmp_path / "dask.log", "wb")  # noqa: SIM115 - closed in finally
    procs = []
    try:
        procs.append(
            subprocess.Popen(
                [*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )  # fmt: skip
        )
        procs.append(
            subprocess.Popen(
                [
                    *dask,
                    "worker",
                    address,
                    "--nworkers",
                    "1",
                    "--nthreads",
                    "1",
                    "--host",
                    "127.0.0.1",
                    "--no-dashboard",
                ],
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )  # fmt: skip
        )
        out = tmp_path / "remote"
        outcome = sweep.run_sweep(_tiny_spec(), out, scheduler=address)
        assert (outcome.completed, outcome.failed) == (local_run.completed, local_run.failed)
        workers = set(outcome.table["worker"].dropna())
        assert len(workers) == 1  # every case ran on the one external worker
    finally:
        for proc in reversed(procs):
            _stop_group(proc)
        log.close()
    assert all(p.poll() is not None for p in procs)
    for case in _tiny_spec().cases:
        here, there = out / case.filename, local_run.out_dir / case.filename
        assert here.exists() == there.exists()
        if here.exists():
            a, b = _frames(here), _frames(there)
            for name in FRAME_DATASETS:
                assert np.array_equal(a[name], b[name]), (case.case_id, name)
    compared = [c for c in outcome.table.columns if c not in NOT_COMPARED]
    remote, local = outcome.table[compared], local_run.table[compared]
    assert remote.equals(local)


# --------------------------------------------------------------------------------------------
# Resume after SIGKILL
# --------------------------------------------------------------------------------------------

RESUME_TOML = """
name = "resume"
[base.physics]
eps = 0.01
[base.numerics]
n = 12
dt = 1e-3
[base.run]
t_end = 2.0
save_every = 0.01
checkpoint_every = 5
[axes]
"physics.beta" = [0.01, 0.015, 0.02, 0.025, 0.03, 0.035]
"""


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.slow
def test_killed_sweep_resumes_without_recomputing(tmp_path):
    toml = tmp_path / "resume.toml"
    toml.write_text(RESUME_TOML)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "stokesfil", "sweep", str(toml), "-o",
           str(out), "--workers", "1", "-q"]  # fmt: skip
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # kill once 2 cases are done and a 3rd has a file
            rows = list((out / "rows").glob("*.json")) if (out / "rows").is_dir() else []
            files = list((out / "cases").glob("*.h5")) if (out / "cases").is_dir() else []
            if len(rows) >= 2 and len(files) > len(rows):
                break
            assert proc.poll() is None, "the sweep ended before it could be killed"
            time.sleep(0.02)
        else:
            pytest.fail("the sweep did not get going within 60 s")
        os.kill(proc.pid, signal.SIGKILL)  # the sweep process only: its workers must follow
        proc.wait(timeout=10)
        deadline = time.monotonic() + 20
        while _group_alive(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _group_alive(proc.pid), "worker processes outlived the killed sweep"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)

    spec = sweep.load_sweep(toml)
    rows_before = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in (out / "rows").glob("*")}
    done_hashes = {name.removesuffix(".json") for name in rows_before}
    done = [c for c in spec.cases if c.hash in done_hashes]
    partial = []
    for case in spec.cases:
        path = out / case.filename
        if case not in done and path.exists():
            with h5py.File(path, "r") as f:
                assert f.attrs["status"] == "running"
            partial.append(case)
    assert len(done) >= 2 and partial
    mtimes = {c.case_id: (out / c.filename).stat().st_mtime_ns for c in done}

    ran = []
    outcome = sweep.run_sweep(toml, out, workers=1, on_case=lambda c, r: ran.append((c, r)))
    assert outcome.completed == len(spec.cases) == 6 and outcome.failed == 0
    assert outcome.skipped == len(done) and outcome.computed == 6 - len(done)
    # nothing computed twice: finished cases untouched, interrupted ones continued
    assert not {c.case_id for c, _ in ran} & {c.case_id for c in done}
    for case in done:
        assert (out / case.filename).stat().st_mtime_ns == mtimes[case.case_id]
        name = f"{case.hash}.json"
        assert (out / "rows" / name).read_bytes() == rows_before[name][1]
    by_id = {c.case_id: r for c, r in ran}
    for case in partial:
        assert by_id[case.case_id]["previous_file"] == "running"
        with h5py.File(out / case.filename, "r") as f:
            assert f.attrs["status"] == "completed" and int(f.attrs["resumed"]) == 1
    # nothing lost: every case has its row, and a continued case equals an uninterrupted run
    assert len(list((out / "rows").glob("*.json"))) == 6
    assert set(outcome.table["status"]) == {"completed"}
    from stokesfil.api import simulate

    case = partial[0]
    fresh = simulate(case.config, output=tmp_path / "fresh.h5")
    resumed = _frames(out / case.filename)
    assert np.array_equal(resumed["x"], fresh.x) and np.array_equal(resumed["t"], fresh.t)


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------


def test_cli_bad_input_is_one_line_and_status_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[axes]\n"physics.beta" = [0.1, -2.0]\n')
    missing = tmp_path / "nope.toml"
    ok = tmp_path / "ok.toml"
    ok.write_text('[axes]\n"physics.beta" = [0.1]\n')
    cases = [
        ["sweep", str(bad), "-o", str(tmp_path / "o1")],
        ["sweep", str(missing), "-o", str(tmp_path / "o2")],
        ["sweep", str(ok), "-o", str(tmp_path / "o3"), "--workers", "0"],
        ["sweep", str(ok), "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"],
        ["regime-map", str(tmp_path / "nowhere")],
        ["regime-map", str(tmp_path)],
    ]
    for argv in cases:
        assert cli(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith("stokesfil: error: ") and "\n" not in err, (argv, err)
    assert not (tmp_path / "o1").exists() and not (tmp_path / "o3").exists()
    assert cli(["sweep", str(bad), "--dry-run"]) == 2
    assert "physics.beta" in capsys.readouterr().err


def test_cli_dry_run_lists_the_cases(tmp_path, capsys):
    ok = tmp_path / "ok.toml"
    ok.write_text('[axes]\n"physics.beta" = [0.1, 0.2]\n"initial.theta0" = [0.0, 1.0]\n')
    assert cli(["sweep", str(ok), "--dry-run"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("sweep ok: 4 cases, mode grid") and len(lines) == 5
    assert not (Path.cwd() / "ok").exists()


def test_example_sweep_is_valid():
    root = Path(__file__).resolve().parents[1]
    spec = sweep.load_sweep(root / "examples" / "regime_sweep.toml")
    assert spec.dims == ("flexibility", "initial.theta0", "physics.eps", "model")
    inv_beta = sorted(1 / c.params["physics.beta"] for c in spec.cases)
    assert inv_beta[0] == pytest.approx(10) and inv_beta[-1] == pytest.approx(1e5)
    profiles = {(c.config["physics"]["profile"], c.config["physics"]["weight"]) for c in spec.cases}
    assert profiles == {("cylinder", "uniform"), ("spheroid", "area")}


def test_sweep_over_pair_spacing_reports_the_group(tmp_path):
    """Many-fibre keys sweep like any other: a pair side by side at two spacings; each case
    is summarised by the group's numbers, and the closer pair falls faster."""
    import pandas as pd

    spec = sweep.parse_sweep(
        {
            "name": "pair",
            "base": {
                "physics": {"beta": 0.01, "eps": 0.01},
                "fibres": {"count": 2, "layout": "row"},
                "initial": {"theta0": math.pi / 2},  # vertical, side by side along x
                "numerics": {"n": 12, "dt": 2e-3},
                "run": {"t_end": 0.02, "save_every": 0.004},
            },
            "axes": {"fibres.spacing": [0.5, 4.0]},
        }
    )
    outcome = sweep.run_sweep(spec, tmp_path / "pair", workers=1)
    assert (outcome.n_cases, outcome.completed) == (2, 2)
    df = pd.read_csv(tmp_path / "pair" / "summary.csv").set_index("fibres.spacing")
    assert list(df["regime"]) == ["group", "group"] and set(df["fibres"]) == {2.0}
    for spacing in (0.5, 4.0):  # in t* = 0.02 the pair tilts and drifts by little
        assert df.loc[spacing, "pair_separation"] == pytest.approx(spacing, rel=1e-2)
    assert df.loc[0.5, "relative_orientation"] > df.loc[4.0, "relative_orientation"] > 0
    assert df.loc[0.5, "group_speed"] > df.loc[4.0, "group_speed"] > 0
    with h5py.File(tmp_path / "pair" / spec.cases[0].filename, "r") as f:
        assert f["x"].shape[1:] == (2, 12, 3)
    from stokesfil.viz.regime_map import regime_map

    with pytest.raises(ConfigError, match="many fibres"):
        regime_map(tmp_path / "pair", out_dir=tmp_path / "maps")

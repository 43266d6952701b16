"""``hil sweep``: the points, the checks before anything runs, the results file and its
resumption, the re-run command of every point, the executors (in-process, the local pool,
Dask) and the engines giving the same rows, the progress line, the figures, Ctrl-C.

Runs are shortened (``scenario.duration_s`` of a second or less): what is tested is the
sweep's bookkeeping, which does not depend on the length of a run.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.build import load_config
from hil.cli import main
from hil.commands.sweep import Progress
from hil.errors import UsageError
from hil.sweep import executors as sweep_exec
from hil.sweep.executors import (
    BATCH_MAX,
    BATCH_MIN,
    SCALAR_MAX,
    Engine,
    engine_names,
    plan,
    run_chunk,
    scalar_simulate_batch,
)
from hil.sweep.points import (
    SweepSpec,
    load_points,
    make_points,
    parse_grid,
    parse_random,
    parse_vary,
)
from hil.sweep.store import flatten, metric_columns

ROOT = Path(__file__).resolve().parents[1]
SIM1 = str(ROOT / "configs" / "paper_sim1.yaml")
SHORT = ["--set", "scenario.duration_s=0.4"]
GRID = ["--grid", "controller.gamma=5,10", "--grid", "controller.mu=10,30"]


def cli(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


def sweep_json(*args: str) -> dict:
    code, out, err = cli("sweep", SIM1, *SHORT, *args, "--json")
    assert code == 0, err
    return json.loads(out)


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def same_rows(a: list[dict], b: list[dict]) -> bool:
    return sorted(a, key=_index) == sorted(b, key=_index)


def _index(row: dict) -> int:
    return row["index"]


# --- the points ---------------------------------------------------------------------------


def test_grids_are_a_product_in_order_and_draws_are_seeded():
    base = load_config(SIM1)
    spec = SweepSpec(grids=(parse_grid("controller.gamma=5,10,20"),
                            parse_grid("controller.A2=[4,4],[5, 6]")))
    points = make_points(spec, base)
    assert [p.id for p in points] == [
        f"controller.gamma={g} controller.A2={a}" for g in ("5", "10", "20")
        for a in ("[4,4]", "[5, 6]")]
    assert [p.index for p in points] == list(range(6))

    spec = SweepSpec(grids=(parse_grid("controller.gamma=5,10"),),
                     randoms=(parse_random("controller.mu=10:40"),
                              parse_random("scenario.seed=0:9")), n=3, seed=7)
    points = make_points(spec, base)
    assert len(points) == 6 and make_points(spec, base) == points
    # every grid point meets the same three draws
    assert [p.overrides[1:] for p in points[:3]] == [p.overrides[1:] for p in points[3:]]
    for p in points:
        mu, seed = float(p.overrides[1][1]), p.overrides[2][1]
        assert 10 <= mu <= 40 and seed.isdigit() and 0 <= int(seed) <= 9
    other = make_points(SweepSpec(spec.grids, spec.randoms, n=3, seed=8), base)
    assert [p.id for p in other] != [p.id for p in points]


def test_vary_perturbs_the_true_plant_within_its_spread_around_the_config():
    base = load_config(SIM1, ["truth.l_cb=0.3"])
    spec = SweepSpec(varies=(parse_vary("main.a=±20%"), parse_vary("plant.l_cb=+-5%")), n=200,
                     seed=1)
    points = make_points(spec, base)
    a = [float(p.overrides[0][1]) for p in points]
    lcb = [float(p.overrides[1][1]) for p in points]
    assert {p.overrides[0][0] for p in points} == {"truth.main.a"}
    assert all(0.73 * 0.8 <= v <= 0.73 * 1.2 for v in a)
    assert all(0.3 * 0.95 <= v <= 0.3 * 1.05 for v in lcb)  # around the truth the config has
    assert max(a) > 0.73 * 1.15 and min(a) < 0.73 * 0.85  # the spread is used
    cfgs = load_points(SIM1, ["truth.l_cb=0.3"], points[:3])
    for cfg, v in zip(cfgs, a):
        assert cfg["truth.main.a"] == v and cfg["plant.main.a"] == 0.73


@pytest.mark.parametrize("parse,text,needle", [
    (parse_grid, "controller.gamma", "KEY=V1,V2"),
    (parse_grid, "controller.gamma=5,,10", "empty value"),
    (parse_grid, "controller.gamma=5,5", "given twice"),
    (parse_random, "controller.mu=40:10", "LO < HI"),
    (parse_random, "controller.mu=a:b", "expected a number"),
    (parse_vary, "main.a=20", "±P%"),
    (parse_vary, "main.a=±0%", "P > 0"),
    (parse_vary, "main.kind=±5%", "not a numeric key of the plant"),
    (parse_vary, "controller.mu=±5%", "not a numeric key of the plant"),
])
def test_bad_sweep_flags_say_what_was_expected(parse, text, needle):
    with pytest.raises(UsageError) as info:
        parse(text)
    assert needle in str(info.value)


@pytest.mark.parametrize("args,needle", [
    (["--grid", "controller.gamma=5,10", "--random", "controller.gamma=1:2"], "swept twice"),
    (["--vary", "main.a=±5%", "--grid", "plant.main.a=0.7,0.8"], "sweep one or the other"),
    (["--grid", "controller.gamma=5"], None),
    ([], "nothing to sweep"),
    (["--grid", "controller.gamma=5", "--n", "3"], "--n draws"),
    (["--grid", "controller.gamma=5", "--metric", "speed"], "--metric speed"),
    (["--grid", "controller.gamma=5", "-o", "results.txt"], "NAME.csv or NAME.parquet"),
    (["--grid", "controller.gamma=5", "--jobs", "2", "--dask", "tcp://127.0.0.1:1"],
     "one or the other"),
    (["--grid", "controller.gamma=5,10", "--plot", "x.png"], "heatmap"),
])
def test_bad_command_lines_are_exit_2_before_anything_runs(tmp_path, monkeypatch, args,
                                                           needle):
    monkeypatch.chdir(tmp_path)
    code, out, err = cli("sweep", SIM1, *SHORT, *args)
    if needle is None:
        assert code == 0, err
        return
    assert code == 2 and needle in err and err.count("\n") == 1, err
    assert out == "" and list(tmp_path.iterdir()) == []


def test_every_point_is_checked_before_anything_runs(tmp_path, monkeypatch):
    ran = []
    monkeypatch.setattr(sweep_exec, "run_chunk", lambda *a: ran.append(a))
    out = tmp_path / "r.csv"
    code, _, err = cli("sweep", SIM1, *SHORT, "--grid", "controller.gamma=5,10,600", "--jobs",
                       "1", "-o", str(out))
    assert code == 2 and not ran and not out.exists()
    assert "point 3 of 3 (controller.gamma=600): controller.gamma: 600.0" in err
    code, _, err = cli("sweep", SIM1, *SHORT, "--grid", "controller.gama=5", "-o", str(out))
    assert code == 2 and "controller.gama: unknown key" in err and not out.exists()
    code, _, err = cli("sweep", SIM1, *SHORT, "--vary", "l_cb=±150%", "--n", "50", "--jobs",
                       "1")
    # a negative length drawn: the point, the key and the value named
    assert code == 2 and "truth.l_cb: expected a number >= 0, got -" in err, err
    assert not ran


# --- the results ----------------------------------------------------------------------------


def test_a_grid_gives_one_row_per_point_and_each_reruns_as_hil_simulate(tmp_path):
    out = tmp_path / "r.csv"
    rep = sweep_json(*GRID, "--set", "scenario.duration_s=1", "--window", "0.1:0.3", "--jobs",
                     "1", "-o", str(out))
    rows = rep["rows"]
    assert rep["points"] == rep["ran"] == 4 and rep["resumed"] == 0
    assert [r["point"] for r in rows] == [f"controller.gamma={g} controller.mu={m}"
                                         for g in (5, 10) for m in (10, 30)]
    header = out.read_text().partition("\n")[0].split(",")
    assert header[:4] == ["index", "point", "controller.gamma", "controller.mu"]
    assert "window[0.1:0.3].pitch.rmse_deg" in header
    on_file = read_csv(out)
    assert len(on_file) == 4
    metrics = metric_columns([(0.1, 0.3)])
    for r, f in zip(rows, sorted(on_file, key=lambda f: int(f["index"]))):
        assert [float(f[c]) for c in metrics] == [r[c] for c in metrics]  # exact on file
        # the printed command gives the same metrics, exactly
        argv = shlex.split(r["command"])
        assert argv[:3] == ["hil", "simulate", SIM1]
        code, sim, err = cli(*argv[1:], "--json", "--no-record")
        assert code == 0, err
        again = flatten(json.loads(sim) | {"failed": None}, [(0.1, 0.3)])
        assert {c: again[c] for c in metrics} == {c: r[c] for c in metrics}
    values = [r["overall.pitch.rmse_deg"] for r in rows]
    assert len(set(values)) == 4  # the points differ
    assert rep["best"][0]["overall.pitch.rmse_deg"] == min(values)


def test_a_failed_point_is_a_row_with_its_reason():
    rep = sweep_json("--grid", "limits.rate_deg_s=400,1", "--jobs", "1")
    ok, bad = rep["rows"]
    assert ok["failed"] is None and ok["ticks"] == 400
    assert "motors commanded to 0 V" in bad["failed"] and bad["ticks"] < 400
    assert rep["failed"] == 1 and [r["point"] for r in rep["best"]] == [ok["point"]]
    code, out, _ = cli("sweep", SIM1, *SHORT, "--grid", "limits.rate_deg_s=400,1", "--jobs",
                       "1")
    assert code == 0 and "failed: 1 points, the first: limits.rate_deg_s=1" in out


def test_a_rerun_skips_finished_points_and_drops_a_cut_row(tmp_path):
    out = tmp_path / "r.csv"
    full = sweep_json(*GRID, "--jobs", "1", "-o", str(out))
    text = out.read_text()
    lines = text.splitlines(keepends=True)
    # Keep the header, two rows and half of the third (a crash mid-write).
    out.write_text("".join(lines[:3]) + lines[3][:25])
    again = sweep_json(*GRID, "--jobs", "1", "-o", str(out))
    assert again["ran"] == 2 and again["resumed"] == 2
    assert same_rows(again["rows"], full["rows"])
    assert sorted(out.read_text().splitlines()) == sorted(text.splitlines())
    done = sweep_json(*GRID, "--jobs", "1", "-o", str(out))
    assert done["ran"] == 0 and same_rows(done["rows"], full["rows"])


def test_another_sweeps_file_or_a_foreign_file_is_refused_untouched(tmp_path):
    out = tmp_path / "r.csv"
    sweep_json(*GRID, "--jobs", "1", "-o", str(out))
    before = out.read_bytes()
    for args in (["--grid", "controller.gamma=5,10", "--grid", "controller.mu=10,31"],
                 [*GRID, "--set", "scenario.seed=2"],
                 [*GRID, "--window", "0:0.2"],
                 ["--grid", "controller.gamma=5,10"]):
        code, _, err = cli("sweep", SIM1, *SHORT, *args, "--jobs", "1", "-o", str(out))
        assert code == 2 and "holds the results of another sweep" in err, err
        assert out.read_bytes() == before
    foreign = tmp_path / "notes.csv"
    foreign.write_text("a,b\n1,2\n")
    code, _, err = cli("sweep", SIM1, *SHORT, *GRID, "-o", str(foreign))
    assert code == 2 and "not a hil sweep results file" in err
    assert foreign.read_text() == "a,b\n1,2\n"


def test_parquet_holds_the_same_rows_and_resumes(tmp_path):
    pytest.importorskip("pyarrow", reason="Parquet results need pyarrow")
    import pyarrow.parquet as pq

    csv_rep = sweep_json(*GRID, "--jobs", "1", "-o", str(tmp_path / "r.csv"))
    out = tmp_path / "r.parquet"
    rep = sweep_json(*GRID, "--jobs", "1", "-o", str(out))
    assert rep["rows"] == csv_rep["rows"]
    table = pq.read_table(out).to_pylist()
    assert same_rows(table, rep["rows"])
    # drop two rows as an interrupted sweep would have left them, and resume
    import pyarrow as pa

    t = pq.read_table(out)
    pq.write_table(pa.Table.from_pylist(t.to_pylist()[:2], schema=t.schema), out)
    again = sweep_json(*GRID, "--jobs", "1", "-o", str(out))
    assert again["ran"] == 2 and same_rows(again["rows"], rep["rows"])
    assert same_rows(pq.read_table(out).to_pylist(), rep["rows"])
    code, _, err = cli("sweep", SIM1, *SHORT, "--grid", "controller.gamma=5,10", "-o", str(out))
    assert code == 2 and "another sweep" in err


# --- where and how the points run -------------------------------------------------------------


def test_the_local_pool_gives_the_rows_of_one_process():
    args = ["--grid", "controller.gamma=5,10,20", "--random", "controller.mu=10:40", "--n",
            "2", "--chunk", "1"]
    one = sweep_json(*args, "--jobs", "1")
    pool = sweep_json(*args, "--jobs", "2")
    assert "2 local worker processes" in pool["executor"]
    assert pool["rows"] == one["rows"] and len(one["rows"]) == 6


def test_points_are_grouped_by_batch_key_and_chunked(monkeypatch):
    calls = []

    def fake_batch(cfgs, windows=()):
        keys = {c["controller.disturbance_observer"] for c in cfgs}
        assert len(keys) == 1  # the contract: one batch_key per call
        calls.append(len(cfgs))
        return scalar_simulate_batch(cfgs, windows)

    fake = Engine("batch", fake_batch, lambda c: (c["controller.disturbance_observer"],))
    real = sweep_exec.engine
    monkeypatch.setattr(sweep_exec, "engine",
                        lambda name=None: fake if name == "batch" else real(name))
    monkeypatch.setattr(sweep_exec, "engine_names", lambda: ["batch", "scalar"])
    args = ["--grid", "controller.disturbance_observer=true,false", "--grid",
            "controller.gamma=5,10,20", "--jobs", "1"]
    batched = sweep_json(*args, "--engine", "batch", "--chunk", "2")
    assert calls == [2, 1, 2, 1]  # per key: 3 points in chunks of 2
    assert batched["engine"] == "batch"
    monkeypatch.undo()
    scalar = sweep_json(*args, "--engine", "scalar")
    assert batched["rows"] == scalar["rows"]


def test_the_plan_gives_big_batches_and_small_scalar_chunks(monkeypatch):
    real = sweep_exec.engine
    fake = Engine("batch", scalar_simulate_batch, lambda c: (c["controller.integrator"],))
    monkeypatch.setattr(sweep_exec, "engine",
                        lambda name=None: fake if name == "batch" else real(name))
    monkeypatch.setattr(sweep_exec, "engine_names", lambda: ["batch", "scalar"])
    big = BATCH_MAX + 200
    cfgs = [load_config(SIM1, ["controller.integrator=true"])] * big \
        + [load_config(SIM1, ["controller.integrator=false"])] * 6
    idx = list(range(big + 6))

    def shape(tasks):
        return [(t.engine, len(t.points)) for t in tasks]

    # The big group: split evenly over the workers, at most BATCH_MAX a task; the small one
    # runs a point at a time, in chunks that balance.
    assert shape(plan(cfgs, idx, 1)) == [("batch", BATCH_MAX), ("batch", 200),
                                         ("scalar", 2), ("scalar", 2), ("scalar", 2)]
    assert shape(plan(cfgs, idx, 4)) == [("batch", big // 4)] * 4 + [("scalar", 1)] * 6
    # big / 1000 points a worker: below BATCH_MIN, one point at a time, ~4 chunks a worker
    assert shape(plan(cfgs, idx, 1000)) == [("scalar", 1)] * (big + 6)
    assert shape(plan(cfgs, idx, 1000, "batch")) == [("batch", 2)] * (big // 2) \
        + [("batch", 1)] * 6
    assert shape(plan(cfgs, idx, 1, "scalar")) == [("scalar", SCALAR_MAX)] * \
        ((big + 6) // SCALAR_MAX) + [("scalar", (big + 6) % SCALAR_MAX)] * \
        bool((big + 6) % SCALAR_MAX)
    assert shape(plan(cfgs, idx, 2, chunk=300)) == [("batch", 300)] * 4 + [("batch", 6)]
    assert [t.points for t in plan(cfgs, [0, big, 1, big + 1], 1, "batch")] == \
        [[0, 1], [big, big + 1]]
    assert BATCH_MIN > 1


@pytest.mark.skipif("batch" not in engine_names(), reason="the batch simulator (hil.batch) "
                    "is not in the tree")
def test_the_batch_and_the_scalar_simulator_give_the_same_rows():
    # Two batch keys (observer on and off), perturbed plants, a window, a failing point.
    args = ["--grid", "controller.disturbance_observer=true,false", "--grid",
            "limits.rate_deg_s=400,20", "--vary", "main.a=±10%", "--vary", "l_cb=±5%", "--n",
            "3", "--window", "0.1:0.4", "--jobs", "1"]
    batch = sweep_json(*args, "--engine", "batch")
    scalar = sweep_json(*args, "--engine", "scalar")
    assert batch["engine"] == "batch" and scalar["engine"] == "scalar"
    assert batch["rows"] == scalar["rows"] and len(batch["rows"]) == 12
    assert 0 < batch["failed"] < 12  # both kinds of row are compared


def test_run_chunk_is_what_a_worker_runs():
    cfgs = load_points(SIM1, ["scenario.duration_s=0.2"],
                       make_points(SweepSpec(grids=(parse_grid("controller.mu=10,30"),)),
                                   load_config(SIM1)))
    res = run_chunk("scalar", cfgs, [(0.0, 0.1)])
    assert [r["ticks"] for r in res] == [200, 200] and all(r["failed"] is None for r in res)
    assert res[0]["windows"][0]["from_s"] == 0.0


@pytest.fixture
def dask_cluster():
    pytest.importorskip("distributed", reason="the Dask tests need distributed "
                        "(pip install 'trms-hil[cluster]')")
    import psutil
    from distributed import LocalCluster

    me = psutil.Process()
    before = {p.pid for p in me.children(recursive=True)}
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None)
    # multiprocessing's resource tracker is this interpreter's own helper (shared by every
    # pool it starts), and ends with it: not the cluster's.
    started = {p.pid for p in me.children(recursive=True)
               if "resource_tracker" not in " ".join(p.cmdline())} - before
    try:
        yield cluster
    finally:
        cluster.close()
        assert started, "the cluster started no worker processes"
        left = _still_running(started)
        assert not left, f"LocalCluster left processes behind: {left}"


def _running(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie has ended; its parent has not reaped it yet)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rpartition(")")[2].split()[0] != "Z"


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rpartition(")")[2].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


def _still_running(pids) -> list[int]:
    """Of ``pids``, those still running after 10 s; those are then ended by their id."""
    deadline = time.monotonic() + 10
    alive = [p for p in pids if _running(p)]
    while alive and time.monotonic() < deadline:
        time.sleep(0.05)  # polling their state
        alive = [p for p in alive if _running(p)]
    for p in alive:
        with contextlib.suppress(OSError):
            os.kill(p, signal.SIGKILL)
    return alive


def test_a_dask_cluster_gives_the_local_rows(dask_cluster, tmp_path):
    args = ["--grid", "controller.gamma=5,10,20", "--vary", "main.a=±10%", "--n", "2",
            "--chunk", "2"]
    local = sweep_json(*args, "--jobs", "1")
    out = tmp_path / "r.csv"
    remote = sweep_json(*args, "--dask", dask_cluster.scheduler_address, "-o", str(out))
    assert "Dask scheduler" in remote["executor"] and "2 workers" in remote["executor"]
    assert remote["rows"] == local["rows"] and len(local["rows"]) == 6
    assert len(read_csv(out)) == 6


def test_an_unreachable_scheduler_is_a_usage_error():
    pytest.importorskip("distributed", reason="needs distributed")
    import socket

    from hil.sweep.executors import DaskCluster

    with socket.socket() as s:  # a port that nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(UsageError) as info:
        DaskCluster(f"tcp://127.0.0.1:{port}", timeout_s=1.0)
    assert f"--dask tcp://127.0.0.1:{port}: cannot reach a scheduler there" in str(info.value)


# --- what it prints and draws ---------------------------------------------------------------


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_the_progress_line_shows_rate_and_eta_on_a_terminal_only():
    tty = _Tty()
    p = Progress(tty, total=100, resumed=10)
    assert p.line(30, 2, now=p.t0 + 60.0) == "40/100 points, 30.0/min, ETA 2:00, 2 failed"
    assert p.line(0, 0, now=p.t0 + 1.0) == "10/100 points, --/min, ETA --:--"
    p.update(5, 0)
    p.update(6, 1)
    p.close()
    first, second = tty.getvalue().split("\r")[1:]
    assert first.startswith("15/100 points, ") and second.startswith("16/100 points, ")
    assert second.endswith(", 1 failed\n") and len(first) <= len(second.rstrip("\n"))
    pipe = io.StringIO()
    q = Progress(pipe, total=5, resumed=0)
    q.update(1, 0)
    q.close()
    assert pipe.getvalue() == ""
    code, _, err = cli("sweep", SIM1, *SHORT, "--grid", "controller.gamma=5,10", "--jobs", "1")
    assert code == 0 and "\r" not in err and "points/min" not in err


def test_the_summary_names_the_best_points_and_their_commands():
    code, out, _ = cli("sweep", SIM1, *SHORT, *GRID, "--jobs", "1", "--top", "2",
                       "--metric", "yaw.max_abs_err_deg")
    assert code == 0
    assert "best 2 by overall.yaw.max_abs_err_deg" in out
    assert out.count("      hil simulate ") == 2
    assert "(no -o: pass -o FILE.csv" in out


def test_a_heatmap_of_a_2d_grid_and_a_histogram_of_a_vary_study(tmp_path):
    pytest.importorskip("matplotlib", reason="--plot needs matplotlib")
    heat, hist = tmp_path / "heat.png", tmp_path / "hist.png"
    sweep_json(*GRID, "--jobs", "1", "--plot", str(heat))
    sweep_json("--vary", "main.a=±20%", "--n", "6", "--jobs", "1", "--plot", str(hist))
    for f in (heat, hist):
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 5000
    code, _, err = cli("sweep", SIM1, *SHORT, *GRID, "--plot", str(heat))
    assert code == 2 and "exists" in err
    assert cli("sweep", SIM1, *SHORT, *GRID, "--jobs", "1", "--plot", str(heat),
               "--force")[0] == 0


# --- Ctrl-C -----------------------------------------------------------------------------------


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds the pool's workers "
                    "in /proc")
def test_ctrl_c_leaves_a_readable_resumable_file(tmp_path):
    out = tmp_path / "r.csv"
    args = [sys.executable, "-m", "hil", "sweep", SIM1, "--set", "scenario.duration_s=0.5",
            "--grid", "controller.gamma=" + ",".join(str(g) for g in range(5, 65)),
            "--jobs", "2", "--chunk", "1", "-o", str(out)]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path)
    workers = []
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists() and out.read_text().count("\n") >= 3:  # header and two rows
                break
            workers = _children(proc.pid) or workers
            time.sleep(0.02)  # polling the file, not waiting for a guess of a duration
        workers = _children(proc.pid) or workers
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "rerun the same command to resume" in err
    assert workers, "the pool's workers were never seen"
    assert not _still_running(workers), "the pool's workers outlived the sweep"
    text = out.read_text()
    assert text.endswith("\n")
    rows = read_csv(out)
    assert 2 <= len(rows) < 60
    assert all(r["sweep"] == rows[0]["sweep"] and r["ticks"] == "500" for r in rows)
    done = subprocess.run(args, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{len(rows)} already in" in done.stderr
    final = read_csv(out)
    assert sorted(int(r["index"]) for r in final) == list(range(60))
    assert {r["point"]: r for r in final}.keys() >= {r["point"] for r in rows}


def test_no_stray_files_in_the_working_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sweep_json("--grid", "controller.gamma=5,10", "--jobs", "1")
    assert os.listdir(tmp_path) == []


def test_every_row_says_whether_its_true_plant_is_feasible():
    """A --vary study's rows carry hil.sweep.feasibility's verdict on each point's config; the
    JSON's percentiles are over the feasible points that completed."""
    from hil.sweep.feasibility import feasible

    sets = ["scenario.duration_s=0.6", "scenario.disturbances.0.from_s=0.3"]
    code, out, err = cli("sweep", SIM1, *(a for s in sets for a in ("--set", s)), "--vary",
                         "main.a=±20%", "--n", "8", "--seed", "3", "--jobs", "1", "--json")
    assert code == 0, err
    rep = json.loads(out)
    verdicts = [feasible(load_config(SIM1, [*sets, f"truth.main.a={r['truth.main.a']}"]))
                for r in rep["rows"]]
    assert [(r["feasible"], r["infeasible_reason"] or "") for r in rep["rows"]] == verdicts
    assert 0 < rep["infeasible"] < 8 and rep["feasible"] == 8 - rep["infeasible"]
    kept = [r["overall.pitch.rmse_deg"] for r in rep["rows"] if r["feasible"] and not r["failed"]]
    assert rep["over_feasible"]["points"] == len(kept)
    assert rep["over_feasible"]["max"] == max(kept)

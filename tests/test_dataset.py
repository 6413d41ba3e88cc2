"""CPC dataset: task sampling, Dask generation (local and external cluster), resume after
kill -9, corruption detection, pairs (paper eqs. 6-7) and the train/validation split."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from distributed import Client, LocalCluster

from paperlib import config, quad
from paperlib.dataset import (
    adopt,
    build_pairs,
    fingerprint,
    generate,
    make_pairs,
    read_dataset,
    sample_task,
    sample_tasks,
    split_tasks,
    trajectories,
)
from paperlib.dataset.headings import with_headings
from paperlib.dataset.pairs import delay_steps, states_at
from paperlib.dataset.report import write_report
from paperlib.dataset.store import ShardError, read_index, read_shard, shard_dir, write_shard
from paperlib.policy import INPUT_NAMES, OUTPUT_NAMES, network_input
from paperlib.policy.stage import (
    near_waypoints,
    run_train,
    switch_radius,
    training_pairs,
    waypoint_copies,
    with_extra,
)

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
TIMING = ["solve_s", "setup_s", "wall_s"]


def small_raw() -> dict:
    """The repo's params with a tiny, fast dataset: short legs, 10 nodes, no C code.

    ``max_iter`` is low enough that some tasks fail, so the failed table is exercised.
    """
    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    raw["box"] = {"min_m": [-1.0, -1.0, 0.4], "max_m": [1.0, 1.0, 2.0]}
    raw["planner"] |= {"codegen": False, "nodes_min": 10, "nodes_max": 10}
    raw["planner"] |= {"validate_tol_m": 0.1, "max_iter": 45}
    raw["dataset"] |= {"n_tasks": 6, "shard_size": 2, "n_workers": 2, "min_leg_m": 0.5}
    return raw


@pytest.fixture(scope="module")
def P() -> config.Params:
    return config.parse(small_raw())


@pytest.fixture(scope="module")
def reference(P, tmp_path_factory) -> Path:
    """Uninterrupted run on a LocalCluster that :func:`generate` starts itself."""
    out = tmp_path_factory.mktemp("ref")
    res = generate(P, out, progress=False)
    assert res.computed == [0, 1, 2] and res.n_workers == 2
    return out


@pytest.fixture(scope="module")
def client() -> Iterator[Client]:
    with (
        LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster,
        Client(cluster) as c,
    ):
        yield c


def content(out: Path) -> tuple[pd.DataFrame, ...]:
    """Dataset tables without the timing columns (the only ones that may differ)."""
    ds = read_dataset(out)
    return ds.nodes, ds.tasks.drop(columns=TIMING), ds.failed.drop(columns=["solve_s", "wall_s"])


def assert_same(a: Path, b: Path) -> None:
    for x, y in zip(content(a), content(b), strict=True):
        pd.testing.assert_frame_equal(x, y, check_exact=True)


def mtimes(out: Path) -> dict[str, float]:
    return {d.name: (d / "manifest.json").stat().st_mtime_ns for d in (out / "shards").iterdir()}


# --------------------------------------------------------------------------- sampling
def test_tasks_deterministic_per_index_and_order_free(P):
    a = sample_tasks(P.seed, range(20), P.box, 1.0)
    b = sample_tasks(P.seed, list(reversed(range(20))), P.box, 1.0)[::-1]
    c = [sample_task(P.seed, i, P.box, 1.0) for i in (7, 3)]
    for t, u in zip(a, b, strict=True):
        np.testing.assert_array_equal(t.points, u.points)
    np.testing.assert_array_equal(c[0].points, a[7].points)
    np.testing.assert_array_equal(c[1].points, a[3].points)
    assert not np.array_equal(a[0].points, sample_task(P.seed + 1, 0, P.box, 1.0).points)
    assert not np.array_equal(a[0].points, sample_task(P.seed, 0, P.box, 1.0, stream=9).points)


def test_tasks_in_box_with_long_legs():
    box = config.load(ROOT / "params.yaml").box
    for t in sample_tasks(3, range(200), box, 2.5):
        t.check_in_box(box.min_m, box.max_m)
        assert np.all(t.leg_lengths >= 2.5)
        assert t.end_hover and t.start_yaw == 0.0 and t.waypoints.shape == (2, 3)


def test_heading_tasks_keep_positions_and_draw_headings_apart(P):
    t = sample_task(P.seed, 4, P.box, 1.0)
    h = with_headings(t, P.seed, 4, 90.0)
    np.testing.assert_array_equal(h.points, t.points)  # same positions as the plain task
    assert t.headings is None and h.headings.shape == (2,)
    assert np.all(np.abs(h.headings) <= np.pi / 2)
    np.testing.assert_array_equal(h.headings, with_headings(t, P.seed, 4, 90.0).headings)
    assert not np.array_equal(h.headings, with_headings(t, P.seed, 5, 90.0).headings)
    hp = P.model_copy(update={"dataset": P.dataset.model_copy(update={"heading_range_deg": 90.0})})
    assert fingerprint(hp) != fingerprint(P)


def test_unreachable_min_leg_is_a_clear_error(P):
    with pytest.raises(ValueError, match=r"min_leg_m \(50"):
        sample_task(P.seed, 0, P.box, 50.0)


def test_split_by_task():
    mask = split_tasks(1, 100, 0.2)
    assert mask.sum() == 20
    np.testing.assert_array_equal(mask, split_tasks(1, 100, 0.2))
    assert split_tasks(1, 6, 0.1).sum() == 1 and not split_tasks(1, 6, 0.0).any()


# --------------------------------------------------------------------------- generation
def test_reference_dataset_is_consistent(P, reference):
    ds = read_dataset(reference)
    solved, failed = set(ds.tasks["task"]), set(ds.failed["task"])
    assert solved | failed == set(range(6)) and not solved & failed
    assert solved and failed, "tiny profile should give both solved and failed tasks"
    assert set(ds.nodes["task"]) == solved
    assert (ds.failed["return_status"] == "Maximum_Iterations_Exceeded").all()
    for i, traj in trajectories(ds).items():
        task = sample_task(P.seed, i, P.box, P.dataset.min_leg_m)
        np.testing.assert_array_equal(traj.task.points, task.points)
        assert len(traj.t) == 21 and traj.x.shape == (21, 13) and traj.u.shape == (20, 4)
        np.testing.assert_allclose(traj.x[-1, :3], task.waypoints[1], atol=1e-3)


def test_external_cluster_gives_same_dataset(P, reference, tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    addr = f"tcp://127.0.0.1:{port}"
    common = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [
        subprocess.Popen(
            [
                BIN / "dask",
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                str(port),
                "--no-dashboard",
            ],
            **common,
        )
    ]
    try:
        for _ in range(2):
            cmd = [BIN / "dask", "worker", addr, "--nthreads", "1", "--no-dashboard"]
            procs.append(subprocess.Popen(cmd, **common))
        Pe = P.model_copy(
            update={"dataset": P.dataset.model_copy(update={"scheduler_address": addr})}
        )
        with Client(addr, timeout=60) as c:
            c.wait_for_workers(2, timeout=60)
        res = generate(Pe, tmp_path, progress=False)  # connects by scheduler_address
        assert res.computed == [0, 1, 2] and res.n_workers == 2
        assert_same(reference, tmp_path)
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_resume_skips_finished_shards(P, reference, client, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    shutil.rmtree(shard_dir(out, 1))
    before = mtimes(out)
    res = generate(P, out, client=client, progress=False)
    assert res.computed == [1] and not res.rejected
    after = mtimes(out)
    assert {k: after[k] for k in before} == before
    assert_same(reference, out)
    assert generate(P, out, client=client, progress=False).computed == []


def test_corrupted_shard_is_detected_and_regenerated(P, reference, client, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    f = shard_dir(out, 0) / "nodes.parquet"
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    with pytest.raises(ShardError, match=r"nodes\.parquet is corrupted or truncated"):
        read_shard(out, 0, [0, 1], fingerprint(P))
    with pytest.raises(ShardError, match="corrupted"):
        read_dataset(out)
    res = generate(P, out, client=client, progress=False)
    assert res.computed == [0] and "truncated" in res.rejected[0]
    assert_same(reference, out)


def _manifest(out: Path, shard: int) -> Path:
    return shard_dir(out, shard) / "manifest.json"


def _no_manifest(out: Path) -> None:
    _manifest(out, 0).unlink()


def _garbled_manifest(out: Path) -> None:
    _manifest(out, 0).write_text("{not json")


def _other_tasks(out: Path) -> None:
    m = json.loads(_manifest(out, 0).read_text())
    _manifest(out, 0).write_text(json.dumps(m | {"tasks": [0, 2]}))


def _missing_table(out: Path) -> None:
    (shard_dir(out, 0) / "failed.parquet").unlink()


def _not_parquet(out: Path) -> None:  # garbage whose hash the manifest agrees with
    f = shard_dir(out, 0) / "tasks.parquet"
    f.write_bytes(b"PAR1 but not really")
    m = json.loads(_manifest(out, 0).read_text())
    m["files"]["tasks.parquet"] = hashlib.sha256(f.read_bytes()).hexdigest()
    _manifest(out, 0).write_text(json.dumps(m))


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (_no_manifest, "no readable manifest.json"),
        (_garbled_manifest, "no readable manifest.json"),
        (_other_tasks, r"holds tasks \[0, 2\], expected \[0, 1\]"),
        (_missing_table, r"cannot read failed\.parquet"),
        (_not_parquet, r"tasks\.parquet is not readable Parquet"),
    ],
)
def test_a_damaged_shard_names_its_damage_and_is_regenerated(
    P, reference, client, tmp_path, damage, message
):
    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    damage(out)
    with pytest.raises(ShardError, match=rf"^shard 0 \(.*\): {message}"):
        read_shard(out, 0, [0, 1], fingerprint(P))
    res = generate(P, out, client=client, progress=False)
    assert res.computed == [0] and list(res.rejected) == [0]
    assert_same(reference, out)


def test_inconsistent_tables_are_refused_before_writing(P, reference, tmp_path):
    shard = next(
        s
        for s in range(3)
        if len(read_shard(reference, s, [2 * s, 2 * s + 1], fingerprint(P))["tasks"])
    )
    ids = [2 * shard, 2 * shard + 1]
    good = read_shard(reference, shard, ids, fingerprint(P))
    first = good["tasks"]["task"].iloc[0]
    bad = {
        "tables ['failed'] missing": {k: v for k, v in good.items() if k != "failed"},
        "are both solved and failed": good
        | {"failed": pd.concat([good["failed"], good["tasks"][["task"]].head(1)])},
        "node table's tasks differ": good
        | {"nodes": good["nodes"][good["nodes"]["task"] != first]},
        "node table has": good | {"nodes": good["nodes"].iloc[:-1]},
    }
    for message, tables in bad.items():
        with pytest.raises(ShardError) as err:
            write_shard(tmp_path, 9, ids, tables, "fp")
        assert str(err.value).startswith("shard 9 (before writing): ") and message in str(err.value)
    with pytest.raises(ShardError, match=r"tables hold tasks .*, expected \[7\]"):
        write_shard(tmp_path, 9, [7], good, "fp")
    assert not (tmp_path / "shards").exists()  # nothing written
    with pytest.raises(ShardError, match=r"no readable dataset index.*run generate first"):
        read_index(tmp_path)


def test_changed_parameters_invalidate_shards(P, reference, client, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    P2 = P.model_copy(update={"dataset": P.dataset.model_copy(update={"d_tol_m": 0.25})})
    res = generate(P2, out, client=client, progress=False)
    assert res.computed == [0, 1, 2] and all("fingerprint" in r for r in res.rejected.values())
    # the task's tolerance is the benchmarks' alone: the training plans keep theirs
    assert fingerprint(P.model_copy(update={"d_tol_m": 0.25})) == fingerprint(P)
    P3 = P.model_copy(update={"dataset": P.dataset.model_copy(update={"rate_cost_s2": 1e-3})})
    assert fingerprint(P3) != fingerprint(P)  # the rate cost changes the plans
    P4 = P.model_copy(update={"dataset": P.dataset.model_copy(update={"yaw_rate_cost_s2": 1e-3})})
    assert fingerprint(P4) not in (fingerprint(P), fingerprint(P3))  # and so does the yaw's
    P5 = P.model_copy(update={"dataset": P.dataset.model_copy(update={"heading_hold_nodes": 1})})
    assert fingerprint(P5) == fingerprint(P)  # a heading hold without headings is no change
    Ph = P.model_copy(update={"dataset": P.dataset.model_copy(update={"heading_range_deg": 90.0})})
    Phk = Ph.model_copy(update={"dataset": Ph.dataset.model_copy(update={"heading_hold_nodes": 1})})
    assert fingerprint(Phk) != fingerprint(Ph)  # with headings it changes the plans


def stamp(out: Path, fp: str) -> None:
    """Give every manifest and the index ``fp``, as if older code had planned them."""
    for f in [*(out / "shards").glob("*/manifest.json"), out / "index.json"]:
        f.write_text(f.read_text().replace(read_index(out)["fingerprint"], fp))


def test_adopt_rekeys_a_dataset_that_replans_identically(P, reference, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    stamp(out, "0" * 16)
    with pytest.raises(ShardError, match="fingerprint differs"):
        read_shard(out, 0, [0, 1], fingerprint(P))
    assert adopt(P, out, n_check=2) == [0, 2]  # the first and the last shard replanned
    assert read_index(out)["fingerprint"] == fingerprint(P)
    assert generate(P, out, progress=False).computed == []
    assert_same(reference, out)
    assert adopt(P, out) == []  # nothing to do


def test_adopt_refuses_a_dataset_that_replans_differently(P, reference, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    tables = read_shard(out, 2, [4, 5], fingerprint(P))
    tables["nodes"].loc[0, "p_x"] += 1e-12  # older code planned a hair differently
    write_shard(out, 2, [4, 5], tables, fingerprint(P))
    stamp(out, "0" * 16)
    with pytest.raises(ShardError, match="shard 2: its nodes table replans differently"):
        adopt(P, out, n_check=2)
    assert read_index(out)["fingerprint"] == "0" * 16  # nothing rewritten
    assert json.loads((shard_dir(out, 0) / "manifest.json").read_text())["fingerprint"] == "0" * 16


KILLED_CHILD = """
import sys
from paperlib import config
from paperlib.dataset import generate
generate(config.load(sys.argv[1]), sys.argv[2], progress=False)
"""


def test_kill_9_then_rerun_gives_every_task_once(P, reference, client, tmp_path):
    raw = small_raw()
    raw["dataset"] |= {"shard_size": 1, "n_workers": 1}
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump(raw))
    out = tmp_path / "ds"
    child = subprocess.Popen(
        [sys.executable, "-c", KILLED_CHILD, str(params), str(out)],
        start_new_session=True,  # its own process group: the kill takes its workers too
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 90
        while not (out / "shards").exists() or not any((out / "shards").glob("shard-*")):
            assert child.poll() is None, "generation ended before it could be killed"
            assert time.monotonic() < deadline, "no shard landed in 90 s"
            time.sleep(0.05)
    finally:
        os.killpg(child.pid, signal.SIGKILL)
        child.wait()
    assert not (out / "index.json").exists(), "killed before the end"
    P1 = config.load(params)
    done = mtimes(out)
    res = generate(P1, out, client=client, progress=False)
    assert done and not set(done) & {shard_dir(out, s).name for s in res.computed}
    assert {k: mtimes(out)[k] for k in done} == done
    assert len(res.computed) + len(done) == 6
    assert_same(reference, out)  # shard size does not change the data


# --------------------------------------------------------------------------- pairs
def test_pairs_by_hand(P, reference):
    ds = read_dataset(reference)
    traj = next(iter(trajectories(ds).values()))
    veh = P.vehicle.to_vehicle()
    dt, d = P.sim.control_period_s, P.dataset.delay_s
    pairs = make_pairs(traj, veh, dt, d, 0.3)
    assert pairs.inputs.shape[1] == len(INPUT_NAMES) == 12
    assert pairs.targets.shape[1] == len(OUTPUT_NAMES) == 4
    assert len(pairs.t) == int(np.floor((traj.t_final + 0.3) / dt + 1e-9))
    j = 20  # t = 0.2 s: input at 0.17 s, target at 0.21 s, both inside the flight
    assert traj.t_final > 0.25
    xs, us = traj.at(np.array([j * dt - d, (j + 1) * dt]), veh)
    p, v, q = xs[0, :3], xs[0, 3:6], xs[0, 6:10]
    w, y, z = q[0], q[2], q[3]
    x_ = q[1]
    roll = np.arctan2(2 * (w * x_ + y * z), 1 - 2 * (x_**2 + y**2))
    pitch = np.arcsin(2 * (w * y - z * x_))
    yaw = np.arctan2(2 * (w * z + x_ * y), 1 - 2 * (y**2 + z**2))
    wp1, wp2 = traj.task.waypoints
    c, s = np.cos(yaw), np.sin(yaw)
    Rt = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # world -> heading frame
    expect_in = np.concatenate([Rt @ (wp1 - p), Rt @ (wp2 - p), Rt @ v, [roll, pitch], [us[0, 0]]])
    np.testing.assert_allclose(pairs.inputs[j], expect_in, atol=1e-12)
    np.testing.assert_allclose(pairs.targets[j], [*xs[1, 10:13], us[1, 0]], atol=1e-12)
    k = np.searchsorted(traj.t, (j + 1) * dt, side="right") - 1
    assert us[1, 0] == traj.u[k, 0]
    # Before t = 0 the input is the start hover with hover thrust.
    hover = network_input(quad.hover_state(traj.task.start), np.array(veh.hover_thrust_N), wp1, wp2)
    np.testing.assert_allclose(pairs.inputs[0], hover, atol=1e-12)
    # The tail: hold the hover at wp2 with zero rates and hover thrust.
    np.testing.assert_allclose(pairs.targets[-1], [0, 0, 0, veh.hover_thrust_N], atol=1e-12)
    np.testing.assert_allclose(pairs.inputs[-1, 3:9], 0.0, atol=2e-3)


def test_states_at_matches_nodes(P, reference):
    traj = next(iter(trajectories(read_dataset(reference)).values()))
    veh = P.vehicle.to_vehicle()
    x, T = states_at(traj, traj.t[:-1], veh)
    np.testing.assert_allclose(x, traj.x[:-1], atol=1e-12)
    np.testing.assert_array_equal(T, traj.u[:, 0])


def test_delay_must_be_whole_periods():
    assert delay_steps(0.03, 0.01) == 3 and delay_steps(0.0, 0.01) == 0
    with pytest.raises(ValueError, match=r"delay \(0.025 s\).*period \(0.01 s\)"):
        delay_steps(0.025, 0.01)
    raw = small_raw()
    raw["dataset"]["delay_s"] = 0.025
    with pytest.raises(config.ConfigError, match=r"dataset.delay_s \(0.025\).*control_period_s"):
        config.parse(raw)


def test_build_pairs_split_by_trajectory(P, reference, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    Pv = P.model_copy(update={"dataset": P.dataset.model_copy(update={"val_fraction": 0.4})})
    res = build_pairs(Pv, out)
    train, val = pd.read_parquet(res.train), pd.read_parquet(res.val)
    solved = set(read_dataset(out).tasks["task"])
    assert not set(train["task"]) & set(val["task"])
    assert set(train["task"]) | set(val["task"]) == solved
    assert set(val["task"]) == set(res.val_tasks) and res.val_tasks
    assert len(train) == res.n_train and len(val) == res.n_val
    veh = P.vehicle.to_vehicle()
    n = sum(
        len(make_pairs(t, veh, 0.01, 0.03, 0.3).t) for t in trajectories(read_dataset(out)).values()
    )
    assert res.n_train + res.n_val == n
    m = write_report(out, tmp_path / "results", res)
    assert m["n_tasks"] == 6 and m["n_pairs"] == n and m["n_solved"] + m["n_failed"] == 6
    for f in (
        "metrics/cpc_dataset.json",
        "tables/cpc_dataset_solver.md",
        "figures/cpc_dataset.png",
    ):
        assert (tmp_path / "results" / f).stat().st_size > 0


def test_pairs_near_a_waypoint_enter_waypoint_weight_times(P, reference, tmp_path):
    """``train.waypoint_weight``: the training pairs of the last ``waypoint_window_s``
    before a plan's wp1 or its end enter that many times; the validation pairs once."""
    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    Pv = P.model_copy(update={"dataset": P.dataset.model_copy(update={"val_fraction": 0.4})})
    build_pairs(Pv, out)
    pairs, w = out / "pairs", 0.1
    near = near_waypoints(pairs / "train.parquet", out, w)
    df = pd.read_parquet(pairs / "train.parquet", columns=["task", "t_s"])
    per_window = w / P.sim.control_period_s  # one pair per control period
    counts = pd.Series(near).groupby(df["task"]).sum()
    assert len(counts) >= 2 and counts.between(2 * per_window - 2, 2 * per_window + 2).all()
    last = df.groupby("task")["t_s"].idxmax()  # the pair at the end is past the plan's end
    assert not near[last.to_numpy()].any()

    base = with_extra(pairs, False, None, switch_radius(Pv))
    assert all(np.array_equal(a, b) for a, b in zip(base, training_pairs(Pv, pairs), strict=True))
    P3 = Pv.model_copy(
        update={"train": Pv.train.model_copy(update={"waypoint_weight": 3, "waypoint_window_s": w})}
    )
    xi, yo, xv, yv = training_pairs(P3, pairs)
    n, m = len(base[0]), int(near.sum())
    assert len(xi) == len(yo) == n + 2 * m
    for k in (n, n + m):
        np.testing.assert_array_equal(xi[k : k + m], base[0][near])
        np.testing.assert_array_equal(yo[k : k + m], base[1][near])
    np.testing.assert_array_equal(xi[:n], base[0])
    np.testing.assert_array_equal(xv, base[2])
    np.testing.assert_array_equal(yv, base[3])

    tiny = P3.model_copy(
        update={"train": P3.train.model_copy(update={"hidden": (8,), "epochs": 1})}
    )
    _, metrics = run_train(tiny, pairs, tmp_path / "model", tmp_path / "results", progress=False)
    assert metrics["n_train_pairs"] == n + 2 * m and metrics["n_val_pairs"] == len(xv)


def test_heading_net_weights_its_own_pairs_against_the_free_ones() -> None:
    """The heading net's own pairs enter ``heading.own_pairs_repeat`` times, so those near a
    waypoint need that many times more copies to weigh ``train.waypoint_weight`` times."""
    P0 = config.load(ROOT / "params.yaml")
    assert P0.train.waypoint_weight == 1 and waypoint_copies(P0) == 0  # off by default

    def copies(weight: int, free: bool, heading: bool) -> int:
        t = P0.train.model_copy(update={"waypoint_weight": weight})
        h = P0.heading.model_copy(update={"free_pairs": free, "own_pairs_repeat": 2})
        return waypoint_copies(P0.model_copy(update={"train": t, "heading": h}), heading)

    assert copies(4, True, True) == 6
    assert copies(4, False, True) == copies(4, True, False) == 3
    assert copies(1, True, True) == 0


def test_fingerprint_covers_the_code_of_the_planner_it_runs() -> None:
    """Every paperlib module the multi-phase planner imports (transitively) is hashed."""
    import ast
    import importlib

    gen = importlib.import_module("paperlib.dataset.generate")  # the module, not generate()

    src = ROOT / "src" / "paperlib"
    hashed = {p.resolve() for pat in gen._SOURCES for p in src.glob(pat)}
    todo, seen = [src / "planning" / "multiphase.py", src / "dataset" / "tasks.py"], set()
    while todo:
        f = todo.pop()
        if f in seen:
            continue
        seen.add(f)
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("paperlib"):
                for name in [node.module, *(f"{node.module}.{a.name}" for a in node.names)]:
                    base = src.parent / Path(*name.split("."))
                    todo += [g for g in (base.with_suffix(".py"),) if g.is_file()]
    # config.py holds parameters (hashed by value) and __init__ files only re-export.
    code = {f.resolve() for f in seen if f.name not in ("config.py", "__init__.py")}
    assert code <= hashed, sorted(str(f) for f in code - hashed)
    assert (src / "planning" / "cpc.py").resolve() not in hashed  # the dataset never runs CPC


def test_benchmark_plans_keep_the_task_tolerance_while_training_plans_take_their_own() -> None:
    """The held-out plans (free-heading and heading) pass wp1 within ``d_tol_m``, the
    training plans within their own tighter tolerance: a net's margin never makes its
    benchmark slower. Likewise the benchmarks stay minimum-time under a rate cost."""
    from paperlib.dataset.generate import heading_hold, rate_cost
    from paperlib.evaluation.heading import dagger_params, eval_params, heading_params
    from paperlib.evaluation.sim_compare import benchmark_params

    P0 = config.load(ROOT / "params.yaml")
    P = P0.model_copy(
        update={
            "dataset": P0.dataset.model_copy(update={"d_tol_m": 0.07}),
            "heading": P0.heading.model_copy(update={"d_tol_m": 0.09}),
        }
    )
    assert benchmark_params(P).dataset.d_tol_m == P.d_tol_m
    assert eval_params(P).dataset.d_tol_m == P.d_tol_m
    Pw = P.model_copy(update={"dataset": P.dataset.model_copy(update={"rate_cost_s2": 1e-3})})
    assert benchmark_params(Pw).dataset.rate_cost_s2 == eval_params(Pw).dataset.rate_cost_s2 == 0
    assert heading_params(Pw).dataset.rate_cost_s2 == 1e-3  # the heading training plans
    # the yaw-rate cost: the heading training plans' alone (their relabels inherit it)
    Py = P.model_copy(update={"heading": P.heading.model_copy(update={"yaw_rate_cost_s2": 2e-3})})
    assert rate_cost(heading_params(Py)) == (0.0, 0.0, 2e-3)
    assert rate_cost(dagger_params(Py)) == (0.0, 0.0, 2e-3)
    assert rate_cost(eval_params(Py)) == rate_cost(benchmark_params(Py)) == (0.0, 0.0, 0.0)
    assert rate_cost(Py) == (0.0, 0.0, 0.0)  # the free-heading dataset keeps its plans
    # the heading hold around wp1: likewise the heading training plans' alone
    Pk = P.model_copy(update={"heading": P.heading.model_copy(update={"heading_hold_nodes": 2})})
    hold = (2, pytest.approx(np.deg2rad(P.heading.heading_hold_deg)))
    assert heading_hold(heading_params(Pk)) == heading_hold(dagger_params(Pk)) == hold
    assert heading_hold(eval_params(Pk)) == heading_hold(benchmark_params(Pk)) == (0, 0.0)
    assert heading_params(P).dataset.d_tol_m == 0.09
    assert eval_params(P).dataset.heading_range_deg == P.heading.heading_range_deg
    assert eval_params(P).seed == P.heading.task_seed != P.seed


def test_free_heading_pairs_need_plans_that_keep_their_yaw(tmp_path) -> None:
    """The free-heading pairs are heading pairs only if their plans never yaw."""
    from paperlib.evaluation.heading import free_heading_pairs

    P0 = config.load(ROOT / "params.yaml")
    P = P0.model_copy(update={"planner": P0.planner.model_copy(update={"yaw_rate_max_rad_s": 1.0})})
    with pytest.raises(ValueError, match="yaw_rate_max_rad_s 0"):
        free_heading_pairs(P, tmp_path, tmp_path)

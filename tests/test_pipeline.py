"""The pipeline's notebooks, executed by papermill on a tiny profile (what `dvc repro` runs)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import nbformat
import numpy as np
import pandas as pd
import papermill
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))

TINY = {
    "box": {"min_m": [-1.5, -1.5, 0.5], "max_m": [1.5, 1.5, 1.8]},
    # max_iter: a tiny NLP that does not converge gives up in seconds, not in a minute
    "planner": {"codegen": False, "nodes_min": 20, "nodes_max": 20, "max_iter": 300},
    "dataset": {"n_tasks": 6, "shard_size": 3, "n_workers": 2, "min_leg_m": 0.8},
    # switch_after_pass: the default, pinned here since the tests rely on it
    "train": {"hidden": [16, 16], "epochs": 3, "batch_size": 256, "switch_after_pass": True},
    "dagger": {"rounds": 1, "n_tasks": 4, "states_per_task": 2, "epochs": 2, "t_max_s": 3.0},
    "sim_compare": {"n_tasks": 3, "t_max_s": 4.0, "n_plot": 2},
    "delay_sweep": {"delays_s": [0.0, 0.03], "t_max_s": 4.0},
    "multi_waypoint": {
        "t_max_s": 3.0,
        "run_cpc": False,  # the 8-leg CPC without codegen takes minutes
        "moving_laps": 1,
        "moving_t_max_s": 2.0,
        "flower_t_max_s": 2.0,
    },
    "transition": {"rollout_t_max_s": 0.5},
    "heading": {
        "n_tasks": 6,
        "eval_n_tasks": 3,
        "t_max_s": 3.0,
        "settle_s": 0.2,
        "dagger_rounds": 1,
        "dagger_n_tasks": 3,
    },
}


def test_notebooks_are_thin() -> None:
    assert [p.name[:2] for p in NOTEBOOKS] == ["01", "02", "03", "04", "05", "06", "07"]
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert "parameters" in code[0].metadata.get("tags", []), path.name
        for c in code:
            assert "def " not in c.source and "class " not in c.source, path.name


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("pipeline")
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    for section, values in TINY.items():
        params[section].update(values)
    (tmp / "params.yaml").write_text(yaml.safe_dump(params))
    args = {
        "params_path": str(tmp / "params.yaml"),
        "data_dir": str(tmp / "data" / "cpc_dataset"),
        "pairs_dir": str(tmp / "data" / "cpc_dataset" / "pairs"),
        "bench_dir": str(tmp / "data" / "sim_compare"),
        "heading_dir": str(tmp / "data" / "heading"),
        "model_dir": str(tmp / "models"),
        "bc_dir": str(tmp / "models_bc"),
        "work_dir": str(tmp / "data" / "dagger"),
        "free_pairs_dir": str(tmp / "data" / "cpc_dataset" / "pairs"),
        "free_dagger_dir": str(tmp / "data" / "dagger"),
        "results_dir": str(tmp / "results"),
    }
    for nb in NOTEBOOKS:
        declared = nbformat.read(nb, as_version=4).cells[1].source
        given = {k: v for k, v in args.items() if k in declared}
        if nb.name == "02_train.ipynb":  # its net is DAgger's start (dvc.yaml: models_bc)
            given["model_dir"] = args["bc_dir"]
        papermill.execute_notebook(
            str(nb),
            str(tmp / nb.name),
            parameters=given,
            kernel_name="python3",
            cwd=str(tmp),
            progress_bar=False,
        )
    return tmp


@pytest.mark.parametrize(
    ("stage", "keys"),
    [
        (
            "cpc_dataset",
            [
                "n_tasks",
                "n_solved",
                "n_failed",
                "solve_s_median",
                "solve_s_p90",
                "trajectories_per_core_hour",
                "n_pairs",
            ],
        ),
        ("train", ["n_train_pairs", "val_loss_best", "export_max_abs_err_onnx"]),
        ("dagger", ["rounds", "tasks_flown", "final_flown_success", "per_round"]),
        (
            "sim_compare",
            [
                "n_tasks",
                "cpc_tf_mean_s",
                "net_tf_mean_s",
                "tf_ratio",
                "cpc_wp1_err_mean_m",
                "net_wp1_err_mean_m",
                "success_rate",
                "rollout_wall_s",
            ],
        ),
        ("delay_sweep", ["delays_s", "net_tf_s", "cpc_tf_s", "trained_delay_s"]),
        (
            "heading",
            [
                "n_tasks",
                "cpc_tf_mean_s",
                "net_tf_mean_s",
                "wp1_heading_err_deg_mean",
                "wp2_heading_err_deg_mean",
                "success_rate",
                "n_extra_train_pairs",
            ],
        ),
        (
            "multi_waypoint",
            [
                "cpc_tf_s",
                "minco_tf_s",
                "net_tf_s",
                "stopgo_tf_s",
                "net_vmax",
                "net_emax_m",
                "transition_tp_ms_median",
                "moving_emax_m",
                "flower_completed",
            ],
        ),
    ],
)
def test_stage_outputs(tiny_run: Path, stage: str, keys: list[str]) -> None:
    m = json.loads((tiny_run / "results" / "metrics" / f"{stage}.json").read_text())
    assert set(keys) <= set(m), set(keys) - set(m)


def test_tiny_pipeline_is_consistent(tiny_run: Path) -> None:
    res = tiny_run / "results"
    ds = json.loads((res / "metrics" / "cpc_dataset.json").read_text())
    assert ds["n_solved"] + ds["n_failed"] == ds["n_tasks"] == 6
    tr = json.loads((res / "metrics" / "train.json").read_text())
    assert tr["n_train_pairs"] + tr["n_val_pairs"] == ds["n_pairs"]
    assert max(v for k, v in tr.items() if k.startswith("export_max_abs_err")) < 1e-5
    for f in ("wncnet.ckpt", "wncnet.pt", "wncnet.onnx"):
        assert (tiny_run / "models_bc" / f).stat().st_size > 0
        assert (tiny_run / "models" / f).stat().st_size > 0
    dg = json.loads((res / "metrics" / "dagger.json").read_text())
    (r0,) = dg["per_round"]  # one round (TINY), its pairs added to the dataset's
    assert r0["visits"] == 2 * dg["tasks_flown"] and r0["plans_ok"] > 0
    assert r0["train_pairs"] + r0["val_pairs"] == ds["n_pairs"] + r0["new_pairs"]
    assert max(v for k, v in dg.items() if k.startswith("export_max_abs_err")) < 1e-5
    sc = json.loads((res / "metrics" / "sim_compare.json").read_text())
    assert sc["n_tasks"] + sc["n_planned_failed"] == 3 and 0 <= sc["success_rate"] <= 1
    # the planner's side, whatever the tiny net does: plans through wp1 within d_tol
    assert 0 < sc["cpc_tf_mean_all_s"] < 4.0 and sc["cpc_wp1_err_mean_m"] <= 0.2 + 1e-4
    dl = json.loads((res / "metrics" / "delay_sweep.json").read_text())
    assert dl["delays_s"] == [0.0, 0.03] and len(dl["net_tf_s"]) == len(dl["net_wp1_err_m"]) == 2
    assert dl["trained_delay_s"] == 0.03 and 0 < dl["cpc_tf_s"] < 4.0
    # the hold is on by default: the stage also flies the same tasks with the net alone
    assert sc["terminal_hold"] and 0 <= sc["net_alone"]["success_rate"] <= 1
    assert "ours, net alone" in (res / "tables" / "sim_compare.md").read_text()
    mw = json.loads((res / "metrics" / "multi_waypoint.json").read_text())
    assert len(mw["moving_emax_m"]) == 4 and mw["cpc_tf_s"] is None  # CPC skipped
    assert "| method" in (res / "tables" / "multi_waypoint.md").read_text()
    hd = json.loads((res / "metrics" / "heading.json").read_text())
    assert hd["dataset_n_tasks"] == 6 and hd["n_tasks"] + hd["n_planned_failed"] == 3
    assert hd["cpc_wp1_heading_err_deg_mean"] <= np.degrees(0.2) + 1e-6  # within d_tol
    assert hd["terminal_hold"] and 0 <= hd["net_alone"]["success_rate"] <= 1
    names = pd.read_parquet(tiny_run / "data" / "heading" / "dataset" / "pairs" / "val.parquet")
    assert "in_dpsi_wp1" in names and "in_yaw" not in names
    for f in ("wncnet.ckpt", "wncnet.pt", "wncnet.onnx"):
        assert (tiny_run / "data" / "heading" / "model" / f).stat().st_size > 0
        assert (tiny_run / "data" / "heading" / "model_dagger" / f).stat().st_size > 0
    hdg = json.loads((res / "metrics" / "heading_dagger.json").read_text())
    # heading.free_pairs: the free-heading net's pairs (the dataset's and its DAgger
    # round's, i.e. what that round trained on) and the heading pairs once more
    assert hd["free_pairs"] and hd["own_pairs_repeat"] == 2
    assert hd["n_extra_train_pairs"] == r0["train_pairs"] + hd["n_train_pairs"]
    assert hd["n_free_val_pairs"] == r0["val_pairs"]
    (h0,) = hdg["per_round"]  # the heading net's round: 14-input pairs added to its own
    assert hdg["tasks_flown"] <= 3 and h0["visits"] == 2 * hdg["tasks_flown"]
    own = hd["n_train_pairs"] + hd["n_val_pairs"] + hd["n_extra_train_pairs"]
    assert h0["train_pairs"] + h0["val_pairs"] == own + hd["n_free_val_pairs"] + h0["new_pairs"]
    assert hd["dagger_rounds"] == 1 and 0 <= hd["bc"]["success_rate"] <= 1
    figs = (
        "cpc_dataset",
        "train_loss",
        "dagger",
        "sim_compare",
        "delay_sweep",
        "multi_waypoint",
        "heading",
        "heading_dagger",
    )
    for fig in figs:
        assert (res / "figures" / f"{fig}.png").stat().st_size > 1000
    assert "| metric" in (res / "tables" / "sim_compare.md").read_text()


def readme_example() -> str:
    """The Python block of the README's section "Use from Python"."""
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## Use from Python\n", 1)[1].split("\n## ", 1)[0]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


def test_readme_example_runs(tiny_run: Path) -> None:
    """The README's example flies the tiny pipeline's net (its params.yaml and models/)."""
    out = subprocess.run(
        [sys.executable, "-c", readme_example()],
        cwd=tiny_run,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    two, many = out.stdout.splitlines()[-2:]
    # the tiny net may not arrive (nan), the planner always does
    assert re.fullmatch(r"t_f net (\d+\.\d\d|nan) s, CPC \d+\.\d\d s; wp1 error \d+\.\d\d m", two)
    assert re.fullmatch(r"t_f (\d+\.\d\d|nan) s, largest waypoint error \d+\.\d\d m", many)


# ------------------------------------------------------------------ stage dependencies
def _imports(source: str, here: str = "") -> list[tuple[str, list[str]]]:
    """``(module, names)`` of each ``paperlib`` import in ``source`` (``import a.b``: no names)."""
    import ast

    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names if a.name.split(".")[0] == "paperlib"]
        elif isinstance(node, ast.ImportFrom) and node.module:
            mod = node.module
            if node.level:  # relative import inside the package
                mod = ".".join([*here.split(".")[: -node.level], mod])
            if mod.split(".")[0] == "paperlib":
                out.append((mod, [a.name for a in node.names]))
    return out


def _module_file(mod: str) -> Path | None:
    base = ROOT / "src" / Path(*mod.split("."))
    for f in (base.with_suffix(".py"), base / "__init__.py"):
        if f.is_file():
            return f
    return None  # a name imported from a module, not a module


def _defining_files(mod: str, names: list[str]) -> set[Path]:
    """Files whose code ``from mod import names`` (or ``import mod``) brings in.

    A submodule is its own file; a name re-exported by a package's ``__init__`` is the
    ``__init__`` and the file that defines it. The other re-exports of that ``__init__``,
    which Python also executes, define nothing the importer uses and are not counted.
    """
    f = _module_file(mod)
    if f is None:
        return set()
    if not names:
        return {f}
    out: set[Path] = set()
    reexports = {}
    if f.name == "__init__.py":
        for m, ns in _imports(f.read_text(), mod + ".__init__"):
            reexports |= {n: m for n in ns}
    for n in names:
        sub = _module_file(f"{mod}.{n}")
        if sub is not None:
            out.add(sub)
        elif n in reexports:
            out |= {f} | _defining_files(reexports[n], [n])
        else:
            out.add(f)
    return out


def stage_code(notebook: str) -> list[str]:
    """The ``src/`` files (repo-relative) whose code a stage's notebook runs, transitively."""
    cells = nbformat.read(ROOT / notebook, as_version=4).cells
    todo = [i for c in cells if c.cell_type == "code" for i in _imports(c.source)]
    seen: set[Path] = set()
    while todo:
        for f in _defining_files(*todo.pop()) - seen:
            seen.add(f)
            here = ".".join(f.relative_to(ROOT / "src").with_suffix("").parts)
            todo += _imports(f.read_text(), here)
    return sorted(str(f.relative_to(ROOT)) for f in seen)


def test_every_stage_depends_on_exactly_the_code_its_notebook_runs() -> None:
    """dvc.yaml lists each module a stage runs (transitively), so edits rerun it, and no
    other, so edits elsewhere (the transition, the deploy script) leave it alone."""
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    missing: dict[str, list[str]] = {}
    extra: dict[str, list[str]] = {}
    for name, stage in stages.items():
        deps = [d for d in stage["deps"] if d.startswith("src/")]
        nb = next(d for d in stage["deps"] if d.endswith(".ipynb"))
        code = stage_code(nb)
        gaps = [f for f in code if not any(f == d or f.startswith(d + "/") for d in deps)]
        if gaps:
            missing[name] = gaps
        unused = [d for d in deps if not any(f == d or f.startswith(d + "/") for f in code)]
        if unused:
            extra[name] = unused
    assert missing == {}, f"stages run code that dvc.yaml does not list as a dependency: {missing}"
    assert extra == {}, f"dvc.yaml lists code a stage never runs: {extra}"


PROBE = """
import json, numpy, scipy.linalg, threadpoolctl, torch
blas = sorted({(i["architecture"], i["num_threads"]) for i in threadpoolctl.threadpool_info()
               if i["internal_api"] == "openblas"})
print(json.dumps({"blas": blas, "torch": torch.backends.cpu.get_cpu_capability(),
                  "avx512": numpy._core._multiarray_umath.__cpu_features__["X86_V4"]}))
"""


def test_pins_apply_only_with_avx2_and_fma(tmp_path) -> None:
    from paperlib.numerics import pins_apply

    (tmp_path / "a").write_text("flags\t\t: fpu sse4_2 avx fma avx2 bmi2\n")
    (tmp_path / "b").write_text("flags\t\t: fpu sse4_2 avx\n")
    (tmp_path / "c").write_text("flags\t\t: fpu avx2\n")
    assert pins_apply(tmp_path / "a")
    assert not pins_apply(tmp_path / "b") and not pins_apply(tmp_path / "c")
    assert not pins_apply(tmp_path / "missing")


def test_the_pipeline_kernel_runs_the_pinned_numerical_paths() -> None:
    """The kernel papermill starts (by name, as dvc.yaml does) carries the pins of
    paperlib.numerics and every library in it honours them: OpenBLAS (NumPy's and
    SciPy's) on its Haswell kernel with one thread, torch on AVX2, NumPy without AVX-512."""
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import start_new_kernel

    from paperlib.numerics import PINS, pins_apply

    spec = KernelSpecManager().get_kernel_spec("python3")
    if not pins_apply():
        assert not set(PINS) & set(spec.env), "pins set on a CPU without AVX2+FMA"
        pytest.skip("no AVX2+FMA: the kernel has no pins")
    assert {k: spec.env.get(k) for k in PINS} == PINS
    km, kc = start_new_kernel(kernel_name="python3")
    out: list[str] = []
    try:
        kc.execute_interactive(
            PROBE,
            timeout=120,
            output_hook=lambda m: (
                out.append(m["content"].get("text", "")) if m["msg_type"] == "stream" else None
            ),
        )
    finally:
        kc.stop_channels()
        km.shutdown_kernel(now=True)
    info = json.loads("".join(out))
    assert info["blas"] == [["Haswell", 1]]
    assert info["torch"] == "AVX2"
    assert info["avx512"] is False

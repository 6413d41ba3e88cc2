"""Every benchmark script still imports and parses its command line (no test runs them:
they time things and run experiments for hours; an API change must not rot them)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted((ROOT / "benchmarks").glob("*.py"))

# One interpreter for all of them (each alone would import torch and CasADi again):
# import each script as a module (its folder on the path, as when it is run) and run its
# main() with --help, which argparse answers
# with exit 0 after parsing the parser it built.
CHECK = """
import contextlib, importlib.util, io, pathlib, sys
bad = []
scripts = sys.argv[1:]
sys.path.insert(0, str(pathlib.Path(scripts[0]).parent))  # as `python benchmarks/x.py`
for path in scripts:
    spec = importlib.util.spec_from_file_location(pathlib.Path(path).stem, path)
    mod = sys.modules[spec.name] = importlib.util.module_from_spec(spec)  # for dataclasses
    try:
        spec.loader.exec_module(mod)
        sys.argv = [path, "--help"]
        with contextlib.redirect_stdout(io.StringIO()) as out:
            mod.main()
        bad.append(f"{path}: main() returned without --help")
    except SystemExit as exc:
        if exc.code not in (0, None) or "usage:" not in out.getvalue():
            bad.append(f"{path}: --help exited {exc.code}")
    except Exception as exc:
        bad.append(f"{path}: {type(exc).__name__}: {exc}")
print("\\n".join(bad))
"""


def test_every_benchmark_imports_and_parses_its_arguments() -> None:
    assert len(SCRIPTS) >= 20
    run = subprocess.run(
        [sys.executable, "-c", CHECK, *map(str, SCRIPTS)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip() == "", run.stdout


def test_heading_compare_counts_the_tasks_each_run_alone_succeeds_on() -> None:
    import importlib.util

    import pandas as pd
    import pytest

    spec = importlib.util.spec_from_file_location("hc", ROOT / "benchmarks/heading_compare.py")
    hc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hc)
    tasks = {"psi_wp1_deg": [10.0, -20.0, 30.0, 5.0], "psi_wp2_deg": 0.0, "cpc_tf_s": 2.0}
    base = pd.DataFrame(
        tasks | {"success": [True, False, False, True], "net_wp1_heading_err_deg": [5, 30, 25, 8]},
        index=pd.Index([0, 1, 2, 3], name="task"),
    )
    run = base.assign(success=[True, True, True, False], net_wp1_heading_err_deg=[4, 9, 12, 21])
    c = hc.compare(run, base)
    assert (c["success_both"], c["success_run_only"], c["success_base_only"]) == (1, 2, 1)
    assert c["mcnemar_p"] == pytest.approx(1.0)  # 2 against 1: no evidence either way
    assert c["wp1_heading_err_change_deg_median"] == pytest.approx(-7.0)  # -1, -21, -13, +13
    assert c["wp1_heading_err_lower_in_run"] == 3
    with pytest.raises(ValueError, match="different held-out tasks"):
        hc.compare(run.iloc[:3], base)
    with pytest.raises(ValueError, match="psi_wp1_deg"):
        hc.compare(run.assign(psi_wp1_deg=[1.0, 2.0, 3.0, 4.0]), base)

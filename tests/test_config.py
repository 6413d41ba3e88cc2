"""params.yaml loading and validation (paperlib.config)."""

from __future__ import annotations

import copy
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from paperlib import config, quad

PARAMS = Path(__file__).resolve().parents[1] / "params.yaml"


@pytest.fixture(scope="module")
def raw() -> dict[str, Any]:
    return yaml.safe_load(PARAMS.read_text())


def write(tmp_path: Path, data: Any) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_repo_params_load():
    p = config.load(PARAMS)
    veh = p.vehicle.to_vehicle()
    assert isinstance(veh, quad.Vehicle)
    assert veh.mass_kg == 0.195
    assert veh.inertia_kgm2 == (1.5e-4, 1.5e-4, 2.6e-4)
    assert veh.thrust_to_weight == pytest.approx(4.2 / (0.195 * 9.81))
    assert p.sim.delay_s == 0.03 and p.sim.dt_s == 0.0025
    assert p.box.min_m[2] < p.box.max_m[2]
    assert p.planner.linear_solver == "mumps"


def test_round_trip_through_tmp_file(tmp_path, raw):
    assert config.load(write(tmp_path, raw)) == config.load(PARAMS)


def _set(section: str, key: str, value: Any) -> Callable[[dict], None]:
    def edit(d: dict) -> None:
        d[section][key] = value

    return edit


def _drop(section: str, key: str) -> Callable[[dict], None]:
    def edit(d: dict) -> None:
        del d[section][key]

    return edit


# (edit of the real params, strings the error message must contain)
BAD = {
    "unknown key": (_set("sim", "dt_ss", 0.001), ["sim.dt_ss", "unknown key", "0.001"]),
    "unknown top-level key": (
        lambda d: d.__setitem__("sed", 7),
        ["sed", "unknown key", "7"],
    ),
    "missing key": (_drop("vehicle", "mass_kg"), ["vehicle.mass_kg", "missing"]),
    "missing section": (lambda d: d.pop("planner"), ["planner", "missing"]),
    "wrong type": (_set("vehicle", "mass_kg", "heavy"), ["vehicle.mass_kg", "'heavy'"]),
    "wrong type int": (_set("planner", "nodes_min", 20.5), ["planner.nodes_min", "20.5"]),
    "vector too short": (_set("vehicle", "inertia_kgm2", [1e-4, 1e-4]), ["vehicle.inertia_kgm2"]),
    "negative mass": (_set("vehicle", "mass_kg", -0.2), ["vehicle.mass_kg", "-0.2"]),
    "negative inertia": (
        _set("vehicle", "inertia_kgm2", [1e-4, -1e-4, 1e-4]),
        ["vehicle.inertia_kgm2", "-0.0001"],
    ),
    "box min > max": (
        _set("box", "min_m", [-5.0, 6.0, 0.4]),
        ["box", "min_m (6.0)", "max_m (5.0)"],
    ),
    "delay not a multiple of dt": (_set("sim", "delay_s", 0.031), ["delay_s (0.031)", "dt_s"]),
    "control period not a multiple": (
        _set("sim", "control_period_s", 0.011),
        ["control_period_s (0.011)", "dt_s"],
    ),
    "thrust range": (_set("vehicle", "thrust_min_N", 5.0), ["thrust_min_N (5.0)", "thrust_max_N"]),
    "cannot hover": (_set("vehicle", "mass_kg", 1.0), ["thrust_max_N (4.2)", "mass_kg (1.0)"]),
    "nodes order": (_set("planner", "nodes_min", 90), ["nodes_min (90)", "nodes_max (80)"]),
    "pair delay not a multiple of the control period": (
        _set("dataset", "delay_s", 0.025),
        ["dataset.delay_s (0.025)", "sim.control_period_s (0.01)"],
    ),
    "validation share": (_set("dataset", "val_fraction", 1.0), ["dataset.val_fraction", "1.0"]),
    "missing dataset key": (_drop("dataset", "shard_size"), ["dataset.shard_size", "missing"]),
    "infinite float": (_set("train", "lr", float("inf")), ["train.lr", "finite", "inf"]),
    "nan in a vector": (
        _set("vehicle", "drag_per_s", [0.3, float("nan"), 0.1]),
        ["vehicle.drag_per_s", "finite", "nan"],
    ),
    "waypoint weight below 1": (
        _set("train", "waypoint_weight", 0),
        ["train.waypoint_weight", "greater than or equal to 1"],
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_invalid_params_name_key_and_value(tmp_path, raw, case):
    edit, needles = BAD[case]
    data = copy.deepcopy(raw)
    edit(data)
    path = write(tmp_path, data)
    with pytest.raises(config.ConfigError) as info:
        config.load(path)
    msg = str(info.value)
    assert str(path) in msg
    for needle in needles:
        assert needle in msg, f"{needle!r} not in {msg!r}"


def test_config_error_is_value_error():
    assert issubclass(config.ConfigError, ValueError)


def test_unreadable_yaml(tmp_path):
    path = tmp_path / "params.yaml"
    path.write_text("vehicle: [1, 2\nsim: {dt_s: ")
    with pytest.raises(config.ConfigError, match="not valid YAML"):
        config.load(path)


def test_missing_file(tmp_path):
    with pytest.raises(config.ConfigError, match="cannot read"):
        config.load(tmp_path / "nope.yaml")


def test_top_level_not_a_mapping(tmp_path):
    path = tmp_path / "params.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(config.ConfigError, match="expected a mapping"):
        config.load(path)


def test_params_are_frozen():
    p = config.load(PARAMS)
    with pytest.raises(Exception, match="frozen"):
        p.sim.dt_s = 0.001  # type: ignore[misc]


def test_sim_with_delay_changes_the_delay_only_and_validates_it():
    sp = config.load(PARAMS).sim
    other = sp.with_delay(0.05)
    assert other.delay_s == 0.05 and sp.delay_s == 0.03
    assert other.model_dump() == {**sp.model_dump(), "delay_s": 0.05}
    with pytest.raises(ValueError, match=r"delay_s \(0\.031\) must be a whole multiple"):
        sp.with_delay(0.031)

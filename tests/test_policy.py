"""Network, training, exports and the online controller."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch

from paperlib import config, quad, sim
from paperlib.control.wncnet import WNCNetController
from paperlib.dataset.pairs import make_pairs
from paperlib.deploy.frames import quat_mul
from paperlib.planning import Task
from paperlib.planning.multiphase import MultiPhasePlanner
from paperlib.policy import HEADING_INPUT_NAMES, INPUT_NAMES, as_heading_inputs, network_input
from paperlib.policy.export import (
    CHECKPOINT,
    NumpyPolicy,
    OnnxPolicy,
    TorchPolicy,
    export_onnx,
    export_torchscript,
    load_policy,
)
from paperlib.policy.network import NetConfig, WNCNet
from paperlib.policy.train import TrainConfig, load_checkpoint, save_checkpoint, train

P = config.load(Path(__file__).resolve().parents[1] / "params.yaml")
VEH = P.vehicle.to_vehicle()


@pytest.fixture(scope="module")
def pairs():
    pp = P.planner.model_copy(update={"codegen": False, "nodes_min": 20, "nodes_max": 20})
    mp = MultiPhasePlanner(VEH, pp, P.d_tol_m)
    out = []
    for i, (s, w1, w2) in enumerate(
        [
            ([0, 0, 1], [1.5, 0.8, 1.4], [2.5, -0.5, 1.0]),
            ([0, 0, 1.2], [-1.2, 1.0, 1.0], [-2.0, -0.5, 1.5]),
        ]
    ):
        tr = mp.plan(Task(s, [w1, w2], name=f"p{i}"))
        out.append(make_pairs(tr, VEH, 0.01, 0.03, 0.2))
    return out


@pytest.fixture(scope="module")
def trained(pairs):
    xi = np.vstack([p.inputs for p in pairs[:1]])
    yo = np.vstack([p.targets for p in pairs[:1]])
    xv, yv = pairs[1].inputs, pairs[1].targets
    cfg = TrainConfig(
        epochs=100, batch_size=64, lr=3e-3, lr_patience=100, patience=100, seed=0, device="cpu"
    )
    return train(xi, yo, xv, yv, NetConfig(hidden=(32, 32)), cfg, progress=False), xi, yo


def test_training_decreases_the_loss(trained) -> None:
    res, _, _ = trained
    h = res.history
    assert h.train_loss.iloc[-1] < 0.3 * h.train_loss.iloc[0]
    assert res.best_val_loss == pytest.approx(h.val_loss.min())


def test_normalisation_is_inside_the_model(trained) -> None:
    res, xi, yo = trained
    np.testing.assert_allclose(res.model.in_mean.numpy(), xi.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(res.model.out_std.numpy(), yo.std(0), rtol=1e-5, atol=1e-6)


def test_exports_and_runtimes_match_the_model(trained, tmp_path) -> None:
    res, xi, _ = trained
    with torch.no_grad():
        ref = res.model(torch.as_tensor(xi[:50], dtype=torch.float32)).numpy()
    export_torchscript(res.model, tmp_path / "m.pt")
    export_onnx(res.model, tmp_path / "m.onnx")
    save_checkpoint(tmp_path / "m.ckpt", res.model, {"delay_s": 0.03})
    back, ck = load_checkpoint(tmp_path / "m.ckpt")
    runtimes = {
        "eager": TorchPolicy(res.model),
        "torchscript": TorchPolicy.load_torchscript(tmp_path / "m.pt"),
        "onnx": OnnxPolicy(tmp_path / "m.onnx"),
        "numpy": NumpyPolicy(res.model),
        "checkpoint": NumpyPolicy(back),
    }
    for name, rt in runtimes.items():
        np.testing.assert_allclose(rt(xi[:50]), ref, rtol=1e-5, atol=1e-5, err_msg=name)
        np.testing.assert_allclose(rt(xi[0]), ref[0], rtol=1e-5, atol=1e-5, err_msg=name)
    assert ck["meta"]["delay_s"] == 0.03 and tuple(ck["inputs"]) == INPUT_NAMES


def test_load_policy_reads_a_model_directory_or_a_checkpoint_file(trained, tmp_path) -> None:
    res, xi, _ = trained
    save_checkpoint(tmp_path / CHECKPOINT, res.model, {"delay_s": 0.02})
    ref = NumpyPolicy(res.model)(xi[:20])
    for where in (tmp_path, tmp_path / CHECKPOINT, str(tmp_path)):
        policy, ck = load_policy(where)
        np.testing.assert_array_equal(policy(xi[:20]), ref)
        assert ck["meta"]["delay_s"] == 0.02
    with pytest.raises(FileNotFoundError, match=re.escape(f"no checkpoint at {tmp_path / 'none'}")):
        load_policy(tmp_path / "none")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match=re.escape(str(empty / CHECKPOINT))):
        load_policy(empty)


def test_controller_input_is_the_dataset_layout(pairs) -> None:
    # The controller must build exactly the pair inputs: record what it feeds the policy.
    seen = []

    def policy(x: np.ndarray) -> np.ndarray:
        seen.append(x.copy())
        return np.tile([0.0, 0.0, 0.0, VEH.hover_thrust_N], (len(x), 1))

    wp1, wp2 = np.array([1.5, 0.8, 1.4]), np.array([2.5, -0.5, 1.0])
    x = quad.hover_state([0.3, -0.2, 1.1], yaw=0.4)
    x[quad.V] = [1.0, 2.0, -0.5]
    ctrl = WNCNetController(policy, VEH, wp1, wp2)
    ctrl(0.0, np.concatenate([x, [2.5]])[None])
    np.testing.assert_allclose(seen[0][0], network_input(x, np.array(2.5), wp1, wp2))
    # wp1 - p = (1.2, 1.0, 0.3) turned by -0.4 rad into the heading frame
    c, s = np.cos(0.4), np.sin(0.4)
    np.testing.assert_allclose(seen[0][0][:3], [1.2 * c + s, c - 1.2 * s, 0.3], atol=1e-12)
    np.testing.assert_allclose(seen[0][0][6:9], [c + 2 * s, 2 * c - s, -0.5], atol=1e-12)
    assert seen[0][0][9:11] == pytest.approx([0.0, 0.0], abs=1e-12) and seen[0][0][-1] == 2.5


def _turn(psi: float) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _turned(x: np.ndarray, psi: float) -> np.ndarray:
    """States (..., 13) with the world turned by ``psi`` about z (body rates unchanged)."""
    R = _turn(psi)
    out = np.array(x, dtype=float)
    out[..., quad.P] = x[..., quad.P] @ R.T
    out[..., quad.V] = x[..., quad.V] @ R.T
    qz = np.array([np.cos(psi / 2), 0.0, 0.0, np.sin(psi / 2)])
    out[..., quad.Q] = quat_mul(qz, x[..., quad.Q])
    return out


@pytest.mark.parametrize("heading", [False, True])
def test_the_input_does_not_change_when_the_world_turns_about_gravity(heading: bool) -> None:
    rng = np.random.default_rng(3)
    n = 200
    x = np.zeros((n, quad.NX))
    x[:, quad.P] = rng.uniform(-3, 3, (n, 3))
    x[:, quad.V] = rng.normal(0, 4, (n, 3))
    q = rng.normal(size=(n, 4))
    x[:, quad.Q] = q / np.linalg.norm(q, axis=1, keepdims=True)  # any attitude, flips too
    thrust, wp1, wp2 = (
        rng.uniform(0.5, 4, n),
        rng.uniform(-4, 4, (n, 3)),
        rng.uniform(-4, 4, (n, 3)),
    )
    hd = rng.uniform(-np.pi, np.pi, (n, 2)) if heading else None
    ref = network_input(x, thrust, wp1, wp2, hd)
    for psi in (0.3, 2.0, np.pi, -2.9):
        R = _turn(psi)
        hd2 = None if hd is None else hd + psi
        got = network_input(_turned(x, psi), thrust, wp1 @ R.T, wp2 @ R.T, hd2)
        np.testing.assert_allclose(got, ref, atol=1e-9)
    # ... while turning the vehicle alone changes it
    assert np.abs(network_input(_turned(x, 0.3), thrust, wp1, wp2, hd) - ref).max() > 0.5


def test_a_flight_from_another_yaw_is_the_turned_flight() -> None:
    """Closed loop: any net flies the turned task from the turned hover along the turned path."""
    torch.manual_seed(0)
    net = NumpyPolicy(WNCNet(NetConfig(hidden=(16, 16))))

    def policy(xi: np.ndarray) -> np.ndarray:  # a random net around hover thrust
        return net(xi) * [1.0, 1.0, 1.0, 0.3] + [0.0, 0.0, 0.0, VEH.hover_thrust_N]

    s, wp1, wp2 = np.array([0.2, -0.4, 1.0]), np.array([1.5, 0.8, 1.4]), np.array([2.5, -0.5, 1.0])
    sp = P.sim.model_copy(update={"delay_s": 0.03})
    res = sim.simulate(quad.hover_state(s), WNCNetController(policy, VEH, wp1, wp2), VEH, sp, 1.0)
    psi = 1.1
    R = _turn(psi)
    ctrl = WNCNetController(policy, VEH, wp1 @ R.T, wp2 @ R.T)
    turned = sim.simulate(quad.hover_state(s @ R.T, psi), ctrl, VEH, sp, 1.0)
    assert np.abs(res.x[0, :, quad.W]).max() > 1.0  # the flight does manoeuvre
    np.testing.assert_allclose(turned.x[0], _turned(res.x[0], psi), atol=1e-8)


def test_nan_observation_gives_the_safe_command() -> None:
    def policy(x: np.ndarray) -> np.ndarray:
        return np.tile([5.0, -5.0, 1.0, 3.0], (len(x), 1))

    ctrl = WNCNetController(policy, VEH, np.zeros(3), np.ones(3))
    good = np.concatenate([quad.hover_state([0, 0, 1]), [1.9]])
    nan = good.copy()
    nan[4] = np.nan
    far = good.copy()
    far[0] = 1e4
    cmd = ctrl(0.0, np.stack([good, nan, far]))
    assert np.all(np.isfinite(cmd))
    np.testing.assert_array_equal(ctrl.flags, [False, True, True])
    np.testing.assert_allclose(cmd[1:], [[VEH.hover_thrust_N, 0, 0, 0]] * 2)
    assert cmd[0, 0] == 3.0 and cmd[0, 1] == 5.0  # [omega, T] reordered to [T, omega]


def test_controller_clips_to_vehicle_limits() -> None:
    ctrl = WNCNetController(
        lambda x: np.tile([99.0, -99.0, 99.0, 99.0], (len(x), 1)), VEH, np.zeros(3), np.ones(3)
    )
    cmd = ctrl(0.0, np.concatenate([quad.hover_state([0, 0, 1]), [1.9]])[None])
    np.testing.assert_allclose(
        cmd[0], [VEH.thrust_max_N, *np.multiply([1, -1, 1], VEH.omega_max_rad_s)]
    )


def test_heading_layout_replaces_yaw_by_wrapped_heading_errors() -> None:
    x = quad.hover_state([0.3, -0.2, 1.1], yaw=3.0)
    wp1, wp2 = np.array([1.5, 0.8, 1.4]), np.array([2.5, -0.5, 1.0])
    plain = network_input(x, np.array(2.0), wp1, wp2)
    hd = network_input(x, np.array(2.0), wp1, wp2, np.array([-3.0, 0.5]))
    assert hd.shape == (len(HEADING_INPUT_NAMES),) == (14,)
    np.testing.assert_allclose(hd[:11], plain[:11])
    # -3 - 3 = -6 rad wraps to 2 pi - 6; 0.5 - 3 = -2.5 needs no wrap
    np.testing.assert_allclose(hd[11:13], [2 * np.pi - 6.0, -2.5], atol=1e-12)
    assert hd[13] == 2.0


def test_free_heading_inputs_are_heading_inputs_that_ask_for_the_current_yaw() -> None:
    """A free-heading input with zero heading errors is the heading-layout input of the
    same state whose desired headings are its own yaw."""
    rng = np.random.default_rng(3)
    yaw = rng.uniform(-np.pi, np.pi, 20)
    x = np.stack([quad.hover_state(rng.uniform(-2, 2, 3), yaw=y) for y in yaw])
    x[:, quad.V] = rng.normal(size=(20, 3))
    thrust, wp1, wp2 = rng.uniform(0.5, 4, 20), rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    plain = network_input(x, thrust, wp1, wp2)
    want = network_input(x, thrust, wp1, wp2, np.stack([yaw, yaw], axis=1))
    np.testing.assert_allclose(as_heading_inputs(plain), want, atol=1e-12)
    with pytest.raises(ValueError, match="plain-layout inputs"):
        as_heading_inputs(want)


def test_heading_net_checkpoint_and_controller(tmp_path) -> None:
    rng = np.random.default_rng(0)
    xi = rng.normal(size=(256, 14)).astype(np.float32)
    yo = rng.normal(size=(256, 4)).astype(np.float32)
    cfg = TrainConfig(epochs=2, batch_size=64, device="cpu")
    res = train(xi, yo, xi, yo, NetConfig(hidden=(8,), n_in=14), cfg, progress=False)
    save_checkpoint(tmp_path / "h.ckpt", res.model, {})
    export_onnx(res.model, tmp_path / "h.onnx")
    back, ck = load_checkpoint(tmp_path / "h.ckpt")
    assert tuple(ck["inputs"]) == HEADING_INPUT_NAMES and back.cfg.n_in == 14
    np.testing.assert_allclose(
        OnnxPolicy(tmp_path / "h.onnx")(xi[:5]), NumpyPolicy(back)(xi[:5]), atol=1e-5
    )
    with pytest.raises(ValueError, match="must have shape"):  # a 12-input set for a 14-input net
        train(xi[:, :13], yo, xi[:, :13], yo, NetConfig(hidden=(8,), n_in=14), cfg, False)
    seen = []

    def policy(x: np.ndarray) -> np.ndarray:
        seen.append(x.copy())
        return NumpyPolicy(back)(x)

    x = quad.hover_state([0.0, 0.0, 1.0], yaw=0.2)
    ctrl = WNCNetController(policy, VEH, np.ones(3), np.zeros(3), headings=np.array([-1.0, 0.0]))
    ctrl(0.0, np.concatenate([x, [1.9]])[None])
    np.testing.assert_allclose(seen[0][0, 11:13], [-1.2, -0.2], atol=1e-12)


def test_heading_pairs_carry_the_task_headings() -> None:
    pp = P.planner.model_copy(
        update={"codegen": False, "nodes_min": 20, "nodes_max": 20, "yaw_rate_max_rad_s": 3.0}
    )
    task = Task([0, 0, 1], [[1.5, 0.8, 1.4], [2.5, -0.5, 1.0]], headings=[-1.0, 0.5], name="h")
    tr = MultiPhasePlanner(VEH, pp, P.d_tol_m).plan(task)
    pr = make_pairs(tr, VEH, 0.01, 0.03, 0.2)
    assert pr.inputs.shape[1] == 14
    # Hover tail: at wp2 with the desired final heading (the planner's end constraint).
    np.testing.assert_allclose(pr.inputs[-1, 11:13], [-1.5, 0.0], atol=1e-4)
    assert np.degrees(np.abs(pr.inputs[0, 12])) == pytest.approx(np.degrees(0.5), abs=1e-6)

"""The x-y symmetries used to augment the training pairs (paperlib.policy.symmetry)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from paperlib import config, quad
from paperlib.planning import Task
from paperlib.planning.multiphase import MultiPhasePlanner
from paperlib.policy import network_input
from paperlib.policy.export import TorchPolicy
from paperlib.policy.layout import network_target
from paperlib.policy.network import NetConfig
from paperlib.policy.symmetry import (
    GROUP,
    augment,
    check_vehicle,
    group_for,
    transform_pairs,
    transform_state,
)
from paperlib.policy.train import TrainConfig, train

P = config.load(Path(__file__).resolve().parents[1] / "params.yaml")
VEH = P.vehicle.to_vehicle()


def _flight(n: int = 120, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """States (n+1, 13) and inputs (n, 4) of an aggressive open-loop flight."""
    rng = np.random.default_rng(seed)
    x = quad.hover_state([0.3, -0.2, 1.0], yaw=0.4)
    xs, us = [x], []
    for k in range(n):
        tau = np.array(VEH.torque_max_Nm) * np.sin(0.1 * k + rng.uniform(0, 6, 3)) * 0.3
        u = np.array([VEH.mass_kg * 9.81 * (1.2 + 0.3 * np.sin(0.05 * k)), *tau])
        x = quad.rk4_numpy(x, u, 0.005, VEH)
        xs.append(x)
        us.append(u)
    return np.array(xs), np.array(us)


def test_the_group_is_d4() -> None:
    assert len(GROUP) == 8
    np.testing.assert_allclose(GROUP[0], np.eye(3))
    for A in GROUP:
        np.testing.assert_allclose(A @ A.T, np.eye(3), atol=0)
        for B in GROUP:  # closed under composition
            assert min(np.abs(A @ B - C).max() for C in GROUP) == 0
    assert len({tuple(M.ravel()) for M in GROUP}) == 8


@pytest.mark.parametrize("k", range(8))
def test_each_element_maps_flights_onto_flights(k: int) -> None:
    M = GROUP[k]
    xs, us = _flight()
    assert np.abs(xs[:, quad.W]).max(axis=0).min() > 0.2  # it rotates about every axis
    ys = [transform_state(xs[0], M)]
    for u in us:  # fly the image of the inputs from the image of the start
        u2 = np.concatenate([u[:1], np.linalg.det(M) * M @ u[1:]])
        ys.append(quad.rk4_numpy(ys[-1], u2, 0.005, VEH))
    np.testing.assert_allclose(np.array(ys), transform_state(xs, M), atol=1e-9)


@pytest.mark.parametrize("k", range(8))
def test_pair_transform_is_the_state_transform(k: int) -> None:
    M = GROUP[k]
    xs, us = _flight(seed=1)
    wp1, wp2 = np.array([1.5, 0.5, 1.2]), np.array([-0.7, 2.0, 0.8])
    inp = network_input(xs[1:], us[:, 0], wp1, wp2)
    tgt = network_target(xs[1:], us[:, 0])
    xi, yo = transform_pairs(inp, tgt, M)
    x2 = transform_state(xs[1:], M)
    np.testing.assert_allclose(xi, network_input(x2, us[:, 0], M @ wp1, M @ wp2), atol=1e-9)
    np.testing.assert_allclose(yo, network_target(x2, us[:, 0]), atol=1e-12)


def test_the_image_of_an_optimal_task_is_as_fast() -> None:
    """The planner finds the same optimal time for a task and its rotated mirror image."""
    pp = P.planner.model_copy(update={"codegen": False, "nodes_min": 20, "nodes_max": 20})
    mp = MultiPhasePlanner(VEH, pp, P.d_tol_m)
    s, w1, w2 = np.array([0, 0, 1.0]), np.array([1.5, 0.8, 1.4]), np.array([2.5, -0.5, 1.0])
    M = GROUP[4]  # the mirror that swaps x and y
    assert np.linalg.det(M) < 0
    a = mp.plan(Task(s, [w1, w2], name="a"))
    b = mp.plan(Task(M @ s, [M @ w1, M @ w2], name="b"))
    assert a.ok and b.ok
    assert b.t_final == pytest.approx(a.t_final, rel=2e-3)


def test_asymmetric_vehicle_is_refused() -> None:
    check_vehicle(VEH)
    bad = P.vehicle.model_copy(update={"drag_per_s": (0.3, 0.4, 0.1)}).to_vehicle()
    with pytest.raises(ValueError, match="drag_per_s"):
        check_vehicle(bad)


def test_augmented_training_learns_an_equivariant_map() -> None:
    """Trained with augmentation on one image only, the net answers the other images."""
    xs, us = _flight(n=400, seed=2)
    wp1, wp2 = np.array([1.5, 0.5, 1.2]), np.array([-0.7, 2.0, 0.8])
    inp = network_input(xs[1:], us[:, 0], wp1, wp2).astype(np.float32)
    tgt = network_target(xs[1:], us[:, 0]).astype(np.float32)
    ai, ao = augment(inp, tgt)
    assert ai.shape == (8, len(inp), 12) and ao.shape == (8, len(inp), 4)
    np.testing.assert_allclose(ai[0], inp, atol=1e-6)
    cfg = TrainConfig(
        epochs=30,
        batch_size=64,
        lr=3e-3,
        lr_patience=100,
        patience=100,
        device="cpu",
        symmetry_augment=True,
    )
    res = train(inp, tgt, ai[3], ao[3], NetConfig(hidden=(32, 32)), cfg, progress=False)
    plain = train(
        inp,
        tgt,
        ai[3],
        ao[3],
        NetConfig(hidden=(32, 32)),
        TrainConfig(**{**cfg.__dict__, "symmetry_augment": False}),
        progress=False,
    )

    def errs(r) -> np.ndarray:  # mean squared error in physical units on each image
        return np.array([np.mean((TorchPolicy(r.model)(ai[k]) - ao[k]) ** 2) for k in range(8)])

    e_aug, e_plain = errs(res), errs(plain)
    assert e_plain[0] < e_aug[0]  # without augmentation it fits its one image best ...
    assert e_aug.max() < 0.5 * e_plain.max()  # ... and fails on the others
    assert e_aug[1:].mean() < 0.6 * e_plain[1:].mean()
    assert e_aug.max() < 2.5 * e_aug.min()  # with it, every image is answered alike


def test_heading_layout_uses_the_four_exact_elements() -> None:
    """Mirrors of x, y and the half turn keep ZYX headings exact; the others are refused."""
    G = group_for(14)
    assert len(G) == 4 and np.array_equal(G[0], np.eye(3))
    xs, us = _flight(seed=3)
    wp1, wp2 = np.array([1.5, 0.5, 1.2]), np.array([-0.7, 2.0, 0.8])
    hd = np.array([-1.0, 2.5])
    inp = network_input(xs[1:], us[:, 0], wp1, wp2, hd)
    tgt = network_target(xs[1:], us[:, 0])
    for M in G:
        xi, yo = transform_pairs(inp, tgt, M)
        x2 = transform_state(xs[1:], M)
        d = np.linalg.det(M)  # a mirror flips the desired headings too
        ref = network_input(x2, us[:, 0], M @ wp1, M @ wp2, d * hd)
        np.testing.assert_allclose(xi, ref, atol=1e-9)
        np.testing.assert_allclose(yo, network_target(x2, us[:, 0]), atol=1e-12)
    quarter = next(M for M in GROUP if M[0, 1] != 0)
    with pytest.raises(ValueError, match="not a symmetry"):
        transform_pairs(inp, tgt, quarter)


def test_the_mirror_image_of_a_heading_task_is_as_fast() -> None:
    pp = P.planner.model_copy(
        update={"codegen": False, "nodes_min": 20, "nodes_max": 20, "yaw_rate_max_rad_s": 3.0}
    )
    mp = MultiPhasePlanner(VEH, pp, P.d_tol_m)
    s, w1, w2 = np.array([0, 0, 1.0]), np.array([1.5, 0.8, 1.4]), np.array([2.5, -0.5, 1.0])
    hd = np.array([-1.0, 0.4])
    M = np.diag([-1.0, 1.0, 1.0])
    a = mp.plan(Task(s, [w1, w2], headings=hd, name="a"))
    b = mp.plan(Task(M @ s, [M @ w1, M @ w2], headings=-hd, name="b"))
    assert a.ok and b.ok
    assert b.t_final == pytest.approx(a.t_final, rel=2e-3)

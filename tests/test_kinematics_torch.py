"""The pytorch-kinematics backend agrees with the MuJoCo backend (needs the [torch] extra)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pytorch_kinematics")

from actfovea_replay.assets import robot_urdf_path
from actfovea_replay.kinematics import Kinematics, MujocoKinematics, make_kinematics
from actfovea_replay.kinematics.torch_backend import TorchKinematics

pytestmark = pytest.mark.torch

# pytorch-kinematics builds joint offsets from float32 quaternions in some releases.
TOL = 1e-6


def _configs(kin: MujocoKinematics, n: int, seed: int) -> np.ndarray:
    desc = kin.description
    lower = np.where(np.isfinite(desc.lower_limits), desc.lower_limits, -math.pi)
    upper = np.where(np.isfinite(desc.upper_limits), desc.upper_limits, math.pi)
    return np.random.default_rng(seed).uniform(lower, upper, size=(n, desc.n_joints))


@pytest.fixture(scope="module", params=["panda", "ur5e"])
def pair(request: pytest.FixtureRequest) -> tuple[MujocoKinematics, TorchKinematics]:
    xml = robot_urdf_path(request.param).read_text(encoding="utf-8")
    return MujocoKinematics(xml), TorchKinematics(xml)


def test_factory_builds_torch_backend() -> None:
    xml = robot_urdf_path("panda").read_text(encoding="utf-8")
    kin = make_kinematics(xml, backend="torch")
    assert isinstance(kin, TorchKinematics)
    assert isinstance(kin, Kinematics)


def test_torch_matches_mujoco_on_every_link(pair: tuple[MujocoKinematics, TorchKinematics]) -> None:
    mj, th = pair
    assert th.joint_names == mj.joint_names
    q = _configs(mj, 50, seed=0)
    expected = mj.forward_kinematics(q)
    actual = th.forward_kinematics(q)
    assert set(actual) == set(expected)
    for link, poses in expected.items():
        assert actual[link].shape == (50, 4, 4)
        assert actual[link].dtype == np.float64
        np.testing.assert_allclose(actual[link], poses, atol=TOL, err_msg=link)


def test_torch_batched_equals_single(pair: tuple[MujocoKinematics, TorchKinematics]) -> None:
    mj, th = pair
    q = _configs(mj, 8, seed=1)
    batched = th.link_poses(q, "tcp")
    for i, row in enumerate(q):
        np.testing.assert_allclose(th.link_pose(row, "tcp"), batched[i], atol=1e-12)
    assert th.link_poses(np.zeros((0, q.shape[1])), "tcp").shape == (0, 4, 4)


def test_torch_joint_subset_and_mimic(pair: tuple[MujocoKinematics, TorchKinematics]) -> None:
    mj, th = pair
    arm = mj.joint_names[:-1]  # everything but the gripper finger
    mj_arm = MujocoKinematics(mj.description, joint_names=arm)
    th_arm = TorchKinematics(th.description, joint_names=arm)
    q = _configs(mj, 10, seed=2)[:, :-1]
    for link in mj.link_names:
        np.testing.assert_allclose(
            th_arm.link_poses(q, link), mj_arm.link_poses(q, link), atol=TOL, err_msg=link
        )
    # with the finger driven, the mimic finger must follow it
    q_full = _configs(mj, 10, seed=3)
    for link in mj.link_names:
        np.testing.assert_allclose(
            th.link_poses(q_full, link), mj.link_poses(q_full, link), atol=TOL, err_msg=link
        )

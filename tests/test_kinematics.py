"""Kinematics: URDF loading, MuJoCo forward kinematics against yourdfpy and the DH tables."""

from __future__ import annotations

import io
import math
from functools import cache
from xml.etree import ElementTree

import numpy as np
import pytest
import yourdfpy
from hypothesis import given, settings
from hypothesis import strategies as st

from actfovea_replay.assets import available_robots, robot_urdf_path
from actfovea_replay.errors import InputError, OptionalDependencyError, UsageError
from actfovea_replay.kinematics import (
    Kinematics,
    MujocoKinematics,
    RobotDescription,
    UrdfError,
    load_urdf,
    make_kinematics,
    strip_geometry,
)
from actfovea_replay.kinematics.mujoco_backend import mujoco_urdf_xml

TOL = 1e-9  # m for positions, dimensionless for rotation-matrix entries
HALF_PI = math.pi / 2

# A small robot rooted at "world": a chain of fixed links, links without <inertial>, a massless
# moving link, a continuous joint, a prismatic joint on an oblique axis, a mimic joint with a
# negative multiplier and an offset, and visuals naming meshes that do not exist.
TINY_URDF = """<?xml version="1.0"?>
<robot name="tiny">
  <link name="world"/>
  <link name="base">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual><geometry><mesh filename="meshes/does_not_exist.stl"/></geometry></visual>
    <collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision>
  </link>
  <link name="arm">
    <visual><geometry><mesh filename="package://nowhere/arm.dae" scale="0.001 0.001 0.001"/>
    </geometry></visual>
  </link>
  <link name="bracket_a"/>
  <link name="bracket_b"/>
  <link name="forearm">
    <inertial>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <link name="slider">
    <inertial>
      <origin xyz="0.01 0 0" rpy="0.3 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/>
    </inertial>
  </link>
  <link name="tip"/>
  <link name="finger"/>
  <link name="tcp"/>
  <joint name="world_to_base" type="fixed">
    <parent link="world"/><child link="base"/>
    <origin xyz="0.1 -0.2 0.05" rpy="0 0 0.3"/>
  </joint>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="arm"/>
    <origin xyz="0 0 0.2" rpy="0.1 -0.2 0.3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="10" velocity="1"/>
  </joint>
  <joint name="arm_to_bracket_a" type="fixed">
    <parent link="arm"/><child link="bracket_a"/>
    <origin xyz="0.3 0 0" rpy="0 1.5707963267948966 0"/>
  </joint>
  <joint name="bracket_a_to_b" type="fixed">
    <parent link="bracket_a"/><child link="bracket_b"/>
    <origin xyz="0 0.05 0.1" rpy="0.4 0 -0.7"/>
  </joint>
  <joint name="j2" type="continuous">
    <parent link="bracket_b"/><child link="forearm"/>
    <origin xyz="0 0 0.02" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <joint name="j3" type="prismatic">
    <parent link="forearm"/><child link="slider"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="0.6 0 0.8"/>
    <limit lower="-0.1" upper="0.3" effort="10" velocity="1"/>
  </joint>
  <joint name="slider_to_tip" type="fixed">
    <parent link="slider"/><child link="tip"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
  </joint>
  <joint name="tip_to_tcp" type="fixed">
    <parent link="tip"/><child link="tcp"/>
    <origin xyz="0.01 0.02 0.03" rpy="0.2 0.3 0.4"/>
  </joint>
  <joint name="finger_joint" type="revolute">
    <parent link="forearm"/><child link="finger"/>
    <origin xyz="0.05 0 0.1" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-5" upper="5" effort="1" velocity="1"/>
    <mimic joint="j1" multiplier="-2" offset="0.1"/>
  </joint>
</robot>
"""

ROBOTS = ("panda", "ur5e", "tiny")


@cache
def urdf_text(robot: str) -> str:
    if robot == "tiny":
        return TINY_URDF
    return robot_urdf_path(robot).read_text(encoding="utf-8")


@cache
def kinematics(robot: str) -> MujocoKinematics:
    return MujocoKinematics(urdf_text(robot), source=f"{robot}.urdf")


@cache
def reference(robot: str) -> yourdfpy.URDF:
    """yourdfpy's own forward kinematics of the unmodified URDF (scene graph, no meshes)."""
    return yourdfpy.URDF.load(
        io.BytesIO(urdf_text(robot).encode("utf-8")), build_scene_graph=True, load_meshes=False
    )


def sample_limits(desc: RobotDescription) -> tuple[np.ndarray, np.ndarray]:
    """Joint limits with continuous joints clamped to [-pi, pi] for sampling."""
    lower = np.where(np.isfinite(desc.lower_limits), desc.lower_limits, -math.pi)
    upper = np.where(np.isfinite(desc.upper_limits), desc.upper_limits, math.pi)
    return lower, upper


def random_configs(robot: str, n: int, seed: int = 0) -> np.ndarray:
    lower, upper = sample_limits(kinematics(robot).description)
    return np.random.default_rng(seed).uniform(lower, upper, size=(n, lower.size))


def reference_pose(robot: str, q: np.ndarray, link: str) -> np.ndarray:
    desc = kinematics(robot).description
    ref = reference(robot)
    # trimesh's scene graph silently keeps an edge whose new matrix differs from the old one by
    # less than 1e-8 (peak-to-peak), which would leave a stale reference for tiny joint steps;
    # going through a configuration 1 rad/m away first makes every edge update take effect.
    ref.update_cfg(dict(zip(desc.joint_names, (q + 1.0).tolist(), strict=True)))
    ref.update_cfg(dict(zip(desc.joint_names, q.tolist(), strict=True)))
    return np.asarray(ref.get_transform(frame_to=link, frame_from=desc.root_link), np.float64)


def rot(axis: str, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    m = np.eye(4)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def trans(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def assert_pose_close(actual: np.ndarray, expected: np.ndarray, tol: float = TOL) -> None:
    assert actual.shape == expected.shape
    pos_err = np.abs(actual[..., :3, 3] - expected[..., :3, 3]).max()
    rot_err = np.abs(actual[..., :3, :3] - expected[..., :3, :3]).max()
    assert pos_err <= tol, f"position error {pos_err:.3e} m"
    assert rot_err <= tol, f"rotation error {rot_err:.3e}"


# ---------------------------------------------------------------------------- descriptions


def test_bundled_robots_are_listed_and_found() -> None:
    assert available_robots() == ("panda", "ur5e")
    for name in available_robots():
        path = robot_urdf_path(name)
        assert path.is_file()
        assert path.suffix == ".urdf"
    with pytest.raises(UsageError, match=r"no bundled robot 'kuka'.*panda, ur5e"):
        robot_urdf_path("kuka")


def test_panda_description() -> None:
    desc = load_urdf(urdf_text("panda"), source="panda.urdf")
    assert desc.name == "panda"
    assert desc.joint_names == (*(f"panda_joint{i}" for i in range(1, 8)), "panda_finger_joint1")
    assert desc.n_joints == 8
    assert desc.root_link == "panda_link0"
    assert desc.links[:9] == tuple(f"panda_link{i}" for i in range(9))
    assert {"panda_hand", "panda_leftfinger", "panda_rightfinger", "tcp"} <= set(desc.links)
    assert desc.ee_link == "tcp"
    assert desc.ee_link_candidates[0] == "tcp"
    assert set(desc.ee_link_candidates) == {"tcp", "panda_leftfinger", "panda_rightfinger"}
    assert desc.fixed_links == ("panda_link8", "panda_hand", "tcp")
    assert dict(desc.mimic_joints) == {
        "panda_finger_joint2": desc.joint("panda_finger_joint2").mimic
    }
    assert desc.joint("panda_finger_joint2").mimic.joint == "panda_finger_joint1"  # type: ignore[union-attr]
    np.testing.assert_array_equal(desc.joint_limits[3], [-3.0718, -0.0698])
    np.testing.assert_array_equal(desc.joint_limits[7], [0.0, 0.04])
    assert desc.joint_limits.shape == (8, 2)
    assert not desc.joint_limits.flags.writeable
    assert desc.xml == urdf_text("panda")
    assert "package://franka_description/meshes/visual/link0.dae" in desc.xml


def test_ur5e_description() -> None:
    desc = load_urdf(urdf_text("ur5e"), source="ur5e.urdf")
    assert desc.joint_names == (
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
        "gripper_left_finger_joint",
    )
    assert desc.root_link == "base_link"
    assert desc.ee_link == "tcp"
    # leaves other than tcp, deepest first, the shallow ROS "base" frame last
    assert desc.ee_link_candidates == ("tcp", "gripper_left_finger", "gripper_right_finger", "base")
    assert {"flange", "tool0", "tcp", "base"} <= set(desc.fixed_links)
    root = ElementTree.fromstring(desc.xml)
    no_inertial = [link.get("name") for link in root.iter("link") if link.find("inertial") is None]
    assert set(no_inertial) == {"base", "flange", "tool0", "tcp"}


def test_tiny_description_handles_continuous_and_mimic() -> None:
    desc = kinematics("tiny").description
    assert desc.joint_names == ("j1", "j2", "j3")
    assert desc.joint_types == ("revolute", "continuous", "prismatic")
    assert desc.root_link == "world"
    np.testing.assert_array_equal(desc.joint_limits[1], [-math.inf, math.inf])
    mimic = desc.mimic_joints["finger_joint"]
    assert (mimic.joint, mimic.multiplier, mimic.offset) == ("j1", -2.0, 0.1)
    assert desc.ee_link_candidates[0] == "tcp"
    np.testing.assert_allclose(desc.joint("j3").axis, [0.6, 0.0, 0.8])


def test_joint_name_selection_is_validated() -> None:
    desc = kinematics("panda").description
    assert desc.resolve_joint_names(None) == desc.joint_names
    with pytest.raises(UrdfError, match=r"mimic joint.*follows 'panda_finger_joint1'"):
        desc.resolve_joint_names(["panda_joint1", "panda_finger_joint2"])
    with pytest.raises(UrdfError, match="'panda_joint8' is a fixed joint"):
        desc.resolve_joint_names(["panda_joint8"])
    with pytest.raises(UrdfError, match="'elbow' is not a joint"):
        desc.resolve_joint_names(["elbow"])
    with pytest.raises(UrdfError, match="more than once"):
        desc.resolve_joint_names(["panda_joint1", "panda_joint1"])
    with pytest.raises(TypeError, match="sequence of names"):
        desc.resolve_joint_names("panda_joint1")


# ---------------------------------------------------------------------------- strip_geometry


@pytest.mark.parametrize("robot", ROBOTS)
def test_strip_geometry_keeps_links_and_adds_inertials(robot: str) -> None:
    original = ElementTree.fromstring(urdf_text(robot))
    stripped = ElementTree.fromstring(strip_geometry(urdf_text(robot)))
    names = [link.get("name") for link in original.findall("link")]
    assert [link.get("name") for link in stripped.findall("link")] == names
    assert [j.get("name") for j in stripped.findall("joint")] == [
        j.get("name") for j in original.findall("joint")
    ]
    assert not list(stripped.iter("visual"))
    assert not list(stripped.iter("collision"))
    assert not list(stripped.iter("mesh"))
    assert not list(stripped.iter("mimic"))
    for before, after in zip(original.findall("link"), stripped.findall("link"), strict=True):
        inertials = after.findall("inertial")
        assert len(inertials) == 1
        mass = inertials[0].find("mass")
        assert mass is not None
        if before.find("inertial") is None:
            assert float(mass.get("value", "nan")) == 1e-3
            inertia = inertials[0].find("inertia")
            assert inertia is not None
            assert [float(inertia.get(k, "nan")) for k in ("ixx", "iyy", "izz")] == [1e-6] * 3
        else:
            original_mass = before.find("inertial/mass")
            assert original_mass is not None
            assert mass.get("value") == original_mass.get("value")


def test_mujoco_xml_disables_static_body_fusing() -> None:
    root = ElementTree.fromstring(mujoco_urdf_xml(urdf_text("panda")))
    compilers = root.findall("mujoco/compiler")
    assert len(compilers) == 1
    assert compilers[0].get("fusestatic") == "false"
    # an existing <mujoco> extension is replaced, not duplicated
    with_ext = urdf_text("tiny").replace(
        '<robot name="tiny">', '<robot name="tiny"><mujoco><compiler fusestatic="true"/></mujoco>'
    )
    root = ElementTree.fromstring(mujoco_urdf_xml(with_ext))
    assert [c.get("fusestatic") for c in root.findall("mujoco/compiler")] == ["false"]
    assert "tcp" in MujocoKinematics(with_ext).link_names


# ---------------------------------------------------------------------------- MuJoCo model


@pytest.mark.parametrize("robot", ROBOTS)
def test_every_link_survives_as_a_body(robot: str) -> None:
    kin = kinematics(robot)
    model = kin.model
    bodies = {model.body(i).name for i in range(model.nbody)}
    assert set(kin.description.links) <= bodies
    assert "tcp" in bodies
    # nothing fused, nothing added: one body per link plus MuJoCo's world (unless root is world)
    extra = 0 if kin.description.root_link == "world" else 1
    assert model.nbody == len(kin.description.links) + extra
    assert isinstance(kin, Kinematics)


def test_package_mesh_urdf_loads_without_resolving_meshes() -> None:
    xml = urdf_text("panda")
    assert "package://franka_description/meshes/visual/link0.dae" in xml
    kin = make_kinematics(xml, source="panda.urdf")
    pose = kin.link_pose(np.zeros(kin.description.n_joints), "panda_link0")
    np.testing.assert_array_equal(pose, np.eye(4))
    # relative and package:// meshes that do not exist, on fixed and moving links
    assert "meshes/does_not_exist.stl" in TINY_URDF
    assert MujocoKinematics(TINY_URDF).description.name == "tiny"
    # textures, gazebo and transmission blocks are carried along and ignored
    extras = _robot(
        '<material name="m"><texture filename="package://x/t.png"/></material>'
        '<link name="a"><visual><geometry><box size="1 1 1"/></geometry><material name="m"/>'
        '</visual></link><link name="b"/>'
        + _joint("j", "a", "b", "continuous", '<axis xyz="0 0 1"/>')
        + '<gazebo reference="a"><material>Gazebo/Red</material></gazebo>'
        "<transmission name='t'><type>simple</type></transmission>"
    )
    np.testing.assert_allclose(
        MujocoKinematics(extras).link_pose(np.array([1.0]), "b"), rot("z", 1.0), atol=TOL
    )


def test_inertia_mujoco_rejects_does_not_block_kinematics() -> None:
    # not positive definite: MuJoCo refuses it, the backend retries with placeholder inertias
    xml = _robot(
        '<link name="a"/><link name="b"><inertial><mass value="1"/>'
        '<inertia ixx="1" iyy="1" izz="1" ixy="5" ixz="0" iyz="0"/></inertial></link>'
        + _joint("j", "a", "b", extra=LIMIT + '<axis xyz="1 0 0"/>')
    )
    pose = MujocoKinematics(xml).link_pose(np.array([0.5]), "b")
    np.testing.assert_allclose(pose, rot("x", 0.5), atol=TOL)


@pytest.mark.parametrize("robot", ROBOTS)
def test_mujoco_matches_yourdfpy_on_random_configs(robot: str) -> None:
    kin = kinematics(robot)
    q = random_configs(robot, 64, seed=1)
    poses = kin.forward_kinematics(q)
    assert set(poses) == set(kin.description.links)
    for i in range(q.shape[0]):
        for link in kin.description.links:
            assert_pose_close(poses[link][i], reference_pose(robot, q[i], link))


@pytest.mark.parametrize("robot", ROBOTS)
@settings(max_examples=50, deadline=None, database=None)
@given(data=st.data())
def test_tcp_matches_yourdfpy_property(robot: str, data: st.DataObject) -> None:
    kin = kinematics(robot)
    lower, upper = sample_limits(kin.description)
    q = np.array(
        [
            data.draw(st.floats(float(lo), float(hi), allow_nan=False), label=name)
            for lo, hi, name in zip(lower, upper, kin.joint_names, strict=True)
        ]
    )
    assert_pose_close(kin.link_pose(q, "tcp"), reference_pose(robot, q, "tcp"))


@pytest.mark.parametrize("robot", ROBOTS)
def test_batched_equals_loop(robot: str) -> None:
    kin = kinematics(robot)
    q = random_configs(robot, 20, seed=2)
    batched = kin.link_poses(q, "tcp")
    assert batched.shape == (20, 4, 4)
    assert batched.dtype == np.float64
    looped = np.stack([kin.link_pose(row, "tcp") for row in q])
    np.testing.assert_array_equal(batched, looped)
    many = kin.forward_kinematics(q, ["tcp", kin.description.root_link])
    np.testing.assert_array_equal(many["tcp"], batched)
    np.testing.assert_array_equal(
        many[kin.description.root_link], np.broadcast_to(np.eye(4), batched.shape)
    )
    assert kin.link_poses(np.zeros((0, kin.description.n_joints)), "tcp").shape == (0, 4, 4)


def test_undriven_joints_stay_at_zero_and_columns_are_mapped_by_name() -> None:
    full = kinematics("panda")
    arm = [f"panda_joint{i}" for i in range(1, 8)]
    arm_only = MujocoKinematics(full.description, joint_names=arm)
    assert arm_only.joint_names == tuple(arm)
    q_arm = random_configs("panda", 10, seed=3)[:, :7]
    q_full = np.hstack([q_arm, np.zeros((10, 1))])
    for link in ("tcp", "panda_leftfinger", "panda_rightfinger"):
        np.testing.assert_array_equal(
            arm_only.link_poses(q_arm, link), full.link_poses(q_full, link)
        )
    # reversed column order gives the same poses for reversed columns
    reversed_kin = MujocoKinematics(full.description, joint_names=arm[::-1])
    np.testing.assert_array_equal(
        reversed_kin.link_poses(q_arm[:, ::-1], "tcp"), arm_only.link_poses(q_arm, "tcp")
    )


def test_mimic_fingers_follow_their_master() -> None:
    kin = kinematics("panda")
    q = np.zeros(8)
    q[:7] = [0.0, 0.0, 0.0, -HALF_PI, 0.0, HALF_PI, math.pi / 4]
    closed_l, closed_r = (kin.link_pose(q, f"panda_{s}finger") for s in ("left", "right"))
    q[7] = 0.03
    open_l, open_r = (kin.link_pose(q, f"panda_{s}finger") for s in ("left", "right"))
    hand = kin.link_pose(q, "panda_hand")
    y_hand = hand[:3, 1]
    np.testing.assert_allclose(open_l[:3, 3] - closed_l[:3, 3], 0.03 * y_hand, atol=TOL)
    np.testing.assert_allclose(open_r[:3, 3] - closed_r[:3, 3], -0.03 * y_hand, atol=TOL)
    np.testing.assert_allclose(np.linalg.norm(open_l[:3, 3] - open_r[:3, 3]), 0.06, atol=TOL)
    # qpos carries the mimic value explicitly
    kin_tiny = kinematics("tiny")
    qpos = kin_tiny.qpos(np.array([[0.5, 0.0, 0.0]]))
    adr = int(kin_tiny.model.joint("finger_joint").qposadr[0])
    assert qpos[0, adr] == pytest.approx(-2 * 0.5 + 0.1)
    # a mimic whose master is not driven sits at its offset
    no_master = MujocoKinematics(TINY_URDF, joint_names=["j2", "j3"])
    assert no_master.qpos(np.zeros((1, 2)))[0, adr] == pytest.approx(0.1)


# ---------------------------------------------------------------------------- hand-computed poses


def panda_dh_tcp(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Franka's modified-DH table, independently of the URDF: (flange pose, tcp pose)."""
    table = [  # (a_{i-1}, d_i, alpha_{i-1})
        (0.0, 0.333, 0.0),
        (0.0, 0.0, -HALF_PI),
        (0.0, 0.316, HALF_PI),
        (0.0825, 0.0, HALF_PI),
        (-0.0825, 0.384, -HALF_PI),
        (0.0, 0.0, HALF_PI),
        (0.088, 0.0, HALF_PI),
    ]
    pose = np.eye(4)
    for (a, d, alpha), theta in zip(table, q, strict=True):
        pose = pose @ rot("x", alpha) @ trans(x=a) @ rot("z", theta) @ trans(z=d)
    flange = pose @ trans(z=0.107)
    return flange, flange @ rot("z", -math.pi / 4) @ trans(z=0.1034)


def ur5e_dh_tool0(q: np.ndarray) -> np.ndarray:
    """Universal Robots' standard-DH table, independently of the URDF: tool0 pose."""
    table = [  # (a_i, d_i, alpha_i)
        (0.0, 0.1625, HALF_PI),
        (-0.425, 0.0, 0.0),
        (-0.3922, 0.0, 0.0),
        (0.0, 0.1333, HALF_PI),
        (0.0, 0.0997, -HALF_PI),
        (0.0, 0.0996, 0.0),
    ]
    pose = np.eye(4)
    for (a, d, alpha), theta in zip(table, q, strict=True):
        pose = pose @ rot("z", theta) @ trans(z=d) @ trans(x=a) @ rot("x", alpha)
    return pose


def test_panda_zero_pose_by_hand() -> None:
    # At q = 0 all joint z axes are vertical or horizontal: the tcp sits at
    # x = a4 + a5 + a7 = 0.0825 - 0.0825 + 0.088 = 0.088,
    # z = d1 + d3 + d5 - d_flange - d_tcp = 0.333 + 0.316 + 0.384 - 0.107 - 0.1034 = 0.8226,
    # pointing down (flange z = -world z), the hand turned -pi/4 about it.
    kin = kinematics("panda")
    pose = kin.link_pose(np.zeros(8), "tcp")
    np.testing.assert_allclose(pose[:3, 3], [0.088, 0.0, 0.8226], atol=TOL)
    np.testing.assert_allclose(
        pose[:3, :3], (rot("x", math.pi) @ rot("z", -math.pi / 4))[:3, :3], atol=TOL
    )


def test_panda_ready_pose_by_hand() -> None:
    # q = [0, 0, 0, -pi/2, 0, pi/2, pi/4]: link 5 origin at (a4 + d5, 0, d1 + d3 + a4)
    # = (0.4665, 0, 0.7315); joint 7 lies a7 = 0.088 further along +x; the flange then points
    # straight down: tcp = (0.5545, 0, 0.7315 - 0.107 - 0.1034) = (0.5545, 0, 0.5211), and the
    # -pi/4 hand turn cancels q7 = pi/4, so the tcp frame is diag(1, -1, -1).
    kin = kinematics("panda")
    q = np.array([0.0, 0.0, 0.0, -HALF_PI, 0.0, HALF_PI, math.pi / 4, 0.0])
    pose = kin.link_pose(q, "tcp")
    np.testing.assert_allclose(pose[:3, 3], [0.5545, 0.0, 0.5211], atol=TOL)
    np.testing.assert_allclose(pose[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=TOL)


def test_ur5e_zero_pose_by_hand() -> None:
    # q = 0: x = a2 + a3 = -0.8172, y = -(d4 + d6) - tcp = -0.2329 - 0.09, z = d1 - d5 = 0.0628.
    kin = kinematics("ur5e")
    q = np.zeros(7)
    np.testing.assert_allclose(
        kin.link_pose(q, "tool0")[:3, 3], [-0.8172, -0.2329, 0.0628], atol=TOL
    )
    np.testing.assert_allclose(kin.link_pose(q, "tcp")[:3, 3], [-0.8172, -0.3229, 0.0628], atol=TOL)


def test_urdfs_reproduce_the_published_dh_tables() -> None:
    panda, ur5e = kinematics("panda"), kinematics("ur5e")
    for q in random_configs("panda", 25, seed=4):
        flange, tcp = panda_dh_tcp(q[:7])
        assert_pose_close(panda.link_pose(q, "panda_link8"), flange)
        assert_pose_close(panda.link_pose(q, "tcp"), tcp)
    for q in random_configs("ur5e", 25, seed=5):
        tool0 = ur5e_dh_tool0(q[:6])
        assert_pose_close(ur5e.link_pose(q, "wrist_3_link"), tool0)
        assert_pose_close(ur5e.link_pose(q, "tool0"), tool0)
        assert_pose_close(ur5e.link_pose(q, "tcp"), tool0 @ trans(z=0.09))


# ---------------------------------------------------------------------------- Jacobians


def rotation_vector(r: np.ndarray) -> np.ndarray:
    """Axis-angle vector of a rotation matrix (angles well below pi)."""
    w = 0.5 * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    s = np.linalg.norm(w)
    angle = math.atan2(s, 0.5 * (np.trace(r) - 1.0))
    return w if s < 1e-15 else w * (angle / s)


@pytest.mark.parametrize(
    ("robot", "link"),
    [
        ("panda", "tcp"),
        ("panda", "panda_leftfinger"),
        ("ur5e", "tcp"),
        ("tiny", "tcp"),
        ("tiny", "finger"),
    ],
)
def test_jacobian_matches_finite_differences(robot: str, link: str) -> None:
    kin = kinematics(robot)
    h = 1e-6
    for q in random_configs(robot, 5, seed=6):
        jac = kin.jacobian(q, link)
        assert jac.shape == (6, kin.description.n_joints)
        numeric = np.zeros_like(jac)
        for j in range(q.size):
            step = np.zeros_like(q)
            step[j] = h
            plus, minus = kin.link_pose(q + step, link), kin.link_pose(q - step, link)
            numeric[:3, j] = (plus[:3, 3] - minus[:3, 3]) / (2 * h)
            numeric[3:, j] = rotation_vector(plus[:3, :3] @ minus[:3, :3].T) / (2 * h)
        np.testing.assert_allclose(jac, numeric, atol=1e-7)


def test_jacobian_credits_mimic_joints_to_their_master() -> None:
    kin = kinematics("tiny")
    q = np.array([0.3, -0.4, 0.1])
    jac = kin.jacobian(q, "finger")
    # finger rotates about its own x axis at -2 x the rate of j1, on top of j1's own rotation
    hand_axis = kin.link_pose(q, "finger")[:3, 0]
    j1_axis = kin.link_pose(q, "arm")[:3, 2]
    np.testing.assert_allclose(jac[3:, 0], j1_axis - 2.0 * hand_axis, atol=1e-12)
    batch = random_configs("tiny", 4, seed=7)
    np.testing.assert_array_equal(
        kin.jacobians(batch, "finger"), np.stack([kin.jacobian(row, "finger") for row in batch])
    )


# ---------------------------------------------------------------------------- errors


def _robot(body: str) -> str:
    return f'<robot name="bad">{body}</robot>'


LINK_AB = '<link name="a"/><link name="b"/>'
LIMIT = '<limit lower="-1" upper="1" effort="1" velocity="1"/>'


def _joint(name: str, parent: str, child: str, jtype: str = "revolute", extra: str = LIMIT) -> str:
    return (
        f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
        f"{extra}</joint>"
    )


INVALID_URDFS = {
    "empty": ("", "URDF is empty"),
    "malformed": ('<robot name="x"><link name="a">', "not well-formed XML"),
    "not_robot": ('<model name="x"/>', r"root element is <model>, expected <robot>"),
    "no_name": ("<robot><link name='a'/></robot>", "no 'name' attribute"),
    "no_links": (_robot(""), "defines no <link>"),
    "duplicate_link": (_robot('<link name="a"/><link name="a"/>'), "link 'a' is defined more"),
    "unknown_child": (_robot(LINK_AB + _joint("j", "a", "ghost")), "child link 'ghost'"),
    "two_roots": (_robot(LINK_AB), "2 root links"),
    "loop": (
        _robot('<link name="r"/>' + LINK_AB + _joint("j1", "a", "b") + _joint("j2", "b", "a")),
        "not connected to root link 'r'",
    ),
    "two_parents": (
        _robot('<link name="c"/>' + LINK_AB + _joint("j1", "a", "c") + _joint("j2", "b", "c")),
        "child of two joints",
    ),
    "floating": (_robot(LINK_AB + _joint("j", "a", "b", "floating", "")), "type 'floating'"),
    "no_limit": (_robot(LINK_AB + _joint("j", "a", "b", "revolute", "")), "<limit>"),
    "inverted_limit": (
        _robot(
            LINK_AB
            + _joint("j", "a", "b", extra='<limit lower="1" upper="-1" effort="1" velocity="1"/>')
        ),
        "lower limit 1.0 above upper limit -1.0",
    ),
    "bad_number": (
        _robot(LINK_AB + _joint("j", "a", "b", extra=LIMIT + '<origin xyz="0 0 abc"/>')),
        "could not be parsed",
    ),
    "zero_axis": (
        _robot(LINK_AB + _joint("j", "a", "b", extra=LIMIT + '<axis xyz="0 0 0"/>')),
        "zero <axis>",
    ),
    "mimic_unknown": (
        _robot(LINK_AB + _joint("j", "a", "b", extra=LIMIT + '<mimic joint="nope"/>')),
        "mimics joint 'nope', which is not defined",
    ),
}


@pytest.mark.parametrize("case", sorted(INVALID_URDFS))
def test_invalid_urdf_raises_clear_error(case: str) -> None:
    xml, message = INVALID_URDFS[case]
    with pytest.raises(UrdfError, match=message) as info:
        load_urdf(xml, source="bad.urdf")
    assert str(info.value).startswith("bad.urdf: ")
    assert isinstance(info.value, InputError)
    with pytest.raises(UrdfError):
        MujocoKinematics(xml, source="bad.urdf")


def test_backend_argument_errors() -> None:
    kin = kinematics("panda")
    with pytest.raises(ValueError, match=r"shape \(N, n_joints\) with n_joints=8"):
        kin.link_poses(np.zeros((3, 7)), "tcp")
    with pytest.raises(ValueError, match=r"shape \(n_joints,\)"):
        kin.link_pose(np.zeros((1, 8)), "tcp")
    with pytest.raises(UrdfError, match="no link 'gripper'"):
        kin.link_pose(np.zeros(8), "gripper")
    with pytest.raises(TypeError, match="sequence of link names"):
        kin.forward_kinematics(np.zeros((1, 8)), "tcp")
    with pytest.raises(UsageError, match=r"unknown kinematics backend 'pinocchio'.*mujoco, torch"):
        make_kinematics(urdf_text("panda"), backend="pinocchio")


def test_torch_backend_without_extra_names_the_extra() -> None:
    try:
        import pytorch_kinematics  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("pytorch-kinematics is installed")
    with pytest.raises(OptionalDependencyError, match=r"pip install 'actfovea-replay\[torch\]'"):
        make_kinematics(urdf_text("panda"), backend="torch")

"""URDF meshes in the robot silhouette: resolution, bounded loading, capsule fit, reporting."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from actfovea_replay.assets import robot_urdf_path
from actfovea_replay.ingest import meshes
from actfovea_replay.ingest.meshes import (
    MeshSearch,
    SearchLayout,
    SearchRoot,
    fit_capsule,
    mesh_geometry,
    resolve_mesh,
    search_roots,
)
from actfovea_replay.model.robot_geometry import CapsuleSource
from actfovea_replay.monitor.silhouette import robot_capsules
from tests.cli_helpers import Run, run_cli

SCRIPTED = Path(__file__).resolve().parent.parent / "sample_logs" / "scripted_reach.mcap"

F64 = NDArray[np.float64]


def _cli(*args: str | Path) -> Run:
    return run_cli(*(str(arg) for arg in args))


def _rotation(roll: float, pitch: float, yaw: float) -> F64:
    """R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    matrix: F64 = rz @ ry @ rx
    return matrix


def _axis_error(a: F64, b: F64, axis: F64) -> float:
    """The angle (rad) between segment a-b and ``axis``, either way along it."""
    direction = (b - a) / np.linalg.norm(b - a)
    return math.acos(min(1.0, abs(float(direction @ axis))))


angles = st.floats(-math.pi, math.pi, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(
    radius=st.floats(0.01, 0.2),
    length_ratio=st.floats(2.5, 12.0),
    roll=angles,
    pitch=angles,
    yaw=angles,
)
def test_a_cylinder_mesh_fits_its_axis_radius_and_caps(
    radius: float, length_ratio: float, roll: float, pitch: float, yaw: float
) -> None:
    length = radius * length_ratio
    rotation = _rotation(roll, pitch, yaw)
    cylinder = trimesh.creation.cylinder(radius=radius, height=length, sections=48)
    vertices = np.asarray(cylinder.vertices) @ rotation.T + np.array([0.1, -0.2, 0.3])
    a, b, fitted = fit_capsule(vertices)
    assert _axis_error(a, b, rotation[:, 2]) < 1e-6
    assert fitted == pytest.approx(radius, rel=1e-3)
    # The ends sit on the cap centres (as the URDF cylinder primitive's do).
    assert float(np.linalg.norm(b - a)) == pytest.approx(length, rel=1e-3)
    assert (a + b) / 2 == pytest.approx([0.1, -0.2, 0.3], abs=1e-6)


def test_a_box_mesh_fits_its_longest_side_and_the_half_diagonal_of_the_others() -> None:
    box = trimesh.creation.box(extents=(0.1, 0.6, 0.2))
    a, b, radius = fit_capsule(np.asarray(box.vertices))
    assert _axis_error(a, b, np.array([0.0, 1.0, 0.0])) < 1e-6
    assert radius == pytest.approx(math.hypot(0.1, 0.2) / 2, rel=1e-6)
    assert float(np.linalg.norm(b - a)) == pytest.approx(0.6, rel=1e-6)


def test_a_ball_mesh_fits_a_sphere_about_its_centre() -> None:
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.08)
    a, b, radius = fit_capsule(np.asarray(ball.vertices))
    assert float(np.linalg.norm(b - a)) < 0.01
    assert radius == pytest.approx(0.08, rel=0.05)


def test_one_stray_vertex_does_not_inflate_the_radius() -> None:
    cylinder = trimesh.creation.cylinder(radius=0.05, height=0.4, sections=64)
    dense = cylinder.subdivide().subdivide()
    vertices = np.vstack([np.asarray(dense.vertices), [[1.0, 0.0, 0.0]]])
    _, _, radius = fit_capsule(vertices)
    assert radius == pytest.approx(0.05, rel=0.02)


# -- resolution ------------------------------------------------------------------------------


def _write_stl(path: Path, mesh: trimesh.Trimesh | None = None) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    shape = mesh if mesh is not None else trimesh.creation.cylinder(radius=0.04, height=0.3)
    data = shape.export(file_type="stl")
    assert isinstance(data, bytes)
    path.write_bytes(data)
    return path


def _roots(*paths: Path) -> tuple[SearchRoot, ...]:
    return search_roots(paths)


def test_package_uris_resolve_under_each_layout_of_a_search_root(tmp_path: Path) -> None:
    in_root = _write_stl(tmp_path / "ws" / "arm_description" / "meshes" / "a.stl")
    in_share = _write_stl(tmp_path / "prefix" / "share" / "arm_description" / "meshes" / "b.stl")
    flat = _write_stl(tmp_path / "flat" / "meshes" / "c.stl")
    search = MeshSearch(
        roots=_roots(tmp_path / "ws", tmp_path / "prefix", tmp_path / "flat"), urdf_dir=None
    )
    assert resolve_mesh("package://arm_description/meshes/a.stl", search) == in_root
    assert resolve_mesh("package://arm_description/meshes/b.stl", search) == in_share
    assert resolve_mesh("package://arm_description/meshes/c.stl", search) == flat
    with pytest.raises(meshes._SkipError, match="not found"):
        resolve_mesh("package://arm_description/meshes/none.stl", search)
    with pytest.raises(meshes._SkipError, match=r"\.\."):
        resolve_mesh("package://arm_description/../../flat/meshes/c.stl", search)
    with pytest.raises(meshes._SkipError, match="no --package-path"):
        resolve_mesh("package://arm_description/meshes/a.stl", MeshSearch())


def test_the_first_search_root_that_has_the_file_wins(tmp_path: Path) -> None:
    first = _write_stl(tmp_path / "one" / "pkg" / "m.stl")
    _write_stl(tmp_path / "two" / "pkg" / "m.stl")
    search = MeshSearch(roots=_roots(tmp_path / "one", tmp_path / "two"))
    assert resolve_mesh("package://pkg/m.stl", search) == first


def test_file_and_relative_filenames_resolve_against_the_urdf_folder(tmp_path: Path) -> None:
    mesh = _write_stl(tmp_path / "robot" / "meshes" / "a.stl")
    (tmp_path / "robot" / "urdf").mkdir()
    search = MeshSearch(urdf_dir=tmp_path / "robot" / "urdf")
    assert (
        resolve_mesh("../meshes/a.stl", search) == tmp_path / "robot" / "urdf" / "../meshes/a.stl"
    )
    assert resolve_mesh(f"file://{mesh}", MeshSearch()) == mesh
    assert resolve_mesh(str(mesh), MeshSearch()) == mesh
    with pytest.raises(meshes._SkipError, match="does not come from a file"):
        resolve_mesh("meshes/a.stl", MeshSearch())
    with pytest.raises(meshes._SkipError, match="never downloaded"):
        resolve_mesh("https://example.com/a.stl", search)


def test_the_ros_environment_is_the_fallback_and_the_flag_overrides_it(tmp_path: Path) -> None:
    environ = {
        "ROS_PACKAGE_PATH": f"{tmp_path / 'a'}:{tmp_path / 'pkg'}",
        "AMENT_PREFIX_PATH": "/opt/x",
    }
    roots = search_roots((), environ)
    assert [root.layout for root in roots] == [
        SearchLayout.ROS_PACKAGE_PATH,
        SearchLayout.ROS_PACKAGE_PATH,
        SearchLayout.AMENT_PREFIX_PATH,
    ]
    assert search_roots((tmp_path,), environ) == (
        SearchRoot(path=tmp_path, layout=SearchLayout.PACKAGE_PATH),
    )
    assert search_roots((), {}) == ()
    # A ROS_PACKAGE_PATH entry may be the package folder itself.
    mesh = _write_stl(tmp_path / "pkg" / "m.stl")
    assert resolve_mesh("package://pkg/m.stl", MeshSearch(roots=roots)) == mesh


# -- loading through a URDF ------------------------------------------------------------------


def _urdf(*visuals: str) -> str:
    links = "".join(
        f'<link name="l{i}"><visual>{visual}</visual></link>' for i, visual in enumerate(visuals)
    )
    return f'<robot name="r">{links}</robot>'


def _mesh(filename: str, scale: str | None = None, origin: str = "") -> str:
    scaled = "" if scale is None else f' scale="{scale}"'
    return f'{origin}<geometry><mesh filename="{filename}"{scaled}/></geometry>'


def test_a_mesh_is_scaled_placed_by_its_origin_and_fitted_in_the_link_frame(
    tmp_path: Path,
) -> None:
    # A 300 mm cylinder along z, in millimetres as CAD exports it.
    _write_stl(tmp_path / "pkg" / "m.stl", trimesh.creation.cylinder(radius=40.0, height=300.0))
    origin = '<origin xyz="0 0 0.5" rpy="0 1.5707963267948966 0"/>'
    xml = _urdf(_mesh("package://pkg/m.stl", "0.001 0.001 0.001", origin))
    geometry = mesh_geometry(xml, MeshSearch(roots=_roots(tmp_path)))
    assert geometry.referenced == 1
    assert geometry.loaded == ("package://pkg/m.stl",)
    (capsule,) = geometry.capsules
    assert capsule.link == "l0"
    assert capsule.source is CapsuleSource.MESH
    assert capsule.radius == pytest.approx(0.04, rel=1e-3)
    # Pitched a quarter turn: the cylinder lies along x, centred 0.5 m up.
    assert _axis_error(capsule.a, capsule.b, np.array([1.0, 0.0, 0.0])) < 1e-6
    assert (capsule.a + capsule.b) / 2 == pytest.approx([0.0, 0.0, 0.5], abs=1e-6)
    assert float(np.linalg.norm(capsule.b - capsule.a)) == pytest.approx(0.3, rel=1e-3)


def _skipped_reason(tmp_path: Path, visual: str) -> tuple[str, bool]:
    geometry = mesh_geometry(_urdf(visual), MeshSearch(roots=_roots(tmp_path)))
    assert geometry.capsules == ()
    assert geometry.referenced == 1 and geometry.loaded == ()
    (skipped,) = geometry.skipped
    return skipped.reason, skipped.found


def test_hostile_meshes_are_skipped_with_a_reason_and_the_files_are_left_alone(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "corrupt.stl").write_bytes(b"\x00\x01garbage" * 20)
    (pkg / "nan.obj").write_text("v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (pkg / "empty.obj").write_text("")
    (pkg / "big.stl").write_bytes(b"\x00" * 80 + (10**8).to_bytes(4, "little") + b"\x00" * 50)
    (pkg / "model.xyz").write_text("0 0 0\n")
    _write_stl(pkg / "ok.stl")
    before = {path.name: path.read_bytes() for path in pkg.iterdir()}
    cases = {
        "package://pkg/missing.stl": ("not found", False),
        "package://pkg/corrupt.stl": ("", True),
        "package://pkg/nan.obj": ("not finite", True),
        "package://pkg/empty.obj": ("no vertices", True),
        "package://pkg/big.stl": ("exceed the cap", True),
        "package://pkg/model.xyz": ("not read", True),
        "http://example.com/m.stl": ("never downloaded", False),
    }
    for filename, (reason, found) in cases.items():
        got, was_found = _skipped_reason(tmp_path, _mesh(filename))
        assert reason in got, filename
        assert was_found is found, filename
    for scale, reason in (("1e6 1e6 1e6", "exceeds"), ("0 1 1", "zero"), ("1 nan 1", "finite")):
        got, _ = _skipped_reason(tmp_path, _mesh("package://pkg/ok.stl", scale))
        assert reason in got, scale
    got, _ = _skipped_reason(
        tmp_path, _mesh("package://pkg/ok.stl", origin='<origin xyz="0 0 inf"/>')
    )
    assert "origin" in got
    monkeypatch.setattr(meshes, "MAX_MESH_FILE_BYTES", 100)
    got, _ = _skipped_reason(tmp_path, _mesh("package://pkg/ok.stl"))
    assert "exceeds the cap" in got
    assert {path.name: path.read_bytes() for path in pkg.iterdir()} == before


@settings(max_examples=30, deadline=None)
@given(data=st.binary(max_size=400), suffix=st.sampled_from([".stl", ".obj", ".ply", ".dae"]))
def test_any_bytes_as_a_mesh_give_a_capsule_or_a_reason_never_an_exception(
    tmp_path_factory: pytest.TempPathFactory, data: bytes, suffix: str
) -> None:
    folder = tmp_path_factory.mktemp("fuzz")
    (folder / f"m{suffix}").write_bytes(data)
    geometry = mesh_geometry(_urdf(_mesh(f"m{suffix}")), MeshSearch(urdf_dir=folder))
    assert len(geometry.capsules) + len(geometry.skipped) == 1
    for capsule in geometry.capsules:
        assert np.all(np.isfinite(capsule.a)) and np.all(np.isfinite(capsule.b))
        assert math.isfinite(capsule.radius)


def test_meshes_that_cannot_be_found_leave_the_silhouette_as_it_was() -> None:
    xml = robot_urdf_path("panda").read_text()
    geometry = mesh_geometry(xml, MeshSearch())
    assert geometry.referenced == 1 and geometry.capsules == ()
    links = ("panda_link0", "panda_link1", "panda_hand")
    before = robot_capsules(xml, links)
    after = robot_capsules(xml, links, meshes=geometry.capsules)
    assert len(before) == len(after)
    for old, new in zip(before, after, strict=True):
        assert (old.link, old.radius, old.source) == (new.link, new.radius, new.source)
        np.testing.assert_array_equal(old.a, new.a)
        np.testing.assert_array_equal(old.b, new.b)


# -- end to end ------------------------------------------------------------------------------


def _panda_with_mesh_on_disk(tmp_path: Path) -> tuple[Path, Path]:
    """The panda URDF with its base mesh as an STL under a package root: (urdf, root)."""
    xml = robot_urdf_path("panda").read_text().replace("link0.dae", "link0.stl")
    urdf = tmp_path / "urdf" / "panda.urdf"
    urdf.parent.mkdir()
    urdf.write_text(xml)
    root = tmp_path / "src"
    mesh = root / "franka_description" / "meshes" / "visual" / "link0.stl"
    _write_stl(mesh, trimesh.creation.cylinder(radius=0.06, height=0.14))
    return urdf, root


def test_audit_and_info_with_package_path_draw_the_mesh(tmp_path: Path) -> None:
    urdf, root = _panda_with_mesh_on_disk(tmp_path)
    out = tmp_path / "audit"
    run = _cli("audit", SCRIPTED, "--urdf", urdf, "--package-path", root, "-o", out)
    assert run.code == 0, run.stderr
    text = (out / "scripted_reach" / "report.json").read_text()
    geometry = json.loads(text)["robot"]["geometry"]
    assert geometry["capsules"]["mesh"] == 1
    assert geometry["meshes"] == {
        "referenced": 1,
        "loaded": 1,
        "search": "--package-path",
        "skipped": [],
    }
    assert str(tmp_path) not in text  # meshes are named by their URDF string, not the path
    info = _cli("info", SCRIPTED, "--json", "--urdf", urdf, "--package-path", root)
    assert info.code == 0, info.stderr
    (log,) = info.json()["logs"]
    assert log["robot"]["geometry"] == geometry
    assert "mesh 1" in _cli("info", SCRIPTED, "--urdf", urdf, "--package-path", root).stdout


def test_a_search_path_without_the_mesh_warns_and_audits_as_before(tmp_path: Path) -> None:
    urdf, _ = _panda_with_mesh_on_disk(tmp_path)
    empty = tmp_path / "empty"
    empty.mkdir()
    run = _cli("info", SCRIPTED, "--json", "--urdf", urdf, "--package-path", empty)
    assert run.code == 0
    assert "mesh_skipped" not in run.stderr  # the warning's text names the mesh, not its kind
    assert "link0.stl" in run.stderr and "WARNING" in run.stderr
    (log,) = run.json()["logs"]
    assert log["robot"]["geometry"]["capsules"]["mesh"] == 0
    missing = _cli("info", SCRIPTED, "--package-path", tmp_path / "nowhere")
    assert missing.code == 2

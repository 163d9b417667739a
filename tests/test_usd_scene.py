"""fit._usd_scene.read_usd_frame: one frame of a shot read from a USD stage, in world space.

Each stage is built here with usd-core and each expected value is computed with numpy from the values
authored, in the column-vector convention (``x_world = R @ [x, 1]``): a point cache under an animated
head, a UsdSkel skinned mesh (rigid on the head joint, and with a blend shape), whose joint rig space is the
mesh's rest-point space carried by the joint (skinning transform after geomBindTransform), a camera, a
distant light, and every error a user can cause (one line naming the prim and the file).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from conftest import MESHES, missing  # noqa: E402

try:
    from pxr import Gf, Usd, UsdGeom, UsdLux, UsdSkel, Vt
except ImportError:  # pragma: no cover - usd-core is a test dependency
    missing("usd-core is needed to read USD shots: run tests/run.sh (pip install 'shadingrig[usd]')")

from shadingrig.fit._usd_scene import UsdFrame, read_usd_frame  # noqa: E402
from shadingrig.rigs import Camera, ShadingRigError, load_mesh, pose_from_matrix  # noqa: E402

TIMES = (1, 2, 3, 4, 5)
CHAR_T = np.array([1.0, 0.0, 0.0])
HEAD_T = np.array([0.0, 1.5, 0.0])


@pytest.fixture(scope="module")
def suzanne():
    return load_mesh(MESHES / "suzanne.obj")


def rot_y(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def rot_x(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def rot_z(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def affine(r: np.ndarray | None = None, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    m = np.eye(4)
    if r is not None:
        m[:3, :3] = r
    m[:3, 3] = t
    return m


def apply(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ m[:3, :3].T + m[:3, 3]


def head_angle(t: float) -> float:
    return 10.0 * (t - 1.0)  # 0° at 1 to 40° at 5


def jaw(mesh, t: float) -> np.ndarray:
    """The rest points with the lower half pulled down by 0.1·(t−1)/4 (a jaw opening)."""
    v = mesh.vertices.copy()
    lower = v[:, 1] < mesh.vertices[:, 1].mean()
    v[lower, 1] -= 0.1 * (t - 1.0) / 4.0
    return v


def set_mesh(mesh: UsdGeom.Mesh, faces: np.ndarray) -> None:
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(faces)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray([int(i) for i in faces.ravel()]))


def new_stage(path: Path):
    """A new stage at ``path`` whose time codes run over TIMES."""
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetStartTimeCode(TIMES[0])
    stage.SetEndTimeCode(TIMES[-1])
    return stage


def point_cache_stage(path: Path, suzanne) -> Path:
    """/Char (translate CHAR_T) / Head (translate HEAD_T, rotateY head_angle(t) at 1..5) / Mesh (points(t) = jaw)."""
    stage = new_stage(path)
    char = UsdGeom.Xform.Define(stage, "/Char")
    char.AddTranslateOp().Set(Gf.Vec3d(*CHAR_T))
    head = UsdGeom.Xform.Define(stage, "/Char/Head")
    head.AddTranslateOp().Set(Gf.Vec3d(*HEAD_T))
    ry = head.AddRotateYOp()
    mesh = UsdGeom.Mesh.Define(stage, "/Char/Head/Mesh")
    set_mesh(mesh, suzanne.faces)
    points = mesh.CreatePointsAttr()
    for t in TIMES:
        ry.Set(head_angle(t), t)
        points.Set(Vt.Vec3fArray.FromNumpy(jaw(suzanne, t).astype(np.float32)), t)
    mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(suzanne.normals.astype(np.float32)))
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    UsdGeom.Xform.Define(stage, "/Char/Props")
    UsdGeom.Scope.Define(stage, "/Looks")
    UsdLux.SphereLight.Define(stage, "/Lights/Bulb")
    UsdGeom.Mesh.Define(stage, "/Char/Empty").CreatePointsAttr([(0, 0, 0), (1, 0, 0)])
    stage.GetRootLayer().Save()
    return path


# ---- (1) a point cache under an animated head ------------------------------------------------


def test_point_cache_vertices_and_rig_to_world_in_world(tmp_path, suzanne):
    path = point_cache_stage(tmp_path / "shot.usda", suzanne)
    frame = read_usd_frame(path, "/Char/Head/Mesh", "/Char/Head", 3.0)
    head = affine(None, CHAR_T) @ affine(None, HEAD_T) @ affine(rot_y(head_angle(3.0)))
    assert isinstance(frame, UsdFrame)
    assert frame.vertices.dtype == np.float64 and frame.vertices.shape == suzanne.vertices.shape
    np.testing.assert_allclose(frame.vertices, apply(head, jaw(suzanne, 3.0)), atol=1e-5)
    np.testing.assert_allclose(frame.rig_to_world, head, atol=1e-12)
    assert frame.faces.dtype == np.int64
    np.testing.assert_array_equal(frame.faces, suzanne.faces)
    np.testing.assert_allclose(frame.normals, suzanne.normals @ head[:3, :3].T, atol=1e-5)
    assert frame.camera is None and frame.light is None
    assert not frame.vertices.flags.writeable
    # Between samples the points and the transform are usd-core's linear interpolation.
    half = read_usd_frame(path, "/Char/Head/Mesh", "/Char/Head", 2.5)
    np.testing.assert_allclose(half.rig_to_world, affine(None, CHAR_T + HEAD_T) @ affine(rot_y(15.0)), atol=1e-12)


def test_polygons_are_fanned_in_order_holes_dropped_and_left_handed_reversed(tmp_path):
    stage = Usd.Stage.CreateNew(str(tmp_path / "quads.usda"))
    mesh = UsdGeom.Mesh.Define(stage, "/M")
    mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0), (2, 1, 0), (3, 0, 0)])
    mesh.CreateFaceVertexCountsAttr([4, 2, 3, 3])  # a quad, a line (left out), a hole, a triangle
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 3, 1, 4, 1, 4, 5, 4, 6, 5])
    mesh.CreateHoleIndicesAttr([2])
    stage.GetRootLayer().Save()
    frame = read_usd_frame(tmp_path / "quads.usda", "/M", "/M", 1.0)
    np.testing.assert_array_equal(frame.faces, [[0, 1, 2], [0, 2, 3], [4, 6, 5]])
    assert frame.normals is None
    np.testing.assert_array_equal(frame.rig_to_world, np.eye(4))
    mesh.CreateOrientationAttr(UsdGeom.Tokens.leftHanded)
    stage.GetRootLayer().Save()
    np.testing.assert_array_equal(read_usd_frame(tmp_path / "quads.usda", "/M", "/M", 1.0).faces, [[0, 2, 1], [0, 3, 2], [4, 5, 6]])


def test_a_changed_file_is_read_again(tmp_path, suzanne):
    """The kept stage is opened again when its file changes on disk (here rewritten as text, as a DCC re-export does)."""
    path = point_cache_stage(tmp_path / "shot.usda", suzanne)
    before = read_usd_frame(path, "/Char/Head/Mesh", "/Char/Head", 1.0)
    text = path.read_text()
    assert text.count("xformOp:translate = (1, 0, 0)") == 1
    path.write_text(text.replace("xformOp:translate = (1, 0, 0)", "xformOp:translate = (5, 0, 0)"))
    st = os.stat(path)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # a later modification time, whatever the clock's resolution
    after = read_usd_frame(path, "/Char/Head/Mesh", "/Char/Head", 1.0)
    np.testing.assert_allclose(after.vertices - before.vertices, np.tile([4.0, 0, 0], (len(before.vertices), 1)), atol=1e-5)
    np.testing.assert_allclose(after.rig_to_world[:3, 3] - before.rig_to_world[:3, 3], [4.0, 0, 0], atol=1e-12)


# ---- (2) a UsdSkel skinned mesh -----------------------------------------------------------------

ROOT_T = np.array([0.0, 0.0, 2.0])
SKEL_T = np.array([0.5, 0.0, 0.0])
BIND_HEAD = np.array([0.0, 1.5, 0.0])
BIND_ROT = rot_z(90.0)  # the DCC's joint orientation (a bone along the joint's X): no part of rig space
GEOM_BIND = affine(rot_y(25.0), (0.1, 1.4, 0.2))  # the mesh's rest space in skeleton space, not the joint's


def gf(m: np.ndarray) -> Gf.Matrix4d:
    """A column-vector 4×4 as Gf's row-vector matrix."""
    return Gf.Matrix4d(m.T.tolist())


def head_rotation(t: float) -> Gf.Quatf:
    """The head joint's local rotation: its bind orientation BIND_ROT, then head_angle(t) about the skeleton's Y."""
    return Gf.Quatf(gf(affine(rot_y(head_angle(t)) @ BIND_ROT)).ExtractRotationQuat())


def skel_stage(path: Path, suzanne, blend_shape: bool = False) -> Path:
    """/Char (SkelRoot, translate ROOT_T) / Skel (Skeleton, translate SKEL_T; joints root, root/head; the head
    bound at BIND_HEAD turned by BIND_ROT) with an animation turning the head 0° at 1 to 40° at 5 about Y;
    /Char/Body: suzanne in its own rest space, geomBindTransform GEOM_BIND (not the head's bind transform),
    all weights 1 on the head joint, optionally a blend shape ``open`` (the jaw offset at t = 5) whose weight
    goes 0 → 1 over 1..5 (the animation also drives a ``smile`` the mesh does not have)."""
    stage = new_stage(path)
    root = UsdSkel.Root.Define(stage, "/Char")
    root.AddTranslateOp().Set(Gf.Vec3d(*ROOT_T))
    skel = UsdSkel.Skeleton.Define(stage, "/Char/Skel")
    skel.AddTranslateOp().Set(Gf.Vec3d(*SKEL_T))
    skel.CreateJointsAttr(["root", "root/head"])
    bind_head = gf(affine(BIND_ROT, BIND_HEAD))
    skel.CreateBindTransformsAttr([Gf.Matrix4d(1), bind_head])
    skel.CreateRestTransformsAttr([Gf.Matrix4d(1), bind_head])
    anim = UsdSkel.Animation.Define(stage, "/Char/Skel/Anim")
    anim.CreateJointsAttr(["root", "root/head"])
    anim.CreateTranslationsAttr([Gf.Vec3f(0, 0, 0), Gf.Vec3f(*BIND_HEAD)])
    anim.CreateScalesAttr([Gf.Vec3h(1, 1, 1), Gf.Vec3h(1, 1, 1)])
    rotations = anim.CreateRotationsAttr()
    for t in (1, 5):
        rotations.Set([Gf.Quatf(1, 0, 0, 0), head_rotation(t)], t)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    body = UsdGeom.Mesh.Define(stage, "/Char/Body")
    body.AddTranslateOp().Set(Gf.Vec3d(9, 9, 9))  # a skinned prim's own transform plays no part (UsdSkel)
    set_mesh(body, suzanne.faces)
    body.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(suzanne.vertices.astype(np.float32)))
    binding = UsdSkel.BindingAPI.Apply(body.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    n = len(suzanne.vertices)
    binding.CreateJointIndicesPrimvar(False, 1).Set(Vt.IntArray([1] * n))
    binding.CreateJointWeightsPrimvar(False, 1).Set(Vt.FloatArray([1.0] * n))
    binding.CreateGeomBindTransformAttr(gf(GEOM_BIND))
    if blend_shape:
        offsets = jaw(suzanne, 5.0) - suzanne.vertices
        moved = np.flatnonzero(np.abs(offsets).sum(axis=1) > 0)
        shape = UsdSkel.BlendShape.Define(stage, "/Char/Body/open")
        shape.CreateOffsetsAttr(Vt.Vec3fArray.FromNumpy(offsets[moved].astype(np.float32)))
        shape.CreatePointIndicesAttr(Vt.IntArray([int(i) for i in moved]))
        binding.CreateBlendShapesAttr(["open"])
        binding.CreateBlendShapeTargetsRel().SetTargets([shape.GetPath()])
        anim.CreateBlendShapesAttr(["smile", "open"])  # another order than the mesh's: usd-core remaps the weights
        weights = anim.CreateBlendShapeWeightsAttr()
        weights.Set(Vt.FloatArray([0.7, 0.0]), 1)
        weights.Set(Vt.FloatArray([0.7, 1.0]), 5)
    stage.GetRootLayer().Save()
    return path


SKEL_TO_WORLD = affine(None, ROOT_T) @ affine(None, SKEL_T)  # SkelRoot, then the skeleton prim


def head_skinning(t: float) -> np.ndarray:
    """The head joint's skinning transform in skeleton space: its pose at t times its inverse bind transform
    (BIND_ROT cancels: the turn about Y at the joint)."""
    pose = affine(rot_y(head_angle(t)) @ BIND_ROT, BIND_HEAD)
    return pose @ np.linalg.inv(affine(BIND_ROT, BIND_HEAD))


def skinned_head(t: float) -> np.ndarray:
    """Where UsdSkel puts a rest point weighted fully to the head: skelLocalToWorld · skinXf · geomBind."""
    return SKEL_TO_WORLD @ head_skinning(t) @ GEOM_BIND


def test_skinned_mesh_is_posed_by_usd_skinning_and_the_joint_is_the_rig_space(tmp_path, suzanne):
    path = skel_stage(tmp_path / "skel.usda", suzanne)
    frame = read_usd_frame(path, "/Char/Body", "/Char/Skel:root/head", 3.0)
    head = skinned_head(3.0)  # the quaternions' slerp half way: 20°
    np.testing.assert_allclose(frame.vertices, apply(head, suzanne.vertices), atol=1e-5)
    np.testing.assert_array_equal(frame.faces, suzanne.faces)
    assert frame.normals is None
    # Rig space is the mesh's rest-point space carried by the joint: the skinned points taken into it are the rest points.
    np.testing.assert_allclose(frame.rig_to_world, head, atol=1e-6)
    rest = pose_from_matrix(frame.rig_to_world).point_to_rig(frame.vertices)
    np.testing.assert_allclose(rest, suzanne.vertices, atol=1e-5)
    literal = SKEL_TO_WORLD @ affine(rot_y(head_angle(3.0)) @ BIND_ROT, BIND_HEAD)  # the joint's own world transform
    assert np.abs(frame.rig_to_world - literal).max() > 0.5
    # At the bind pose rig space is where the mesh was bound: skelLocalToWorld · geomBind.
    bind = read_usd_frame(path, "/Char/Body", "/Char/Skel:root/head", 1.0)
    np.testing.assert_allclose(bind.rig_to_world, SKEL_TO_WORLD @ GEOM_BIND, atol=1e-6)
    np.testing.assert_allclose(pose_from_matrix(bind.rig_to_world).point_to_rig(bind.vertices), suzanne.vertices, atol=1e-5)
    # The root (never animated, bound at the identity): skinXf = I.
    root = read_usd_frame(path, "/Char/Body", "/Char/Skel:root", 3.0)
    np.testing.assert_allclose(root.rig_to_world, SKEL_TO_WORLD @ GEOM_BIND, atol=1e-12)


def add_static_triangle(path: Path) -> None:
    """Add ``/Static``, one unanimated triangle, to the stage at ``path``."""
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh.Define(stage, "/Static")
    mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    mesh.CreateFaceVertexCountsAttr([3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2])
    stage.GetRootLayer().Save()


def test_joint_rig_space_of_a_mesh_the_skeleton_does_not_skin(tmp_path, suzanne):
    """A mesh with no binding to the skeleton has no geomBindTransform: the joint's rig space is its skinning
    transform under the skeleton's local-to-world (at the bind pose, skeleton space)."""
    path = skel_stage(tmp_path / "skel.usda", suzanne)
    add_static_triangle(path)
    frame = read_usd_frame(path, "/Static", "/Char/Skel:root/head", 3.0)
    np.testing.assert_allclose(frame.rig_to_world, SKEL_TO_WORLD @ head_skinning(3.0), atol=1e-6)
    np.testing.assert_allclose(read_usd_frame(path, "/Static", "/Char/Skel:root/head", 1.0).rig_to_world, SKEL_TO_WORLD, atol=1e-6)


def test_blend_shapes_are_applied_before_skinning(tmp_path, suzanne):
    path = skel_stage(tmp_path / "blend.usda", suzanne, blend_shape=True)
    frame = read_usd_frame(path, "/Char/Body", "/Char/Skel:root/head", 3.0)
    np.testing.assert_allclose(frame.vertices, apply(skinned_head(3.0), jaw(suzanne, 3.0)), atol=1e-5)
    # In rig space the skinned, shape-keyed points are the rest mesh with its blend shape alone.
    np.testing.assert_allclose(pose_from_matrix(frame.rig_to_world).point_to_rig(frame.vertices), jaw(suzanne, 3.0), atol=1e-5)


# ---- (3) a camera, (4) a distant light --------------------------------------------------------------


def camera_light_stage(path: Path, suzanne) -> Path:
    point_cache_stage(path, suzanne)
    stage = Usd.Stage.Open(str(path))
    rig = UsdGeom.Xform.Define(stage, "/CamRig")
    rig.AddTranslateOp().Set(Gf.Vec3d(0, 1, 5))
    rig.AddRotateYOp().Set(30.0)
    cam = UsdGeom.Camera.Define(stage, "/CamRig/Cam")
    cam.CreateFocalLengthAttr(50.0)
    cam.CreateVerticalApertureAttr(24.0)
    cam.CreateHorizontalApertureAttr(36.0)
    ortho = UsdGeom.Camera.Define(stage, "/Ortho")
    ortho.CreateProjectionAttr(UsdGeom.Tokens.orthographic)
    ortho.CreateVerticalApertureAttr(20.0)
    ortho.AddTranslateOp().Set(Gf.Vec3d(0, 0, 10))
    sun = UsdLux.DistantLight.Define(stage, "/Lights/Sun")
    sun.AddRotateYOp().Set(30.0)
    sun.AddRotateXOp().Set(-45.0)
    stage.GetRootLayer().Save()
    return path


def test_camera_in_world_space(tmp_path, suzanne):
    path = camera_light_stage(tmp_path / "cam.usda", suzanne)
    frame = read_usd_frame(path, "/Char/Head/Mesh", "/Char/Head", 2.0, camera_prim="/CamRig/Cam", width=320, height=240)
    cam = frame.camera
    r = rot_y(30.0)
    np.testing.assert_allclose(cam["position"], [0, 1, 5], atol=1e-12)
    np.testing.assert_allclose(np.subtract(cam["target"], cam["position"]), r @ [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(cam["up"], [0, 1, 0], atol=1e-12)
    assert cam["projection"] == "perspective" and (cam["width"], cam["height"]) == (320, 240)
    assert cam["fov"] == pytest.approx(math.degrees(2 * math.atan(24.0 / (2 * 50.0))), abs=1e-9)
    assert Camera.from_dict(cam).fov == pytest.approx(cam["fov"])
    ortho = read_usd_frame(path, "/Char/Head/Mesh", "/Char/Head", 2.0, camera_prim="/Ortho").camera
    assert ortho["projection"] == "orthographic" and ortho["ortho_height"] == pytest.approx(2.0)
    assert "fov" not in ortho and (ortho["width"], ortho["height"]) == (512, 512)
    np.testing.assert_allclose(ortho["target"], [0, 0, 9], atol=1e-12)
    Camera.from_dict(ortho)


@pytest.mark.parametrize("offset", ["horizontalApertureOffset", "verticalApertureOffset"])
def test_a_camera_with_lens_shift_is_refused_naming_it(tmp_path, suzanne, offset):
    """shadingrig's cameras have no lens shift: a shifted camera's pixels would not be the paintings' pixels."""
    path = camera_light_stage(tmp_path / "shift.usda", suzanne)
    stage = Usd.Stage.Open(str(path))
    stage.GetPrimAtPath("/CamRig/Cam").GetAttribute(offset).Set(1.5)
    stage.GetRootLayer().Save()
    with pytest.raises(ShadingRigError) as e:
        read_usd_frame(path, "/Char/Head/Mesh", "/Char/Head", 2.0, camera_prim="/CamRig/Cam")
    one_line(e, "shift.usda", "/CamRig/Cam", "lens shift", offset, "1.5", "offsets 0")
    assert read_usd_frame(path, "/Char/Head/Mesh", "/Char/Head", 2.0, camera_prim="/Ortho").camera  # the other camera reads


def test_distant_light_direction_towards_the_light(tmp_path, suzanne):
    path = camera_light_stage(tmp_path / "sun.usda", suzanne)
    frame = read_usd_frame(path, "/Char/Head/Mesh", "/Char/Head", 2.0, light_prim="/Lights/Sun")
    expected = rot_y(30.0) @ rot_x(-45.0) @ [0, 0, 1]  # xformOpOrder [rotateY, rotateX]: X first, then Y
    np.testing.assert_allclose(frame.light, expected, atol=1e-12)
    assert np.linalg.norm(frame.light) == pytest.approx(1.0)


# ---- (5) errors -------------------------------------------------------------------------------------


def one_line(excinfo, *names: str) -> str:
    msg = str(excinfo.value)
    assert "\n" not in msg, msg
    for name in names:
        assert name in msg, (name, msg)
    return msg


def test_file_missing_or_unreadable(tmp_path, capfd):
    with pytest.raises(ShadingRigError) as e:
        read_usd_frame(tmp_path / "nope.usda", "/Char/Head/Mesh", "/Char/Head", 1.0)
    one_line(e, "nope.usda", "does not exist")
    bad = tmp_path / "bad.usda"
    bad.write_text("#usda 1.0\n(((garbage")
    with pytest.raises(ShadingRigError) as e:
        read_usd_frame(bad, "/Char/Head/Mesh", "/Char/Head", 1.0)
    one_line(e, "bad.usda", "cannot read")
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(ShadingRigError) as e:
        read_usd_frame(text, "/Char/Head/Mesh", "/Char/Head", 1.0)
    one_line(e, "notes.txt", "file format")
    assert "Traceback" not in capfd.readouterr().err


@pytest.mark.parametrize(
    "kwargs, names",
    [
        (dict(mesh_prim="/Char/Head/Mesj"), ["/Char/Head/Mesj", "Mesh prims there", "/Char/Head/Mesh"]),
        (dict(mesh_prim="Char/Head/Mesh"), ["Char/Head/Mesh", "absolute prim path"]),
        (dict(rig_space_prim="/Char/Haed"), ["/Char/Haed", "/Char/Head"]),
        (dict(camera_prim="/Cam"), ["/Cam", "no prim"]),
        (dict(mesh_prim="/Char/Head"), ["/Char/Head", "is a Xform, not a Mesh", "/Char/Head/Mesh"]),
        (dict(rig_space_prim="/Looks"), ["/Looks", "is a Scope, not a Xformable"]),
        (dict(camera_prim="/Char/Head"), ["/Char/Head", "not a Camera"]),
        (dict(light_prim="/Lights/Bulb"), ["/Lights/Bulb", "is a SphereLight, not a DistantLight"]),
        (dict(time=9.0), ["/Char/Head/Mesh", "time code 9", "1 to 5", "the stage's range is 1 to 5"]),
        (dict(time=0.5), ["/Char/Head/Mesh", "time code 0.5"]),
        (dict(mesh_prim="/Char/Empty"), ["/Char/Empty", "has no faces"]),
        (dict(time=math.nan), ["time code nan"]),
    ],
)
def test_user_errors_are_one_line_naming_prim_and_file(tmp_path, suzanne, capfd, kwargs, names):
    path = point_cache_stage(tmp_path / "shot.usda", suzanne)
    args = dict(mesh_prim="/Char/Head/Mesh", rig_space_prim="/Char/Head", time=3.0) | kwargs
    with pytest.raises(ShadingRigError) as e:
        read_usd_frame(path, args.pop("mesh_prim"), args.pop("rig_space_prim"), args.pop("time"), **args)
    one_line(e, "shot.usda", *names)
    assert "Traceback" not in capfd.readouterr().err


def test_rig_space_time_outside_its_samples(tmp_path, suzanne):
    path = point_cache_stage(tmp_path / "shot.usda", suzanne)
    add_static_triangle(path)
    assert read_usd_frame(path, "/Static", "/Char/Props", 100.0).vertices.shape == (3, 3)  # nothing animated
    with pytest.raises(ShadingRigError) as e:
        read_usd_frame(path, "/Static", "/Char/Head", 100.0)
    one_line(e, "shot.usda", "rig space prim /Char/Head", "time code 100")


def test_skeleton_errors(tmp_path, suzanne, capfd):
    path = skel_stage(tmp_path / "skel.usda", suzanne)
    with pytest.raises(ShadingRigError) as e:
        read_usd_frame(path, "/Char/Body", "/Char/Skel:head", 3.0)
    one_line(e, "skel.usda", "/Char/Skel", "'head'", "root/head")
    with pytest.raises(ShadingRigError) as e:
        read_usd_frame(path, "/Char/Body", "/Char/Skel:root/neck", 3.0)
    one_line(e, "skel.usda", "/Char/Skel", "'root/neck'")
    with pytest.raises(ShadingRigError) as e:
        read_usd_frame(path, "/Char/Body", "/Char/Body:root/head", 3.0)
    one_line(e, "skel.usda", "/Char/Body", "not a Skeleton")
    with pytest.raises(ShadingRigError) as e:
        read_usd_frame(path, "/Char/Body", "/Char/Skel:root/head", 7.0)
    one_line(e, "skel.usda", "/Char/Body", "time code 7", "1 to 5")
    assert "Traceback" not in capfd.readouterr().err

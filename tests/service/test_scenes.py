"""glTF scenes (service/scenes.py) of parts built here with known features, and of corrections: node
names and structure, the Z-up root, poses to 1e-9, feature geometry from the construction, colours."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from cadloc.alignment.correction import correct
from cadloc.alignment.model import Assembly
from cadloc.cad.model import Pose
from cadloc.service import scenes
from tests.alignment.builders import MM, base_plate, collared_pin, features, observe, pose

HOLE_D, SQUARE, THICK = 8.0, 10.4, 10.0  # mm, the base plate's construction


@pytest.fixture(scope="module")
def parts(tmp_path_factory):
    d = tmp_path_factory.mktemp("scene-parts")
    plate = features(base_plate(round_holes=[(-30, 0)], square_holes=[(30, 0)]), "plate", d)
    pin = features(collared_pin(), "pin", d)
    return {"plate": plate, "pin": pin}


def glb_json(data: bytes) -> dict:
    """The JSON chunk of a GLB (magic, version, length, then the JSON chunk's length and type)."""
    assert data[:4] == b"glTF" and struct.unpack("<I", data[4:8])[0] == 2
    n, kind = struct.unpack("<II", data[12:20])
    assert kind == 0x4E4F534A  # "JSON"
    return json.loads(data[20 : 20 + n])


def load(data: bytes) -> trimesh.Scene:
    return trimesh.load(trimesh.util.wrap_as_stream(data), file_type="glb")


def world_name(scene: trimesh.Scene) -> str:
    """trimesh keeps its own synthetic base frame called "world": the file's `world` node comes back
    under another name, as the one child of that base."""
    [w] = [n for n, parent in scene.graph.transforms.parents.items() if parent == scene.graph.base_frame]
    return w


def local(scene: trimesh.Scene, name: str) -> np.ndarray:
    """A node's transform relative to the file's `world` node (the Z-up world frame)."""
    return scene.graph.get(frame_to=name, frame_from=world_name(scene))[0]


def vertices(scene: trimesh.Scene, name: str) -> np.ndarray:
    """A node's geometry vertices in its part's frame (the node's own frame)."""
    geom = scene.graph[name][1]
    return np.asarray(scene.geometry[geom].vertices, float)


def test_the_root_node_world_turns_z_up_into_y_up(parts):
    data = scenes.to_glb(scenes.part_scene(parts["plate"]))
    doc = glb_json(data)
    [root] = doc["scenes"][0]["nodes"]
    world = doc["nodes"][root]
    assert world["name"] == "world"
    m = np.array(world["matrix"]).reshape(4, 4).T  # glTF matrices are column-major
    assert np.allclose(m @ [0, 0, 1, 0], [0, 1, 0, 0]) and np.allclose(m @ [1, 0, 0, 0], [1, 0, 0, 0])
    assert np.isclose(np.linalg.det(m[:3, :3]), 1.0)
    assert [doc["nodes"][i]["name"] for i in world["children"]] == ["plate"]


def test_part_scene_has_the_mesh_and_every_feature_as_a_named_node(parts):
    pf = parts["plate"]
    scene = load(scenes.to_glb(scenes.part_scene(pf)))
    names = set(scene.graph.nodes)
    ids = [f.id for f in (*pf.planes, *pf.holes, *pf.polygonal_holes, *pf.pegs)]
    assert {"plate", "plate/features"} | {f"plate/{i}" for i in ids} <= names
    assert {f"plate/{p}/resting" for p in pf.resting_planes} <= names
    assert not {f"plate/{p.id}/resting" for p in pf.planes if p.id not in pf.resting_planes} & names
    assert np.allclose(local(scene, "plate"), np.eye(4))
    assert np.allclose(vertices(scene, "plate"), pf.mesh.vertices, atol=1e-7)  # float32 in the file


def test_hole_and_polygon_nodes_carry_the_constructed_radius_depth_and_outline(parts):
    pf = parts["plate"]
    scene = load(scenes.to_glb(scenes.part_scene(pf)))
    [hole] = pf.holes
    v = vertices(scene, f"plate/{hole.id}")
    a, d = hole.axis.point, hole.axis.direction
    along = (v - a) @ d
    radial = np.linalg.norm((v - a) - np.outer(along, d), axis=1)
    assert np.isclose(along.max() - along.min(), THICK * MM, atol=1e-6)  # the axis segment: the depth
    assert np.isclose(radial.max(), HOLE_D / 2 * MM, atol=1e-6)  # the circles: the radius
    assert np.isclose(np.abs(hole.axis.point[:2] - [-30 * MM, 0]).max(), 0, atol=1e-6)
    [square] = pf.polygonal_holes
    v = vertices(scene, f"plate/{square.id}")
    off = v - square.axis.point
    x = square.x_dir / np.linalg.norm(square.x_dir)
    y = np.cross(square.axis.direction, x)
    ends = np.abs(off @ x) > 1e-6  # the outline corners (the axis segment has none off the axis)
    assert np.allclose(np.abs(off[ends] @ x), SQUARE / 2 * MM, atol=1e-6)
    assert np.allclose(np.abs(off[ends] @ y), SQUARE / 2 * MM, atol=1e-6)


def test_plane_patches_cover_their_faces(parts):
    pf = parts["plate"]
    scene = load(scenes.to_glb(scenes.part_scene(pf)))
    top = next(p for p in pf.planes if p.normal[2] > 0.99 and p.point[2] > (THICK - 0.1) * MM)
    patch = scene.geometry[scene.graph[f"plate/{top.id}"][1]]
    dist = (np.asarray(patch.vertices) - top.point) @ top.normal
    assert np.all(dist > 0) and np.all(dist < 1e-4)  # on the face, lifted a hair towards the outside
    expected = (100 * 60 - np.pi * (HOLE_D / 2) ** 2 - SQUARE**2) * MM**2
    assert np.isclose(patch.area, expected, rtol=2e-3)  # the tessellated circle is a polygon


@pytest.fixture(scope="module")
def pinned(parts):
    """A pin observed off its hole, corrected onto it: a real Correction (a free spin about the hole)."""
    asm = Assembly("pin", {"plate": "plate", "a": "pin"}, "plate", (("a", ("plate",)),))
    true = pose(-30, 0, 0)
    obs = {
        "plate": observe(Pose.identity()),
        "a": observe(true, (3.0, -2.0, 4.0), Rotation.from_euler("xyz", [4, -3, 50], degrees=True)),
    }
    corr = correct(asm, {"plate": parts["plate"], "pin": parts["pin"]}, obs)
    return corr, {k: o.pose for k, o in obs.items()}


def test_correction_scene_puts_every_instance_at_its_corrected_pose_with_ghosts_and_spin(parts, pinned):
    corr, observed = pinned
    by_instance = {"plate": parts["plate"], "a": parts["pin"]}
    data = scenes.to_glb(scenes.correction_scene(corr, by_instance, observed))
    doc = glb_json(data)
    [root] = doc["scenes"][0]["nodes"]
    beside = {doc["nodes"][i]["name"] for i in doc["nodes"][root]["children"]}
    alternatives = {f"{n}/alternative" for n, pc in corr.parts.items() if pc.alternative}
    assert beside == {"plate", "a", "plate/observed", "a/observed", "a/spin"} | alternatives
    scene = load(data)
    for name, pc in corr.parts.items():
        assert np.allclose(local(scene, name), pc.pose.matrix(), atol=1e-9, rtol=0)
        assert np.allclose(local(scene, f"{name}/observed"), observed[name].matrix(), atol=1e-9, rtol=0)
        if pc.alternative:
            alt = Pose.from_dict(pc.alternative["pose"]).matrix()
            assert np.allclose(local(scene, f"{name}/alternative"), alt, atol=1e-9, rtol=0)
    pc = corr.parts["a"]
    assert pc.free == ("spin",) and np.allclose(pc.pose.position, [-30 * MM, 0, 0], atol=1e-9)
    q, u = pc.spin_axis
    line = vertices(scene, "a/spin")
    off = line - q
    assert np.allclose(np.linalg.norm(off - np.outer(off @ u, u), axis=1), 0, atol=1e-6)  # on the spin axis
    assert {"a/features"} | {f"a/{h.id}" for h in parts["pin"].pegs} <= set(scene.graph.nodes)
    meshes = {n["name"]: doc["meshes"][n["mesh"]] for n in doc["nodes"] if "mesh" in n}
    nodes = {n["name"]: n for n in doc["nodes"]}
    assert nodes["a"]["extras"] == {
        "instance": "a",
        "status": pc.status,
        "confidence": pc.confidence,
        "part": parts["pin"].id,
    }
    ghost = doc["materials"][meshes["a/observed"]["primitives"][0]["material"]]
    assert ghost["alphaMode"] == "BLEND" and ghost["pbrMetallicRoughness"]["baseColorFactor"][3] < 0.5
    body = doc["materials"][meshes["a"]["primitives"][0]["material"]]
    rgba = body["pbrMetallicRoughness"]["baseColorFactor"]
    assert np.allclose(rgba, scenes.status_color(pc.status, pc.confidence), atol=1 / 255)  # trimesh stores 8 bits


def test_statuses_alternatives_and_unplaced_instances_from_a_correction_document(parts):
    p = lambda x: {"position": [x, 0.0, 0.0], "orientation": [0.0, 0.0, 0.0, 1.0]}  # noqa: E731
    turned = {"position": [0.01, 0.02, 0.03], "orientation": Rotation.from_euler("z", 0.3).as_quat().tolist()}
    doc = {
        "parts": {
            "plate": {"status": "corrected", "pose": p(0.0), "confidence": 1.0, "alternative": None},
            "a": {"status": "low_confidence", "pose": p(0.05), "confidence": 0.6, "alternative": {"pose": turned}},
            "b": {"status": "infeasible", "pose": p(-0.05), "confidence": 0.0, "alternative": None},
            "c": {"status": "unobserved", "pose": None, "confidence": 0.0, "alternative": None},
        }
    }
    by_instance = {"plate": parts["plate"], "a": parts["pin"], "b": parts["pin"], "c": parts["pin"]}
    data = scenes.to_glb(scenes.correction_scene(doc, by_instance, {}, features=False))
    gl = glb_json(data)
    nodes = {n["name"]: n for n in gl["nodes"]}
    assert set(nodes) == {"world", "plate", "a", "b", "c", "a/alternative"}
    assert "mesh" not in nodes["c"] and nodes["c"]["extras"]["placed"] is False and "matrix" not in nodes["c"]
    scene = load(data)
    want = np.eye(4)
    want[:3, :3] = Rotation.from_quat(turned["orientation"]).as_matrix()
    want[:3, 3] = turned["position"]
    assert np.allclose(local(scene, "a/alternative"), want, atol=1e-12)
    colors = {}
    for name in ("plate", "a", "b"):
        mat = gl["materials"][gl["meshes"][nodes[name]["mesh"]]["primitives"][0]["material"]]
        colors[name] = np.array(mat["pbrMetallicRoughness"]["baseColorFactor"])
    assert len({tuple(c) for c in colors.values()}) == 3
    assert colors["plate"][1] > colors["plate"][0]  # corrected: green
    assert colors["b"][0] > colors["b"][1]  # infeasible: red
    # a lower confidence is paler: nearer white in every channel
    assert np.all(
        np.array(scenes.status_color("corrected", 0.2))[:3] > np.array(scenes.status_color("corrected", 1))[:3]
    )


def test_bad_inputs_are_scene_errors_with_a_sentence(parts):
    ok = {"status": "corrected", "pose": {"position": [0, 0, 0], "orientation": [0, 0, 0, 1]}, "confidence": 1.0}
    with pytest.raises(scenes.SceneError, match="No part features for instance"):
        scenes.correction_scene({"parts": {"x": ok}}, {}, {})
    with pytest.raises(scenes.SceneError, match="used twice"):
        scenes.correction_scene({"parts": {"world": ok}}, {"world": parts["pin"]}, {})
    with pytest.raises(scenes.SceneError, match="not a valid Correction entry"):
        scenes.correction_scene({"parts": {"x": {"pose": ok["pose"]}}}, {"x": parts["pin"]}, {})
    with pytest.raises(scenes.SceneError, match="must be a Correction document"):
        scenes.correction_scene({"poses": {}}, {}, {})
    with pytest.raises(scenes.SceneError, match="no part"):
        scenes.part_scene([])


def test_an_assembly_files_parts_are_drawn_at_their_placements(parts):
    import dataclasses

    moved = dataclasses.replace(parts["pin"], name="pin_2", placement=pose(10, 20, 30))
    scene = load(scenes.to_glb(scenes.part_scene([parts["plate"], moved])))
    assert np.allclose(local(scene, "plate"), np.eye(4))
    assert np.allclose(local(scene, "pin_2")[:3, 3], [0.01, 0.02, 0.03], atol=1e-12)
    assert "pin_2/features" in scene.graph.nodes

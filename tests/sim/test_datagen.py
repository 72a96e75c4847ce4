"""sim.datagen: the data set's layout and label values, determinism, and trials that
label a known-good spot good and a known-bad spot bad."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from sim.datagen import DatagenConfig, SceneJob, generate, scene_seed
from sim.datagen.config import BIN, heightmap_grid, layout
from sim.datagen.grasp_trials import N_ANGLES, candidate_mask, jaw_orientation, run_grasp_trials, try_grasp
from sim.datagen.scene import Capture, Scene, cast
from sim.datagen.suction_trials import BAD, GOOD, UNLABELLED, SuctionTrial, label_image, try_suction
from sim.datagen.writer import VIEW_FOLDERS
from sim.objects import ObjectSpec, data_path, pool_indices, pool_object_set
from sim.pb import p
from sim.world import SimWorld

#: Small scenes: few objects, few trials (a scene takes ~1-2 s).
TINY = DatagenConfig(objects=4, suction_trials=8, grasp_trials=3)


def tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(f.relative_to(root)): f.read_bytes() for f in sorted(root.rglob("*")) if f.is_file()}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Two test scenes made in one process."""
    root = tmp_path_factory.mktemp("data")
    summaries = generate(root, ["test"], 2, 7, TINY, workers=1)
    return root, summaries


# -- object pools and seeds ---------------------------------------------------------------

def test_known_and_novel_pools_split_the_random_urdfs_in_halves():
    known, novel = set(pool_indices("known")), set(pool_indices("novel"))
    assert len(known) == len(novel) == 500 and not known & novel and known | novel == set(range(1000))
    specs = pool_object_set(3, 8, "novel")
    assert all(int(Path(s.urdf).stem) in novel and not s.known for s in specs)
    assert all(0.6 <= s.scale <= 1.0 for s in specs) and len({s.name for s in specs}) == 8
    assert pool_object_set(3, 8, "novel") == specs
    with pytest.raises(ValueError, match="pool"):
        pool_indices("seen")


def test_a_scene_seed_depends_on_base_seed_split_and_index_only():
    assert scene_seed(0, "test", 3) == scene_seed(0, "test", 3)
    assert len({scene_seed(0, "test", 3), scene_seed(1, "test", 3), scene_seed(0, "train", 3),
                scene_seed(0, "test", 4)}) == 4


# -- layout ------------------------------------------------------------------------------

def test_layout_files_and_label_values(dataset):
    root, summaries = dataset
    split = root / "test"
    assert (split / "scenes.txt").read_text() == "000000\n000001\n"
    meta = json.loads((root / "dataset.json").read_text())
    assert meta["format"] == "pickfirst-affordance-dataset/1"
    assert meta["splits"]["test"]["pool"] == "novel" and meta["splits"]["test"]["scenes"] == 2
    for s in summaries:
        scene = json.loads((split / "scene" / f"{s.scene}.json").read_text())
        assert scene["heightmap"]["shape"] == [200, 300] and scene["heightmap"]["resolution"] == 0.002
        assert [v["sample"] for v in scene["views"]] == [f"{s.scene}-0", f"{s.scene}-1"]
        assert all(int(o["urdf_index"]) % 2 == 1 and not o["known"] for o in scene["objects"])
        for v in scene["views"]:
            for folder in VIEW_FOLDERS:
                assert (split / folder / f"{v['sample']}{'.txt' if 'camera' in folder else '.png'}").is_file()
            depth = cv2.imread(str(split / "depth-input" / f"{v['sample']}.png"), cv2.IMREAD_UNCHANGED)
            assert depth.dtype == np.uint16 and depth.shape == (480, 640)
            assert 6000 < np.median(depth[depth > 0]) < 9000  # 0.1 mm: the floor is ~0.75 m away
            label = cv2.imread(str(split / "label" / f"{v['sample']}.png"), cv2.IMREAD_UNCHANGED)
            assert label.dtype == np.uint8 and label.shape == (480, 640)
            assert set(np.unique(label)) <= {BAD, GOOD, UNLABELLED}
            trials = [t for t in scene["suction_trials"] if t["sample"] == v["sample"]]
            for t in trials:  # each attempt's verdict is at its pixel
                u, vv = t["pixel"]
                assert label[vv, u] == (GOOD if t["good"] else BAD)
            assert np.count_nonzero(label != UNLABELLED) <= 13 * len(trials)  # discs of radius 2
            K = np.loadtxt(split / "camera-intrinsics" / f"{v['sample']}.txt")
            T = np.loadtxt(split / "camera-pose" / f"{v['sample']}.txt")
            assert K.shape == (3, 3) and T.shape == (4, 4)
            np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6)
        grasps = json.loads((split / "grasp-label" / f"{s.scene}.json").read_text())["grasps"]
        assert len(grasps) == s.grasp_trials == 3
        for g in grasps:
            col, row = g["pixel"]
            assert 0 <= col < 300 and 0 <= row < 200 and 0 <= g["angle"] < np.pi and g["width"] == 0.11
            assert isinstance(g["good"], bool) and (g["object"] is not None) == g["good"]


def test_label_image_paints_a_disc_on_the_same_object_only():
    seg = np.full((20, 20), -1, np.int32)
    seg[:, :10] = 5
    seg[:, 10:] = 6
    cap = Capture("c", None, None, None, None, None, seg)  # type: ignore[arg-type]
    trials = [SuctionTrial(0, (9, 5), 5, np.zeros(3), np.zeros(3), True, "ok"),
              SuctionTrial(0, (4, 15), 5, np.zeros(3), np.zeros(3), False, "edge")]
    label = label_image(cap, trials, radius=2)
    assert label[5, 9] == GOOD and label[5, 10] == UNLABELLED and label[5, 7] == GOOD and label[5, 6] == UNLABELLED
    assert np.count_nonzero(label == GOOD) == 9  # the disc of 13 less the 4 pixels across the border
    assert np.count_nonzero(label == BAD) == 13
    assert np.array_equal(label_image(cap, trials, radius=0) != UNLABELLED,
                          np.isin(np.arange(400).reshape(20, 20), [5 * 20 + 9, 15 * 20 + 4]))


# -- determinism -------------------------------------------------------------------------

def test_same_seed_same_files_whatever_the_workers(dataset, tmp_path):
    root, _ = dataset
    generate(tmp_path, ["test"], 2, 7, TINY, workers=2)
    a, b = tree_bytes(root / "test"), tree_bytes(tmp_path / "test")
    assert a.keys() == b.keys() and all(a[k] == b[k] for k in a), [k for k in a if a[k] != b.get(k)]
    assert (root / "dataset.json").read_bytes() == (tmp_path / "dataset.json").read_bytes()


def test_arc_scenes_keep_novel_items_out_of_training():
    from sim.arc_items import KNOWN_ITEMS, NOVEL_ITEMS
    from sim.datagen.scene import scene_objects

    arc = DatagenConfig(objects=5, object_set="arc", camera_noise=True)
    test = scene_objects(SceneJob("out", "test", 0, scene_seed(3, "test", 0), arc))
    assert len(test) == 5 and all(o.name in NOVEL_ITEMS and not o.known for o in test)
    train = scene_objects(SceneJob("out", "train", 0, scene_seed(3, "train", 0), arc))
    items = [o for o in train if o.name in KNOWN_ITEMS]
    blobs = [o for o in train if o.name.startswith("blob")]
    assert len(items) == 3 and len(blobs) == 2 and all(o.known for o in train)
    assert all(int(Path(o.urdf).stem) % 2 == 0 for o in blobs)  # the known pool: even indices
    with pytest.raises(ValueError, match="object_set must be one of"):
        DatagenConfig(object_set="ycb")


def test_scenes_as_ray_tasks_on_a_local_instance_make_the_same_files(dataset, tmp_path):
    pytest.importorskip("ray", reason="the Ray path needs the 'ray' extra (make venv installs it)")
    root, _ = dataset
    seen = []
    summaries = generate(tmp_path, ["test"], 2, 7, TINY, workers=2, ray_address="local", on_scene=seen.append)
    assert sorted(s.scene for s in seen) == ["000000", "000001"] == [s.scene for s in summaries]
    a, b = tree_bytes(root / "test"), tree_bytes(tmp_path / "test")
    assert a.keys() == b.keys() and all(a[k] == b[k] for k in a), [k for k in a if a[k] != b.get(k)]
    assert (root / "dataset.json").read_bytes() == (tmp_path / "dataset.json").read_bytes()


def test_without_ray_the_ray_path_is_one_clear_line(tmp_path, monkeypatch, capsys):
    import builtins

    from executive.cli import main

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray":
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    code = main(["sim", "datagen", "--out", str(tmp_path / "d"), "--split", "test", "--scenes", "1",
                 "--objects", "2", "--ray", "local", "--quiet"])
    assert code == 2
    assert "--ray needs Ray: pip install 'pickfirst[ray]'" in capsys.readouterr().err


def test_another_seed_other_labels_and_existing_folders_are_kept(dataset, tmp_path):
    root, _ = dataset
    generate(tmp_path, ["test"], 1, 8, TINY, workers=1)
    assert (tmp_path / "test" / "label" / "000000-0.png").read_bytes() != \
        (root / "test" / "label" / "000000-0.png").read_bytes()
    with pytest.raises(FileExistsError, match="overwrite"):
        generate(tmp_path, ["test"], 1, 8, TINY)
    generate(tmp_path, ["test"], 1, 7, TINY, overwrite=True)
    assert (tmp_path / "test" / "label" / "000000-0.png").read_bytes() == \
        (root / "test" / "label" / "000000-0.png").read_bytes()


# -- trials on known spots ---------------------------------------------------------------

def box(name: str, porous: bool = False, scale: float = 1.0) -> ObjectSpec:
    return ObjectSpec(name=name, urdf=data_path("cube_small.urdf"), mass=0.1, color=(0.8, 0.2, 0.2),
                      porous=porous, scale=scale)


@pytest.fixture
def box_scene():
    """The data-set cell with a 5 cm box lying flat at (0.1, 0.05) and a porous one at (-0.1, -0.05)."""
    world = SimWorld(layout(), [box("box"), box("sponge", porous=True)], seed=1, source=BIN.name, settle_steps=60)
    world.set_pose("box", (0.1, 0.05, 0.026))
    world.set_pose("sponge", (-0.1, -0.05, 0.026))
    job = SceneJob("unused", "test", 0, 1, TINY)
    scene = Scene(job, world, [], [], heightmap_grid(0.002), p.saveState(physicsClientId=world.client))
    yield scene
    world.close()


def surface_below(scene: Scene, x: float, y: float):
    bodies, points, normals = cast(scene.world.client, [(x, y, 0.5)], [(x, y, -0.01)])
    return int(bodies[0]), points[0], normals[0]


def test_suction_on_a_flat_box_top_is_good_on_the_floor_or_a_porous_box_bad(box_scene):
    world = box_scene.world
    body, point, normal = surface_below(box_scene, 0.1, 0.05)
    assert body == world.body_of("box") and normal[2] > 0.99
    assert try_suction(box_scene, body, point, normal) == (True, "ok")
    body, point, normal = surface_below(box_scene, 0.0, 0.15)  # the bin floor
    assert body in world.static_bodies
    assert try_suction(box_scene, body, point, normal) == (False, "no-contact")
    body, point, normal = surface_below(box_scene, -0.1, -0.05)
    assert try_suction(box_scene, body, point, normal) == (False, "porous")
    body, point, normal = surface_below(box_scene, 0.1 + 0.02, 0.05)  # the cup's lip overhangs the edge
    assert try_suction(box_scene, body, point, normal) == (False, "edge")
    # every trial started from the saved scene: the box is where it was
    np.testing.assert_allclose(world.position("box"), (0.1, 0.05, 0.025), atol=0.003)


def test_grasp_across_a_box_is_good_on_the_empty_floor_bad(box_scene):
    world = box_scene.world
    good, reason, body = try_grasp(box_scene, 0.1, 0.05, 0.0, 0.11, top=0.05, clear_z=0.12)
    assert (good, reason, body) == (True, "held", world.body_of("box"))
    good, reason, body = try_grasp(box_scene, 0.1, 0.05, np.pi / 4, 0.11, top=0.05, clear_z=0.12)
    assert good, reason  # the 7 cm diagonal fits the 11 cm opening
    assert try_grasp(box_scene, 0.0, 0.15, 0.0, 0.11, top=0.0, clear_z=0.12) == (False, "empty", None)


def test_grasp_candidates_are_where_the_fingers_have_room():
    """A 4 cm x 14 cm bar 5 cm tall on the floor (2 mm cells): jaws opened to 11 cm fit
    across its 4 cm side (angle 0: along x) but not along its 14 cm length (angle 90
    degrees), nor where a finger would land on a neighbour or off the grid."""
    height = np.zeros((100, 150), np.float32)
    height[15:85, 60:80] = 0.05  # the bar: rows (y) 14 cm, cols (x) 4 cm
    on_object = height > 0
    mask = candidate_mask(height, on_object, 0.11, 0.002)
    assert mask.shape == (N_ANGLES, 100, 150)
    assert mask[0, 50, 70] and mask[0, 20:80, 60:80].all()  # across the bar, along its length
    assert not mask[N_ANGLES // 2].any()  # along the bar: a finger would stand on it
    assert not mask[:, ~on_object].any()  # only cells on an object
    blocked = height.copy()
    blocked[40:60, 84:120] = 0.04  # a 4 cm tall neighbour 8 mm beside the bar, where its +x fingers land
    mask = candidate_mask(blocked, blocked > 0, 0.11, 0.002)
    assert not mask[0, 45:55, 60:80].any()
    assert mask[0, 18:22, 60:80].all()  # the fingers (6 cm long) clear of the neighbour
    post = height.copy()
    post[55:60, 97:103] = 0.04  # a 1 cm post 1-2 cm along the +x finger of a grasp at (row 50, col 70)
    mask = candidate_mask(post, post > 0, 0.11, 0.002)
    assert not mask[0, 50, 70] and mask[0, 30, 70]
    near_edge = np.zeros((100, 150), np.float32)
    near_edge[40:60, 5:15] = 0.05  # 2 cm from the grid's edge: the -x finger is off the grid
    assert not candidate_mask(near_edge, near_edge > 0, 0.11, 0.002)[0].any()


def test_candidate_trials_follow_the_uniform_ones_and_say_so(box_scene):
    """The uniform trials draw from the generator first, so a data set made without
    candidates has the same attempts as before; the candidates, over the box, hold it."""
    rng = np.random.default_rng(5)
    uniform = run_grasp_trials(box_scene, 2, 0.11, np.random.default_rng(5))
    trials = run_grasp_trials(box_scene, 2, 0.11, rng, candidates=4)
    assert [t.pixel for t in trials[:2]] == [t.pixel for t in uniform]
    assert [t.sampler for t in trials] == ["uniform"] * 2 + ["candidate"] * 4
    assert all(t.good and t.body in box_scene.object_bodies() for t in trials[2:]), trials[2:]


def test_jaw_orientation_closes_the_fingers_along_the_angle():
    for angle in (0.0, np.pi / 8, np.pi / 2, 3 * np.pi / 4):
        R = np.asarray(p.getMatrixFromQuaternion(jaw_orientation(angle))).reshape(3, 3)
        np.testing.assert_allclose(R[:, 2], (0, 0, -1), atol=1e-9)  # pointing down
        slide = R[:, 1]  # the fingers slide along the tool's y axis
        assert abs(abs(slide @ (np.cos(angle), np.sin(angle), 0.0)) - 1.0) < 1e-9


# -- dense seal-model labels ---------------------------------------------------------------

def test_dense_seal_labels_cover_the_objects_and_agree_with_the_seal_model():
    from sim.datagen.scene import build_scene, pixel_rays
    from sim.datagen.suction_trials import seal_labels
    from sim.suction_model import evaluate_seal

    cfg = DatagenConfig(objects=4, suction_trials=0, grasp_trials=0, porous_fraction=0.5)
    scene = build_scene(SceneJob("unused", "test", 0, scene_seed(11, "test", 0), cfg))
    try:
        cap = scene.captures[0]
        label = seal_labels(scene, 0, 4)
        objects = np.isin(cap.segmentation, list(scene.object_bodies())) & (cap.depth > 0)
        assert label.shape == cap.segmentation.shape and set(np.unique(label)) <= {BAD, GOOD, UNLABELLED}
        seen = cap.depth > 0
        assert np.all(label[~objects & seen] == BAD)  # the bin: the cup picks nothing there
        assert np.all(label[~seen] == UNLABELLED)
        assert (label[objects] != UNLABELLED).mean() > 0.8  # nearly every object pixel has a label
        assert (label == GOOD).any() and (label == BAD).any()
        # each grid point's verdict is the seal model's there (a sample of them)
        world = scene.world
        grid = [(u, v) for v in range(2, label.shape[0], 4) for u in range(2, label.shape[1], 4)
                if objects[v, u]][::37]
        starts, ends = pixel_rays(cap.spec, np.array(grid))
        hit, points, normals = cast(world.client, starts, ends)
        world.effector.teleport(np.array([0.0, 0.0, 50.0]), (1.0, 0.0, 0.0, 0.0))
        checked = 0
        for (u, v), body, point, normal in zip(grid, hit, points, normals):
            if int(body) not in scene.object_bodies():
                continue
            seal = evaluate_seal(world.client, int(body), point, -normal, world.masses()[int(body)],
                                 world.porous()[int(body)], world.effector.cup)
            assert label[v, u] == (GOOD if seal.sealed else BAD)
            checked += 1
        assert checked >= 10
        # a porous object never seals
        for body, is_porous in world.porous().items():
            if is_porous:
                assert not (label[cap.segmentation == body] == GOOD).any()
    finally:
        scene.close()
    with pytest.raises(ValueError, match="stride"):
        seal_labels(scene, 0, 0)

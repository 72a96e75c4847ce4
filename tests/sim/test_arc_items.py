"""The ARC 2017 items as sim objects: the fixed split, bad item folders, cached assets,
scenes of real products in the tote, a catalog of every item."""
import logging
import os
import shutil

import numpy as np
import pytest

from sim.arc_items import (
    ITEM_TYPES,
    KNOWN_ITEMS,
    NOVEL_ITEMS,
    POROUS_ITEMS,
    ItemError,
    arc_object_set,
    default_items_folder,
    read_items,
)
from sim.item_assets import prepare
from sim.layout import default_layout
from sim.pb import p
from sim.world import SimWorld

ITEMS = default_items_folder()
needs_items = pytest.mark.skipif(not ITEMS.is_dir(), reason=f"ARC items not found at {ITEMS} (set PICKFIRST_ARC_DATA)")


def test_split_is_fixed_disjoint_and_balanced():
    assert len(KNOWN_ITEMS) == len(NOVEL_ITEMS) == 20
    assert not set(KNOWN_ITEMS) & set(NOVEL_ITEMS)
    assert POROUS_ITEMS & set(KNOWN_ITEMS) and POROUS_ITEMS & set(NOVEL_ITEMS)  # a mesh container on each side


@needs_items
def test_every_item_is_read_and_in_the_split():
    items = read_items()
    assert not items.problems
    assert sorted(items.items) == sorted(KNOWN_ITEMS + NOVEL_ITEMS)
    for side in (KNOWN_ITEMS, NOVEL_ITEMS):
        types = {items.get(n).type for n in side}
        assert types == set(ITEM_TYPES)  # every type is both known and novel
        heavy = [n for n in side if items.get(n).weight > 0.85]
        assert len(heavy) == 1  # hand_weight known, epsom_salts novel
        assert any(items.get(n).mesh is None for n in side)  # proxies on both sides


@pytest.fixture
def item_copy(tmp_path):
    """A private copy of three real items, to break."""
    if not ITEMS.is_dir():
        pytest.skip(f"ARC items not found at {ITEMS}")
    for name in ("flashlight", "crayons", "mesh_cup", "fiskars_scissors"):
        shutil.copytree(ITEMS / name, tmp_path / name, copy_function=shutil.copyfile)
        for root, dirs, files in os.walk(tmp_path / name):
            for d in dirs:
                os.chmod(os.path.join(root, d), 0o755)
            for f in files:
                os.chmod(os.path.join(root, f), 0o644)
    return tmp_path


@pytest.mark.parametrize("damage, file, message", [
    (lambda d: (d / "top.jpg").unlink(), "top.jpg", "missing"),
    (lambda d: (d / "top.jpg").write_bytes(b"not a jpeg"), "top.jpg", "not a readable image"),
    (lambda d: (d / "info.json").write_text("{ weight: "), "info.json", "not valid JSON"),
    (lambda d: (d / "info.json").write_text('{"weight": -1, "dimensions": [0.1, 0.1, 0.1], "type": "box"}'),
     "info.json", "'weight' must be a positive"),
    (lambda d: (d / "info.json").write_text('{"weight": 0.1, "dimensions": [0.1, 0.1], "type": "box"}'),
     "info.json", "three positive numbers"),
    (lambda d: (d / "mesh" / "mesh.obj").write_text(""), "mesh.obj", "empty file"),
])
def test_a_broken_item_is_left_out_with_its_name_and_file(item_copy, caplog, damage, file, message):
    damage(item_copy / "crayons")
    with caplog.at_level(logging.WARNING, logger="sim.arc_items"):
        items = read_items(item_copy)
    assert sorted(items.items) == ["fiskars_scissors", "flashlight", "mesh_cup"]
    warning = " ".join(r.getMessage() for r in caplog.records)
    assert "item crayons" in warning and file in warning and message in warning
    with pytest.raises(ItemError, match="the scene needs crayons, which is left out") as info:
        items.get("crayons")
    assert file in str(info.value)


def test_a_corrupt_mesh_is_reported_when_prepared(item_copy, tmp_path):
    (item_copy / "crayons" / "mesh" / "mesh.obj").write_text("v 0 0 0\nf 1 2 3\n")
    items = read_items(item_copy)
    with pytest.raises(ItemError, match="item crayons: .*mesh.obj: a face refers to vertex"):
        prepare(items.get("crayons"), root=tmp_path / "cache")


def test_a_scene_that_needs_a_broken_item_is_refused_before_anything_is_built(item_copy):
    (item_copy / "flashlight" / "top.jpg").unlink()
    items = read_items(item_copy)
    built = []
    with pytest.raises(ItemError, match="needs flashlight"):
        for seed in range(40):  # some seed's 2-item scene draws the flashlight (known 0, novel 2)
            arc_object_set(items, seed, 2, known_share=0.0, assets=lambda item: built.append(item))
    assert all(b.name != "flashlight" for b in built)


def test_assets_are_cached_and_rebuilt_when_the_item_changes(item_copy, tmp_path):
    items = read_items(item_copy)
    cache = tmp_path / "cache"
    first = prepare(items.get("flashlight"), root=cache)
    stamp = os.stat(first.urdf).st_mtime_ns
    assert prepare(items.get("flashlight"), root=cache) == first
    assert os.stat(first.urdf).st_mtime_ns == stamp  # read from the cache, not rebuilt
    info = item_copy / "flashlight" / "info.json"
    info.write_text(info.read_text().replace("0.052", "0.053"))
    changed = prepare(read_items(item_copy).get("flashlight"), root=cache)
    assert changed.urdf != first.urdf and os.path.exists(changed.urdf)


def test_scanned_and_proxy_items_load_at_their_size_with_a_texture(item_copy, tmp_path):
    items = read_items(item_copy)
    client = p.connect(p.DIRECT)
    try:
        for name in ("crayons", "mesh_cup"):  # a scan, and a cylinder proxy (never scanned)
            item = items.get(name)
            assets = prepare(item, root=tmp_path / "cache")
            assert os.path.getsize(assets.texture) > 0 and os.path.getsize(assets.collision) > 0
            body = p.loadURDF(assets.urdf, physicsClientId=client)
            lo, hi = p.getAABB(body, physicsClientId=client)
            size = np.sort(np.asarray(hi) - np.asarray(lo))
            assert size[-1] == pytest.approx(max(item.dimensions), abs=0.02)
    finally:
        p.disconnect(client)


@needs_items
def test_a_scene_of_items_is_drawn_by_seed_half_known():
    items = read_items()
    fake = lambda item: type("A", (), {"urdf": item.name, "texture": item.photo})()  # noqa: E731
    a = arc_object_set(items, 7, 10, assets=fake)
    assert [s.name for s in a] == [s.name for s in arc_object_set(items, 7, 10, assets=fake)]
    assert [s.name for s in a] != [s.name for s in arc_object_set(items, 8, 10, assets=fake)]
    assert sum(s.known for s in a) == 5
    assert all(s.mass == items.get(s.name).weight for s in a)
    assert all((s.name in POROUS_ITEMS) == s.porous for s in a)
    with pytest.raises(ItemError, match="needs 21 known"):
        arc_object_set(items, 7, 42, assets=fake)


@needs_items
def test_ten_items_settle_inside_the_tote_in_seconds():
    items = read_items()
    specs = arc_object_set(items, 3, 10)
    world = SimWorld(default_layout(), specs, seed=3)
    try:
        assert sorted(world.contents("tote")) == sorted(s.name for s in specs)
        color, depth = world.render("tote-0")
        assert color.reshape(-1, 3).std(axis=0).min() > 20  # textured products, not one flat colour
    finally:
        world.close()


@needs_items
@pytest.mark.parametrize("seed", [9101, 25454, 101])
def test_twenty_items_all_start_inside_the_tote_at_rest_also_one_that_slid_off_the_pile(seed):
    # seed 9101: the tissue box and the index cards, perched on the pile, slid over the wall
    # while the scene settled, after every product had been checked in; seed 25454: the
    # mesh cup, dropped again onto the top of the pile three times, stayed on the wall;
    # seed 101: the bath sponge slid into bin-b in the first seconds after the scene was built
    items = read_items()
    specs = arc_object_set(items, seed, 20)
    world = SimWorld(default_layout(), specs, seed=seed)
    try:
        assert sorted(world.contents("tote")) == sorted(s.name for s in specs)
        world.step(960)  # four seconds untouched: nothing was still on its way out
        assert sorted(world.contents("tote")) == sorted(s.name for s in specs)
    finally:
        world.close()


def test_packaged_goods_collide_as_one_hull_and_irregular_items_as_a_decomposition(item_copy, tmp_path):
    items = read_items(item_copy)

    def hulls(name: str) -> int:
        with open(prepare(items.get(name), root=tmp_path / "cache").collision) as f:
            return sum(1 for line in f if line.startswith("o "))
    assert hulls("crayons") == 0  # a box: one mesh, which pybullet collides as its convex hull
    assert 2 <= hulls("fiskars_scissors") <= 16  # V-HACD, capped


@pytest.mark.parametrize("name", ["flashlight", "band_aid_tape", "speed_stick"])
def test_an_item_lying_as_it_was_scanned_shows_its_top_to_the_cameras(name):
    """These scans are wound inwards and pybullet's renderer culls faces seen from behind:
    lying as scanned, the cameras saw through the top to the inside of the bottom (the
    flashlight's top 2.4 cm low, the band-aid box's 4 cm), and the item got no grasp."""
    from sim.arc_items import item_spec
    from sim.render import cam_to_world, render

    world = SimWorld(default_layout(), [], seed=0, settle_steps=0)
    try:
        world.add_object(item_spec(read_items().get(name)), (0.0, 0.0, 0.2), p.getQuaternionFromEuler([0.0, 0.0, 0.3]),
                         settle_steps=0)
        body = world.body_of(name)
        top = p.getAABB(body, physicsClientId=world.client)[1][2]
        spec = world.cameras["tote-0"]
        seg: list = []
        _, depth = render(world.client, spec, world.rng, segmentation=seg)
        rows, cols = np.nonzero(seg[0] == body)
        z = depth[rows, cols]
        seen = cam_to_world(spec) @ np.stack([(cols - spec.cx) * z / spec.fx, (rows - spec.cy) * z / spec.fy, z,
                                              np.ones_like(z)])
        assert top - np.percentile(seen[2], 95) < 0.01
    finally:
        world.close()


@pytest.mark.parametrize("name", ["tissue_box", "flashlight"])
def test_where_a_scan_has_holes_the_cameras_see_the_solid_physics_has(name):
    """The turntable scans miss sides (the tissue box's, the flashlight's ends) where pybullet
    collides a solid hull: lying on such a side, the tissue box looked like a hollow ring
    to the cameras and drew grasps on its "walls" that landed on its side. Rays from all
    round aimed at the item's centre meet its visual no deeper than its collision shape
    (before: 43 % and 53 % of them more than 1 cm deeper)."""
    prepared = prepare(read_items().get(name))
    client = p.connect(p.DIRECT)
    try:
        visual = p.createMultiBody(0, p.createCollisionShape(p.GEOM_MESH, fileName=prepared.visual,
                                                             flags=p.GEOM_FORCE_CONCAVE_TRIMESH,
                                                             physicsClientId=client), physicsClientId=client)
        solid = p.createMultiBody(0, p.createCollisionShape(p.GEOM_MESH, fileName=prepared.collision,
                                                            physicsClientId=client),
                                  basePosition=(2.0, 0.0, 0.0), physicsClientId=client)
        n = 300
        k = np.arange(n) + 0.5
        polar, turn = np.arccos(1 - 2 * k / n), np.pi * (1 + 5 ** 0.5) * k  # evenly round a sphere
        starts = 0.5 * np.stack([np.cos(turn) * np.sin(polar), np.sin(turn) * np.sin(polar), np.cos(polar)], 1)

        def depth(body, offset):
            hits = p.rayTestBatch((starts + offset).tolist(), [list(offset)] * n, physicsClientId=client)
            return np.array([h[2] if h[0] == body else 1.0 for h in hits]) * 0.5

        deeper = depth(visual, (0.0, 0.0, 0.0)) - depth(solid, (2.0, 0.0, 0.0))
        assert np.mean(deeper > 0.01) < 0.05
    finally:
        p.disconnect(client)

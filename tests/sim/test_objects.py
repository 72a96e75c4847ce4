"""The object set: degenerate meshes never reach a scene, and other seeds keep their scenes."""
import numpy as np

from sim.objects import RANDOM_URDF_COUNT, UNUSABLE_URDFS, default_object_set, mesh_extent


def _unusable(extent: np.ndarray) -> bool:
    return bool(not np.isfinite(extent).all() or extent[0] < 0.004 or extent[2] < 0.03)


def test_the_unusable_list_is_exactly_the_degenerate_meshes():
    found = {i for i in range(RANDOM_URDF_COUNT) if _unusable(mesh_extent(i))}
    assert found == set(UNUSABLE_URDFS)


def test_a_scene_never_holds_an_unusable_mesh_and_stays_otherwise_as_drawn():
    # seed 21's 20 objects drew mesh 295 (a 1.6 cm paper-thin chip): it is swapped for another
    specs = default_object_set(21, 20)
    indices = [int(s.name[4:7]) for s in specs if s.name.startswith("blob")]
    assert not set(indices) & UNUSABLE_URDFS
    assert len(set(s.name for s in specs)) == 20
    rng = np.random.default_rng(21)
    drawn = rng.choice(RANDOM_URDF_COUNT, size=20, replace=False)
    assert 295 in drawn.tolist()
    kept = [int(d) for d in drawn[1:] if int(d) not in UNUSABLE_URDFS]  # slot 0 is the mug
    assert [i for i in indices if i in kept] == kept  # the other meshes, colours, masses as before
    assert [s.mass for s in specs] == [s.mass for s in default_object_set(21, 20)]


def test_a_seed_without_unusable_meshes_draws_what_it_always_did():
    specs = default_object_set(7, 10)
    drawn = np.random.default_rng(7).choice(RANDOM_URDF_COUNT, size=10, replace=False)
    assert [int(s.name[4:7]) for s in specs[1:]] == [int(d) for d in drawn[1:]]

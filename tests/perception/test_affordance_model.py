"""perception.affordance_model: trained FCNs behind the maps the cell's proposals come from."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from perception.affordance_model import GraspNet, SuctionNet
from perception.affordance_training import MODEL_FORMAT
from perception.grasp import grasp_affordance, grasp_proposals
from perception.nets.affordance import FLUSH_GRASP_HEAD, GRASP_DOWN_HEAD, GraspFCN, SuctionFCN
from perception.suction import suction_affordance
from perception.types import Bounds, Heightmap
from perception_scenes import Box, render, top_down

WIDTH = 4  # a tiny trunk: the tests check bookkeeping, not skill


def write_model(path, kind: str, heads=("grasp-down",)):
    torch.manual_seed(0)
    net = SuctionFCN(18, WIDTH, 0.5) if kind == "suction" else GraspFCN(18, WIDTH, 16, 0.5)
    torch.save({"format": MODEL_FORMAT, "kind": kind, "config": {"depth": 18, "width": WIDTH, "scale": 0.5},
                "state_dict": net.state_dict(), "trained": {"steps": 0, "heads": list(heads)}}, path)
    return path


def box_views():
    boxes = [Box((-0.04, -0.03, 0.0), (0.04, 0.03, 0.05)), Box((0.06, 0.02, 0.0), (0.1, 0.08, 0.03), (200, 200, 40))]
    cams = [top_down(0.0, 0.0, 0.5), top_down(0.02, 0.01, 0.55)]
    return [render(T, boxes)[0] for T in cams]


def test_suction_maps_are_the_networks_on_the_geometrys_valid_pixels(tmp_path):
    net = SuctionNet.load(write_model(tmp_path / "s.pt", "suction"))
    views = box_views()
    masks = [v.depth > 0 for v in views]
    batched = net.affordances(views)
    one_by_one = [net.affordances([v])[0] for v in views]
    for b, o in zip(batched, one_by_one):  # one forward pass for all views, the same maps
        np.testing.assert_allclose(b, o, atol=1e-5)
    for view, mask, smap, aff in zip(views, masks, net.maps(views, masks), batched):
        geometry = suction_affordance(view, foreground=mask)
        np.testing.assert_array_equal(smap.valid, geometry.valid)
        np.testing.assert_array_equal(smap.normals_world, geometry.normals_world)
        np.testing.assert_allclose(smap.affordance[smap.valid], aff[smap.valid], atol=1e-6)
        assert (smap.affordance[~smap.valid] == 0).all()


def bar_map() -> Heightmap:
    h = np.zeros((100, 120), np.float32)
    h[30:70, 55:65] = 0.05  # 2 cm across x, 8 cm along y
    return Heightmap(color=np.full(h.shape + (3,), 90, np.uint8), height=h, foreground=h > 0,
                     observed=np.ones(h.shape, bool), filled=np.zeros(h.shape, bool),
                     bounds=Bounds((0.4, 0.64), (-0.1, 0.1), (0.0, 0.3)), resolution=0.002)


def test_grasp_rescore_keeps_the_geometry_and_maps_its_rotations_onto_the_fcns(tmp_path):
    net = GraspNet.load(write_model(tmp_path / "g.pt", "grasp"))
    assert not net.flush_head  # the model says only grasp down was trained
    geometry = grasp_affordance(bar_map())
    assert (geometry.confidence > 0).any()
    fcn = net.affordances(geometry.heightmap)
    assert fcn.shape == (16, 2, 100, 120)
    scored = net.rescore(geometry)
    for r in range(16):  # the geometry's rotation r (22.5 degrees, a full turn) is the FCN's 2r mod 16
        k = (2 * r) % 16
        feasible = geometry.confidence[r] > 0
        np.testing.assert_allclose(scored.confidence[r][feasible], fcn[k, GRASP_DOWN_HEAD][feasible], atol=1e-6)
        assert (scored.confidence[r][~feasible] == 0).all()
        np.testing.assert_allclose(np.degrees(geometry.angles[r]) % 180, k * 11.25, atol=1e-4)
    np.testing.assert_array_equal(scored.width, geometry.width)
    np.testing.assert_array_equal(scored.flush_confidence, geometry.flush_confidence)  # untrained head: not used
    props = grasp_proposals(scored, max_proposals=5)
    best = props[0]
    col, row = best.pixel  # the best proposal is the network's best feasible grasp
    assert best.score == pytest.approx(float(scored.confidence[:8].max()), abs=1e-6)


def test_a_trained_flush_head_scores_the_flush_grasps(tmp_path):
    net = GraspNet.load(write_model(tmp_path / "g.pt", "grasp", heads=("grasp-down", "flush")))
    assert net.flush_head
    h = np.zeros((100, 120), np.float32)
    h[5:45, 4:16] = 0.05  # against the left wall
    hm = Heightmap(color=np.zeros(h.shape + (3,), np.uint8), height=h, foreground=h > 0,
                   observed=np.ones(h.shape, bool), filled=np.zeros(h.shape, bool),
                   bounds=Bounds((0.4, 0.64), (-0.1, 0.1), (0.0, 0.3)), resolution=0.002)
    geometry = grasp_affordance(hm)
    assert (geometry.flush_confidence > 0).any()
    fcn = net.affordances(hm)
    scored = net.rescore(geometry)
    k = (2 * np.arange(16)) % 16
    feasible = geometry.flush_confidence > 0
    np.testing.assert_allclose(scored.flush_confidence[feasible], fcn[k, FLUSH_GRASP_HEAD][feasible], atol=1e-6)


def test_a_model_of_the_other_kind_is_refused(tmp_path):
    with pytest.raises(ValueError, match="grasp model, not a suction one"):
        SuctionNet.load(write_model(tmp_path / "g.pt", "grasp"))
    with pytest.raises(ValueError, match="suction model, not a grasp one"):
        GraspNet.load(write_model(tmp_path / "s.pt", "suction"))
    with pytest.raises(ValueError, match="no such model file"):
        SuctionNet.load(tmp_path / "missing.pt")

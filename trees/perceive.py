"""Perceive the source bin: capture its cameras, fuse a heightmap, propose suction points and grasps."""
from __future__ import annotations

import dataclasses

import cv2
import numpy as np
from py_trees.common import Status

from hal.types import RGBDFrame
from perception.geometry import backproject, transform_points
from perception.grasp import FINGER_WIDTH, flush_sweep_clear, grasp_affordance, grasp_proposals
from perception.heightmap import fuse_heightmap
from perception.suction import suction_affordance, suction_proposals
from perception.suction_quality import seal_quality
from perception.surface_colour import patch_colour
from perception.target_prior import target_histogram, target_likelihood
from perception.types import GRASP_DOWN, Bounds, CameraView, GraspProposal
from trees.base import TaskBehaviour
from trees.checks import reconcile_source, still_in_source
from trees.motion import above
from trees.tools import can_grasp

FLOOR_MARGIN = 0.006  # metres above the bin floor that count as an object
WALL_MARGIN = 0.01  # metres inside the walls
DOUBTFUL_SCORE = 0.5  # flush grasps the sweep or slot check refused, when nothing else is left, score this much
FLUSH_SLOT = 0.003  # a flush grasp's finger (1.2 cm + clearance) needs the first cells past the wall margin free
#: Filled cells (missing depth over the floor) it takes to be an object the cameras see no
#: depth on: a clear wine glass alone in the tote fills 800 to 3200; the fills beside the
#: objects they do see (edge dropouts behind a box) are strips of 50 to 130.
DEPTHLESS_MIN_CELLS = 300


def frame_to_view(frame: RGBDFrame) -> CameraView:
    return CameraView(frame.color, frame.depth, frame.intrinsics.matrix(), frame.cam_to_world)


def location_bounds(center, size, wall_height: float, margin: float = 0.0) -> Bounds:
    cx, cy, cz = center
    sx, sy = size
    return Bounds((cx - sx / 2 + margin, cx + sx / 2 - margin), (cy - sy / 2 + margin, cy + sy / 2 - margin),
                  (cz, cz + wall_height + 0.3))


def object_mask(view: CameraView, bounds: Bounds, floor_margin: float = FLOOR_MARGIN) -> np.ndarray:
    """Pixels whose point lies inside the bin and above its floor: objects, without a background capture."""
    pts = transform_points(backproject(view.depth, view.K), view.cam_to_world)
    with np.errstate(invalid="ignore"):
        inside = ((pts[..., 0] >= bounds.x[0]) & (pts[..., 0] <= bounds.x[1])
                  & (pts[..., 1] >= bounds.y[0]) & (pts[..., 1] <= bounds.y[1])
                  & (pts[..., 2] > bounds.z[0] + floor_margin))
    return inside


def occupied_cells(heightmap, wall_margin: float) -> int:
    """Foreground cells above the floor, away from the walls (whose inner faces show at the edges)."""
    return _inside_walls(heightmap.foreground & (heightmap.height > FLOOR_MARGIN), heightmap, wall_margin)


def filled_cells(heightmap, wall_margin: float) -> int:
    """Cells filled for missing depth (an object the cameras see no depth on), away from the walls."""
    return _inside_walls(heightmap.filled, heightmap, wall_margin)


def _inside_walls(cells: np.ndarray, heightmap, wall_margin: float) -> int:
    m = max(int(round(wall_margin / heightmap.resolution)), 0)
    if m:
        cells = cells[m:-m, m:-m]
    return int(np.count_nonzero(cells))


class ChooseSource(TaskBehaviour):
    """Where this attempt picks from: the goal's choice (the bin with the most wanted items
    in a pick task), else the cell's source. FAILURE when the goal has nowhere to pick."""

    WRITES = ("source",)

    def step(self) -> Status:
        self.task.cycles += 1
        goal = self.task.goal
        source = goal.next_source() if goal is not None else self.task.cell.source()
        if source is None:
            self.feedback_message = "nowhere left to pick from"
            return Status.FAILURE
        self.bb.source = source
        wanted = goal.wanted_in(source) if goal is not None else []
        self.feedback_message = source + (f" ({len(wanted)} wanted there)" if wanted else "")
        return Status.SUCCESS


class CaptureSource(TaskBehaviour):
    """Move the arm home, out of the cameras' view; capture every camera over the
    source bin, and the source scale's reading."""

    WRITES = ("frames", "source_grams_before")

    def step(self):
        cell = self.task.cell
        source = self.source()
        yield cell.arm.start_move_to(above(cell.arm.pose().xyz, self.task.motion.safe_z))
        yield cell.arm.start_home()
        frames = yield from self.capture(cell.cameras_of(source))
        self.bb.frames = frames
        scale = cell.scale_of(source)
        self.bb.source_grams_before = (yield from self.weigh(scale)) if scale is not None else None
        if scale is not None:  # anything that left or came in since the tree last weighed it
            yield from reconcile_source(self, self.bb.source_grams_before)
        self.feedback_message = f"{len(frames)} frames of {source}"
        return Status.SUCCESS


class ProposeSuction(TaskBehaviour):
    """Heightmap of the source, and suction proposals from every view, best first.

    The suction map of each view is the baseline's (normal variance) or, with a trained
    suction FCN in the task (`[perception] suction = "fcn"`), the network's over the same
    valid pixels, every view in one forward pass. FAILURE with `source_empty` set when
    the heightmap shows (almost) nothing in the bin.
    """

    READS = ("frames", "source_grams_before")
    WRITES = ("heightmap", "proposals", "source_empty")

    def step(self) -> Status:
        cell, settings = self.task.cell, self.task.perception
        loc = cell.locations[self.source()]
        bounds = location_bounds(loc.center, loc.size, loc.wall_height)
        inner = location_bounds(loc.center, loc.size, loc.wall_height, margin=WALL_MARGIN)
        views = [frame_to_view(f) for f in self.bb.frames]
        heightmap = fuse_heightmap(views, None, bounds, resolution=settings.heightmap_resolution,
                                   floor_margin=FLOOR_MARGIN)  # flat objects too: a 1 cm thick one is still there
        occupied = occupied_cells(heightmap, WALL_MARGIN)
        weighs_empty = self._weighs_empty()
        unseen = 0
        if occupied < settings.depthless_below_cells and not weighs_empty:
            heightmap, unseen = self._look_for_objects_without_depth(views, bounds)
        self.bb.heightmap = heightmap
        if (occupied < settings.empty_cells and unseen < settings.empty_cells) or weighs_empty:
            self.bb.source_empty = True
            self.bb.proposals = []
            self.feedback_message = (f"source empty ({occupied} occupied cells)" if not weighs_empty else
                                     f"source empty (its scale reads {self.bb.source_grams_before:.0f} g and "
                                     f"the tracker lists nothing there; {occupied} occupied cells)")
            return Status.FAILURE
        proposals = []
        objects = [object_mask(view, inner) for view in views]
        masks = objects
        if settings.lip_margin_px > 0:  # keep the cup's lip on the object: no spot at its very edge
            k = 2 * settings.lip_margin_px + 1
            masks = [cv2.erode(o.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool) for o in objects]
        net = self.task.suction_net
        if net is not None:  # every view in one forward pass
            smaps = net.maps(views, masks)
        else:
            smaps = [suction_affordance(view, foreground=mask) for view, mask in zip(views, masks)]
        for i, (view, smap) in enumerate(zip(views, smaps)):
            found = suction_proposals(smap, max_proposals=settings.max_proposals,
                                      min_distance_px=settings.proposal_spacing_px, bounds=inner,
                                      peaks_only=False, view_index=i)
            if settings.seal_check and found:
                # would the cup really seal there? lip ring, approach corridor, torque, from the depth
                others = [v for j, v in enumerate(views) if j != i]
                found = seal_quality(view, found, objects[i], context_views=others, keep_rejected=True)
            proposals.extend(self._doubt_leaky_looks(view, found))
        proposals.sort(key=lambda p: -p.score)
        self.bb.source_empty = False
        self.bb.proposals = proposals
        self.feedback_message = f"{len(proposals)} suction proposals, {occupied} occupied cells" + (
            f", {unseen} cells without depth filled" if unseen else "")
        return Status.SUCCESS  # none for the cup can still leave grasps (a thin stick); SelectProposal decides

    def _look_for_objects_without_depth(self, views: list[CameraView], bounds: Bounds):
        """The heightmap again, with the depth dropouts over the bin's floor filled (a clear
        glass, a black flashlight: the cameras return almost no depth on them), and how many
        such cells lie away from the walls. Only once few objects are left
        (`depthless_below_cells`): in a full bin, dropouts at the edges of tall objects
        would fill the gaps between them."""
        filled_map = fuse_heightmap(views, None, bounds, resolution=self.task.perception.heightmap_resolution,
                                    floor_margin=FLOOR_MARGIN, floor_dropouts=True,  # filled at 3 cm, as the paper
                                    min_filled_cells=DEPTHLESS_MIN_CELLS)  # no strips beside objects the cameras see
        return filled_map, filled_cells(filled_map, WALL_MARGIN)

    def _weighs_empty(self) -> bool:
        """The source scale reads no more than `policy.back_in_source_g` and the tracker lists
        nothing there: what the cameras still see is no object (shadows and wall edges gave
        a tote emptied of all 20 products flush-grasp proposals until three cycles passed)."""
        grams = self.bb.source_grams_before
        return grams is not None and self.task.state is not None and not still_in_source(self, grams)

    def _doubt_leaky_looks(self, view: CameraView, found: list) -> list:
        """Scale down spots that look like a surface a suction attempt leaked on (the planner remembers)."""
        planner = self.task.planner
        out = []
        for prop in found:
            factor = planner.leak_factor(patch_colour(view.color, prop.pixel))
            out.append(prop if factor == 1.0 else dataclasses.replace(prop, score=float(prop.score) * factor))
        return out


class ProposeGrasps(TaskBehaviour):
    """Parallel-jaw grasps (grasp down and flush) on the heightmap, added to the proposals;
    with a trained grasp FCN in the task (`[perception] grasp = "fcn"`) it scores the
    grasps the geometry can make.

    Grasps the jaws cannot make well are held back as a last resort, at half their score,
    for when every other proposal is suppressed: flush grasps whose sweep or slot check
    fails, and grasps down whose opening leaves the fingers less than `grasp_margin`.
    Only in a cell that has jaws and an arm that can use them; always SUCCESS (a scene
    without a grasp still has its suction proposals).
    """

    READS = ("heightmap", "proposals")
    WRITES = ("proposals",)

    def step(self) -> Status:
        cell, settings = self.task.cell, self.task.perception
        if not can_grasp(cell):
            self.feedback_message = "no jaws in this cell"
            return Status.SUCCESS
        # the bin's inner wall faces show at the heightmap's edges: the walls, for the grasps, start inside them.
        # The fingers' footprint is checked longer than the fingers: a finger's end lands on what the cameras
        # barely resolve (thin rims and legs) or on cells the rotated footprint cuts off.
        finger = FINGER_WIDTH + 2 * settings.finger_margin
        floor_hill = settings.floor_grasp_height or None  # thin objects lying flat: fingers down to the floor
        gmap = grasp_affordance(self.bb.heightmap, wall_margin=WALL_MARGIN, finger_width=finger,
                                floor_hill=floor_hill)
        if self.task.grasp_net is not None:  # the network scores the grasps the geometry can make
            gmap = self.task.grasp_net.rescore(gmap)
        grasps = grasp_proposals(gmap, max_proposals=settings.max_grasp_proposals,
                                 min_distance_px=settings.grasp_spacing_cells)
        # a flush grasp closes from the full opening: not where that sweeps a neighbour in
        motion = self.task.motion_settings()
        clear = flush_sweep_clear(self.bb.heightmap, grasps, motion.jaw_stroke, wall_margin=WALL_MARGIN,
                                  slot=FLUSH_SLOT, finger_width=finger)
        # a grasp down the jaws cannot open `grasp_margin` wider than has no room for the fingers to land beside
        # the object (in the 8-seed stow at da63c6c, 23 of 90 such grasps held, 26 of 32 narrower ones)
        room = motion.jaw_stroke + 1e-6 - motion.grasp_margin
        tight = [g for g in clear if g.primitive == GRASP_DOWN and g.width > room]
        fitting = [g for g in clear if not any(g is t for t in tight)]
        proposals = list(self.bb.proposals) + fitting
        doubtful = [g for g in grasps if not any(g is c for c in clear)] + tight
        planner = self.task.planner
        last_resort = bool(doubtful) and all(planner.suppressed(p) for p in proposals)
        if last_resort:
            # everything else has failed here (a porous object leaning on a wall, a bag as wide as the jaws):
            # a flush grasp whose finger may find no slot, or a grasp without room, beats giving the object up
            proposals += [dataclasses.replace(g, score=g.score * DOUBTFUL_SCORE) for g in doubtful]
        self.bb.proposals = sorted(proposals, key=lambda p: -p.score)
        self.feedback_message = (f"{len(fitting)} grasp proposals"
                                 + (f", {len(doubtful)} doubtful grasps as a last resort" if last_resort else ""))
        return Status.SUCCESS


class PreferTargets(TaskBehaviour):
    """Pick task: scale each proposal by how much its spot looks like a wanted item.

    score x ((1 - w) + w x likelihood), w = `target_weight`, the likelihood from the
    wanted items' product images back-projected onto the view the proposal came from
    (the heightmap's colour image for grasps). Grasp first, recognize after: this only
    makes a wanted object likelier to be the one picked. Nothing wanted here (a stow):
    the proposals are left as they are.
    """

    READS = ("frames", "heightmap", "proposals")
    WRITES = ("proposals",)

    def step(self) -> Status:
        goal, settings = self.task.goal, self.task.perception
        wanted = goal.wanted_in(self.source()) if goal is not None else []
        images = [im for name in wanted for im in self.task.product_images.get(name, [])]
        if not images:
            self.feedback_message = "no wanted items here" if not wanted else "no product images of the wanted items"
            return Status.SUCCESS
        hist = target_histogram(images)
        views = [target_likelihood(f.color, hist) for f in self.bb.frames]
        hm = self.bb.heightmap
        top = target_likelihood(np.ascontiguousarray(hm.color), hist)
        w = settings.target_weight
        out = []
        for prop in self.bb.proposals:
            like = top if isinstance(prop, GraspProposal) or prop.view < 0 else views[prop.view]
            u, v = prop.pixel
            lik = float(like[int(np.clip(v, 0, like.shape[0] - 1)), int(np.clip(u, 0, like.shape[1] - 1))])
            out.append(dataclasses.replace(prop, score=float(prop.score) * ((1.0 - w) + w * lik)))
        out.sort(key=lambda p: -p.score)
        self.bb.proposals = out
        self.feedback_message = f"preferring {', '.join(wanted)}"
        return Status.SUCCESS

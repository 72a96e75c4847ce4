"""Grasp first, then recognize: show the held object to the cameras, match it, weigh it."""
from __future__ import annotations

import numpy as np
from py_trees.common import Status

from perception.held import crop, held_object_mask
from perception.recognition import identify
from trees.base import TaskBehaviour
from trees.motion import above
from trees.perceive import frame_to_view

MIN_OBJECT_PIXELS = 30


class PresentToCameras(TaskBehaviour):
    """Carry the object at travel height to the recognition station and capture its cameras."""

    WRITES = ("recognition_frames", "tcp_at_capture")

    def step(self) -> Status:
        cell, motion = self.task.cell, self.task.motion
        arm = cell.arm
        point = np.asarray(cell.recognition.present_point, dtype=float)
        arm.move_to(above(arm.pose().xyz, motion.safe_z))
        arm.move_to(above(point, motion.safe_z))
        pose = arm.move_to(above(point, point[2]))
        self.bb.recognition_frames = [cell.camera(name).capture() for name in cell.recognition.cameras]
        self.bb.tcp_at_capture = pose.xyz
        self.feedback_message = f"{len(cell.recognition.cameras)} recognition frames"
        return Status.SUCCESS


class Recognize(TaskBehaviour):
    """Match the held object against the product images; weigh it by the source scale's delta.

    Weight comes from the scale under the source bin: its reading before the pick minus
    its reading now. SUCCESS with a result even when unsure (`name` may be None): the
    place step decides what an unknown object means.
    """

    READS = ("recognition_frames", "tcp_at_capture", "source_grams_before")
    WRITES = ("recognition",)

    def step(self) -> Status:
        cell, recognizer = self.task.cell, self.task.recognizer
        distances: dict[str, float] = {}
        seen = 0
        for frame in self.bb.recognition_frames:
            view = frame_to_view(frame)
            mask = held_object_mask(view, self.bb.tcp_at_capture)
            if int(mask.sum()) < MIN_OBJECT_PIXELS:
                continue
            seen += 1
            image, m = crop(view.color, mask)
            for name, d in recognizer.distances(image, m).items():
                distances[name] = min(d, distances.get(name, np.inf))
        measured = None
        scale = cell.scale_of(cell.source())
        before = self.bb.source_grams_before
        if scale is not None and before is not None:
            measured = (before - scale.reading().grams) / 1000.0
        if not seen and measured is None:
            self.feedback_message = "object not visible and no scale"
            return Status.FAILURE
        result = identify(distances, measured, self.task.masses)
        self.bb.recognition = result
        self.task.emit("recognition", name=result.name, confidence=round(float(result.confidence), 4),
                       measured_kg=None if measured is None else round(measured, 4),
                       candidates=[[n, round(float(s), 4)] for n, s in result.candidates[:3]],
                       views_seen=seen)
        weight = "" if measured is None else f", {measured * 1000:.0f} g"
        self.feedback_message = f"{result.name} ({result.confidence:.2f}{weight})"
        return Status.SUCCESS

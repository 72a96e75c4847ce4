"""The trained affordance networks a run uses, from the deployment's `[perception]` settings.

`suction = "fcn"` / `grasp = "fcn"` load their model files (resolved by executive.config)
onto `device`; `"baseline"` loads nothing, and nothing imports torch then.
"""
from __future__ import annotations

from typing import Any


def build_affordance_nets(settings: Any) -> tuple[Any, Any]:
    """(SuctionNet or None, GraspNet or None) for the deployment's PerceptionConfig."""
    suction = grasp = None
    if settings.suction == "fcn" or settings.grasp == "fcn":
        from perception.affordance_model import GraspNet, SuctionNet

        if settings.suction == "fcn":
            suction = SuctionNet.load(settings.suction_model, settings.device)
        if settings.grasp == "fcn":
            grasp = GraspNet.load(settings.grasp_model, settings.device)
    return suction, grasp

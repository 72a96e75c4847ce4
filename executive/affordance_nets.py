"""The trained affordance networks a run uses, from the deployment's `[perception]` settings.

`suction = "fcn"` / `grasp = "fcn"` load their model files (resolved by executive.config)
onto `device`; `"baseline"` loads nothing, and nothing imports torch then.
"""
from __future__ import annotations

from typing import Any


def build_affordance_net(settings: Any, kind: str) -> Any:
    """The SuctionNet (`kind` "suction") or GraspNet ("grasp") the deployment's
    PerceptionConfig asks for, or None for its baseline. ValueError for a model file that
    is unreadable or of the other kind, or a device that is not here."""
    if getattr(settings, kind) != "fcn":
        return None
    from perception.affordance_model import GraspNet, SuctionNet

    net = SuctionNet if kind == "suction" else GraspNet
    return net.load(getattr(settings, f"{kind}_model"), settings.device)

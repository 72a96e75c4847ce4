"""The ARC 2017 item set as sim objects: real weights, types and photos, scanned meshes.

The items live in `../shared/data/arc2017/items/` (see its README): per item an
`info.json` (dimensions, weight, type), a product photo `top.jpg` and, for 32 of the
40, a textured mesh scanned from photos. `read_items` checks every folder and leaves
out, with a warning that names the item and the file, any item whose files are missing
or corrupt; `arc_object_set` draws a scene's items from a seed, and `item_spec` turns an
item into an `ObjectSpec` whose URDF points at preprocessed assets (`sim.item_assets`).

The split into known and novel items is fixed (`KNOWN_ITEMS`, `NOVEL_ITEMS`): the ARC
2017 rule was that half of the competition's items were new on the day. The split keeps
each type, the porous containers, the heavy items and the items without a scan on both
sides (docs/arc-items.md lists the reasons).
"""
from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from sim.objects import ObjectSpec

log = logging.getLogger(__name__)

ITEM_TYPES = ("box", "book", "cylinder", "deformable", "clamshell", "wrapped", "other")

#: In training (the recognizer and the affordance models may see them) and in the cell.
KNOWN_ITEMS: tuple[str, ...] = (
    "crayons", "expo_eraser", "robots_dvd", "tissue_box",  # box
    "composition_book", "laugh_out_loud_jokes", "avery_binder",  # book
    "duct_tape", "tennis_ball_container", "poland_spring_water",  # cylinder
    "balloons", "marbles", "white_facecloth",  # deformable (marbles: a porous mesh bag)
    "glue_sticks", "band_aid_tape",  # clamshell
    "scotch_sponges", "hanes_socks",  # wrapped
    "hand_weight", "fiskars_scissors", "windex",  # other
)
#: Never in any training output: only in test scenes and the catalog.
NOVEL_ITEMS: tuple[str, ...] = (
    "irish_spring_soap", "reynolds_wrap", "speed_stick", "ticonderoga_pencils",  # box
    "hinged_ruled_index_cards", "robots_everywhere",  # book
    "flashlight", "mesh_cup",  # cylinder (mesh_cup: a porous mesh container)
    "bath_sponge", "black_fashion_gloves", "epsom_salts", "table_cloth",  # deformable
    "colgate_toothbrush_4pk",  # clamshell
    "burts_bees_baby_wipes", "ice_cube_tray", "mouse_traps",  # wrapped
    "measuring_spoons", "pie_plates", "plastic_wine_glass", "toilet_brush",  # other
)
#: Mesh containers a cup cannot seal on (the paper: suctionable only at their tag).
POROUS_ITEMS = frozenset({"marbles", "mesh_cup"})
#: The card tied to a porous item, where a cup still seals: its corners as (column, row)
#: pixels of the item's top.jpg, read off the photo (the marbles' 5 x 8 cm card on the
#: net; the mesh cup's label is smaller than the cup). `sim.item_assets.seal_tag` puts
#: it on the proxy's face that shows the photo from above.
SEAL_TAGS: dict[str, tuple[tuple[int, int], ...]] = {
    "marbles": ((128, 182), (290, 150), (352, 338), (182, 392)),
}
#: Transparent: a depth camera sees little of them.
TRANSPARENT_ITEMS = frozenset({"plastic_wine_glass"})
#: Proxies (items without a scan) built as upright cylinders instead of boxes.
CYLINDER_PROXIES = frozenset({"mesh_cup", "poland_spring_water", "plastic_wine_glass", "pie_plates"})

#: Surface friction by type: soft packaging slides more than card and plastic.
FRICTION = {"deformable": 0.5, "wrapped": 0.6}
DEFAULT_FRICTION = 0.7


@dataclass(frozen=True)
class ItemInfo:
    """One item folder, checked: its facts and the paths of its files."""

    name: str
    weight: float  # kilograms
    dimensions: tuple[float, float, float]  # bounding box, metres
    type: str
    description: str
    photo: str  # top.jpg
    mesh: str | None  # mesh/mesh.obj, None for items never scanned (a proxy is built)
    folder: str

    @property
    def known(self) -> bool:
        return self.name in KNOWN_ITEMS

    @property
    def porous(self) -> bool:
        return self.name in POROUS_ITEMS

    @property
    def friction(self) -> float:
        return FRICTION.get(self.type, DEFAULT_FRICTION)


class ItemError(ValueError):
    """An item folder that cannot be used; the message names the item and the file."""


def default_items_folder() -> Path:
    """`$PICKFIRST_ARC_DATA/items`, else `<repo>/../shared/data/arc2017/items`."""
    env = os.environ.get("PICKFIRST_ARC_DATA")
    base = Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "data" / "arc2017"
    return base / "items"


def read_item(folder: str | Path) -> ItemInfo:
    """One item folder, checked; `ItemError` names the item and the file at fault."""
    folder = Path(folder)
    name = folder.name
    info_path = folder / "info.json"
    try:
        info = json.loads(info_path.read_text())
    except OSError as exc:
        raise ItemError(f"item {name}: {info_path}: cannot read: {exc.strerror or exc}") from exc
    except json.JSONDecodeError as exc:
        raise ItemError(f"item {name}: {info_path}: not valid JSON: {exc}") from exc
    try:
        weight = float(info["weight"])
        dims = tuple(float(d) for d in info["dimensions"])
        kind = str(info["type"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ItemError(f"item {name}: {info_path}: expected 'weight' (kg), 'dimensions' [x, y, z] (m) "
                        f"and 'type': {exc!r}") from exc
    if len(dims) != 3 or not all(np.isfinite(d) and d > 0 for d in dims):
        raise ItemError(f"item {name}: {info_path}: 'dimensions' must be three positive numbers, got {info['dimensions']!r}")
    if not (np.isfinite(weight) and weight > 0):
        raise ItemError(f"item {name}: {info_path}: 'weight' must be a positive number of kilograms, got {weight!r}")
    if kind not in ITEM_TYPES:
        raise ItemError(f"item {name}: {info_path}: 'type' must be one of {ITEM_TYPES}, got {kind!r}")
    photo = folder / "top.jpg"
    if not photo.is_file():
        raise ItemError(f"item {name}: {photo}: missing (the product photo)")
    if cv2.imread(str(photo), cv2.IMREAD_COLOR) is None:
        raise ItemError(f"item {name}: {photo}: not a readable image")
    mesh = folder / "mesh" / "mesh.obj"
    mesh_path = None
    if mesh.exists():
        if mesh.stat().st_size == 0:
            raise ItemError(f"item {name}: {mesh}: empty file")
        mesh_path = str(mesh)
    return ItemInfo(str(info.get("name", name)), weight, dims, kind, str(info.get("description", "")),  # type: ignore[arg-type]
                    str(photo), mesh_path, str(folder))


@dataclass
class ItemSet:
    """The usable items of a folder by name, and why each unusable one was left out."""

    folder: str
    items: dict[str, ItemInfo]
    problems: dict[str, str]

    def __iter__(self):
        return iter(self.items.values())

    def __len__(self) -> int:
        return len(self.items)

    def get(self, name: str) -> ItemInfo:
        """The item, or `ItemError` saying why it is not usable."""
        if name in self.items:
            return self.items[name]
        if name in self.problems:
            raise ItemError(f"the scene needs {name}, which is left out of the item set: {self.problems[name]}")
        raise ItemError(f"no item {name!r} in {self.folder}")


def read_items(folder: str | Path | None = None) -> ItemSet:
    """Every item folder, checked; an unusable one is left out with a warning (logged)
    that names the item and the file."""
    root = Path(folder) if folder is not None else default_items_folder()
    if not root.is_dir():
        raise ItemError(f"ARC item folder not found: {root} (set PICKFIRST_ARC_DATA, or [sim] items)")
    items, problems = {}, {}
    for sub in sorted(p for p in root.iterdir() if p.is_dir()):
        try:
            item = read_item(sub)
            items[item.name] = item
        except ItemError as exc:
            problems[sub.name] = str(exc)
            log.warning("%s; left out of the catalog", exc)
    return ItemSet(str(root), items, problems)


def arc_object_set(items: ItemSet, seed: int, count: int, known_share: float = 0.5,
                   assets=None) -> list[ObjectSpec]:
    """`count` items for a scene, `known_share` of them known, drawn by seed from the fixed
    split (so a seed's scene never depends on which items are usable); a scene that
    draws an unusable item is refused with `ItemError`.

    `assets` turns an item into its URDF (default: `sim.item_assets.prepare`, cached).
    """
    n_known = int(round(count * known_share))
    n_novel = count - n_known
    if not 0 <= n_known <= len(KNOWN_ITEMS) or not 0 <= n_novel <= len(NOVEL_ITEMS):
        raise ItemError(f"a scene of {count} items needs {n_known} known and {n_novel} novel items; "
                        f"the item set has {len(KNOWN_ITEMS)} of each")
    rng = np.random.default_rng([seed, 2017])
    chosen = [KNOWN_ITEMS[i] for i in rng.choice(len(KNOWN_ITEMS), size=n_known, replace=False)] + \
             [NOVEL_ITEMS[i] for i in rng.choice(len(NOVEL_ITEMS), size=n_novel, replace=False)]
    order = rng.permutation(len(chosen))
    infos = [items.get(chosen[i]) for i in order]  # refuse before building anything
    return [item_spec(info, assets) for info in infos]


def item_spec(item: ItemInfo, assets=None) -> ObjectSpec:
    """An item as a sim object: its URDF (preprocessed, cached), real weight, type's friction."""
    if assets is None:
        from sim.item_assets import prepare as assets
    from sim.item_assets import seal_tag
    prepared = assets(item)
    return ObjectSpec(name=item.name, urdf=prepared.urdf, mass=item.weight, color=(1.0, 1.0, 1.0),
                      porous=item.porous, known=item.known, texture=prepared.texture,
                      friction=item.friction, photo=item.photo, item_type=item.type,
                      transparent=item.name in TRANSPARENT_ITEMS, seal_tag=seal_tag(item))

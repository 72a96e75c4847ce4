"""A product catalog read from a folder (`backend = "folder"`), laid out as the ARC 2017
item data is: one sub-folder per item, holding its product images and a JSON file.

    catalog/
      Avery_Binder/
        Avery_Binder.json        {"name": "Avery_Binder", "weight": 0.317, "known": true}
        Avery_Binder_Top_01.png
        Avery_Binder_Bottom_01.png
      ...

`weight` is the item's mass in kilograms; `known` (default true) says whether the item
was seen in training (the paper's known/novel split); `name` defaults to the folder's
name. Images are PNG or JPEG, read as RGB. Everything is checked at configure time; a
problem is a DeviceFault naming the file.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import cv2

from hal.errors import DeviceFault
from hal.interfaces import ProductCatalog
from hal.registry import BackendContext, Option
from hal.types import ProductItem

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


class FolderCatalog(ProductCatalog):
    OPTIONS = {"path": Option(str, doc="folder with one sub-folder per item (ARC 2017 layout)")}

    def __init__(self, name: str, path: str | Path) -> None:
        super().__init__(name)
        self.path = Path(path)
        self._loaded: list[ProductItem] = []

    @classmethod
    def from_config(cls, name: str, options: dict[str, Any], context: BackendContext) -> "FolderCatalog":
        return cls(name, options["path"])

    def _fail(self, detail: str) -> DeviceFault:
        return DeviceFault(self.name, "configure", detail)

    def _on_configure(self) -> None:
        if not self.path.is_dir():
            raise self._fail(f"catalog folder {self.path} does not exist")
        items = []
        for folder in sorted(p for p in self.path.iterdir() if p.is_dir()):
            items.append(self._read_item(folder))
        if not items:
            raise self._fail(f"catalog folder {self.path} has no item sub-folders")
        names = [it.name for it in items]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise self._fail(f"item names repeat in {self.path}: {', '.join(duplicates)}")
        self._loaded = items

    def _read_item(self, folder: Path) -> ProductItem:
        metas = sorted(folder.glob("*.json"))
        if len(metas) != 1:
            raise self._fail(f"{folder}: expected one .json file with the item's weight, found {len(metas)}")
        try:
            meta = json.loads(metas[0].read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise self._fail(f"{metas[0]}: not readable JSON ({exc})") from exc
        if not isinstance(meta, dict):
            raise self._fail(f"{metas[0]}: expected a JSON object")
        weight = meta.get("weight")
        if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not math.isfinite(weight) \
                or weight <= 0:
            raise self._fail(f"{metas[0]}: weight: expected a positive mass in kilograms, got {weight!r}")
        known = meta.get("known", True)
        if not isinstance(known, bool):
            raise self._fail(f"{metas[0]}: known: expected true or false, got {known!r}")
        name = meta.get("name", folder.name)
        if not isinstance(name, str) or not name:
            raise self._fail(f"{metas[0]}: name: expected a non-empty string, got {name!r}")
        images = []
        for image_path in sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES):
            bgr = cv2.imread(str(image_path), cv2.IMREAD_COLOR)
            if bgr is None:
                raise self._fail(f"{image_path}: not a readable image")
            images.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        if not images:
            raise self._fail(f"{folder}: no product images (.png, .jpg)")
        return ProductItem(name, float(weight), images, known)

    def _items(self) -> list[ProductItem]:
        return list(self._loaded)

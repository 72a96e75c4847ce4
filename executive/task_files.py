"""ARC 2017 task files of the pick task: item locations, orders, box sizes.

The Amazon Robotics Challenge 2017 handed each team JSON files at the start of a task
and required the final item location file at its end. The formats (see
docs/task-files.md for examples and sources):

    item_location_file.json  {"bins": [{"bin_id": "A", "contents": [item, ...]}, ...],
                              "boxes": [{"size_id": "1AD", "contents": [...]}, ...],
                              "tote": {"contents": [...]}}
    order_file.json          {"orders": [{"size_id": "1AD", "contents": [item, ...]}, ...]}
    box_sizes.json           {"boxes": [{"size_id": "1AD", "dimensions": [x, y, z]}, ...]}

A task is loaded completely and checked before anything moves: a bad file raises one
`TaskFileError` (a `ConfigError`, so the CLI prints one line and exits 2) naming the
file, the key and what was expected, e.g.

    tasks/t1/order_file.json: orders[0].contents[1]: item 'windex' is in no bin of item_location_file.json

Pure Python: no device, no pybullet; the runner hands in the cell's location names.
"""
from __future__ import annotations

import json
import math
import os
import random
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from executive.config import ConfigError

LOCATION_FILE = "item_location_file.json"
ORDER_FILE = "order_file.json"
BOX_SIZES_FILE = "box_sizes.json"

Target = tuple[str, str]  # (bin_id the item is picked from, size_id of the box it goes to)


class TaskFileError(ConfigError):
    """A task file is unusable; one line naming the file, the key and what was expected."""


# -- the data ------------------------------------------------------------------------
@dataclass
class ItemLocations:
    """Where every item is: storage bins and boxes by id (in file order), and the tote."""

    bins: dict[str, list[str]]
    boxes: dict[str, list[str]] = field(default_factory=dict)
    tote: list[str] = field(default_factory=list)

    def where(self, item: str) -> tuple[str, str | None] | None:
        """("bin", bin_id), ("box", size_id), ("tote", None), or None if the item is nowhere."""
        for bin_id, contents in self.bins.items():
            if item in contents:
                return "bin", bin_id
        for size_id, contents in self.boxes.items():
            if item in contents:
                return "box", size_id
        return ("tote", None) if item in self.tote else None

    def moved(self, item: str, *, bin_id: str | None = None, size_id: str | None = None) -> ItemLocations:
        """A copy with `item` taken from wherever it is and put in one bin or one box.

        A copy, not a mutation, so the task as loaded stays the record of the start.
        """
        if (bin_id is None) == (size_id is None):
            raise ValueError("give exactly one of bin_id, size_id")
        if bin_id is not None and bin_id not in self.bins:
            raise KeyError(f"no bin {bin_id!r} (bins: {', '.join(self.bins)})")
        if size_id is not None and size_id not in self.boxes:
            raise KeyError(f"no box {size_id!r} (boxes: {', '.join(self.boxes)})")
        out = ItemLocations({k: [i for i in v if i != item] for k, v in self.bins.items()},
                            {k: [i for i in v if i != item] for k, v in self.boxes.items()},
                            [i for i in self.tote if i != item])
        (out.bins[bin_id] if bin_id is not None else out.boxes[size_id]).append(item)
        return out


@dataclass(frozen=True)
class Order:
    """One box to fill: its size id (a box of the location file) and the items it wants."""

    size_id: str
    contents: tuple[str, ...]


@dataclass
class PickTask:
    """A pick task as loaded: the start locations, the orders, and where they came from.

    The file fields let later checks (`map_to_cell`) name the file a problem is in.
    """

    locations: ItemLocations
    orders: list[Order]
    box_sizes: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    location_file: Path | None = None
    order_file: Path | None = None
    combined: bool = False  # both parts in one file, the locations under "item_location"

    def location_key(self, key: str) -> str:
        return f"item_location.{key}" if self.combined else key


@dataclass(frozen=True)
class CellMapping:
    """ARC ids to the cell's location names: bin_id -> storage location, size_id -> box location."""

    bins: dict[str, str]
    boxes: dict[str, str]


# -- reading JSON --------------------------------------------------------------------
def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """json.load keeps the last of two equal keys silently; a task file must not."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r} in one JSON object")
        out[key] = value
    return out


def _read_json(path: Path) -> Any:
    """The parsed file, or a TaskFileError saying why not (with line and column for bad JSON)."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TaskFileError(path, "", "no such file") from None
    except UnicodeDecodeError as exc:
        raise TaskFileError(path, "", f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise TaskFileError(path, "", f"cannot read the file ({exc.strerror or exc})") from exc
    try:
        return json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except json.JSONDecodeError as exc:
        raise TaskFileError(path, "", f"not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    except ValueError as exc:  # from _no_duplicate_keys
        raise TaskFileError(path, "", f"not valid here: {exc}") from None


def _type_name(value: Any) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean",
            type(None): "null"}.get(type(value), "a number")


class _Checker:
    """Validates one parsed file; every failure names `path` and a dotted key."""

    def __init__(self, path: Path, prefix: str = "") -> None:
        self.path, self.prefix = path, prefix

    def fail(self, key: str, expected: str) -> TaskFileError:
        return TaskFileError(self.path, f"{self.prefix}{key}" if key else self.prefix.rstrip("."), expected)

    def obj(self, value: Any, key: str, allowed: Sequence[str], required: Sequence[str]) -> dict[str, Any]:
        """An object with only `allowed` keys and every `required` one."""
        if not isinstance(value, dict):
            raise self.fail(key, f"expected an object with {', '.join(allowed)}; got {_type_name(value)}")
        dot = f"{key}." if key else ""
        for name in value:
            if name not in allowed:
                raise self.fail(f"{dot}{name}", f"unknown key; expected one of {', '.join(allowed)}")
        for name in required:
            if name not in value:
                raise self.fail(f"{dot}{name}", f"missing; required keys: {', '.join(required)}")
        return value

    def items(self, value: Any, key: str) -> list[str]:
        """A list of item names: any non-empty strings (ARC product names or sim names)."""
        if not isinstance(value, list):
            raise self.fail(key, f"expected a list of item names, got {_type_name(value)}")
        for i, item in enumerate(value):
            if not isinstance(item, str) or not item:
                raise self.fail(f"{key}[{i}]", f"expected an item name (a non-empty string), got {item!r}")
        return list(value)

    def ident(self, value: Any, key: str, what: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(key, f"expected a {what} (a non-empty string), got {value!r}")
        return value

    def entries(self, value: Any, key: str, what: str) -> list[Any]:
        if not isinstance(value, list):
            raise self.fail(key, f"expected a list of {what}, got {_type_name(value)}")
        return value


# -- parsing the three formats ---------------------------------------------------------
def _parse_locations(raw: Any, c: _Checker) -> ItemLocations:
    """bins (required), boxes and tote (optional: a stow task has no boxes)."""
    raw = c.obj(raw, "", ("bins", "boxes", "tote"), ("bins",))
    seen: dict[str, str] = {}  # item -> key of its first place, for "in two places"

    def place(items: list[str], key: str, where: str) -> None:
        for i, item in enumerate(items):
            if item in seen:
                raise c.fail(f"{key}[{i}]", f"item {item!r} is also at {c.prefix}{seen[item]}; "
                                            f"every item is in one place")
            seen[item] = f"{key}[{i}] ({where})"

    def containers(name: str, id_key: str, what: str, label: str) -> dict[str, list[str]]:
        out: dict[str, list[str]] = {}
        first: dict[str, int] = {}
        for n, entry in enumerate(c.entries(raw.get(name, []), name, f"{{{id_key}, contents}} objects")):
            key = f"{name}[{n}]"
            entry = c.obj(entry, key, (id_key, "contents"), (id_key, "contents"))
            ident = c.ident(entry[id_key], f"{key}.{id_key}", what)
            if ident in out:
                raise c.fail(f"{key}.{id_key}", f"duplicate {what} {ident!r} (also {name}[{first[ident]}])")
            out[ident], first[ident] = c.items(entry["contents"], f"{key}.contents"), n
            place(out[ident], f"{key}.contents", f"{label} {ident!r}")
        return out

    bins = containers("bins", "bin_id", "bin id", "bin")
    boxes = containers("boxes", "size_id", "box size id", "box")
    tote_raw = c.obj(raw.get("tote", {"contents": []}), "tote", ("contents",), ("contents",))
    tote = c.items(tote_raw["contents"], "tote.contents")
    place(tote, "tote.contents", "the tote")
    return ItemLocations(bins, boxes, tote)


def _parse_orders(raw: Any, c: _Checker) -> list[Order]:
    """A list of {size_id, contents}: one order per box, each item ordered once."""
    orders: list[Order] = []
    box_at: dict[str, int] = {}
    item_at: dict[str, str] = {}
    for n, entry in enumerate(c.entries(raw, "orders", "{size_id, contents} objects")):
        key = f"orders[{n}]"
        entry = c.obj(entry, key, ("size_id", "contents"), ("size_id", "contents"))
        size_id = c.ident(entry["size_id"], f"{key}.size_id", "box size id")
        if size_id in box_at:
            raise c.fail(f"{key}.size_id", f"duplicate order for box {size_id!r} (also orders[{box_at[size_id]}])")
        contents = c.items(entry["contents"], f"{key}.contents")
        if not contents:
            raise c.fail(f"{key}.contents", "expected at least one item")
        for i, item in enumerate(contents):
            if item in item_at:
                raise c.fail(f"{key}.contents[{i}]", f"item {item!r} is also ordered at {item_at[item]}")
            item_at[item] = f"{key}.contents[{i}]"
        box_at[size_id] = n
        orders.append(Order(size_id, tuple(contents)))
    return orders


def _parse_box_sizes(raw: Any, c: _Checker) -> dict[str, tuple[float, float, float]]:
    """{"boxes": [{"size_id", "dimensions": [x, y, z] metres}]}."""
    raw = c.obj(raw, "", ("boxes",), ("boxes",))
    out: dict[str, tuple[float, float, float]] = {}
    for n, entry in enumerate(c.entries(raw["boxes"], "boxes", "{size_id, dimensions} objects")):
        key = f"boxes[{n}]"
        entry = c.obj(entry, key, ("size_id", "dimensions"), ("size_id", "dimensions"))
        size_id = c.ident(entry["size_id"], f"{key}.size_id", "box size id")
        if size_id in out:
            raise c.fail(f"{key}.size_id", f"duplicate box size id {size_id!r}")
        dims = entry["dimensions"]
        if not (isinstance(dims, list) and len(dims) == 3
                and all(isinstance(d, (int, float)) and not isinstance(d, bool) and math.isfinite(d) and d > 0
                        for d in dims)):
            raise c.fail(f"{key}.dimensions", f"expected 3 positive numbers (metres), got {dims!r}")
        out[size_id] = (float(dims[0]), float(dims[1]), float(dims[2]))
    return out


def _check_task(task: PickTask) -> None:
    """Cross-file rules: an order's box is in the location file; an ordered item is in a bin."""
    c = _Checker(task.order_file or Path("order file"))
    loc_name = "item_location" if task.combined else (task.location_file.name if task.location_file else "locations")
    boxes = task.locations.boxes
    for n, order in enumerate(task.orders):
        if order.size_id not in boxes:
            listed = ", ".join(boxes) or "none"
            raise c.fail(f"orders[{n}].size_id",
                         f"box {order.size_id!r} is not among the boxes of {loc_name} (it lists: {listed})")
        for i, item in enumerate(order.contents):
            found = task.locations.where(item)
            if found is None or found[0] != "bin":
                now = "" if found is None else (" (it is in the tote)" if found[0] == "tote"
                                                 else f" (it is already in box {found[1]!r})")
                raise c.fail(f"orders[{n}].contents[{i}]", f"item {item!r} is in no bin of {loc_name}{now}")
    if task.box_sizes:
        lc = _Checker(task.location_file or Path("locations"), "item_location." if task.combined else "")
        for n, size_id in enumerate(boxes):
            if size_id not in task.box_sizes:
                raise lc.fail(f"boxes[{n}].size_id", f"box {size_id!r} is not in {BOX_SIZES_FILE}")


# -- loaders -------------------------------------------------------------------------
def load_item_locations(path: str | Path) -> ItemLocations:
    """Read an item location file (a task's start, or a final one we wrote)."""
    path = Path(path)
    return _parse_locations(_read_json(path), _Checker(path))


def load_orders(path: str | Path) -> list[Order]:
    """Read an order file: {"orders": [...]}."""
    path = Path(path)
    raw = _Checker(path).obj(_read_json(path), "", ("orders",), ("orders",))
    return _parse_orders(raw["orders"], _Checker(path))


def load_box_sizes(path: str | Path) -> dict[str, tuple[float, float, float]]:
    """Read a box sizes file: size_id -> (x, y, z) inner dimensions in metres."""
    path = Path(path)
    return _parse_box_sizes(_read_json(path), _Checker(path))


def load_pick_task(path: str | Path) -> PickTask:
    """A whole pick task, checked across files, from a directory or one combined file.

    A directory holds item_location_file.json and order_file.json (and box_sizes.json
    if present), as the ARC handed them out. A single file holds
    {"item_location": {...}, "orders": [...]}, handier for sim scenarios.
    """
    path = Path(path)
    if path.is_dir():
        loc_path, order_path = path / LOCATION_FILE, path / ORDER_FILE
        for p in (loc_path, order_path):
            if not p.is_file():
                raise TaskFileError(p, "", f"missing; a task directory holds {LOCATION_FILE} and {ORDER_FILE}")
        sizes_path = path / BOX_SIZES_FILE
        task = PickTask(load_item_locations(loc_path), load_orders(order_path),
                        load_box_sizes(sizes_path) if sizes_path.is_file() else {},
                        loc_path, order_path)
    else:
        raw = _Checker(path).obj(_read_json(path), "", ("item_location", "orders"), ("item_location", "orders"))
        task = PickTask(_parse_locations(raw["item_location"], _Checker(path, "item_location.")),
                        _parse_orders(raw["orders"], _Checker(path)), {}, path, path, combined=True)
    _check_task(task)
    return task


# -- writing -------------------------------------------------------------------------
def item_locations_json(locations: ItemLocations) -> dict[str, Any]:
    """The ARC form of `locations`: bins, boxes, tote, in that order."""
    return {
        "bins": [{"bin_id": b, "contents": list(c)} for b, c in locations.bins.items()],
        "boxes": [{"size_id": s, "contents": list(c)} for s, c in locations.boxes.items()],
        "tote": {"contents": list(locations.tote)},
    }


def _write_json(path: Path, data: Any) -> None:
    """Write through a temporary file and rename, so a crash never leaves half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=4, ensure_ascii=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def write_item_locations(path: str | Path, locations: ItemLocations) -> Path:
    """Write the final item location file (ARC required it at the end of each task)."""
    path = Path(path)
    _write_json(path, item_locations_json(locations))
    return path


# -- using a task --------------------------------------------------------------------
def pick_targets(task: PickTask) -> dict[str, Target]:
    """Every ordered item -> (the bin it is in, the box it goes to), in order-file order."""
    out: dict[str, Target] = {}
    for order in task.orders:
        for item in order.contents:
            found = task.locations.where(item)
            out[item] = (found[1] if found and found[0] == "bin" else "", order.size_id)
    return out


def remaining(task: PickTask, delivered: Iterable[str] | ItemLocations) -> dict[str, Target]:
    """The pick targets not yet delivered.

    `delivered` is either the items known to be in their box, or the current
    ItemLocations, where an item counts as delivered once it is in its own order's box.
    """
    targets = pick_targets(task)
    if isinstance(delivered, ItemLocations):
        done = {item for item, (_, box) in targets.items() if item in delivered.boxes.get(box, ())}
    else:
        done = set(delivered)
    return {item: t for item, t in targets.items() if item not in done}


def map_to_cell(task: PickTask, storage: Sequence[str], boxes: Sequence[str] = ()) -> CellMapping:
    """ARC bin ids / box size ids -> the cell's location names (deployment order).

    One rule for each kind: if every id already is a location name of the cell it maps
    to itself; otherwise the ids, sorted, take the locations in the order given (bins
    "A", "B" -> "bin-a", "bin-b"). Sorting makes the result independent of the order of
    entries in the file. A mix of both, or more ids than locations, is an error.
    """
    return CellMapping(_map_ids(task, "bins", "bin_id", list(task.locations.bins), storage, "storage locations"),
                       _map_ids(task, "boxes", "size_id", list(task.locations.boxes), boxes, "box locations"))


def _map_ids(task: PickTask, name: str, id_key: str, ids: list[str], names: Sequence[str],
             what: str) -> dict[str, str]:
    path = task.location_file or Path("locations")
    cell = ", ".join(names) or "none"
    if all(i in names for i in ids):
        return {i: i for i in ids}
    for n, i in enumerate(ids):
        if i in names:
            raise TaskFileError(path, task.location_key(f"{name}[{n}].{id_key}"),
                                f"{i!r} is a location of the cell but other {name} are not; "
                                f"name every one by a cell location ({cell}) or none")
    if len(ids) > len(names):
        raise TaskFileError(path, task.location_key(name),
                            f"{len(ids)} {name} but the cell has {len(names)} {what} ({cell})")
    return dict(zip(sorted(ids), names))


# -- sim scenarios -------------------------------------------------------------------
def generate_pick_task(bin_contents: Mapping[str, Sequence[str]], order_sizes: Sequence[str], n_items: int,
                       seed: int, directory: str | Path) -> PickTask:
    """Draw an order of `n_items` from `bin_contents`, write both files, load them back.

    The same arguments give the same files. The items are split over the boxes of
    `order_sizes` as evenly as possible, the first boxes taking the extra ones (10 items
    over 3 boxes: 4, 3, 3). Loading back checks the result like any hand-written task.
    """
    items = [item for contents in bin_contents.values() for item in contents]
    if not order_sizes or len(set(order_sizes)) != len(order_sizes):
        raise ValueError(f"order_sizes must be distinct box size ids, got {list(order_sizes)!r}")
    if not len(order_sizes) <= n_items <= len(items):
        raise ValueError(f"n_items must be from {len(order_sizes)} (one per box) to {len(items)} "
                         f"(the items in the bins), got {n_items}")
    rng = random.Random(seed)
    chosen = rng.sample(items, n_items)
    per_box, extra = divmod(n_items, len(order_sizes))
    orders, start = [], 0
    for k, size_id in enumerate(order_sizes):
        count = per_box + (1 if k < extra else 0)
        orders.append({"size_id": size_id, "contents": chosen[start:start + count]})
        start += count
    locations = ItemLocations({b: list(c) for b, c in bin_contents.items()}, {s: [] for s in order_sizes}, [])
    directory = Path(directory)
    write_item_locations(directory / LOCATION_FILE, locations)
    _write_json(directory / ORDER_FILE, {"orders": orders})
    return load_pick_task(directory)

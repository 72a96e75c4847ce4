"""The pick task's setup and end: task files in, the goal and the start state out, the
final item location file written back.

A real cell is told its task by files (`pickfirst run --task pick --task-file DIR`). In
the simulator, without a file, the task is drawn from what the storage bins really
hold (`generate_pick_task`, seeded) and its files are written into the run directory,
so every sim run can be replayed on its own files. A file given to the simulator must
agree with it: a wrong inventory is a clear error before anything moves.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from executive.task_files import (
    LOCATION_FILE,
    CellMapping,
    ItemLocations,
    PickTask,
    TaskFileError,
    generate_pick_task,
    load_pick_task,
    map_to_cell,
    write_item_locations,
)
from hal.cell import Cell


@dataclass
class PickSetup:
    task: PickTask
    mapping: CellMapping
    initial: dict[str, list[str]]  # location name -> items, for the state tracker
    targets: dict[str, str]  # ordered item -> box location
    files: Path  # where the task's files are


def prepare_pick(cell: Cell, task_file: Path | None, run_dir: Path, seed: int, order_items: int) -> PickSetup:
    """Load (or, in sim, draw) the task, map it onto the cell, and check it against the simulator."""
    truth = cell.ground_truth
    boxes = cell.boxes()
    if not boxes:
        raise TaskFileError(Path("deployment"), "locations", "a pick task needs locations with kind = 'box'")
    if task_file is None:
        if truth is None:
            raise TaskFileError(Path("--task-file"), "task", "a pick task on a real cell needs --task-file "
                                                              "(item_location_file.json + order_file.json)")
        contents = {name: truth.contents(name) for name in cell.storage()}
        files = run_dir / "task"
        try:
            task = generate_pick_task(contents, boxes, order_items, seed, files)
        except ValueError as exc:  # more (or fewer) items than the bins and boxes allow
            raise TaskFileError(Path("--order-items"), "order_items", str(exc)) from exc
    else:
        task = load_pick_task(task_file)
        files = Path(task_file)
    mapping = map_to_cell(task, cell.storage(), boxes)
    initial = {mapping.bins[b]: list(items) for b, items in task.locations.bins.items()}
    for size_id, items in task.locations.boxes.items():
        initial[mapping.boxes[size_id]] = list(items)
    initial.setdefault(cell.source(), []).extend(task.locations.tote)
    if truth is not None and task_file is not None:
        _check_against_truth(task, initial, cell)
    targets = {item: mapping.boxes[order.size_id] for order in task.orders for item in order.contents}
    return PickSetup(task, mapping, initial, targets, files)


def _check_against_truth(task: PickTask, initial: dict[str, list[str]], cell: Cell) -> None:
    truth = cell.ground_truth
    for location, items in initial.items():
        actual = sorted(truth.contents(location))  # type: ignore[union-attr]
        if sorted(items) != actual:
            raise TaskFileError(task.location_file or Path(LOCATION_FILE), location,
                                f"the simulator's {location} holds {actual}, not {sorted(items)}")


def write_final_locations(setup: PickSetup, snapshot: dict[str, list[str]], source: str, path: Path) -> Path:
    """The ARC end-of-task file: where the state tracker says every item is now."""
    bins = {bin_id: list(snapshot.get(loc, [])) for bin_id, loc in setup.mapping.bins.items()}
    boxes = {size_id: list(snapshot.get(loc, [])) for size_id, loc in setup.mapping.boxes.items()}
    return write_item_locations(path, ItemLocations(bins, boxes, list(snapshot.get(source, []))))

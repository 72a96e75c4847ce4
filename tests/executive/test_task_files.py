"""ARC 2017 task files: loading, the errors a person sees, writing, mapping, generation."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from executive.config import ConfigError
from executive.task_files import (
    CellMapping, ItemLocations, Order, PickTask, TaskFileError, generate_pick_task, load_box_sizes,
    load_item_locations, load_orders, load_pick_task, map_to_cell, pick_targets, remaining,
    write_item_locations,
)

# The shape of the ARC 2017 example pick task (jsk_apc's copy of the official files), shortened.
LOCATIONS = {
    "bins": [
        {"bin_id": "A", "contents": ["ice_cube_tray", "composition_book", "mouse_traps"]},
        {"bin_id": "B", "contents": ["hanes_socks", "tennis_ball_container", "irish_spring_soap"]},
    ],
    "boxes": [{"size_id": "A1", "contents": []}, {"size_id": "1B2", "contents": []}],
    "tote": {"contents": []},
}
ORDERS = {"orders": [
    {"size_id": "A1", "contents": ["mouse_traps", "irish_spring_soap"]},
    {"size_id": "1B2", "contents": ["hanes_socks"]},
]}
BOX_SIZES = {"boxes": [{"size_id": "A1", "dimensions": [0.254, 0.178, 0.083]},
                       {"size_id": "1B2", "dimensions": [0.394, 0.330, 0.089]}]}


def task_dir(tmp_path: Path, locations=LOCATIONS, orders=ORDERS, box_sizes=None) -> Path:
    d = tmp_path / "task"
    d.mkdir(exist_ok=True)
    for name, data in (("item_location_file.json", locations), ("order_file.json", orders),
                       ("box_sizes.json", box_sizes)):
        if data is not None:
            (d / name).write_text(data if isinstance(data, str) else json.dumps(data, indent=4))
    return d


def edited(data, **changes):
    out = json.loads(json.dumps(data))
    for dotted, value in changes.items():
        *path, last = dotted.split("__")
        node = out
        for part in path:
            node = node[int(part)] if part.isdigit() else node[part]
        node[int(last) if last.isdigit() else last] = value
    return out


def error(path: Path) -> TaskFileError:
    with pytest.raises(TaskFileError) as info:
        load_pick_task(path)
    return info.value


# -- loading -------------------------------------------------------------------------
def test_directory_task_loads(tmp_path):
    task = load_pick_task(task_dir(tmp_path, box_sizes=BOX_SIZES))
    assert task.locations.bins["A"] == ["ice_cube_tray", "composition_book", "mouse_traps"]
    assert task.locations.boxes == {"A1": [], "1B2": []}
    assert task.locations.tote == []
    assert task.orders == [Order("A1", ("mouse_traps", "irish_spring_soap")), Order("1B2", ("hanes_socks",))]
    assert task.box_sizes["A1"] == (0.254, 0.178, 0.083)


def test_combined_file_loads_the_same_task(tmp_path):
    path = tmp_path / "task.json"
    path.write_text(json.dumps({"item_location": LOCATIONS, "orders": ORDERS["orders"]}))
    combined, separate = load_pick_task(path), load_pick_task(task_dir(tmp_path))
    assert combined.locations == separate.locations and combined.orders == separate.orders


def test_single_file_loaders(tmp_path):
    d = task_dir(tmp_path, box_sizes=BOX_SIZES)
    assert load_item_locations(d / "item_location_file.json").bins.keys() == {"A", "B"}
    assert [o.size_id for o in load_orders(d / "order_file.json")] == ["A1", "1B2"]
    assert set(load_box_sizes(d / "box_sizes.json")) == {"A1", "1B2"}


def test_stow_location_file_needs_no_boxes(tmp_path):
    path = tmp_path / "stow.json"
    path.write_text(json.dumps({"bins": [{"bin_id": "A", "contents": []}], "tote": {"contents": ["blob017-red"]}}))
    locs = load_item_locations(path)
    assert locs.boxes == {} and locs.tote == ["blob017-red"]


def test_task_file_error_is_a_config_error():
    assert issubclass(TaskFileError, ConfigError)


# -- errors: each names the file and the key -------------------------------------------
def test_missing_file_in_directory(tmp_path):
    d = task_dir(tmp_path)
    (d / "order_file.json").unlink()
    exc = error(d)
    assert str(exc).startswith(f"{d / 'order_file.json'}: missing")


def test_missing_path(tmp_path):
    exc = error(tmp_path / "nope.json")
    assert str(exc) == f"{tmp_path / 'nope.json'}: no such file"


def test_invalid_json_gives_the_line(tmp_path):
    d = task_dir(tmp_path, orders='{\n  "orders": [\n    {"size_id": "A1" "contents": []}\n  ]\n}\n')
    exc = error(d)
    assert exc.file == str(d / "order_file.json")
    assert "not valid JSON (line 3, column" in str(exc)


def test_duplicate_json_key(tmp_path):
    d = task_dir(tmp_path, orders='{"orders": [], "orders": []}')
    assert "duplicate key 'orders'" in str(error(d))


LOCATION_CASES = [
    (edited(LOCATIONS, bins="A"), "bins", "expected a list of {bin_id, contents} objects, got a string"),
    (edited(LOCATIONS, bins__0__contents="ice_cube_tray"), "bins[0].contents", "expected a list of item names"),
    (edited(LOCATIONS, bins__0__contents__1=7), "bins[0].contents[1]", "expected an item name"),
    (edited(LOCATIONS, bins__0__contents__1=""), "bins[0].contents[1]", "expected an item name"),
    (edited(LOCATIONS, bins__1__bin_id=2), "bins[1].bin_id", "expected a bin id"),
    (edited(LOCATIONS, bins__1__items=[]), "bins[1].items", "unknown key; expected one of bin_id, contents"),
    (edited(LOCATIONS, shelf=[]), "shelf", "unknown key; expected one of bins, boxes, tote"),
    ({"boxes": []}, "bins", "missing"),
    (edited(LOCATIONS, bins__1__bin_id="A"), "bins[1].bin_id", "duplicate bin id 'A' (also bins[0])"),
    (edited(LOCATIONS, boxes__1__size_id="A1"), "boxes[1].size_id", "duplicate box size id 'A1'"),
    (edited(LOCATIONS, bins__1__contents__0="ice_cube_tray"), "bins[1].contents[0]",
     "item 'ice_cube_tray' is also at bins[0].contents[0] (bin 'A')"),
    (edited(LOCATIONS, tote={"contents": ["hanes_socks"]}), "tote.contents[0]", "is also at bins[1].contents[0]"),
    (edited(LOCATIONS, tote=["x"]), "tote", "expected an object with contents"),
]


@pytest.mark.parametrize("locations, key, expected", LOCATION_CASES, ids=[c[1] for c in LOCATION_CASES])
def test_location_file_errors(tmp_path, locations, key, expected):
    d = task_dir(tmp_path, locations=locations)
    exc = error(d)
    assert exc.file == str(d / "item_location_file.json")
    assert exc.key == key
    assert expected in exc.expected


ORDER_CASES = [
    ({"orders": [], "extra": 1}, "extra", "unknown key; expected one of orders"),
    (edited(ORDERS, orders={}), "orders", "expected a list"),
    (edited(ORDERS, orders__0__box="A1"), "orders[0].box", "unknown key"),
    (edited(ORDERS, orders__1__contents=[]), "orders[1].contents", "expected at least one item"),
    (edited(ORDERS, orders__1__size_id="A1"), "orders[1].size_id", "duplicate order for box 'A1' (also orders[0])"),
    (edited(ORDERS, orders__1__contents=["mouse_traps"]), "orders[1].contents[0]",
     "item 'mouse_traps' is also ordered at orders[0].contents[0]"),
    (edited(ORDERS, orders__1__size_id="1AD"), "orders[1].size_id",
     "box '1AD' is not among the boxes of item_location_file.json (it lists: A1, 1B2)"),
    (edited(ORDERS, orders__1__contents=["windex"]), "orders[1].contents[0]",
     "item 'windex' is in no bin of item_location_file.json"),
]


@pytest.mark.parametrize("orders, key, expected", ORDER_CASES, ids=[c[1] for c in ORDER_CASES])
def test_order_file_errors(tmp_path, orders, key, expected):
    d = task_dir(tmp_path, orders=orders)
    exc = error(d)
    assert exc.file == str(d / "order_file.json")
    assert exc.key == key
    assert expected in exc.expected
    assert str(exc) == f"{d / 'order_file.json'}: {key}: {exc.expected}"


def test_ordered_item_already_in_a_box(tmp_path):
    locations = edited(LOCATIONS, boxes__0__contents=["mouse_traps"],
                       bins__0__contents=["ice_cube_tray", "composition_book"])
    exc = error(task_dir(tmp_path, locations=locations))
    assert exc.key == "orders[0].contents[0]" and "(it is already in box 'A1')" in exc.expected


def test_box_missing_from_box_sizes(tmp_path):
    d = task_dir(tmp_path, box_sizes={"boxes": BOX_SIZES["boxes"][:1]})
    exc = error(d)
    assert (exc.file, exc.key) == (str(d / "item_location_file.json"), "boxes[1].size_id")
    assert "'1B2' is not in box_sizes.json" in exc.expected


def test_bad_box_dimensions(tmp_path):
    d = task_dir(tmp_path, box_sizes=edited(BOX_SIZES, boxes__0__dimensions=[0.2, -1, 0.1]))
    exc = error(d)
    assert (exc.file, exc.key) == (str(d / "box_sizes.json"), "boxes[0].dimensions")


def test_combined_file_errors_name_the_section(tmp_path):
    path = tmp_path / "task.json"
    path.write_text(json.dumps({"item_location": edited(LOCATIONS, bins__1__bin_id="A"), "orders": []}))
    exc = error(path)
    assert (exc.file, exc.key) == (str(path), "item_location.bins[1].bin_id")
    path.write_text(json.dumps({"item_location": LOCATIONS, "orders": [{"size_id": "K3", "contents": ["x"]}]}))
    exc = error(path)
    assert exc.key == "orders[0].size_id" and "boxes of item_location" in exc.expected
    path.write_text(json.dumps({"orders": []}))
    assert error(path).key == "item_location"


def test_cli_style_one_line(tmp_path):
    """The message is one line, as the CLI prints it for any ConfigError."""
    d = task_dir(tmp_path, orders=edited(ORDERS, orders__1__contents=["windex"]))
    code = ("import sys; from executive.task_files import load_pick_task\n"
            "from executive.config import ConfigError\n"
            f"try: load_pick_task({str(d)!r})\n"
            "except ConfigError as e: print(e); sys.exit(2)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 2 and out.stdout.count("\n") == 1 and "orders[1].contents[0]" in out.stdout


# -- writing and the task helpers ----------------------------------------------------
def test_round_trip(tmp_path):
    task = load_pick_task(task_dir(tmp_path))
    final = task.locations.moved("mouse_traps", size_id="A1").moved("hanes_socks", size_id="1B2")
    path = write_item_locations(tmp_path / "out" / "item_location_file.json", final)
    again = load_item_locations(path)
    assert again == final
    assert again.where("mouse_traps") == ("box", "A1") and again.where("ice_cube_tray") == ("bin", "A")
    assert json.loads(path.read_text())["tote"] == {"contents": []}
    assert not list(path.parent.glob(".*.tmp"))
    assert task.locations.where("mouse_traps") == ("bin", "A")  # moved() copies


def test_pick_targets_and_remaining(tmp_path):
    task = load_pick_task(task_dir(tmp_path))
    targets = pick_targets(task)
    assert targets == {"mouse_traps": ("A", "A1"), "irish_spring_soap": ("B", "A1"), "hanes_socks": ("B", "1B2")}
    assert list(remaining(task, ["mouse_traps"])) == ["irish_spring_soap", "hanes_socks"]
    now = task.locations.moved("hanes_socks", size_id="1B2").moved("mouse_traps", size_id="1B2")  # wrong box
    assert list(remaining(task, now)) == ["mouse_traps", "irish_spring_soap"]


# -- mapping to the cell -------------------------------------------------------------
def test_arc_ids_map_sorted_onto_cell_locations(tmp_path):
    locations = edited(LOCATIONS)
    locations["bins"].reverse()  # file order does not matter
    task = load_pick_task(task_dir(tmp_path, locations=locations))
    mapping = map_to_cell(task, ["bin-a", "bin-b", "bin-c"], ["box-1", "box-2"])
    assert mapping == CellMapping({"A": "bin-a", "B": "bin-b"}, {"1B2": "box-1", "A1": "box-2"})


def test_cell_names_map_to_themselves():
    task = PickTask(ItemLocations({"bin-b": ["x"], "bin-a": []}, {"box-1": []}), [Order("box-1", ("x",))])
    assert map_to_cell(task, ["bin-a", "bin-b"], ["box-1"]) == CellMapping(
        {"bin-b": "bin-b", "bin-a": "bin-a"}, {"box-1": "box-1"})


def test_mapping_errors(tmp_path):
    d = task_dir(tmp_path)
    task = load_pick_task(d)
    with pytest.raises(TaskFileError) as info:
        map_to_cell(task, ["bin-a"], ["box-1", "box-2"])
    assert (info.value.file, info.value.key) == (str(d / "item_location_file.json"), "bins")
    assert "2 bins but the cell has 1 storage locations (bin-a)" in info.value.expected
    with pytest.raises(TaskFileError) as info:
        map_to_cell(task, ["bin-a", "B"], ["box-1", "box-2"])
    assert info.value.key == "bins[1].bin_id" and "name every one by a cell location" in info.value.expected
    with pytest.raises(TaskFileError) as info:
        map_to_cell(task, ["bin-a", "bin-b"])
    assert info.value.key == "boxes" and "has 0 box locations (none)" in info.value.expected


# -- generated sim tasks -------------------------------------------------------------
BIN_CONTENTS = {"bin-a": [f"blob{i:03d}-red" for i in range(8)], "bin-b": [f"blob{i:03d}-blue" for i in range(8, 14)]}


def test_generation_is_deterministic_per_seed(tmp_path):
    one = generate_pick_task(BIN_CONTENTS, ["A1", "1B2", "K3"], 10, seed=3, directory=tmp_path / "one")
    two = generate_pick_task(BIN_CONTENTS, ["A1", "1B2", "K3"], 10, seed=3, directory=tmp_path / "two")
    other = generate_pick_task(BIN_CONTENTS, ["A1", "1B2", "K3"], 10, seed=4, directory=tmp_path / "other")
    for name in ("item_location_file.json", "order_file.json"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes()
    assert one.orders != other.orders
    assert [len(o.contents) for o in one.orders] == [4, 3, 3]
    assert one.locations.bins == BIN_CONTENTS and one.locations.boxes == {"A1": [], "1B2": [], "K3": []}
    assert all(bin_id in BIN_CONTENTS for bin_id, _ in pick_targets(one).values())
    assert load_pick_task(tmp_path / "one").orders == one.orders


def test_generation_rejects_impossible_requests(tmp_path):
    with pytest.raises(ValueError, match="n_items"):
        generate_pick_task(BIN_CONTENTS, ["A1"], 15, seed=0, directory=tmp_path)
    with pytest.raises(ValueError, match="n_items"):
        generate_pick_task(BIN_CONTENTS, ["A1", "1B2"], 1, seed=0, directory=tmp_path)
    with pytest.raises(ValueError, match="distinct"):
        generate_pick_task(BIN_CONTENTS, ["A1", "A1"], 4, seed=0, directory=tmp_path)
